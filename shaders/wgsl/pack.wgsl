// Packing dense resident chunks into sparse regions on the device: `pack_table` (one workgroup per chunk: table and header), then `pack_bricks` (one invocation per word of a chunk's brick space).
//
// Twin of crates/terrain-core/src/reference/pack.rs (`pack_table`, `pack_bricks`, `raw_bits`,
// `brick_vertex`, `brick_empty`, `table_counts`, `brick_word`), same names; the contract is
// terrain-core's `sparse::pack` (the same region, word for word). A standalone module composed after
// the generated header shared.wgsl and decode.wgsl (PackParams, ChunkRecord, PACK_*, PRECISION_*, SPARSE_BRICK*,
// OCC_BRICK_WORDS); the host is crates/render-wgpu/src/pack.rs, its recipe
// `terrain_core::sparse::device_generate_sparse`. One dispatch covers the jobs of one source page
// (`pack_table`) or of one source and one destination page (`pack_bricks`).
// Jobs: `pack_table`'s are (record, sample word offset, occupancy word offset, scratch word offset);
// `pack_bricks`'s are (sample word offset, scratch word offset, destination word offset, 0).
//
// Deviations: `load_sample` and `raw_bits` read the bound page instead of a slice. `pack_table`'s
// invocations run at once: their stored-brick counts go through an exclusive scan in workgroup memory
// (Hillis-Steele inclusive scan over the PACK_GROUP counts, minus the own count), and the first air
// and solid brick are workgroup atomicMin; both are order-independent, so table and header are the
// reference's. `brick_word` takes the constant brick's bits or the brick to read instead of a closure.
// Decoding is decode.wgsl's (composed before this module), so the side test `v >= iso` is the CPU's
// bit for bit.

const NONE: u32 = 0xFFFFFFFFu;

@group(0) @binding(0) var<uniform> params: PackParams;
@group(0) @binding(1) var<storage, read> jobs: array<vec4<u32>>;
// The scratch world's sample page (the source page).
@group(0) @binding(2) var<storage, read> samples: array<u32>;
@group(0) @binding(3) var<storage, read> occupancy: array<u32>;
@group(0) @binding(4) var<storage, read> records: array<ChunkRecord>;
// Tables and headers: written by `pack_table`, read by `pack_bricks`.
@group(0) @binding(5) var<storage, read_write> scratch: array<u32>;
// The destination page (`pack_bricks`).
@group(0) @binding(6) var<storage, read_write> dst: array<u32>;

// Sample `i` of the chunk whose words start at `base` (world::load_sample; decode.wgsl).
fn load_sample(base: u32, i: u32) -> f32 {
    return decode_sample(params.prec, samples[base + sample_word(params.prec, i)], i);
}

// The stored bits of sample `i` of the chunk at `base` (sparse.rs `raw`).
fn raw_bits(base: u32, i: u32) -> u32 {
    switch params.prec {
        case PRECISION_F32: {
            return samples[base + i];
        }
        case PRECISION_U8: {
            return (samples[base + (i >> 2u)] >> ((i & 3u) * 8u)) & 0xFFu;
        }
        default: {
            return (samples[base + (i >> 1u)] >> ((i & 1u) * 16u)) & 0xFFFFu;
        }
    }
}

// Dense sample index of vertex `4 b + l` (clamped to the chunk's last sample).
fn brick_vertex(b: u32, l: vec3<u32>) -> u32 {
    let nb = params.bricks_per_edge;
    let n = params.chunk_size;
    let s = n + 1u;
    let bc = vec3<u32>(b % nb, (b / nb) % nb, b / (nb * nb));
    let v = min(bc * SPARSE_BRICK + l, vec3<u32>(n));
    return v.x + s * (v.y + s * v.z);
}

// Whether brick `b`'s occupancy words (at `occ_base`) are all clear.
fn brick_empty(occ_base: u32, b: u32) -> bool {
    for (var k = 0u; k < OCC_BRICK_WORDS; k++) {
        if (occupancy[occ_base + b * OCC_BRICK_WORDS + k] != 0u) {
            return false;
        }
    }
    return true;
}

// What invocation `lid` of `pack_table` finds in its bricks before the workgroup combines: its
// stored-brick count and its first air and solid brick (NONE: none).
fn table_counts(job: vec4<u32>, lid: u32) -> vec3<u32> {
    let nb = params.bricks_per_edge;
    let total = nb * nb * nb;
    let per = (total + PACK_GROUP - 1u) / PACK_GROUP;
    var stored = 0u;
    var air = NONE;
    var solid = NONE;
    let end = min((lid + 1u) * per, total);
    for (var b = lid * per; b < end; b++) {
        if (!brick_empty(job.z, b)) {
            stored += 1u;
            continue;
        }
        let v = load_sample(job.y, brick_vertex(b, vec3<u32>(0u)));
        if (v >= params.iso) {
            solid = min(solid, b);
        } else {
            air = min(air, b);
        }
    }
    return vec3<u32>(stored, air, solid);
}

var<workgroup> scan: array<u32, PACK_GROUP>;
var<workgroup> first_air: atomic<u32>;
var<workgroup> first_solid: atomic<u32>;

// One workgroup per job (workgroup x): the chunk's table and header into `scratch` at `job.w`.
@compute @workgroup_size(PACK_GROUP)
fn pack_table(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let ji = wid.x;
    let valid = ji < params.job_count;
    if (lid == 0u) {
        atomicStore(&first_air, NONE);
        atomicStore(&first_solid, NONE);
    }
    var job = vec4<u32>(0u);
    var c = vec3<u32>(0u, NONE, NONE);
    if (valid) {
        job = jobs[ji];
        c = table_counts(job, lid);
    }
    scan[lid] = c.x;
    workgroupBarrier();
    atomicMin(&first_air, c.y);
    atomicMin(&first_solid, c.z);
    // Inclusive Hillis-Steele scan: log2(PACK_GROUP) = 8 rounds (PACK_GROUP is 256: reference/pack.rs).
    for (var k = 0u; k < 8u; k++) {
        let d = 1u << k;
        var add = 0u;
        if (lid >= d) {
            add = scan[lid - d];
        }
        workgroupBarrier();
        scan[lid] += add;
        workgroupBarrier();
    }
    if (!valid) {
        return;
    }
    let prefix = scan[lid] - c.x;
    let stored = scan[PACK_GROUP - 1u];
    let fa = atomicLoad(&first_air);
    let fs = atomicLoad(&first_solid);
    let nb = params.bricks_per_edge;
    let total = nb * nb * nb;
    let per = (total + PACK_GROUP - 1u) / PACK_GROUP;
    let bw = params.brick_words;
    let has_air = select(0u, 1u, fa != NONE);
    let has_solid = select(0u, 1u, fs != NONE);
    // A brick's block: its occupancy words, then its samples (the entry points at the samples).
    let bk = bw + OCC_BRICK_WORDS;
    let air_at = total + OCC_BRICK_WORDS;
    let solid_at = total + has_air * bk + OCC_BRICK_WORDS; // fma-safe: integer
    let base = total + (has_air + has_solid) * bk; // fma-safe: integer
    // Phase 2: this invocation's bricks' entries.
    let t0 = job.w;
    var k = prefix;
    let end = min((lid + 1u) * per, total);
    for (var b = lid * per; b < end; b++) {
        var entry = 0u;
        if (brick_empty(job.z, b)) {
            let v = load_sample(job.y, brick_vertex(b, vec3<u32>(0u)));
            entry = select(air_at, solid_at, v >= params.iso);
        } else {
            entry = base + k * bk + OCC_BRICK_WORDS; // fma-safe: integer
            k += 1u;
        }
        scratch[t0 + b] = entry;
    }
    if (lid != 0u) {
        return;
    }
    // Invocation 0: the header.
    let r = records[job.x];
    let h = t0 + total;
    var air_bits = 0u;
    if (fa != NONE) {
        air_bits = raw_bits(job.y, brick_vertex(fa, vec3<u32>(0u)));
    }
    var solid_bits = 0u;
    if (fs != NONE) {
        solid_bits = raw_bits(job.y, brick_vertex(fs, vec3<u32>(0u)));
    }
    scratch[h + PACK_H_WORDS] = base + stored * bk; // fma-safe: integer
    scratch[h + PACK_H_STORED] = stored;
    scratch[h + PACK_H_KIND] = r.kind;
    scratch[h + PACK_H_Y_MIN] = r.y_min;
    scratch[h + PACK_H_Y_MAX] = r.y_max;
    scratch[h + PACK_H_FLAGS] = has_air | (has_solid << 1u);
    scratch[h + PACK_H_AIR_BITS] = air_bits;
    scratch[h + PACK_H_SOLID_BITS] = solid_bits;
}

// Word `i` of a stored brick (packed as sparse.rs `put_raw` packs): every sample `bits` where
// `constant`, else the samples of brick `b` of the chunk at `base`.
fn brick_word(i: u32, constant: bool, bits: u32, b: u32, base: u32) -> u32 {
    var per_word = 2u;
    if (params.prec == PRECISION_F32) {
        per_word = 1u;
    } else if (params.prec == PRECISION_U8) {
        per_word = 4u;
    }
    let width = 32u / per_word;
    let e = SPARSE_BRICK + 1u;
    var word = 0u;
    for (var j = 0u; j < per_word; j++) {
        let k = i * per_word + j;
        if (k < SPARSE_BRICK_SAMPLES) {
            var v = bits;
            if (!constant) {
                v = raw_bits(base, brick_vertex(b, vec3<u32>(k % e, (k / e) % e, k / (e * e))));
            }
            word |= v << (j * width);
        }
    }
    return word;
}

// Workgroups (x, y) address the word `t` of the brick space, z the job: table word `t`, word `t` of
// the constant bricks, and word `t % brick_words` of brick `t / brick_words` if it is stored.
@compute @workgroup_size(PACK_BRICKS_GROUP)
fn pack_bricks(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let t = (wid.y * nwg.x + wid.x) * PACK_BRICKS_GROUP + lid;
    let ji = wid.z;
    if (t >= params.brick_space || ji >= params.job_count) {
        return;
    }
    let job = jobs[ji];
    let nb = params.bricks_per_edge;
    let total = nb * nb * nb;
    let bk = params.brick_words + OCC_BRICK_WORDS;
    let s0 = job.y;
    let d0 = job.z;
    let h = s0 + total;
    let flags = scratch[h + PACK_H_FLAGS];
    let has_air = flags & 1u;
    let has_solid = (flags >> 1u) & 1u;
    if (t < total) {
        dst[d0 + t] = scratch[s0 + t];
    }
    if (t < 2u * bk) {
        let c = t / bk;
        let i = t % bk;
        if (((flags >> c) & 1u) == 1u) {
            // A constant brick has no set bit.
            var word = 0u;
            if (i >= OCC_BRICK_WORDS) {
                word = brick_word(i - OCC_BRICK_WORDS, true, scratch[h + PACK_H_AIR_BITS + c], 0u, 0u);
            }
            dst[d0 + total + c * has_air * bk + i] = word; // fma-safe: integer
        }
    }
    let b = t / bk;
    let entry = scratch[s0 + b];
    let base = total + (has_air + has_solid) * bk; // fma-safe: integer
    if (entry >= base) {
        // `entry` points at the samples; the block starts OCC_BRICK_WORDS before.
        let i = t % bk;
        var word = 0u;
        if (i < OCC_BRICK_WORDS) {
            word = occupancy[job.w + b * OCC_BRICK_WORDS + i]; // fma-safe: integer
        } else {
            word = brick_word(i - OCC_BRICK_WORDS, false, 0u, b, job.x);
        }
        dst[d0 + entry - OCC_BRICK_WORDS + i] = word;
    }
}
