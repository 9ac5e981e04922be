// Device-side sparse packing: `pack_table` (one work-group per chunk: brick table and header), then `pack_bricks` (one work-item per word of a chunk's brick space).
//
// Twin of crates/terrain-core/src/reference/pack.rs (`pack_table`, `pack_bricks`, `raw_bits`,
// `brick_vertex`, `brick_empty`, `table_counts`, `brick_word`) and of shaders/wgsl/pack.wgsl, same
// names. Part of the compute program only (render_ocl::compute::COMPUTE_SOURCES, built with
// GENERATE_KERNELS=1, after occupancy.cl, whose `load_sample` it uses); the host is
// crates/render-ocl/src/pack.rs, the recipe terrain_core::sparse::device_generate_sparse. One
// dispatch covers the jobs of one sample page.
//
// Jobs (uint4): `pack_table`'s are (record, sample word offset, occupancy word offset, scratch word
// offset); the scratch holds the chunk's table (nb^3 words, entries relative to the region's start)
// and then its header (PACK_HEADER_WORDS words: PACK_H_*). `pack_bricks`'s are (sample word offset,
// scratch word offset, destination word offset, 0).
//
// Contract: the region of every chunk is terrain_core::sparse::pack's, word for word. The side test
// `v >= iso` decodes through occupancy.cl's `load_sample` (generate.cl's `decode`, constants from the
// f32 bit patterns Rust computes), so every side is the CPU's.
//
// Deviations: `pack_table` combines its work-items' stored-brick counts with a work-group exclusive
// scan (Hillis-Steele, in __local memory) and takes the first air and solid brick with __local
// atomic_min, where the reference runs the invocations one after the other; both are
// order-independent, so the results equal the reference's. `brick_word`'s sample closure is a
// `uniform` flag (every sample `bits`) or the raw bits of brick `b`'s vertices. Buffers are read at
// word offsets instead of slices.
#pragma OPENCL FP_CONTRACT OFF

#if !GENERATE_KERNELS
#error "pack.cl belongs to the compute program (GENERATE_KERNELS=1, after occupancy.cl)"
#endif

// The stored bits of sample `i` of the chunk whose words start at `base` (sparse.rs `raw`).
uint raw_bits(uint prec, __global const uint* samples, uint base, uint i) {
    switch (prec) {
    case PRECISION_F32:
        return samples[base + i];
    case PRECISION_U8:
        return (samples[base + (i >> 2)] >> ((i & 3u) * 8u)) & 0xFFu;
    default:
        return (samples[base + (i >> 1)] >> ((i & 1u) * 16u)) & 0xFFFFu;
    }
}

// Dense sample index of vertex 4·b + l of brick `b` (clamped to the chunk's last sample).
uint brick_vertex(uint nb, uint n, uint b, uint3 l) {
    uint s = n + 1u;
    uint3 bc = (uint3)(b % nb, (b / nb) % nb, b / (nb * nb));
    uint3 v = min(bc * SPARSE_BRICK + l, (uint3)(n, n, n));
    return v.x + s * (v.y + s * v.z);
}

// Whether brick `b`'s occupancy words (at `occ_base`) are all clear.
bool brick_empty(__global const uint* occupancy, uint occ_base, uint b) {
    for (uint k = 0u; k < OCC_BRICK_WORDS; k++) {
        if (occupancy[occ_base + b * OCC_BRICK_WORDS + k] != 0u) {
            return false;
        }
    }
    return true;
}

// What work-item `lid` finds in its bricks before the work-group combines: its stored-brick count
// (x) and its first air (y) and solid (z) brick (0xFFFFFFFF: none).
uint3 table_counts(__global const PackParams* p, __global const uint* samples,
                   __global const uint* occupancy, uint4 job, uint lid) {
    uint nb = p->bricks_per_edge;
    uint total = nb * nb * nb;
    uint per = (total + PACK_GROUP - 1u) / PACK_GROUP;
    uint3 r = (uint3)(0u, 0xFFFFFFFFu, 0xFFFFFFFFu);
    uint end = min((lid + 1u) * per, total);
    for (uint b = lid * per; b < end; b++) {
        if (!brick_empty(occupancy, job.z, b)) {
            r.x += 1u;
            continue;
        }
        uint i = brick_vertex(nb, p->chunk_size, b, (uint3)(0u, 0u, 0u));
        float v = load_sample(samples, p->prec, job.y, i);
        if (v >= p->iso) {
            r.z = min(r.z, b);
        } else {
            r.y = min(r.y, b);
        }
    }
    return r;
}

// One work-group of PACK_GROUP work-items per job (group id 0): writes the chunk's table and header
// into `scratch` at job.w. `records` is read for the chunk's kind and box (chunk_box wrote them).
__kernel __attribute__((reqd_work_group_size(PACK_GROUP, 1, 1))) void pack_table(
    __global const PackParams* p, __global const uint* jobs, __global const uint* samples,
    __global const uint* occupancy, __global const ChunkRecord* records, __global uint* scratch) {
    __local uint scan[PACK_GROUP];
    __local uint first_air;
    __local uint first_solid;
    uint job_index = (uint)get_group_id(0);
    uint lid = (uint)get_local_id(0);
    // No early return: every work-item reaches every barrier.
    bool valid = job_index < p->job_count;
    uint4 job = valid ? vload4(job_index, jobs) : (uint4)(0u, 0u, 0u, 0u);
    if (lid == 0u) {
        first_air = 0xFFFFFFFFu;
        first_solid = 0xFFFFFFFFu;
    }
    uint3 c = valid ? table_counts(p, samples, occupancy, job, lid) : (uint3)(0u, 0xFFFFFFFFu, 0xFFFFFFFFu);
    scan[lid] = c.x;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (c.y != 0xFFFFFFFFu) {
        atomic_min(&first_air, c.y);
    }
    if (c.z != 0xFFFFFFFFu) {
        atomic_min(&first_solid, c.z);
    }
    // Inclusive scan: log2(PACK_GROUP) = 8 rounds (PACK_GROUP is 256: reference/pack.rs).
    for (uint k = 0u; k < 8u; k++) {
        uint off = 1u << k;
        uint add = lid >= off ? scan[lid - off] : 0u;
        barrier(CLK_LOCAL_MEM_FENCE);
        scan[lid] += add;
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (!valid) {
        return;
    }
    uint nb = p->bricks_per_edge;
    uint n = p->chunk_size;
    uint total = nb * nb * nb;
    uint per = (total + PACK_GROUP - 1u) / PACK_GROUP;
    uint bw = p->brick_words;
    uint stored = scan[PACK_GROUP - 1u];
    uint fa = first_air;
    uint fs = first_solid;
    uint has_air = fa != 0xFFFFFFFFu ? 1u : 0u;
    uint has_solid = fs != 0xFFFFFFFFu ? 1u : 0u;
    // A brick's block: its occupancy words, then its samples (the entry points at the samples).
    uint bk = bw + OCC_BRICK_WORDS;
    uint air_at = total + OCC_BRICK_WORDS;
    uint solid_at = total + has_air * bk + OCC_BRICK_WORDS;
    uint base = total + (has_air + has_solid) * bk;
    // This work-item's bricks' entries (exclusive prefix: its inclusive sum minus its own count).
    uint k = scan[lid] - c.x;
    uint t0 = job.w;
    uint end = min((lid + 1u) * per, total);
    for (uint b = lid * per; b < end; b++) {
        uint entry;
        if (brick_empty(occupancy, job.z, b)) {
            uint i = brick_vertex(nb, n, b, (uint3)(0u, 0u, 0u));
            float v = load_sample(samples, p->prec, job.y, i);
            entry = v >= p->iso ? solid_at : air_at;
        } else {
            entry = base + k * bk + OCC_BRICK_WORDS;
            k += 1u;
        }
        scratch[t0 + b] = entry;
    }
    if (lid != 0u) {
        return;
    }
    uint h = t0 + total;
    uint air_bits = has_air != 0u ? raw_bits(p->prec, samples, job.y, brick_vertex(nb, n, fa, (uint3)(0u, 0u, 0u))) : 0u;
    uint solid_bits = has_solid != 0u ? raw_bits(p->prec, samples, job.y, brick_vertex(nb, n, fs, (uint3)(0u, 0u, 0u))) : 0u;
    scratch[h + PACK_H_WORDS] = base + stored * bk;
    scratch[h + PACK_H_STORED] = stored;
    scratch[h + PACK_H_KIND] = records[job.x].kind;
    scratch[h + PACK_H_Y_MIN] = records[job.x].y_min;
    scratch[h + PACK_H_Y_MAX] = records[job.x].y_max;
    scratch[h + PACK_H_FLAGS] = has_air | (has_solid << 1);
    scratch[h + PACK_H_AIR_BITS] = air_bits;
    scratch[h + PACK_H_SOLID_BITS] = solid_bits;
}

// Word `i` of a stored brick (sparse.rs `put_raw` packing of samples k in 0..125): every sample
// `bits` when `uniform`, else the raw bits of brick `b`'s vertex k of the chunk at `base`.
uint brick_word(__global const PackParams* p, uint i, bool uniform, uint bits,
                __global const uint* samples, uint base, uint b) {
    uint pw = per_word(p->prec);
    uint width = 32u / pw;
    uint e = SPARSE_BRICK + 1u;
    uint word = 0u;
    for (uint j = 0u; j < pw; j++) {
        uint k = i * pw + j;
        if (k < SPARSE_BRICK_SAMPLES) {
            uint v = bits;
            if (!uniform) {
                uint3 l = (uint3)(k % e, (k / e) % e, k / (e * e));
                v = raw_bits(p->prec, samples, base, brick_vertex(p->bricks_per_edge, p->chunk_size, b, l));
            }
            word |= v << (j * width);
        }
    }
    return word;
}

// Global id 0: t in 0..brick_space; global id 1: the job. Copies table word t, writes word t of
// the constant bricks' blocks, and word t % block of brick t / block's block if that brick is
// stored (its occupancy words from `occupancy` at job.w, then its samples), into `dst` at job.z.
__kernel void pack_bricks(__global const PackParams* p, __global const uint* jobs,
                          __global const uint* samples, __global const uint* occupancy,
                          __global const uint* scratch, __global uint* dst) {
    uint t = (uint)get_global_id(0);
    uint job_index = (uint)get_global_id(1);
    if (t >= p->brick_space || job_index >= p->job_count) {
        return;
    }
    uint4 job = vload4(job_index, jobs);
    uint nb = p->bricks_per_edge;
    uint total = nb * nb * nb;
    uint bk = p->brick_words + OCC_BRICK_WORDS;
    uint s0 = job.y;
    uint d0 = job.z;
    uint h = s0 + total;
    uint flags = scratch[h + PACK_H_FLAGS];
    uint has_air = flags & 1u;
    uint has_solid = (flags >> 1) & 1u;
    if (t < total) {
        dst[d0 + t] = scratch[s0 + t];
    }
    if (t < 2u * bk) {
        uint c = t / bk;
        uint i = t % bk;
        if (((flags >> c) & 1u) == 1u) {
            // A constant brick has no set bit.
            uint word = 0u;
            if (i >= OCC_BRICK_WORDS) {
                word = brick_word(p, i - OCC_BRICK_WORDS, true, scratch[h + PACK_H_AIR_BITS + c],
                                  samples, 0u, 0u);
            }
            dst[d0 + total + c * has_air * bk + i] = word;
        }
    }
    uint b = t / bk;
    uint entry = scratch[s0 + b];
    uint base = total + (has_air + has_solid) * bk;
    if (entry >= base) {
        // `entry` points at the samples; the block starts OCC_BRICK_WORDS before.
        uint i = t % bk;
        uint word = i < OCC_BRICK_WORDS
            ? occupancy[job.w + b * OCC_BRICK_WORDS + i]
            : brick_word(p, i - OCC_BRICK_WORDS, false, 0u, samples, job.x, b);
        dst[d0 + entry - OCC_BRICK_WORDS + i] = word;
    }
}
