// Ray-isosurface intersection inside one trilinear cell: Linear, Neubauer and Exact (Marmitt) roots.
//
// Twin of crates/terrain-core/src/reference/intersect.rs. Contract as there: the segment runs from
// cell-local `qa` (s = 0) to `qb` (s = 1), `g(s) = trilinear(qa + s (qb - qa)) - iso`, inside iff
// `g >= 0`; the result is the first change of inside/outside. Deviation: `Option<f32>` is the struct
// `CellRoot` (`found`, `s`). Specialised variants compile only their own method (`METHOD`,
// `NEUBAUER_ITERS` are compile-time constants there); GENERIC switches on `FrameUniform::method`.
// Products that feed a sum go through `exact`/`exact3` (sample.wgsl: FMA contraction).

struct CellRoot {
    found: bool,
    s: f32,
}

fn no_root() -> CellRoot {
    return CellRoot(false, 0.0f);
}

fn inside(g: f32) -> bool {
    return g >= 0.0f;
}

// Root of the line through (a, ga), (b, gb); requires `inside(ga) != inside(gb)` (so ga != gb).
fn secant(a: f32, b: f32, ga: f32, gb: f32) -> f32 {
    return a + exact((b - a) * div_rn(ga, ga - gb));
}

#if GENERIC || METHOD == METHOD_LINEAR
// Thesis Alg. 4.
fn intersect_linear(c: array<f32, 8>, qa: vec3<f32>, qb: vec3<f32>, iso: f32) -> CellRoot {
    let ga = trilinear(c, qa) - iso;
    let gb = trilinear(c, qb) - iso;
    if (inside(ga) == inside(gb)) {
        return no_root();
    }
    return CellRoot(true, secant(0.0f, 1.0f, ga, gb));
}
#endif

#if GENERIC || METHOD == METHOD_NEUBAUER
// Thesis Alg. 5: `iters` secant steps keeping the sub-segment with the sign change, then a last one.
fn intersect_neubauer(c: array<f32, 8>, qa: vec3<f32>, qb: vec3<f32>, iso: f32, iters: u32) -> CellRoot {
    var ga = trilinear(c, qa) - iso;
    var gb = trilinear(c, qb) - iso;
    if (inside(ga) == inside(gb)) {
        return no_root();
    }
    var a = 0.0f;
    var b = 1.0f;
    let dq = qb - qa;
    for (var it = 0u; it < iters; it++) {
        let s = secant(a, b, ga, gb);
        let gs = trilinear(c, qa + exact3(dq * s)) - iso;
        if (inside(gs) == inside(ga)) {
            a = s;
            ga = gs;
        } else {
            b = s;
            gb = gs;
        }
    }
    return CellRoot(true, secant(a, b, ga, gb));
}
#endif

#if GENERIC || METHOD == METHOD_EXACT
// Coefficients (d, c, b, a) = (x, y, z, w) of `trilinear(qa + s (qb - qa)) = d + c s + b s^2 + a s^3`,
// built the same way `trilinear` interpolates (x, then y, then z). `cubic_lin` and `cubic_quad` are
// the reference's closures `lin` and `quad`.
fn cubic_lin(c0: f32, c1: f32, qax: f32, dx: f32) -> vec2<f32> {
    let k = c1 - c0;
    // `k * dx` feeds `cubic_quad`'s differences and sums.
    return vec2<f32>(c0 + exact(k * qax), exact(k * dx));
}

fn cubic_quad(e0: vec2<f32>, e1: vec2<f32>, qay: f32, dy: f32) -> vec3<f32> {
    let k0 = e1.x - e0.x;
    let k1 = e1.y - e0.y;
    // `k1 * dy` feeds `cubic_coefficients`' differences and sums.
    return vec3<f32>(e0.x + exact(k0 * qay), e0.y + exact(k0 * dy) + exact(k1 * qay), exact(k1 * dy));
}

fn cubic_coefficients(c: array<f32, 8>, qa: vec3<f32>, qb: vec3<f32>) -> vec4<f32> {
    let d = qb - qa;
    let e00 = cubic_lin(c[0], c[1], qa.x, d.x);
    let e10 = cubic_lin(c[2], c[3], qa.x, d.x);
    let e01 = cubic_lin(c[4], c[5], qa.x, d.x);
    let e11 = cubic_lin(c[6], c[7], qa.x, d.x);
    let f0 = cubic_quad(e00, e10, qa.y, d.y);
    let f1 = cubic_quad(e01, e11, qa.y, d.y);
    let k0 = f1.x - f0.x;
    let k1 = f1.y - f0.y;
    let k2 = f1.z - f0.z;
    // `k2 * d.z` (the cubic coefficient) only feeds products (`eval_cubic`, `derivative_roots`).
    return vec4<f32>(
        f0.x + exact(k0 * qa.z),
        f0.y + exact(k0 * d.z) + exact(k1 * qa.z),
        f0.z + exact(k1 * d.z) + exact(k2 * qa.z),
        k2 * d.z,
    );
}

// Horner evaluation of `k.x + k.y s + k.z s^2 + k.w s^3`.
fn eval_cubic(k: vec4<f32>, s: f32) -> f32 {
    return exact((exact((exact(k.w * s) + k.z) * s) + k.y) * s) + k.x;
}

// clamp(num / den, 0, 1) for finite num and den != 0, dividing only where the quotient lies in
// [0, 1) (reference `unit_quotient`: the same value, without the correctly rounded division).
fn unit_quotient(num: f32, den: f32) -> f32 {
    if (num != 0.0f && (num < 0.0f) != (den < 0.0f)) {
        return 0.0f;
    }
    if (abs(num) >= abs(den)) {
        return 1.0f;
    }
    return clamp(div_rn(num, den), 0.0f, 1.0f);
}

// Roots of the derivative `3a s^2 + 2b s + c` clamped to [0, 1] and sorted (absent roots land on 0).
// Finite for every finite input: divisors are bounded away from zero.
fn derivative_roots(k: vec4<f32>) -> vec2<f32> {
    // `3 * k.w` only feeds products, a division and a comparison; `2 * k.z` is exact (a power of two
    // >= 1 of a bounded coefficient), so its sum `qb + sq` rounds once either way.
    let qa = 3.0f * k.w;
    let qb = 2.0f * k.z;
    let qc = k.y;
    var r1 = 0.0f;
    var r2 = 0.0f;
    if (abs(qa) > 1.0e-20f) {
        let disc = exact(qb * qb) - exact(4.0f * qa * qc);
        if (disc >= 0.0f) {
            let sq = sqrt_rn(disc);
            // Feeds only divisions and a comparison.
            let q = -0.5f * (qb + select(-sq, sq, qb >= 0.0f));
            if (abs(q) > 1.0e-30f) {
                r1 = unit_quotient(q, qa);
                r2 = unit_quotient(qc, q);
            }
        }
    } else if (abs(qb) > 1.0e-20f) {
        r1 = unit_quotient(-qc, qb);
        r2 = r1;
    }
    let c1 = clamp(r1, 0.0f, 1.0f);
    let c2 = clamp(r2, 0.0f, 1.0f);
    return vec2<f32>(min(c1, c2), max(c1, c2));
}

// `EXACT_REFINE_STEPS` Illinois steps on [a, b] (signs differ), then a final secant.
fn refine_illinois(k: vec4<f32>, a0: f32, b0: f32, ga0: f32, gb0: f32) -> f32 {
    var a = a0;
    var b = b0;
    var ga = ga0;
    var gb = gb0;
    var side = 0i;
    for (var it = 0u; it < EXACT_REFINE_STEPS; it++) {
        let s = secant(a, b, ga, gb);
        let gs = eval_cubic(k, s);
        if (inside(gs) == inside(ga)) {
            a = s;
            ga = gs;
            if (side == 1i) {
                // Exact unless it underflows (|gb| < 2^-125), and it feeds `secant`'s `ga - gb`.
                gb = exact(gb * 0.5f);
            }
            side = 1i;
        } else {
            b = s;
            gb = gs;
            if (side == -1i) {
                ga = exact(ga * 0.5f);
            }
            side = -1i;
        }
    }
    return secant(a, b, ga, gb);
}

// Marmitt et al.: first monotone piece with a sign change, refined by Illinois regula falsi.
fn intersect_exact(c: array<f32, 8>, qa: vec3<f32>, qb: vec3<f32>, iso: f32) -> CellRoot {
    var k = cubic_coefficients(c, qa, qb);
    k.x -= iso;
    let r = derivative_roots(k);
    let bounds = array<f32, 4>(0.0f, r.x, r.y, 1.0f);
    var a = 0.0f;
    var ga = eval_cubic(k, 0.0f);
    for (var j = 1u; j < 4u; j++) {
        let b = bounds[j];
        let gb = eval_cubic(k, b);
        if (inside(ga) != inside(gb)) {
            return CellRoot(true, refine_illinois(k, a, b, ga, gb));
        }
        a = b;
        ga = gb;
    }
    return no_root();
}
#endif

// Whether the segment crosses the iso value as `intersect_cell(..).found` decides it, without refining
// the root: the test of any-hit (shadow) rays. Linear and Neubauer compare the end points, Exact the
// ends of the monotone pieces.
fn cell_crosses(method: u32, c: array<f32, 8>, qa: vec3<f32>, qb: vec3<f32>, iso: f32) -> bool {
#if GENERIC || METHOD == METHOD_EXACT
#ifdef GENERIC
    if (method != METHOD_EXACT) {
        return inside(trilinear(c, qa) - iso) != inside(trilinear(c, qb) - iso);
    }
#endif
    var k = cubic_coefficients(c, qa, qb);
    k.x -= iso;
    let r = derivative_roots(k);
    let bounds = array<f32, 4>(0.0f, r.x, r.y, 1.0f);
    var ga = eval_cubic(k, 0.0f);
    for (var j = 1u; j < 4u; j++) {
        let gb = eval_cubic(k, bounds[j]);
        if (inside(ga) != inside(gb)) {
            return true;
        }
        ga = gb;
    }
    return false;
#else
    return inside(trilinear(c, qa) - iso) != inside(trilinear(c, qb) - iso);
#endif
}

// Dispatches on the method code of `FrameUniform::method` (compile-time in specialised variants).
fn intersect_cell(method: u32, iters: u32, c: array<f32, 8>, qa: vec3<f32>, qb: vec3<f32>, iso: f32) -> CellRoot {
#ifdef GENERIC
    switch method {
        case METHOD_LINEAR: { return intersect_linear(c, qa, qb, iso); }
        case METHOD_NEUBAUER: { return intersect_neubauer(c, qa, qb, iso, iters); }
        default: { return intersect_exact(c, qa, qb, iso); }
    }
#elif METHOD == METHOD_LINEAR
    return intersect_linear(c, qa, qb, iso);
#elif METHOD == METHOD_NEUBAUER
    return intersect_neubauer(c, qa, qb, iso, NEUBAUER_ITERS);
#else
    return intersect_exact(c, qa, qb, iso);
#endif
}
