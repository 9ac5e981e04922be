// The brush kernel: the new density of every sample of a stroke's box, from a snapshot of the box.
//
// Twin of crates/terrain-core/src/reference/brush.rs (`BrushUniform`, `segment_distance2`,
// `stroke_distance2`, `brush_weight`, `input_index`, `smooth_mean`, `brush_sample`, `brush` = one
// work-item of `run_brush`), same names, the same float operations in the same order and no
// contraction (pragma below), so the result is bit-exact with `run_brush`. The contract is at the top
// of brush.rs. Compiled only into the compute program (render_ocl::compute), after shared.h
// (`BrushUniform`, BRUSH_*), vec3.h (`dot3` = brush.rs `dot3`, `clamp_f32` = Rust `f32::clamp`) and
// generate.cl.
//
// Deviations: brush.rs's `sub3` is float3 subtraction (per component, exact IEEE); the uniform is
// passed by pointer; the polyline loop runs at most BRUSH_MAX_POINTS - 1 times whatever
// `point_count` says; `points` is a float array read with vload4 (4 floats per point); BRUSH_ABSENT
// and 1 / 27 are the f32 bit patterns Rust computes.
#pragma OPENCL FP_CONTRACT OFF

// Rust `-3.0e38f32` (BRUSH_ABSENT) and `1.0f32 / 27.0`.
#define BRUSH_ABSENT as_float(0xff61b1e6u)
#define INV_27 as_float(0x3d17b426u)

// Squared distance from `q` to segment `a -> e`; `inv_len2` = 1 / |e - a|^2 (0 for a point).
float segment_distance2(float3 q, float3 a, float3 e, float inv_len2) {
    float3 ab = e - a;
    float3 aq = q - a;
    float t = clamp_f32(dot3(aq, ab) * inv_len2, 0.0f, 1.0f);
    float3 c = (float3)(a.x + ab.x * t, a.y + ab.y * t, a.z + ab.z * t);
    float3 d = q - c;
    return dot3(d, d);
}

// Squared distance from `q` to the stroke's polyline (`points[s].w` = 1 / |segment s|^2).
float stroke_distance2(__global const BrushUniform* b, __global const float* points, float3 q) {
    float4 p0 = vload4(0, points);
    float3 d0 = q - p0.xyz;
    float best = dot3(d0, d0);
    uint count = min(b->point_count, BRUSH_MAX_POINTS);
    for (uint s = 1u; s < count; s++) {
        float4 a = vload4(s - 1u, points);
        float4 e = vload4(s, points);
        best = fmin(best, segment_distance2(q, a.xyz, e.xyz, a.w));
    }
    return best;
}

// The brush weight at `q` (relative to box_lo), in [0, strength].
float brush_weight(__global const BrushUniform* b, __global const float* points, float3 q) {
    float d2 = stroke_distance2(b, points, q);
    float s = clamp_f32((b->r2 - d2) * b->fall_scale, 0.0f, 1.0f);
    return b->strength * (s * s * (3.0f - 2.0f * s));
}

// Snapshot index of input sample (x, y, z) (halo coordinates: output i is input i + 1).
uint input_index(__global const BrushUniform* b, uint x, uint y, uint z) {
    uint dx = b->box_dims.x + 2u;
    uint dy = b->box_dims.y + 2u;
    return x + dx * (y + dy * z);
}

// Mean of the 3x3x3 neighbourhood of output sample (i, j, k); absent samples count as `old`.
float smooth_mean(__global const BrushUniform* b, __global const float* input, uint i, uint j, uint k,
                  float old) {
    float sum = 0.0f;
    for (uint z = 0u; z < 3u; z++) {
        for (uint y = 0u; y < 3u; y++) {
            for (uint x = 0u; x < 3u; x++) {
                float v = input[input_index(b, i + x, j + y, k + z)];
                sum += v == BRUSH_ABSENT ? old : v;
            }
        }
    }
    return sum * INV_27;
}

// The new (unquantised) density of output sample (i, j, k).
float brush_sample(__global const BrushUniform* b, __global const float* points,
                   __global const float* input, uint i, uint j, uint k) {
    float old = input[input_index(b, i + 1u, j + 1u, k + 1u)];
    if (old == BRUSH_ABSENT) {
        return old;
    }
    float w = brush_weight(b, points, (float3)((float)i, (float)j, (float)k));
    switch (b->kind) {
    case BRUSH_REMOVE:
        return fmin(old, old + (b->air - old) * w);
    case BRUSH_ADD:
        return fmax(old, old + (b->solid - old) * w);
    case BRUSH_SMOOTH:
        return old + (smooth_mean(b, input, i, j, k, old) - old) * w;
    case BRUSH_FLATTEN: {
        float target = clamp_f32(b->iso + (b->plane_y - (float)j) * b->ramp, b->air, b->solid);
        return old + (target - old) * w;
    }
    default:
        return old;
    }
}

// One work-item per output sample of the box (global size padded; extra items return).
__kernel void brush(__global const BrushUniform* b, __global const float* points,
                    __global const float* input, __global float* out) {
    uint i = (uint)get_global_id(0);
    uint j = (uint)get_global_id(1);
    uint k = (uint)get_global_id(2);
    uint dx = b->box_dims.x;
    uint dy = b->box_dims.y;
    if (i >= dx || j >= dy || k >= b->box_dims.z) {
        return;
    }
    out[i + dx * (j + dy * k)] = brush_sample(b, points, input, i, j, k);
}
