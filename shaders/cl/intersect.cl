// Ray–isosurface intersection inside one trilinear cell: linear, Neubauer, exact (Marmitt et al.).
//
// Twin of crates/terrain-core/src/reference/intersect.rs. `Option<f32>` becomes a bool result with
// the parameter written through `s_out`. The segment runs from cell-local qa (s = 0) to qb (s = 1).
#pragma OPENCL FP_CONTRACT OFF

bool inside(float g) {
    return g >= 0.0f;
}

// Root of the line through (a, ga), (b, gb); requires inside(ga) != inside(gb).
float secant(float a, float b, float ga, float gb) {
    return a + (b - a) * (ga / (ga - gb));
}

// Thesis Alg. 4.
bool intersect_linear(const float c[8], float3 qa, float3 qb, float iso, float* s_out) {
    float ga = trilinear(c, qa) - iso;
    float gb = trilinear(c, qb) - iso;
    if (inside(ga) == inside(gb)) {
        return false;
    }
    *s_out = secant(0.0f, 1.0f, ga, gb);
    return true;
}

// Thesis Alg. 5: `iters` secant steps keeping the sub-segment with the sign change, then a last one.
bool intersect_neubauer(const float c[8], float3 qa, float3 qb, float iso, uint iters, float* s_out) {
    float ga = trilinear(c, qa) - iso;
    float gb = trilinear(c, qb) - iso;
    if (inside(ga) == inside(gb)) {
        return false;
    }
    float a = 0.0f;
    float b = 1.0f;
    float3 dq = qb - qa;
    for (uint it = 0u; it < iters; ++it) {
        float s = secant(a, b, ga, gb);
        float gs = trilinear(c, qa + dq * s) - iso;
        if (inside(gs) == inside(ga)) {
            a = s;
            ga = gs;
        } else {
            b = s;
            gb = gs;
        }
    }
    *s_out = secant(a, b, ga, gb);
    return true;
}

// Coefficients k = (d, c, b, a) (x..w; a vector, so that it stays in registers) of trilinear(qa + s·(qb − qa)) = d + c·s + b·s² + a·s³,
// built in trilinear's order (x, then y, then z).
float4 cubic_coefficients(const float c[8], float3 qa, float3 qb) {
    float3 d = qb - qa;
    // Along x: e = p + q·s.
    float k00 = c[1] - c[0];
    float e00_0 = c[0] + k00 * qa.x;
    float e00_1 = k00 * d.x;
    float k10 = c[3] - c[2];
    float e10_0 = c[2] + k10 * qa.x;
    float e10_1 = k10 * d.x;
    float k01 = c[5] - c[4];
    float e01_0 = c[4] + k01 * qa.x;
    float e01_1 = k01 * d.x;
    float k11 = c[7] - c[6];
    float e11_0 = c[6] + k11 * qa.x;
    float e11_1 = k11 * d.x;
    // Along y: quadratics.
    float a0 = e10_0 - e00_0;
    float a1 = e10_1 - e00_1;
    float f0_0 = e00_0 + a0 * qa.y;
    float f0_1 = e00_1 + a0 * d.y + a1 * qa.y;
    float f0_2 = a1 * d.y;
    float b0 = e11_0 - e01_0;
    float b1 = e11_1 - e01_1;
    float f1_0 = e01_0 + b0 * qa.y;
    float f1_1 = e01_1 + b0 * d.y + b1 * qa.y;
    float f1_2 = b1 * d.y;
    // Along z: the cubic.
    float k0 = f1_0 - f0_0;
    float k1 = f1_1 - f0_1;
    float k2 = f1_2 - f0_2;
    return (float4)(f0_0 + k0 * qa.z, f0_1 + k0 * d.z + k1 * qa.z, f0_2 + k1 * d.z + k2 * qa.z, k2 * d.z);
}

// Horner evaluation of k[0] + k[1]·s + k[2]·s² + k[3]·s³.
float eval_cubic(float4 k, float s) {
    return ((k.w * s + k.z) * s + k.y) * s + k.x;
}

// clamp(num / den, 0, 1) for finite num and den != 0, dividing only where the quotient lies in
// [0, 1) (reference `unit_quotient`: the same value, without the correctly rounded division).
float unit_quotient(float num, float den) {
    if (num != 0.0f && (num < 0.0f) != (den < 0.0f)) {
        return 0.0f;
    }
    if (fabs(num) >= fabs(den)) {
        return 1.0f;
    }
    return clamp_f32(num / den, 0.0f, 1.0f);
}

// Roots of 3a·s² + 2b·s + c clamped to [0, 1] and sorted (absent roots land on 0).
float2 derivative_roots(float4 k) {
    float qa = 3.0f * k.w;
    float qb = 2.0f * k.z;
    float qc = k.y;
    float r1 = 0.0f;
    float r2 = 0.0f;
    if (fabs(qa) > 1.0e-20f) {
        float disc = qb * qb - 4.0f * qa * qc;
        if (disc >= 0.0f) {
            float sq = sqrt(disc);
            float q = -0.5f * (qb + (qb >= 0.0f ? sq : -sq));
            if (fabs(q) > 1.0e-30f) {
                r1 = unit_quotient(q, qa);
                r2 = unit_quotient(qc, q);
            }
        }
    } else if (fabs(qb) > 1.0e-20f) {
        r1 = unit_quotient(-qc, qb);
        r2 = r1;
    }
    r1 = clamp_f32(r1, 0.0f, 1.0f);
    r2 = clamp_f32(r2, 0.0f, 1.0f);
    return (float2)(fmin(r1, r2), fmax(r1, r2));
}

// EXACT_REFINE_STEPS Illinois steps on [a, b] (signs differ), then a final secant.
float refine_illinois(float4 k, float a0, float b0, float ga0, float gb0) {
    float a = a0;
    float b = b0;
    float ga = ga0;
    float gb = gb0;
    int side = 0;
    for (uint it = 0u; it < EXACT_REFINE_STEPS; ++it) {
        float s = secant(a, b, ga, gb);
        float gs = eval_cubic(k, s);
        if (inside(gs) == inside(ga)) {
            a = s;
            ga = gs;
            if (side == 1) {
                gb *= 0.5f;
            }
            side = 1;
        } else {
            b = s;
            gb = gs;
            if (side == -1) {
                ga *= 0.5f;
            }
            side = -1;
        }
    }
    return secant(a, b, ga, gb);
}

// Marmitt et al.: first monotone piece with a sign change, refined by Illinois regula falsi.
bool intersect_exact(const float c[8], float3 qa, float3 qb, float iso, float* s_out) {
    float4 k = cubic_coefficients(c, qa, qb);
    k.x -= iso;
    float2 r = derivative_roots(k);
    // The three monotone pieces [0, r.x], [r.x, r.y], [r.y, 1] (the reference's loop over bounds).
    float ga = eval_cubic(k, 0.0f);
    float g1 = eval_cubic(k, r.x);
    if (inside(ga) != inside(g1)) {
        *s_out = refine_illinois(k, 0.0f, r.x, ga, g1);
        return true;
    }
    float g2 = eval_cubic(k, r.y);
    if (inside(g1) != inside(g2)) {
        *s_out = refine_illinois(k, r.x, r.y, g1, g2);
        return true;
    }
    float g3 = eval_cubic(k, 1.0f);
    if (inside(g2) != inside(g3)) {
        *s_out = refine_illinois(k, r.y, 1.0f, g2, g3);
        return true;
    }
    return false;
}

// Whether the segment crosses the iso value as `intersect_cell` decides it, without refining the root:
// the test of any-hit (shadow) rays. Linear and Neubauer compare the end points, Exact the ends of the
// monotone pieces.
bool cell_crosses(uint method, const float c[8], float3 qa, float3 qb, float iso) {
    if (method != METHOD_EXACT) {
        return inside(trilinear(c, qa) - iso) != inside(trilinear(c, qb) - iso);
    }
    float4 k = cubic_coefficients(c, qa, qb);
    k.x -= iso;
    float2 r = derivative_roots(k);
    float ga = eval_cubic(k, 0.0f);
    float g1 = eval_cubic(k, r.x);
    float g2 = eval_cubic(k, r.y);
    float g3 = eval_cubic(k, 1.0f);
    return inside(ga) != inside(g1) || inside(g1) != inside(g2) || inside(g2) != inside(g3);
}

// Dispatches on the method code (compile-time in specialised variants: see config.h).
bool intersect_cell(uint method, uint iters, const float c[8], float3 qa, float3 qb, float iso,
                    float* s_out) {
    if (method == METHOD_LINEAR) {
        return intersect_linear(c, qa, qb, iso, s_out);
    } else if (method == METHOD_NEUBAUER) {
        return intersect_neubauer(c, qa, qb, iso, iters, s_out);
    }
    return intersect_exact(c, qa, qb, iso, s_out);
}
