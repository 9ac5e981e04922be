// Edits of the world on the device: `fill_absent` + `gather_box` read a stroke's box from the chunk slots, `scatter_box` writes new densities back.
//
// Twin of crates/terrain-core/src/reference/edit.rs (`fill_absent`, `gather_box`, `local_box`,
// `scatter_range`, `scatter_box`) and of shaders/wgsl/edit.wgsl, same names. Part of the compute
// program only (render_ocl::compute::COMPUTE_SOURCES, built with GENERATE_KERNELS=1), after
// generate.cl (`encode`, `decode`, `per_word`), occupancy.cl (`load_sample` = world::load_sample) and
// brush.cl; the host is crates/render-ocl/src/edit.rs. One dispatch covers the jobs of one sample
// page; a job is (record, sample word offset, chunk origin x, chunk origin z), 4 ints. Global id 0
// addresses the element (gather) or the word of the job's range (scatter), global id 1 the job.
//
// Contract: `values` holds the box `src_lo .. src_lo + src_dims` (x fastest) as f32; an element no
// chunk holds is BRUSH_ABSENT (by its bits). gather_box writes exactly what reference::edit::gather_box
// returns (the decoded stored sample), scatter_box writes exactly the word reference::edit::scatter_box
// returns: samples of the job's local box whose value is not BRUSH_ABSENT are replaced by their encoded
// value, the other bits of the word are kept. Encoding goes through generate.cl's `encode`, which has
// no contraction (pragma below) where WGSL needs its `exact()` barrier.
//
// Deviations: `values` is a float array (the brush kernel reads it as such; WGSL binds u32 words and
// bitcasts), so BRUSH_ABSENT is compared by `as_uint`; local_box is the pair `local_lo` / `local_hi`
// (lo > hi on some axis: none); a face sample held by several chunks is gathered by each of them (the
// same value, so the unordered writes agree; the reference's last job wins). scatter_box runs one
// work-item per packed word of the job's range, so no two work-items write one word; its loop over the
// samples of a word runs at most 4 times whatever `prec` says.
#pragma OPENCL FP_CONTRACT OFF

#if !GENERATE_KERNELS
#error "edit.cl belongs to the compute program (GENERATE_KERNELS=1, after generate.cl and occupancy.cl)"
#endif

// reference::brush::BRUSH_ABSENT (-3.0e38) by its f32 bits.
#define EDIT_ABSENT_BITS 0xff61b1e6u

// One work-item per element of the gathered box (`region_dims`): BRUSH_ABSENT until a chunk writes it.
__kernel void fill_absent(__global const EditParams* edit, __global float* values) {
    uint g = (uint)get_global_id(0);
    uint4 d = edit->region_dims;
    if (g < d.x * d.y * d.z) {
        values[g] = as_float(EDIT_ABSENT_BITS);
    }
}

// One work-item per (element of the region, job): the decoded sample the job's chunk holds there,
// if it holds one.
__kernel void gather_box(__global const EditParams* edit, __global const int* jobs,
                         __global const uint* page, __global float* values) {
    uint g = (uint)get_global_id(0);
    uint job = (uint)get_global_id(1);
    uint4 d = edit->region_dims;
    if (g >= d.x * d.y * d.z || job >= edit->job_count) {
        return;
    }
    int4 j = vload4(job, jobs);
    int n = (int)edit->chunk_size;
    int3 r = (int3)((int)(g % d.x), (int)((g / d.x) % d.y), (int)(g / (d.x * d.y)));
    int3 l = edit->region_lo.xyz + r - (int3)(j.z, 0, j.w);
    if (l.x < 0 || l.y < 0 || l.z < 0 || l.x > n || l.y > n || l.z > n) {
        return;
    }
    uint s = (uint)(n + 1);
    uint i = (uint)l.x + s * ((uint)l.y + s * (uint)l.z);
    values[g] = load_sample(page, edit->prec, (uint)j.y, i);
}

// reference::edit::local_box: the region's chunk-local sample box in job `j` (inclusive; some axis
// with lo > hi: none).
int3 local_lo(__global const EditParams* edit, int4 j) {
    return max(edit->region_lo.xyz - (int3)(j.z, 0, j.w), (int3)(0));
}

int3 local_hi(__global const EditParams* edit, int4 j) {
    int n = (int)edit->chunk_size;
    int3 dims = as_int3(edit->region_dims.xyz);
    return min(edit->region_lo.xyz + dims - (int3)(1) - (int3)(j.z, 0, j.w), (int3)(n));
}

// One work-item per (word of the job's scatter range, job): reference::edit::scatter_range gives the
// range `first..=last`; work-item t rewrites word first + t of the job's slot.
__kernel void scatter_box(__global const EditParams* edit, __global const int* jobs,
                          __global uint* page, __global const float* values) {
    uint t = (uint)get_global_id(0);
    uint job = (uint)get_global_id(1);
    if (job >= edit->job_count) {
        return;
    }
    int4 j = vload4(job, jobs);
    int3 lo = local_lo(edit, j);
    int3 hi = local_hi(edit, j);
    if (lo.x > hi.x || lo.y > hi.y || lo.z > hi.z) {
        return;
    }
    int n = (int)edit->chunk_size;
    int s = n + 1;
    uint prec = edit->prec;
    uint per = per_word(prec);
    uint first = (uint)(lo.x + s * (lo.y + s * lo.z)) / per;
    uint last = (uint)(hi.x + s * (hi.y + s * hi.z)) / per;
    uint w = first + t;
    if (w > last) {
        return;
    }
    uint us = (uint)s;
    uint total = us * us * us;
    uint bits = 32u / per;
    uint mask = bits == 32u ? 0xFFFFFFFFu : (1u << bits) - 1u;
    uint base = (uint)j.y;
    int3 sd = as_int3(edit->src_dims.xyz);
    int3 origin = (int3)(j.z, 0, j.w);
    uint word = page[base + w];
    for (uint k = 0u; k < 4u && k < per; k++) {
        uint i = w * per + k;
        if (i >= total) {
            break;
        }
        int3 l = (int3)((int)(i % us), (int)((i / us) % us), (int)(i / (us * us)));
        if (l.x < lo.x || l.y < lo.y || l.z < lo.z || l.x > hi.x || l.y > hi.y || l.z > hi.z) {
            continue;
        }
        int3 q = origin + l - edit->src_lo.xyz;
        if (q.x < 0 || q.y < 0 || q.z < 0 || q.x >= sd.x || q.y >= sd.y || q.z >= sd.z) {
            continue;
        }
        float v = values[(uint)q.x + edit->src_dims.x * ((uint)q.y + edit->src_dims.y * (uint)q.z)];
        if (as_uint(v) == EDIT_ABSENT_BITS) {
            continue;
        }
        uint e = encode(prec, v) & mask;
        uint sh = k * bits;
        word = (word & ~(mask << sh)) | (e << sh);
    }
    page[base + w] = word;
}
