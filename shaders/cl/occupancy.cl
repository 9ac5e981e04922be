// Occupancy bits and chunk boxes on the device: `occupancy_words` (one work-item per word), then
// `box_words` (one work-group per slice of BOX_GROUP * BOX_ITEM_WORDS words), then `chunk_box` (one
// work-item per chunk).
//
// Twin of crates/terrain-core/src/reference/occupancy.rs (`occupancy_words`, `box_words`, `chunk_box`, `chunk_kind`)
// and of shaders/wgsl/occupancy.wgsl, same names. Part of the compute program only
// (render_ocl::compute::COMPUTE_SOURCES, built with GENERATE_KERNELS=1, after generate.cl, whose
// `decode` it uses); the host is crates/render-ocl/src/resident.rs. One dispatch covers the jobs of
// one sample page; a job is (record, sample word offset, occupancy word offset, 0).
//
// Contract: the same bit per cell as `Occupancy::compute` (`cell_bit` on the 8 corner samples), the
// same tight box (`y_min..y_max` of the layers with a set bit, 0..0 for none) and, with `classify`, the
// same kind as world::generate_chunk's uniform elision. Decoding goes through generate.cl's `decode`,
// whose 1 / 65535 and 1 / 255 are the f32 bit patterns Rust computes, so every decoded value - and
// with it every bit - is the CPU's.
//
// Deviations: `load_sample` reads the page buffer at a word offset instead of a slice; a job's scratch is
// OCC_FLAG_WORDS words of `flags` (resident::occ_flags: differs 0, low 0xFFFFFFFF, end 0): the "some
// sample differs" flag an atomic_or, the box reduced per work-item, then with atomic_min / atomic_max
// on __local words, then folded into the scratch by global atomics (order-independent, so the result
// is the reference's loop).
#pragma OPENCL FP_CONTRACT OFF

#if !GENERATE_KERNELS
#error "occupancy.cl belongs to the compute program (GENERATE_KERNELS=1, after generate.cl)"
#endif

// Sample `i` of the chunk whose packed words start at word `base` of `samples` (world::load_sample).
float load_sample(__global const uint* samples, uint prec, uint base, uint i) {
    switch (prec) {
    case PRECISION_F16:
    case PRECISION_U16:
        return decode(prec, (samples[base + (i >> 1)] >> ((i & 1u) * 16u)) & 0xFFFFu);
    case PRECISION_U8:
        return decode(prec, (samples[base + (i >> 2)] >> ((i & 3u) * 8u)) & 0xFFu);
    default:
        return as_float(samples[base + i]);
    }
}

// Cell of occupancy bit `i` (occupancy.rs `bit_cell`: bricks of 4^3 cells, 64 bits each); w = 0 for
// the always-clear bits of edge bricks past the chunk's edge.
uint4 bit_cell(uint n, uint i) {
    uint nb = (n + 3u) / 4u;
    uint b = i >> 6;
    uint j = i & 63u;
    uint4 c = (uint4)((b % nb) * 4u + (j & 3u), ((b / nb) % nb) * 4u + ((j >> 2) & 3u), (b / (nb * nb)) * 4u + (j >> 4), 0u);
    c.w = (c.x < n && c.y < n && c.z < n && b < nb * nb * nb) ? 1u : 0u;
    return c;
}

// The layers y_lo..y_hi (hi exclusive; lo > hi: none) of the cells of occupancy word `w`'s set bits:
// a word is half a 4^3 brick, and its bit k lies in layer (k >> 2) & 3 of the brick (`bit_cell`), so
// four masks give the range without visiting the bits (padding bits past the chunk's edge are
// always clear).
uint2 word_y_range(uint n, uint w, uint bits) {
    uint nb = (n + 3u) / 4u;
    uint by = (((w >> 1) / nb) % nb) * 4u;
    uint lo = 0xFFFFFFFFu;
    uint hi = 0u;
    for (uint yy = 0u; yy < 4u; yy++) {
        if ((bits & (0x000F000Fu << (4u * yy))) != 0u) {
            lo = min(lo, by + yy);
            hi = max(hi, by + yy + 1u);
        }
    }
    return (uint2)(lo, hi);
}

// Global id 0: the occupancy word of the job's chunk; global id 1: the job. The bits of cells
// 32w..32w+31 inside params->cell_lo..=cell_hi are recomputed, the others keep what the word held;
// the padding bits past the chunk's last cell are cleared.
// The lowest brick of the cell box, clamped into the chunk, and its bricks per axis (reference
// `cell_bricks_lo`, `cell_bricks_dims`).
uint3 cell_bricks_lo(__global const OccParams* params) {
    uint n = params->chunk_size;
    return min(params->cell_lo.xyz, (uint3)(n - 1u)) >> 2;
}

uint3 cell_bricks_dims(__global const OccParams* params) {
    uint n = params->chunk_size;
    uint3 c_lo = min(params->cell_lo.xyz, (uint3)(n - 1u));
    uint3 c_hi = min(params->cell_hi.xyz, (uint3)(n - 1u));
    uint3 d = (c_hi >> 2) - (c_lo >> 2) + (uint3)(1u);
    return (uint3)(c_hi.x < c_lo.x ? 0u : d.x, c_hi.y < c_lo.y ? 0u : d.y, c_hi.z < c_lo.z ? 0u : d.z);
}

// The bricks occupancy_words visits: those that meet the cell box (reference `box_brick_count`).
uint box_brick_count(__global const OccParams* params) {
    uint3 d = cell_bricks_dims(params);
    return d.x * d.y * d.z;
}

// Brick index of the i-th brick of the box (reference `box_brick`).
uint box_brick(__global const OccParams* params, uint i) {
    uint3 lo = cell_bricks_lo(params);
    uint3 d = cell_bricks_dims(params);
    uint nb = (params->chunk_size + 3u) / 4u;
    uint bx = lo.x + i % d.x;
    uint by = lo.y + (i / d.x) % d.y;
    uint bz = lo.z + i / (d.x * d.y);
    return bx + nb * (by + nb * bz);
}

// One work-group per brick of the cell box (group 0), group 1 the job; work-item j is the brick's
// cell j, bit j of its 64 (reference `occupancy_words`, which computes a word: the same bits): a cell
// in the box gets the bit of its 8 corners, one outside keeps its bit, one past the chunk's edge is 0.
__kernel __attribute__((reqd_work_group_size(OCC_GROUP, 1, 1))) void occupancy_words(
    __global const OccParams* params, __global const uint* jobs, __global const uint* samples,
    __global uint* occupancy, __global uint* flags) {
    __local uint brick_bits[2];
    __local uint brick_differs;
    uint i = (uint)get_group_id(0);
    uint job = (uint)get_group_id(1);
    uint lid = (uint)get_local_id(0);
    if (i >= box_brick_count(params) || job >= params->job_count) {
        return;
    }
    if (lid == 0u) {
        brick_bits[0] = 0u;
        brick_bits[1] = 0u;
        brick_differs = 0u;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    uint brick = box_brick(params, i);
    uint w = 2u * brick + (lid >> 5);
    uint j = lid & 31u;
    uint4 jb = vload4(job, jobs);
    uint base = jb.y;
    uint oi = jb.z + w;
    uint prec = params->prec;
    float iso = params->iso;
    uint n = params->chunk_size;
    uint s = n + 1u;
    uint3 lo = params->cell_lo.xyz;
    uint3 hi = params->cell_hi.xyz;
    uint4 c = bit_cell(n, w * 32u + j);
    uint bit = 0u;
    if (c.w != 0u) {
        uint x = c.x;
        uint y = c.y;
        uint z = c.z;
        if (x < lo.x || x > hi.x || y < lo.y || y > hi.y || z < lo.z || z > hi.z) {
            bit = (occupancy[oi] >> j) & 1u;
        } else {
            float s0 = load_sample(samples, prec, base, 0u);
            uint b = x + s * (y + s * z);
            float mn = 0.0f;
            float mx = 0.0f;
            bool differs = false;
            for (uint k = 0u; k < 8u; k++) {
                float v = load_sample(samples, prec, base, b + (k & 1u) + s * ((k >> 1) & 1u) + s * s * (k >> 2));
                if (v != s0) {
                    differs = true;
                }
                if (k == 0u) {
                    mn = v;
                    mx = v;
                } else {
                    // Samples are finite (the host refuses NaN and infinities), so min/max are exact.
                    mn = min(mn, v);
                    mx = max(mx, v);
                }
            }
            if (mn <= iso && iso <= mx) {
                bit = 1u;
            }
            if (differs) {
                atomic_or(&brick_differs, 1u);
            }
        }
    }
    if (bit != 0u) {
        atomic_or(&brick_bits[lid >> 5], 1u << j);
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid < 2u) {
        occupancy[jb.z + 2u * brick + lid] = brick_bits[lid];
    }
    if (lid == 0u && brick_differs != 0u) {
        atomic_or(&flags[job * OCC_FLAG_WORDS], 1u);
    }
}

// Work-group 0: the slice of BOX_GROUP * BOX_ITEM_WORDS words, 1: the job. The layers of the slice's
// set bits (reference `box_words`), reduced per work-item, then in the work-group, then folded into
// the job's scratch.
__kernel __attribute__((reqd_work_group_size(BOX_GROUP, 1, 1))) void box_words(
    __global const OccParams* params, __global const uint* jobs, __global const uint* occupancy,
    __global uint* flags) {
    __local uint box_lo;
    __local uint box_hi;
    uint job = (uint)get_group_id(1);
    uint lid = (uint)get_local_id(0);
    if (lid == 0u) {
        box_lo = 0xFFFFFFFFu;
        box_hi = 0u;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    bool valid = job < params->job_count;
    if (valid) {
        uint o = vload4(job, jobs).z;
        uint n = params->chunk_size;
        uint my_lo = 0xFFFFFFFFu;
        uint my_hi = 0u;
        for (uint k = 0u; k < BOX_ITEM_WORDS; k++) {
            uint w = ((uint)get_group_id(0) * BOX_ITEM_WORDS + k) * BOX_GROUP + lid;
            if (w < params->occ_words) {
                uint2 r = word_y_range(n, w, occupancy[o + w]);
                my_lo = min(my_lo, r.x);
                my_hi = max(my_hi, r.y);
            }
        }
        if (my_lo <= my_hi) {
            atomic_min(&box_lo, my_lo);
            atomic_max(&box_hi, my_hi);
        }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    if (!valid || lid != 0u) {
        return;
    }
    if (box_lo <= box_hi) {
        atomic_min(&flags[job * OCC_FLAG_WORDS + 1u], box_lo);
        atomic_max(&flags[job * OCC_FLAG_WORDS + 2u], box_hi);
    }
}

// One work-item per job: the record's kind and box from the job's scratch (reference `chunk_box`,
// `chunk_kind`).
__kernel void chunk_box(
    __global const OccParams* params, __global const uint* jobs, __global const uint* samples,
    __global const uint* flags, __global ChunkRecord* records) {
    uint job = (uint)get_global_id(0);
    if (job >= params->job_count) {
        return;
    }
    uint4 jb = vload4(job, jobs);
    uint lo = flags[job * OCC_FLAG_WORDS + 1u];
    uint hi = flags[job * OCC_FLAG_WORDS + 2u];
    if (lo > hi) {
        lo = 0u;
        hi = 0u;
    }
    uint kind = CHUNK_DENSE;
    if (params->classify != 0u && flags[job * OCC_FLAG_WORDS] == 0u) {
        float s0 = load_sample(samples, params->prec, jb.y, 0u);
        kind = s0 >= params->iso ? CHUNK_SOLID : CHUNK_AIR;
        lo = 0u;
        hi = 0u;
    }
    records[jb.x].kind = kind;
    records[jb.x].y_min = lo;
    records[jb.x].y_max = hi;
}
