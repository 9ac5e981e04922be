// Storage micro-benchmark: buffers vs 3D images (analogue of the 2014 thesis' Table 6.1).
// Twin of shaders/wgsl/fetch.wgsl; host: crates/render-ocl/src/fetch.rs. Standalone program
// (not part of the render or compute programs), built with `-D FETCH_N=<n>` and, where the device
// has images, `-D FETCH_IMAGES=1`.
//
// One chunk of N^3 voxels, (N+1)^3 f32 samples, x fastest: sample (x, y, z) is
// samples[x + S * (y + S * z)] with S = N + 1 (pixel (x, y, z) of the CL_R / CL_FLOAT 3D image).
//
// Orders: one kernel pair per order, fetch_buffer_<order> and fetch_image_<order>. An order "abc"
// is a loop nest, outermost first (i = x, j = y, k = z); the work-item id drives the axes so:
//   get_global_id(0) (fastest-varying, along a work-group row) -> axis of the last letter (INNER)
//   get_global_id(1)                                           -> axis of the middle letter
//   get_global_id(2) (slowest)                                 -> axis of the first letter (OUTER)
// e.g. kji: neighbouring work-items read neighbouring x (contiguous in the buffer); ijk puts z on
// get_global_id(0) (stride S^2). The axes are literal constants of each kernel (FETCH_ORDER below),
// so the index math is straight-line after constant folding.
//
// Output: the sum of the voxel's 8 corner samples, written at the work-item's linear index
// g0 + N * (g1 + N * g2) (contiguous in every order, so the orders differ only in their reads);
// the host permutes back to voxel order x + N * (y + N * z).
//
// Sum order (bit-exact with the Rust twin `cpu_sums`), c_abc = sample(x + a, y + b, z + c):
//   ((((((c000 + c100) + c010) + c110) + c001) + c101) + c011) + c111
#pragma OPENCL FP_CONTRACT OFF

#ifndef FETCH_N
#error "FETCH_N (voxels per chunk edge) must be defined"
#endif
#ifndef FETCH_IMAGES
#define FETCH_IMAGES 0
#endif

#define FETCH_S (FETCH_N + 1u)

inline float fetch_sum_buffer(__global const float* restrict s, uint x, uint y, uint z) {
#define B(a, b, c) s[(x + (a)) + FETCH_S * ((y + (b)) + FETCH_S * (z + (c)))]
    float t = B(0, 0, 0);
    t = t + B(1, 0, 0);
    t = t + B(0, 1, 0);
    t = t + B(1, 1, 0);
    t = t + B(0, 0, 1);
    t = t + B(1, 0, 1);
    t = t + B(0, 1, 1);
    t = t + B(1, 1, 1);
#undef B
    return t;
}

#if FETCH_IMAGES
__constant sampler_t FETCH_SAMPLER =
    CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST;

inline float fetch_sum_image(__read_only image3d_t v, int x, int y, int z) {
#define T(a, b, c) read_imagef(v, FETCH_SAMPLER, (int4)(x + (a), y + (b), z + (c), 0)).x
    float t = T(0, 0, 0);
    t = t + T(1, 0, 0);
    t = t + T(0, 1, 0);
    t = t + T(1, 1, 0);
    t = t + T(0, 0, 1);
    t = t + T(1, 0, 1);
    t = t + T(0, 1, 1);
    t = t + T(1, 1, 1);
#undef T
    return t;
}
#endif

// p[axis] for the three ids; OUTER, MIDDLE, INNER are literal axis numbers (0 = x, 1 = y, 2 = z).
#define FETCH_VOXEL(OUTER, MIDDLE, INNER)                                                         \
    uint g0 = (uint)get_global_id(0);                                                            \
    if (g0 >= FETCH_N) return;                                                                   \
    uint g1 = (uint)get_global_id(1);                                                            \
    uint g2 = (uint)get_global_id(2);                                                            \
    uint p[3];                                                                                   \
    p[INNER] = g0;                                                                               \
    p[MIDDLE] = g1;                                                                              \
    p[OUTER] = g2;                                                                               \
    uint o = g0 + FETCH_N * (g1 + FETCH_N * g2);

#define FETCH_BUFFER(NAME, OUTER, MIDDLE, INNER)                                                  \
    __kernel void fetch_buffer_##NAME(__global const float* restrict samples,                    \
                                      __global float* restrict sums) {                           \
        FETCH_VOXEL(OUTER, MIDDLE, INNER)                                                        \
        sums[o] = fetch_sum_buffer(samples, p[0], p[1], p[2]);                                   \
    }

#if FETCH_IMAGES
#define FETCH_IMAGE(NAME, OUTER, MIDDLE, INNER)                                                   \
    __kernel void fetch_image_##NAME(__read_only image3d_t volume, __global float* restrict sums) { \
        FETCH_VOXEL(OUTER, MIDDLE, INNER)                                                        \
        sums[o] = fetch_sum_image(volume, (int)p[0], (int)p[1], (int)p[2]);                      \
    }
#else
#define FETCH_IMAGE(NAME, OUTER, MIDDLE, INNER)
#endif

#define FETCH_ORDER(NAME, OUTER, MIDDLE, INNER)                                                   \
    FETCH_BUFFER(NAME, OUTER, MIDDLE, INNER)                                                     \
    FETCH_IMAGE(NAME, OUTER, MIDDLE, INNER)

// name, outer, middle, inner (0 = x = i, 1 = y = j, 2 = z = k)
FETCH_ORDER(ijk, 0, 1, 2)
FETCH_ORDER(ikj, 0, 2, 1)
FETCH_ORDER(jik, 1, 0, 2)
FETCH_ORDER(jki, 1, 2, 0)
FETCH_ORDER(kij, 2, 0, 1)
FETCH_ORDER(kji, 2, 1, 0)
