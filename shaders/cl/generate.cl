// Integer hashes of the terrain generator (the subset the renderer needs: bump-map lattice values).
//
// Twin of crates/terrain-core/src/reference/generate.rs (`hash_u32`, `hash3`). GPU generation of
// whole chunks will extend this file; until then only the hashes live here.
#pragma OPENCL FP_CONTRACT OFF

// "lowbias32" (C. Wellons); uint multiplication wraps like Rust's wrapping_mul.
uint hash_u32(uint x) {
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

uint hash3(int x, int y, int z, uint seed) {
    uint h = hash_u32(seed ^ ((uint)x * 0x8da6b343u));
    h = hash_u32(h ^ ((uint)y * 0xd8163841u));
    return hash_u32(h ^ ((uint)z * 0xcb1ab31fu));
}
