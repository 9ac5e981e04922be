// Occupancy bits and chunk boxes on the device: `occupancy_words` (one invocation per word), then
// `box_words` (one workgroup per slice of BOX_GROUP * BOX_ITEM_WORDS words), then `chunk_box` (one
// invocation per chunk).
//
// Twin of crates/terrain-core/src/reference/occupancy.rs (`occupancy_words`, `box_words`, `chunk_box`, `chunk_kind`),
// same names. A standalone module composed after the generated header shared.wgsl (OccParams,
// ChunkRecord, CHUNK_*, PRECISION_*, OCC_GROUP, BOX_GROUP) and decode.wgsl; the host is
// crates/render-wgpu/src/resident.rs.
// One dispatch covers the jobs of one sample page; a job is (record, sample word offset, occupancy
// word offset, 0).
//
// Deviations: `load_sample` reads the bound page instead of a slice; a job's scratch is OCC_FLAG_WORDS
// words of `flags` (resident::occ_flags: differs 0, low 0xFFFFFFFF, end 0): the "some sample differs"
// flag an atomic OR, the box workgroup atomics folded by global atomic min/max (all
// order-independent, so the result is the reference's). Decoding is decode.wgsl's (composed before
// this module), so every decoded value - and with it every bit - is the CPU's.

@group(0) @binding(0) var<uniform> params: OccParams;
@group(0) @binding(1) var<storage, read> jobs: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> samples: array<u32>;
@group(0) @binding(3) var<storage, read_write> occupancy: array<u32>;
@group(0) @binding(4) var<storage, read_write> flags: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> records: array<ChunkRecord>;

// Sample `i` of the chunk whose words start at `base` (world::load_sample; decode.wgsl).
fn load_sample(base: u32, i: u32) -> f32 {
    return decode_sample(params.prec, samples[base + sample_word(params.prec, i)], i);
}

// Cell of occupancy bit `i` (occupancy.rs `bit_cell`: bricks of 4^3 cells, 64 bits each); w = 0 for
// the always-clear bits of edge bricks past the chunk's edge.
fn bit_cell(n: u32, i: u32) -> vec4<u32> {
    let nb = (n + 3u) / 4u;
    let b = i >> 6u;
    let j = i & 63u;
    let c = vec3<u32>((b % nb) * 4u + (j & 3u), ((b / nb) % nb) * 4u + ((j >> 2u) & 3u), (b / (nb * nb)) * 4u + (j >> 4u));
    let ok = c.x < n && c.y < n && c.z < n && b < nb * nb * nb;
    return vec4<u32>(c, select(0u, 1u, ok));
}

// The layers y_lo..y_hi (hi exclusive; lo > hi: none) of the cells of occupancy word `w`'s set bits:
// a word is half a 4^3 brick, and its bit k lies in layer (k >> 2) & 3 of the brick (`bit_cell`), so
// four masks give the range without visiting the bits (padding bits past the chunk's edge are
// always clear).
fn word_y_range(n: u32, w: u32, bits: u32) -> vec2<u32> {
    let nb = (n + 3u) / 4u;
    let by = (((w >> 1u) / nb) % nb) * 4u;
    var lo = 0xFFFFFFFFu;
    var hi = 0u;
    for (var yy = 0u; yy < 4u; yy++) {
        if ((bits & (0x000F000Fu << (4u * yy))) != 0u) {
            lo = min(lo, by + yy);
            hi = max(hi, by + yy + 1u);
        }
    }
    return vec2<u32>(lo, hi);
}

// The lowest brick (xyz) of the cell box, clamped into the chunk, and its bricks per axis (reference
// `cell_bricks_lo`, `cell_bricks_dims`).
fn cell_bricks_lo() -> vec3<u32> {
    let n = params.chunk_size;
    return min(params.cell_lo.xyz, vec3<u32>(n - 1u)) >> vec3<u32>(2u);
}

fn cell_bricks_dims() -> vec3<u32> {
    let n = params.chunk_size;
    let c_lo = min(params.cell_lo.xyz, vec3<u32>(n - 1u));
    let c_hi = min(params.cell_hi.xyz, vec3<u32>(n - 1u));
    return select((c_hi >> vec3<u32>(2u)) - (c_lo >> vec3<u32>(2u)) + vec3<u32>(1u), vec3<u32>(0u), c_hi < c_lo);
}

// The bricks occupancy_words visits: those that meet the cell box (reference `box_brick_count`).
fn box_brick_count() -> u32 {
    let d = cell_bricks_dims();
    return d.x * d.y * d.z;
}

// Brick index of the i-th brick of the box (reference `box_brick`).
fn box_brick(i: u32) -> u32 {
    let lo = cell_bricks_lo();
    let d = cell_bricks_dims();
    let nb = (params.chunk_size + 3u) / 4u;
    let bx = lo.x + i % d.x;
    let by = lo.y + (i / d.x) % d.y;
    let bz = lo.z + i / (d.x * d.y);
    return bx + nb * (by + nb * bz);
}

// The brick's two words as its 64 invocations set them, and whether a recomputed corner differs.
var<workgroup> brick_bits: array<atomic<u32>, 2>;
var<workgroup> brick_differs: atomic<u32>;

// One workgroup per brick of the cell box (workgroups x, y), z the job; invocation j is the brick's
// cell j, bit j of its 64 (reference `occupancy_words`, which computes a word: the same bits): a
// cell in the box gets the bit of its 8 corners, one outside keeps its bit, one past the chunk's
// edge is 0. Each invocation reads 8 samples (a word of 32 cells read 256 in one invocation).
@compute @workgroup_size(OCC_GROUP)
fn occupancy_words(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = wid.y * nwg.x + wid.x;
    let job = wid.z;
    if (i >= box_brick_count() || job >= params.job_count) {
        return;
    }
    if (lid == 0u) {
        atomicStore(&brick_bits[0], 0u);
        atomicStore(&brick_bits[1], 0u);
        atomicStore(&brick_differs, 0u);
    }
    workgroupBarrier();
    let brick = box_brick(i);
    let w = 2u * brick + (lid >> 5u);
    let j = lid & 31u;
    let base = jobs[job].y;
    let oi = jobs[job].z + w;
    let n = params.chunk_size;
    let s = n + 1u;
    let lo = params.cell_lo.xyz;
    let hi = params.cell_hi.xyz;
    let c = bit_cell(n, w * 32u + j);
    var bit = 0u;
    if (c.w != 0u) {
        let x = c.x;
        let y = c.y;
        let z = c.z;
        if (x < lo.x || x > hi.x || y < lo.y || y > hi.y || z < lo.z || z > hi.z) {
            bit = (occupancy[oi] >> j) & 1u;
        } else {
            let s0 = load_sample(base, 0u);
            let b = x + s * (y + s * z);
            var mn = 0.0f;
            var mx = 0.0f;
            var differs = false;
            for (var k = 0u; k < 8u; k++) {
                let v = load_sample(base, b + (k & 1u) + s * ((k >> 1u) & 1u) + s * s * (k >> 2u));
                if (v != s0) {
                    differs = true;
                }
                if (k == 0u) {
                    mn = v;
                    mx = v;
                } else {
                    mn = min(mn, v);
                    mx = max(mx, v);
                }
            }
            if (mn <= params.iso && params.iso <= mx) {
                bit = 1u;
            }
            if (differs) {
                atomicOr(&brick_differs, 1u);
            }
        }
    }
    if (bit != 0u) {
        atomicOr(&brick_bits[lid >> 5u], 1u << j);
    }
    workgroupBarrier();
    if (lid < 2u) {
        occupancy[jobs[job].z + 2u * brick + lid] = atomicLoad(&brick_bits[lid]);
    }
    if (lid == 0u && atomicLoad(&brick_differs) != 0u) {
        atomicOr(&flags[job * OCC_FLAG_WORDS], 1u);
    }
}

var<workgroup> box_lo: atomic<u32>;
var<workgroup> box_hi: atomic<u32>;

// Workgroup x: the slice of BOX_GROUP * BOX_ITEM_WORDS words, y: the job. The layers of the slice's set
// bits (reference `box_words`), reduced per invocation, then in the workgroup, then folded into the
// job's scratch.
@compute @workgroup_size(BOX_GROUP)
fn box_words(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let job = wid.y;
    if (lid == 0u) {
        atomicStore(&box_lo, 0xFFFFFFFFu);
        atomicStore(&box_hi, 0u);
    }
    workgroupBarrier();
    let valid = job < params.job_count;
    if (valid) {
        let o = jobs[job].z;
        let n = params.chunk_size;
        var my_lo = 0xFFFFFFFFu;
        var my_hi = 0u;
        for (var k = 0u; k < BOX_ITEM_WORDS; k++) {
            let w = (wid.x * BOX_ITEM_WORDS + k) * BOX_GROUP + lid;
            if (w < params.occ_words) {
                let r = word_y_range(n, w, occupancy[o + w]);
                my_lo = min(my_lo, r.x);
                my_hi = max(my_hi, r.y);
            }
        }
        if (my_lo <= my_hi) {
            atomicMin(&box_lo, my_lo);
            atomicMax(&box_hi, my_hi);
        }
    }
    workgroupBarrier();
    if (!valid || lid != 0u) {
        return;
    }
    let lo = atomicLoad(&box_lo);
    let hi = atomicLoad(&box_hi);
    if (lo <= hi) {
        atomicMin(&flags[job * OCC_FLAG_WORDS + 1u], lo);
        atomicMax(&flags[job * OCC_FLAG_WORDS + 2u], hi);
    }
}

// One invocation per job: the record's kind and box from the job's scratch (reference `chunk_box`,
// `chunk_kind`).
@compute @workgroup_size(OCC_GROUP)
fn chunk_box(@builtin(global_invocation_id) gid: vec3<u32>) {
    let job = gid.x;
    if (job >= params.job_count) {
        return;
    }
    let r = jobs[job].x;
    var lo = atomicLoad(&flags[job * OCC_FLAG_WORDS + 1u]);
    var hi = atomicLoad(&flags[job * OCC_FLAG_WORDS + 2u]);
    if (lo > hi) {
        lo = 0u;
        hi = 0u;
    }
    var kind = CHUNK_DENSE;
    if (params.classify != 0u && atomicLoad(&flags[job * OCC_FLAG_WORDS]) == 0u) {
        let s0 = load_sample(jobs[job].y, 0u);
        kind = select(CHUNK_AIR, CHUNK_SOLID, s0 >= params.iso);
        lo = 0u;
        hi = 0u;
    }
    records[r].kind = kind;
    records[r].y_min = lo;
    records[r].y_max = hi;
}
