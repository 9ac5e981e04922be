// glam::Vec3 and f32 operations spelled out in the CPU reference's evaluation order.
//
// No FMA contraction anywhere (Rust never contracts), no `dot`/`normalize`/`length` builtins (their
// summation order and precision are the implementation's). Vector `+ - *` on float3 are exact
// per-component IEEE operations, the same as glam's scalar Vec3. Every .cl file repeats the pragma
// below so that no file depends on being concatenated after this one.
#pragma OPENCL FP_CONTRACT OFF

// glam `Vec3::dot`: (x·x' + y·y') + z·z'.
float dot3(float3 a, float3 b) {
    return ((a.x * b.x) + (a.y * b.y)) + (a.z * b.z);
}

// glam `Vec3::min` / `max`: per-component ternaries (glam's own definition, not fmin/fmax).
float3 vmin3(float3 a, float3 b) {
    return (float3)(a.x < b.x ? a.x : b.x, a.y < b.y ? a.y : b.y, a.z < b.z ? a.z : b.z);
}

float3 vmax3(float3 a, float3 b) {
    return (float3)(a.x > b.x ? a.x : b.x, a.y > b.y ? a.y : b.y, a.z > b.z ? a.z : b.z);
}

// glam `Vec3::clamp`: max then min.
float3 vclamp3(float3 v, float3 lo, float3 hi) {
    return vmin3(vmax3(v, lo), hi);
}

// Rust `f32::clamp`: `if x < lo { lo }`, then `if x > hi { hi }`.
float clamp_f32(float x, float lo, float hi) {
    float r = x;
    if (r < lo) {
        r = lo;
    }
    if (r > hi) {
        r = hi;
    }
    return r;
}

// Rust `i32::clamp` (lo <= hi).
int clamp_i32(int x, int lo, int hi) {
    return x < lo ? lo : (x > hi ? hi : x);
}

// Rust `x as i32` / `x as u32` for a float: truncation with saturation (the reference only ever
// converts floored, in-range values; saturation keeps even a stray value defined).
int f32_to_i32(float x) {
    return convert_int_sat_rtz(x);
}

uint f32_to_u32(float x) {
    return convert_uint_sat_rtz(x);
}

// Component `a` (0 = x, 1 = y, 2 = z) of a vector, and the vector with component `a` replaced (the
// reference indexes `v[a]`; OpenCL C vectors take no run-time index).
float get3(float3 v, uint a) {
    return a == 0u ? v.x : (a == 1u ? v.y : v.z);
}

float3 set3(float3 v, uint a, float x) {
    if (a == 0u) {
        v.x = x;
    } else if (a == 1u) {
        v.y = x;
    } else {
        v.z = x;
    }
    return v;
}

uint getu3(uint3 v, uint a) {
    return a == 0u ? v.x : (a == 1u ? v.y : v.z);
}

uint3 setu3(uint3 v, uint a, uint x) {
    if (a == 0u) {
        v.x = x;
    } else if (a == 1u) {
        v.y = x;
    } else {
        v.z = x;
    }
    return v;
}
