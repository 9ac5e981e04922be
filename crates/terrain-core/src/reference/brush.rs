//! The brush kernel: one invocation per density sample of a stroke's box, reading a snapshot of the
//! box (with a one-sample halo) and returning the sample's new value. [`crate::edit`] gathers the
//! snapshot, dispatches this kernel over the box and writes the results through
//! [`crate::world::World::modify_box`], so shared chunk borders receive the same value in every chunk.
//!
//! Twins to come: `shaders/wgsl/brush.wgsl` (`@compute fn brush`), `shaders/cl/brush.cl`
//! (`__kernel void brush`), with the same function names as here.
//!
//! Contract (what the twins must reproduce):
//! - Invocation `(i, j, k)`, `0 ≤ (i, j, k) < box_dims`, computes world sample `box_lo + (i, j, k)`.
//!   Its position relative to `box_lo` is the exact small integer `(i, j, k)` as f32; every point in
//!   [`BrushUniform`] and `points` is relative to `box_lo` too, so far-from-origin worlds keep their
//!   precision (the same rebasing the frame origin does for rays).
//! - `input` holds decoded densities of the box grown by one sample on every side: dims
//!   `box_dims + 2`, index `x + dx·(y + dy·z)`, output sample `(i, j, k)` at `(i + 1, j + 1, k + 1)`.
//!   A sample outside the world (above, below, or in a chunk that is not resident) is
//!   [`BRUSH_ABSENT`]; smoothing uses the centre value in its place (a zero-gradient border).
//! - The kernel only writes its own output sample: no invocation reads another's result, so the
//!   result does not depend on dispatch order, and smoothing reads neighbours from the snapshot.
//! - Float operations: `+ - *`, `min`/`max`/`clamp`, comparisons. No division and no `sqrt`: the
//!   host precomputes reciprocals (`points[s].w` = 1 / |segment s|², `fall_scale`), and the falloff is
//!   a function of the squared distance. Sums run in a fixed order. So, as in generation, the only
//!   cross-backend difference left is FMA contraction (OpenCL kernels disable it with
//!   `FP_CONTRACT OFF`; WGSL leaves it to the compiler, tests compare with a tolerance there).
//! - Weight: `w = strength · smoothstep(clamp((r² − d²) · fall_scale, 0, 1))`, `d` = distance to the
//!   stroke's polyline (`point_count` points; one point is a sphere). `fall_scale = 1 / (r² − r_core²)`,
//!   `r_core = r · (1 − falloff)`: full strength inside `r_core`, fading to zero at `r`; falloff 0 is a
//!   hard edge (`fall_scale` huge).
//! - Kinds (`old` = snapshot centre, result not yet quantised; storage rounds it):
//!   remove `min(old, old + (air − old)·w)`; add `max(old, old + (solid − old)·w)`;
//!   smooth `old + (mean27 − old)·w` (3×3×3 box mean, z-y-x order, ×(1/27));
//!   flatten `old + (clamp(iso + (plane_y − y)·ramp, air, solid) − old)·w`.
//!   Where `w = 0` every kind returns `old` bit for bit, so samples outside the radius are unchanged.

use rayon::prelude::*;

/// The kind codes, the point limit and the uniform are shared with the kernels (`layout`).
pub use crate::layout::{
    BrushUniform, BRUSH_ADD, BRUSH_FLATTEN, BRUSH_MAX_POINTS, BRUSH_REMOVE, BRUSH_SMOOTH,
};
/// Snapshot value of a sample outside the world.
pub const BRUSH_ABSENT: f32 = -3.0e38;
/// `fall_scale` for a hard edge (falloff 0): any positive `r² − d²` saturates to weight 1.
pub const BRUSH_HARD_EDGE: f32 = 1.0e30;

#[inline]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn sub3(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Squared distance from `q` to segment `a → b`; `inv_len2` = 1 / |b − a|² (0 for a point).
#[inline]
pub fn segment_distance2(q: [f32; 3], a: [f32; 3], b: [f32; 3], inv_len2: f32) -> f32 {
    let ab = sub3(b, a);
    let aq = sub3(q, a);
    let t = (dot3(aq, ab) * inv_len2).clamp(0.0, 1.0);
    let c = [a[0] + ab[0] * t, a[1] + ab[1] * t, a[2] + ab[2] * t];
    let d = sub3(q, c);
    dot3(d, d)
}

/// Squared distance from `q` to the stroke's polyline (`points[s].w` = 1 / |segment s|²).
#[inline]
pub fn stroke_distance2(b: &BrushUniform, points: &[[f32; 4]], q: [f32; 3]) -> f32 {
    let p0 = points[0];
    let mut best = {
        let d = sub3(q, [p0[0], p0[1], p0[2]]);
        dot3(d, d)
    };
    for s in 1..b.point_count as usize {
        let a = points[s - 1];
        let e = points[s];
        best = best.min(segment_distance2(
            q,
            [a[0], a[1], a[2]],
            [e[0], e[1], e[2]],
            a[3],
        ));
    }
    best
}

/// The brush weight at `q` (relative to `box_lo`), in `[0, strength]`.
#[inline]
pub fn brush_weight(b: &BrushUniform, points: &[[f32; 4]], q: [f32; 3]) -> f32 {
    let d2 = stroke_distance2(b, points, q);
    let s = ((b.r2 - d2) * b.fall_scale).clamp(0.0, 1.0);
    b.strength * (s * s * (3.0 - 2.0 * s))
}

/// Snapshot index of input sample `(x, y, z)` (halo coordinates: output `i` is input `i + 1`).
#[inline]
pub fn input_index(b: &BrushUniform, x: u32, y: u32, z: u32) -> usize {
    let dx = (b.box_dims[0] + 2) as usize;
    let dy = (b.box_dims[1] + 2) as usize;
    x as usize + dx * (y as usize + dy * z as usize)
}

/// Mean of the 3×3×3 neighbourhood of output sample `(i, j, k)`; absent samples count as `old`.
#[inline]
pub fn smooth_mean(b: &BrushUniform, input: &[f32], i: u32, j: u32, k: u32, old: f32) -> f32 {
    let mut sum = 0.0f32;
    for z in 0..3 {
        for y in 0..3 {
            for x in 0..3 {
                let v = input[input_index(b, i + x, j + y, k + z)];
                sum += if v == BRUSH_ABSENT { old } else { v };
            }
        }
    }
    sum * (1.0 / 27.0)
}

/// The kernel: the new (unquantised) density of output sample `(i, j, k)`.
pub fn brush_sample(
    b: &BrushUniform,
    points: &[[f32; 4]],
    input: &[f32],
    i: u32,
    j: u32,
    k: u32,
) -> f32 {
    let old = input[input_index(b, i + 1, j + 1, k + 1)];
    if old == BRUSH_ABSENT {
        return old;
    }
    let w = brush_weight(b, points, [i as f32, j as f32, k as f32]);
    match b.kind {
        BRUSH_REMOVE => old.min(old + (b.air - old) * w),
        BRUSH_ADD => old.max(old + (b.solid - old) * w),
        BRUSH_SMOOTH => old + (smooth_mean(b, input, i, j, k, old) - old) * w,
        BRUSH_FLATTEN => {
            let target = (b.iso + (b.plane_y - j as f32) * b.ramp).clamp(b.air, b.solid);
            old + (target - old) * w
        }
        _ => old,
    }
}

/// The CPU dispatch: every output sample of the box, x fastest (rayon over z slices).
pub fn run_brush(b: &BrushUniform, points: &[[f32; 4]], input: &[f32]) -> Vec<f32> {
    let [dx, dy, dz, _] = b.box_dims;
    let slice = dx as usize * dy as usize;
    let mut out = vec![0.0f32; slice * dz as usize];
    out.par_chunks_mut(slice.max(1))
        .enumerate()
        .for_each(|(k, s)| {
            for j in 0..dy {
                for i in 0..dx {
                    s[i as usize + dx as usize * j as usize] =
                        brush_sample(b, points, input, i, j, k as u32);
                }
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(kind: u32, dims: u32, r: f32, falloff: f32) -> BrushUniform {
        let core = r * (1.0 - falloff);
        BrushUniform {
            box_lo: [0; 4],
            box_dims: [dims, dims, dims, 0],
            kind,
            point_count: 1,
            r2: r * r,
            fall_scale: if falloff == 0.0 {
                BRUSH_HARD_EDGE
            } else {
                1.0 / (r * r - core * core)
            },
            strength: 1.0,
            air: 0.0,
            solid: 1.0,
            iso: 0.5,
            plane_y: 2.0,
            ramp: 0.25,
            zero: 0,
            _pad1: 0,
        }
    }

    #[test]
    fn weight_is_full_inside_the_core_and_zero_outside() {
        let b = uniform(BRUSH_REMOVE, 9, 4.0, 0.5);
        let pts = [[4.0, 4.0, 4.0, 0.0]];
        assert_eq!(brush_weight(&b, &pts, [4.0, 4.0, 4.0]), 1.0);
        assert_eq!(brush_weight(&b, &pts, [5.0, 4.0, 4.0]), 1.0);
        assert_eq!(brush_weight(&b, &pts, [8.0, 4.0, 4.0]), 0.0);
        let mid = brush_weight(&b, &pts, [7.0, 4.0, 4.0]);
        assert!(mid > 0.0 && mid < 1.0, "{mid}");
        let hard = uniform(BRUSH_REMOVE, 9, 4.0, 0.0);
        assert_eq!(brush_weight(&hard, &pts, [7.0, 4.0, 4.0]), 1.0);
        assert_eq!(brush_weight(&hard, &pts, [8.0, 4.0, 4.0]), 0.0);
    }

    #[test]
    fn segment_distance_projects_onto_the_segment() {
        let a = [0.0, 0.0, 0.0];
        let e = [10.0, 0.0, 0.0];
        assert_eq!(segment_distance2([5.0, 3.0, 0.0], a, e, 0.01), 9.0);
        assert_eq!(segment_distance2([-2.0, 0.0, 0.0], a, e, 0.01), 4.0);
        assert_eq!(segment_distance2([13.0, 4.0, 0.0], a, e, 0.01), 25.0);
    }

    #[test]
    fn smoothing_treats_absent_samples_as_the_centre() {
        let mut b = uniform(BRUSH_SMOOTH, 1, 2.0, 0.0);
        b.point_count = 1;
        let mut input = vec![BRUSH_ABSENT; 27];
        input[13] = 0.7;
        let pts = [[0.0, 0.0, 0.0, 0.0]];
        // Every neighbour absent: the mean is the centre itself and nothing changes.
        let mean = smooth_mean(&b, &input, 0, 0, 0, 0.7);
        assert!((mean - 0.7).abs() < 1e-6);
        input[0] = 0.7 - 27.0 * 0.01;
        let v = brush_sample(&b, &pts, &input, 0, 0, 0);
        assert!((v - 0.69).abs() < 1e-5, "{v}");
    }
}
