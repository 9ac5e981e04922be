// Edits of the world on the device: `fill_absent` + `gather_box` read a stroke's box from the chunk slots, `scatter_box` writes new densities back.
//
// Twin of crates/terrain-core/src/reference/edit.rs (`fill_absent`, `gather_box`, `local_box`,
// `scatter_range`, `scatter_box`), same names. Composed after shared.wgsl (EditParams, EDIT_GROUP) and
// generate.wgsl, whose packing it reuses (`encode`, `decode`, `per_word`; `encode` keeps its products out
// of FMA contraction through generate.wgsl's `exact()`, so binding 0 is generate's `params` with zero = 0).
// The host is crates/render-wgpu/src/resident.rs. One dispatch covers the jobs of one sample page; a job
// is (record, sample word offset, chunk origin x, chunk origin z). Workgroups (x, y) address the element,
// z the job.
//
// Deviations: a face sample held by several chunks is gathered by each (the same value, so the unordered
// writes agree). scatter_box runs one invocation per packed word of the job's range, so no two
// invocations write one word.

// reference::brush::BRUSH_ABSENT (-3.0e38) by its f32 bits.
const EDIT_ABSENT_BITS: u32 = 0xff61b1e6u;

@group(0) @binding(3) var<uniform> edit: EditParams;
@group(0) @binding(4) var<storage, read> edit_jobs: array<vec4<i32>>;
@group(0) @binding(5) var<storage, read_write> page: array<u32>;
@group(0) @binding(6) var<storage, read_write> values: array<u32>;

fn edit_index(wid: vec3<u32>, lid: u32, nwg: vec3<u32>) -> u32 {
    return (wid.y * nwg.x + wid.x) * EDIT_GROUP + lid;
}

// Sample `i` of the slot whose words start at `base` (world::load_sample).
fn slot_sample(base: u32, i: u32) -> f32 {
    let per = per_word(edit.prec);
    let bits = 32u / per;
    let w = page[base + i / per];
    let mask = select((1u << bits) - 1u, 0xFFFFFFFFu, bits == 32u);
    return decode(edit.prec, (w >> ((i % per) * bits)) & mask);
}

@compute @workgroup_size(EDIT_GROUP)
fn fill_absent(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let g = edit_index(wid, lid, nwg);
    let d = edit.region_dims;
    if (g < d.x * d.y * d.z) {
        values[g] = EDIT_ABSENT_BITS;
    }
}

@compute @workgroup_size(EDIT_GROUP)
fn gather_box(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let g = edit_index(wid, lid, nwg);
    let job = wid.z;
    let d = edit.region_dims;
    if (g >= d.x * d.y * d.z || job >= edit.job_count) {
        return;
    }
    let j = edit_jobs[job];
    let n = i32(edit.chunk_size);
    let r = vec3<i32>(i32(g % d.x), i32((g / d.x) % d.y), i32(g / (d.x * d.y)));
    let l = edit.region_lo.xyz + r - vec3<i32>(j.z, 0, j.w);
    if (any(l < vec3<i32>(0)) || any(l > vec3<i32>(n))) {
        return;
    }
    let s = u32(n + 1);
    let i = u32(l.x) + s * (u32(l.y) + s * u32(l.z));
    values[g] = bitcast<u32>(slot_sample(u32(j.y), i));
}

// reference::edit::local_box: the region's chunk-local sample box in job `j` (x of `lo` > x of `hi`: none).
fn local_lo(j: vec4<i32>) -> vec3<i32> {
    return max(edit.region_lo.xyz - vec3<i32>(j.z, 0, j.w), vec3<i32>(0));
}

fn local_hi(j: vec4<i32>) -> vec3<i32> {
    let n = i32(edit.chunk_size);
    return min(edit.region_lo.xyz + vec3<i32>(edit.region_dims.xyz) - vec3<i32>(1) - vec3<i32>(j.z, 0, j.w), vec3<i32>(n));
}

@compute @workgroup_size(EDIT_GROUP)
fn scatter_box(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let t = edit_index(wid, lid, nwg);
    let job = wid.z;
    if (job >= edit.job_count) {
        return;
    }
    let j = edit_jobs[job];
    let lo = local_lo(j);
    let hi = local_hi(j);
    if (any(lo > hi)) {
        return;
    }
    let n = i32(edit.chunk_size);
    let s = n + 1;
    let per = per_word(edit.prec);
    let first = u32(lo.x + s * (lo.y + s * lo.z)) / per;
    let last = u32(hi.x + s * (hi.y + s * hi.z)) / per;
    let w = first + t;
    if (w > last) {
        return;
    }
    let total = u32(s * s * s);
    let bits = 32u / per;
    let mask = select((1u << bits) - 1u, 0xFFFFFFFFu, bits == 32u);
    let base = u32(j.y);
    var word = page[base + w];
    for (var k = 0u; k < per; k++) {
        let i = w * per + k;
        if (i >= total) {
            break;
        }
        let l = vec3<i32>(i32(i % u32(s)), i32((i / u32(s)) % u32(s)), i32(i / u32(s * s)));
        if (any(l < lo) || any(l > hi)) {
            continue;
        }
        let q = vec3<i32>(j.z, 0, j.w) + l - edit.src_lo.xyz;
        let sd = vec3<i32>(edit.src_dims.xyz);
        if (any(q < vec3<i32>(0)) || any(q >= sd)) {
            continue;
        }
        let vb = values[u32(q.x) + edit.src_dims.x * (u32(q.y) + edit.src_dims.y * u32(q.z))];
        if (vb == EDIT_ABSENT_BITS) {
            continue;
        }
        let e = encode(edit.prec, bitcast<f32>(vb)) & mask;
        let sh = k * bits;
        word = (word & ~(mask << sh)) | (e << sh);
    }
    page[base + w] = word;
}
