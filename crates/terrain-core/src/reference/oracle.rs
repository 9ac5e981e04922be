//! The f64 oracle of the exact first root in a cell, for tests and the accuracy report.
//!
//! Independent of the f32 methods in what matters: coefficients come from expanding the trilinear
//! form corner by corner (not the x-y-z lerp order), derivative roots in f64, then 200 bisection
//! steps on each monotone piece — the root to f64 resolution.

/// `g(s) = trilinear(qa + s (qb − qa)) − iso` as f64 cubic coefficients `[d, c, b, a]`.
pub fn cubic_f64(c: &[f32; 8], qa: [f64; 3], qb: [f64; 3], iso: f64) -> [f64; 4] {
    let mut k = [-iso, 0.0, 0.0, 0.0];
    for (corner, &v) in c.iter().enumerate() {
        // Weight along each axis: w = u + v s with (u, v) = (1 − x, −dx) or (x, dx).
        let mut poly = [v as f64, 0.0, 0.0, 0.0];
        for axis in 0..3 {
            let x0 = qa[axis];
            let dx = qb[axis] - qa[axis];
            let (u, w) = if (corner >> axis) & 1 == 1 {
                (x0, dx)
            } else {
                (1.0 - x0, -dx)
            };
            let mut next = [0.0; 4];
            for i in 0..4 {
                next[i] += poly[i] * u;
                if i < 3 {
                    next[i + 1] += poly[i] * w;
                }
            }
            poly = next;
        }
        for i in 0..4 {
            k[i] += poly[i];
        }
    }
    k
}

pub fn eval_f64(k: &[f64; 4], s: f64) -> f64 {
    ((k[3] * s + k[2]) * s + k[1]) * s + k[0]
}

/// First s ∈ [0, 1] where inside/outside (`g ≥ 0`) changes, to f64 resolution.
pub fn first_root_f64(c: &[f32; 8], qa: [f64; 3], qb: [f64; 3], iso: f64) -> Option<f64> {
    let k = cubic_f64(c, qa, qb, iso);
    let (a, b, cc) = (3.0 * k[3], 2.0 * k[2], k[1]);
    let mut cuts = vec![0.0, 1.0];
    if a != 0.0 {
        let disc = b * b - 4.0 * a * cc;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            cuts.push((-b - sq) / (2.0 * a));
            cuts.push((-b + sq) / (2.0 * a));
        }
    } else if b != 0.0 {
        cuts.push(-cc / b);
    }
    let mut cuts: Vec<f64> = cuts
        .into_iter()
        .filter(|s| (0.0..=1.0).contains(s))
        .collect();
    cuts.sort_by(|x, y| x.partial_cmp(y).unwrap());
    for w in cuts.windows(2) {
        let (mut lo, mut hi) = (w[0], w[1]);
        let glo = eval_f64(&k, lo);
        let ghi = eval_f64(&k, hi);
        if (glo >= 0.0) == (ghi >= 0.0) {
            continue;
        }
        let lo_inside = glo >= 0.0;
        for _ in 0..200 {
            let m = 0.5 * (lo + hi);
            if (eval_f64(&k, m) >= 0.0) == lo_inside {
                lo = m;
            } else {
                hi = m;
            }
        }
        return Some(0.5 * (lo + hi));
    }
    None
}

/// How far the field reaches to both sides of iso along the segment: `min(max g, −min g)`, from
/// 1025 samples. Tests use it to tell real misses from tangencies at f32 rounding level.
pub fn crossing_depth_f64(c: &[f32; 8], qa: [f64; 3], qb: [f64; 3], iso: f64) -> f64 {
    let k = cubic_f64(c, qa, qb, iso);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for i in 0..=1024 {
        let g = eval_f64(&k, i as f64 / 1024.0);
        lo = lo.min(g);
        hi = hi.max(g);
    }
    hi.min(-lo).max(0.0)
}
