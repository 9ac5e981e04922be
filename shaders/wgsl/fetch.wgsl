// Storage micro-benchmark: buffers vs 3D textures (analogue of the 2014 thesis' Table 6.1).
// Twin of shaders/cl/fetch.cl; host: crates/render-wgpu/src/fetch.rs.
//
// One chunk of N^3 voxels, (N+1)^3 f32 samples, x fastest: sample (x, y, z) is
// samples[x + S * (y + S * z)] with S = N + 1 (texel (x, y, z) of the 3D texture).
//
// Order (override constants OUTER, MIDDLE, INNER: axis numbers, 0 = x = i, 1 = y = j, 2 = z = k).
// An order "abc" is a loop nest, outermost first: a = OUTER, b = MIDDLE, c = INNER. The invocation
// id drives the axes so:
//   gid.x (fastest-varying, along a workgroup row) -> axis INNER
//   gid.y                                          -> axis MIDDLE
//   gid.z (slowest)                                -> axis OUTER
// e.g. "kji" = (OUTER, MIDDLE, INNER) = (z, y, x): neighbouring invocations read neighbouring x, the
// contiguous direction of the buffer; "ijk" puts z on gid.x (stride S^2 between neighbours).
// The constants are resolved when the pipeline is created, so the index math is straight-line.
//
// Output: the sum of the voxel's 8 corner samples, written at the invocation's linear index
// gid.x + N * (gid.y + N * gid.z) (coalesced in every order, so the orders differ only in their
// reads); the host permutes back to voxel order x + N * (y + N * z).
//
// Sum order (bit-exact with the Rust twin `cpu_sums`), c_abc = sample(x + a, y + b, z + c):
//   ((((((c000 + c100) + c010) + c110) + c001) + c101) + c011) + c111
// Additions only (no product to contract), left to right.

override N: u32 = 16u;
override OUTER: u32 = 0u;
override MIDDLE: u32 = 1u;
override INNER: u32 = 2u;
override GROUP: u32 = 64u;

@group(0) @binding(0) var<storage, read> samples: array<f32>;
@group(0) @binding(1) var volume: texture_3d<f32>;
@group(0) @binding(2) var<storage, read_write> sums: array<f32>;

// The voxel (x, y, z) of an invocation (gid.x < N, checked by the caller).
fn voxel_of(gid: vec3<u32>) -> vec3<u32> {
    var p: vec3<u32>;
    p[INNER] = gid.x;
    p[MIDDLE] = gid.y;
    p[OUTER] = gid.z;
    return p;
}

fn out_index(gid: vec3<u32>) -> u32 {
    return gid.x + N * (gid.y + N * gid.z);
}

fn buf(x: u32, y: u32, z: u32) -> f32 {
    let s = N + 1u;
    return samples[x + s * (y + s * z)];
}

fn tex(x: u32, y: u32, z: u32) -> f32 {
    return textureLoad(volume, vec3<u32>(x, y, z), 0).x;
}

@compute @workgroup_size(GROUP, 1, 1)
fn fetch_buffer(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= N) {
        return;
    }
    let p = voxel_of(gid);
    let x = p.x;
    let y = p.y;
    let z = p.z;
    var s = buf(x, y, z);
    s = s + buf(x + 1u, y, z);
    s = s + buf(x, y + 1u, z);
    s = s + buf(x + 1u, y + 1u, z);
    s = s + buf(x, y, z + 1u);
    s = s + buf(x + 1u, y, z + 1u);
    s = s + buf(x, y + 1u, z + 1u);
    s = s + buf(x + 1u, y + 1u, z + 1u);
    sums[out_index(gid)] = s;
}

@compute @workgroup_size(GROUP, 1, 1)
fn fetch_texture(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= N) {
        return;
    }
    let p = voxel_of(gid);
    let x = p.x;
    let y = p.y;
    let z = p.z;
    var s = tex(x, y, z);
    s = s + tex(x + 1u, y, z);
    s = s + tex(x, y + 1u, z);
    s = s + tex(x + 1u, y + 1u, z);
    s = s + tex(x, y, z + 1u);
    s = s + tex(x + 1u, y, z + 1u);
    s = s + tex(x, y + 1u, z + 1u);
    s = s + tex(x + 1u, y + 1u, z + 1u);
    sums[out_index(gid)] = s;
}
