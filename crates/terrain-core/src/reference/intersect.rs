//! Ray–isosurface intersection inside one trilinear cell.
//!
//! Contract for every method: the segment runs from cell-local `qa` (s = 0) to `qb` (s = 1);
//! `g(s) = trilinear(qa + s·(qb − qa)) − iso`; a point is *inside* iff `g ≥ 0`. The result is the
//! parameter `s` of the first change of inside/outside along the segment, or `None`.
//! `Linear` and `Neubauer` see only the end points and so miss double crossings; `Exact` splits the
//! segment at the roots of g′ (Marmitt et al. 2004), so every monotone piece has at most one root.
//!
//! Twins: `shaders/wgsl/intersect.wgsl`, `shaders/cl/intersect.cl`.

use glam::Vec3;

use crate::layout::*;

use super::sample::trilinear;

/// Inside the surface (solid) iff `g = density − iso ≥ 0`.
#[inline]
pub fn inside(g: f32) -> bool {
    g >= 0.0
}

/// Root of the line through (a, ga), (b, gb); requires `inside(ga) != inside(gb)` (so ga ≠ gb).
#[inline]
pub fn secant(a: f32, b: f32, ga: f32, gb: f32) -> f32 {
    a + (b - a) * (ga / (ga - gb))
}

/// Thesis Alg. 4.
pub fn intersect_linear(c: &[f32; 8], qa: Vec3, qb: Vec3, iso: f32) -> Option<f32> {
    let ga = trilinear(c, qa) - iso;
    let gb = trilinear(c, qb) - iso;
    if inside(ga) == inside(gb) {
        return None;
    }
    Some(secant(0.0, 1.0, ga, gb))
}

/// Thesis Alg. 5: `iters` secant steps keeping the sub-segment with the sign change, then a last one.
pub fn intersect_neubauer(c: &[f32; 8], qa: Vec3, qb: Vec3, iso: f32, iters: u32) -> Option<f32> {
    let mut ga = trilinear(c, qa) - iso;
    let mut gb = trilinear(c, qb) - iso;
    if inside(ga) == inside(gb) {
        return None;
    }
    let (mut a, mut b) = (0.0f32, 1.0f32);
    let dq = qb - qa;
    for _ in 0..iters {
        let s = secant(a, b, ga, gb);
        let gs = trilinear(c, qa + dq * s) - iso;
        if inside(gs) == inside(ga) {
            a = s;
            ga = gs;
        } else {
            b = s;
            gb = gs;
        }
    }
    Some(secant(a, b, ga, gb))
}

/// Coefficients `[d, c, b, a]` of `trilinear(qa + s·(qb − qa)) = d + c·s + b·s² + a·s³`, built the
/// same way `trilinear` interpolates (x, then y, then z) with linear/quadratic polynomials.
pub fn cubic_coefficients(c: &[f32; 8], qa: Vec3, qb: Vec3) -> [f32; 4] {
    let d = qb - qa;
    // Along x: e(s) = c0 + (c1 - c0)(qa.x + d.x s) = p + q s.
    let lin = |c0: f32, c1: f32| {
        let k = c1 - c0;
        [c0 + k * qa.x, k * d.x]
    };
    let e00 = lin(c[0], c[1]);
    let e10 = lin(c[2], c[3]);
    let e01 = lin(c[4], c[5]);
    let e11 = lin(c[6], c[7]);
    // Along y: f = e0 + (e1 - e0)(qa.y + d.y s): a quadratic.
    let quad = |e0: [f32; 2], e1: [f32; 2]| {
        let k0 = e1[0] - e0[0];
        let k1 = e1[1] - e0[1];
        [e0[0] + k0 * qa.y, e0[1] + k0 * d.y + k1 * qa.y, k1 * d.y]
    };
    let f0 = quad(e00, e10);
    let f1 = quad(e01, e11);
    // Along z: g = f0 + (f1 - f0)(qa.z + d.z s): a cubic.
    let k0 = f1[0] - f0[0];
    let k1 = f1[1] - f0[1];
    let k2 = f1[2] - f0[2];
    [
        f0[0] + k0 * qa.z,
        f0[1] + k0 * d.z + k1 * qa.z,
        f0[2] + k1 * d.z + k2 * qa.z,
        k2 * d.z,
    ]
}

/// Horner evaluation of `k[0] + k[1] s + k[2] s² + k[3] s³`.
#[inline]
pub fn eval_cubic(k: &[f32; 4], s: f32) -> f32 {
    ((k[3] * s + k[2]) * s + k[1]) * s + k[0]
}

/// `clamp(num / den, 0, 1)` for finite `num` and `den != 0`, dividing only where the quotient lies
/// in `[0, 1)`: a strictly negative quotient is 0 and one of magnitude at least 1 is 1 without the
/// (correctly rounded, hence dear) division. The same value as dividing and clamping: the rounded
/// quotient of `|num| >= |den|` is at least 1, and one of `|num| < |den|` at most 1.
#[inline]
pub fn unit_quotient(num: f32, den: f32) -> f32 {
    if num != 0.0 && (num < 0.0) != (den < 0.0) {
        return 0.0;
    }
    if num.abs() >= den.abs() {
        return 1.0;
    }
    (num / den).clamp(0.0, 1.0)
}

/// Roots of the derivative `3a s² + 2b s + c` clamped to [0, 1] and sorted (absent roots land on 0,
/// where they split nothing). Finite for every finite input: divisors are bounded away from zero.
pub fn derivative_roots(k: &[f32; 4]) -> (f32, f32) {
    let qa = 3.0 * k[3];
    let qb = 2.0 * k[2];
    let qc = k[1];
    let mut r1 = 0.0f32;
    let mut r2 = 0.0f32;
    if qa.abs() > 1.0e-20 {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            let q = -0.5 * (qb + if qb >= 0.0 { sq } else { -sq });
            if q.abs() > 1.0e-30 {
                r1 = unit_quotient(q, qa);
                r2 = unit_quotient(qc, q);
            }
        }
    } else if qb.abs() > 1.0e-20 {
        r1 = unit_quotient(-qc, qb);
        r2 = r1;
    }
    let r1 = r1.clamp(0.0, 1.0);
    let r2 = r2.clamp(0.0, 1.0);
    (r1.min(r2), r1.max(r2))
}

/// Marmitt et al.: first monotone piece with a sign change, refined by Illinois regula falsi.
pub fn intersect_exact(c: &[f32; 8], qa: Vec3, qb: Vec3, iso: f32) -> Option<f32> {
    let mut k = cubic_coefficients(c, qa, qb);
    k[0] -= iso;
    let (r1, r2) = derivative_roots(&k);
    let bounds = [0.0f32, r1, r2, 1.0];
    let mut a = 0.0f32;
    let mut ga = eval_cubic(&k, 0.0);
    for &b in &bounds[1..] {
        let gb = eval_cubic(&k, b);
        if inside(ga) != inside(gb) {
            return Some(refine_illinois(&k, a, b, ga, gb));
        }
        a = b;
        ga = gb;
    }
    None
}

/// `EXACT_REFINE_STEPS` Illinois steps on `[a, b]` (signs differ), then a final secant.
pub fn refine_illinois(k: &[f32; 4], a0: f32, b0: f32, ga0: f32, gb0: f32) -> f32 {
    let (mut a, mut b, mut ga, mut gb) = (a0, b0, ga0, gb0);
    let mut side = 0i32;
    for _ in 0..EXACT_REFINE_STEPS {
        let s = secant(a, b, ga, gb);
        let gs = eval_cubic(k, s);
        if inside(gs) == inside(ga) {
            a = s;
            ga = gs;
            if side == 1 {
                gb *= 0.5;
            }
            side = 1;
        } else {
            b = s;
            gb = gs;
            if side == -1 {
                ga *= 0.5;
            }
            side = -1;
        }
    }
    secant(a, b, ga, gb)
}

/// Whether the segment crosses the iso value, as `intersect_cell(..).is_some()` decides it but without
/// refining the root: the test of any-hit (shadow) rays. `Linear` and `Neubauer` compare the end
/// points; `Exact` the ends of the monotone pieces.
pub fn cell_crosses(method: u32, c: &[f32; 8], qa: Vec3, qb: Vec3, iso: f32) -> bool {
    if method != METHOD_EXACT {
        return inside(trilinear(c, qa) - iso) != inside(trilinear(c, qb) - iso);
    }
    let mut k = cubic_coefficients(c, qa, qb);
    k[0] -= iso;
    let (r1, r2) = derivative_roots(&k);
    let bounds = [0.0f32, r1, r2, 1.0];
    let mut ga = eval_cubic(&k, 0.0);
    for b in &bounds[1..] {
        let gb = eval_cubic(&k, *b);
        if inside(ga) != inside(gb) {
            return true;
        }
        ga = gb;
    }
    false
}

/// Dispatches on the method code of `FrameUniform::method`.
#[inline]
pub fn intersect_cell(
    method: u32,
    iters: u32,
    c: &[f32; 8],
    qa: Vec3,
    qb: Vec3,
    iso: f32,
) -> Option<f32> {
    match method {
        METHOD_LINEAR => intersect_linear(c, qa, qb, iso),
        METHOD_NEUBAUER => intersect_neubauer(c, qa, qb, iso, iters),
        _ => intersect_exact(c, qa, qb, iso),
    }
}

#[cfg(test)]
mod tests {
    /// `unit_quotient` gives the bits of `clamp(num / den, 0, 1)` (up to the sign of a zero) over
    /// random magnitudes of both signs, the quotients near 0 and 1, and equal operands.
    #[test]
    fn unit_quotient_is_the_clamped_quotient() {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..200_000 {
            let r = next();
            let den =
                f32::from_bits(((r as u32) & 0x807f_ffff) | (((r >> 32) as u32 % 80 + 87) << 23));
            // Quotients spread over sign and magnitude, many of them next to 0 and 1.
            let num = match (r >> 40) % 4 {
                0 => den * (((r >> 44) % 4001) as f32 / 2000.0 - 1.0),
                1 => f32::from_bits(
                    den.to_bits()
                        .wrapping_add(((r >> 44) % 5) as u32)
                        .wrapping_sub(2),
                ),
                2 => -den * ((r >> 44) % 3) as f32,
                _ => f32::from_bits(
                    ((r >> 16) as u32 & 0x807f_ffff) | (((r >> 50) as u32 % 80 + 87) << 23),
                ),
            };
            let want = (num / den).clamp(0.0, 1.0);
            let got = super::unit_quotient(num, den);
            assert!(
                got == want,
                "unit_quotient({num:e}, {den:e}) = {got:e}, clamp(num / den) = {want:e}"
            );
        }
        assert_eq!(super::unit_quotient(-3.0, 2.0), 0.0);
        assert_eq!(super::unit_quotient(3.0, 2.0), 1.0);
        assert_eq!(super::unit_quotient(-3.0, -4.0), 0.75);
    }
}
