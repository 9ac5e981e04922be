//! The f64 ray oracle and the error measures of the accuracy report (`isoterra accuracy`).
//!
//! The oracle walks a ray through a dense copy of a world's f32 samples in f64 — its own cell
//! walk, not the kernels' DDA — and returns the exact first crossing of the trilinear field
//! (`oracle::first_root_f64` in each cell whose corners straddle the iso value). The ray itself is
//! the kernels' f32 primary ray promoted to f64, so ray generation is not part of the error; what
//! is measured is the intersection method and the storage precision.

use rayon::prelude::*;

use crate::layout::{FrameUniform, PixelOut};
use crate::reference::oracle::first_root_f64;
use crate::reference::raygen::primary_ray;
use crate::world::World;

/// The samples of a world's resident chunk rectangle as one dense f32 array (x fastest, then y,
/// then z), `NaN` where no chunk holds a sample (cells touching it are skipped).
#[derive(Clone, Debug)]
pub struct DenseField {
    /// World sample coordinate of element (0, 0, 0).
    pub origin: [i32; 3],
    /// Samples per axis.
    pub dims: [usize; 3],
    pub values: Vec<f32>,
    pub iso: f32,
}

impl DenseField {
    pub fn from_world(world: &World) -> Option<DenseField> {
        let (lo, hi) = world.chunk_bounds()?;
        let n = world.chunk_size() as i32;
        let origin = [lo.x * n, 0, lo.z * n];
        let dims = [
            ((hi.x - lo.x + 1) * n + 1) as usize,
            (n + 1) as usize,
            ((hi.z - lo.z + 1) * n + 1) as usize,
        ];
        let mut values = vec![f32::NAN; dims[0] * dims[1] * dims[2]];
        values
            .par_chunks_mut(dims[0] * dims[1])
            .enumerate()
            .for_each(|(z, slab)| {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        let p = [
                            origin[0] + x as i32,
                            origin[1] + y as i32,
                            origin[2] + z as i32,
                        ];
                        slab[x + dims[0] * y] = world.sample(p).unwrap_or(f32::NAN);
                    }
                }
            });
        Some(DenseField {
            origin,
            dims,
            values,
            iso: world.desc.iso,
        })
    }

    fn at(&self, x: usize, y: usize, z: usize) -> f32 {
        self.values[x + self.dims[0] * (y + self.dims[1] * z)]
    }

    /// The corners of cell `c` in the oracle's order (bit 0 = x, bit 1 = y, bit 2 = z).
    fn corners(&self, c: [usize; 3]) -> [f32; 8] {
        let mut out = [0.0; 8];
        for (k, v) in out.iter_mut().enumerate() {
            *v = self.at(c[0] + (k & 1), c[1] + ((k >> 1) & 1), c[2] + ((k >> 2) & 1));
        }
        out
    }

    /// The exact first crossing of the field along `a + t d` (field-local coordinates, `t ≥ 0`),
    /// in units of `t`. The walk visits every cell the ray passes, in order; its length is bounded
    /// by the sum of the dimensions.
    pub fn first_hit(&self, a: [f64; 3], d: [f64; 3]) -> Option<f64> {
        self.first_hit_cell(a, d).map(|h| h.0)
    }

    /// [`Self::first_hit`] with the cell of the hit and the root's parameter in the cell's segment.
    pub fn first_hit_cell(&self, a: [f64; 3], d: [f64; 3]) -> Option<(f64, [usize; 3], f64)> {
        let hi = [
            (self.dims[0] - 1) as f64,
            (self.dims[1] - 1) as f64,
            (self.dims[2] - 1) as f64,
        ];
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for i in 0..3 {
            if d[i] == 0.0 {
                if a[i] < 0.0 || a[i] > hi[i] {
                    return None;
                }
            } else {
                let (ta, tb) = ((0.0 - a[i]) / d[i], (hi[i] - a[i]) / d[i]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if t0 > t1 {
            return None;
        }
        let iso = self.iso as f64;
        let max_cells = self.dims.iter().sum::<usize>() * 2 + 8;
        let mut t = t0;
        for _ in 0..max_cells {
            if t >= t1 {
                return None;
            }
            // The cell the ray is in just after `t`: the midpoint of [t, next boundary] decides.
            let p = [a[0] + d[0] * t, a[1] + d[1] * t, a[2] + d[2] * t];
            let mut t_next = t1;
            for i in 0..3 {
                if d[i] != 0.0 {
                    let f = p[i].floor();
                    let step = if d[i] > 0.0 { 1.0 } else { -1.0 };
                    let mut b = if d[i] > 0.0 {
                        f + 1.0
                    } else if f == p[i] {
                        f - 1.0
                    } else {
                        f
                    };
                    let mut tb = (b - a[i]) / d[i];
                    // `p` rounds onto or just short of a boundary the ray has already reached:
                    // the next boundary is one further (never skip a cell).
                    if tb <= t {
                        b += step;
                        tb = (b - a[i]) / d[i];
                    }
                    t_next = t_next.min(tb);
                }
            }
            let tm = 0.5 * (t + t_next);
            let mut c = [0usize; 3];
            for i in 0..3 {
                let v = (a[i] + d[i] * tm).floor().clamp(0.0, hi[i] - 1.0);
                c[i] = v as usize;
            }
            let corners = self.corners(c);
            let (mn, mx) = corners
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            if mn.is_finite() && mx.is_finite() && (mn as f64) <= iso && iso <= mx as f64 {
                let q = |s: f64| {
                    [
                        a[0] + d[0] * s - c[0] as f64,
                        a[1] + d[1] * s - c[1] as f64,
                        a[2] + d[2] * s - c[2] as f64,
                    ]
                };
                if let Some(s) = first_root_f64(&corners, q(t), q(t_next), iso) {
                    return Some((t + s * (t_next - t), c, s));
                }
            }
            // Guarantee progress even where the next boundary rounds onto `t`.
            t = if t_next > t { t_next } else { t + 1e-9 };
        }
        None
    }
}

/// The oracle's first hit distance for every pixel of `frame` (`None` = the ray misses).
pub fn oracle_frame(field: &DenseField, frame: &FrameUniform) -> Vec<Option<f64>> {
    let w = frame.width;
    let o = frame.frame_origin;
    (0..frame.width * frame.height)
        .into_par_iter()
        .map(|i| {
            let ray = primary_ray(frame, i % w, i / w);
            let a = [
                (o[0] - field.origin[0]) as f64 + ray.o.x as f64,
                (o[1] - field.origin[1]) as f64 + ray.o.y as f64,
                (o[2] - field.origin[2]) as f64 + ray.o.z as f64,
            ];
            let d = [ray.d.x as f64, ray.d.y as f64, ray.d.z as f64];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            // Kernels report t along their (normalised, to f32 rounding) direction; the error is
            // measured in voxels: scale by |d|.
            field.first_hit(a, d).map(|t| t * len)
        })
        .collect()
}

/// A kernel's hits against the oracle.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct HitErrors {
    pub pixels: usize,
    /// Pixels the oracle hits.
    pub oracle_hits: usize,
    /// Pixels both hit on the same surface (|Δ| ≤ 1 voxel): where the position error is measured.
    pub matched: usize,
    pub mean_error: f64,
    pub max_error: f64,
    /// The oracle hits but the kernel misses, or hits more than a voxel behind the first crossing.
    pub missed: usize,
    /// The kernel hits where the oracle does not, or more than a voxel before the first crossing.
    pub false_hits: usize,
}

/// Largest distance (voxels) between two hits that still counts as the same surface.
pub const SAME_SURFACE: f64 = 1.0;

pub fn hit_errors(oracle: &[Option<f64>], pixels: &[PixelOut]) -> HitErrors {
    let mut e = HitErrors {
        pixels: pixels.len(),
        ..Default::default()
    };
    let mut sum = 0.0;
    for (o, p) in oracle.iter().zip(pixels) {
        let k = (p.dist >= 0.0).then_some(p.dist as f64);
        if o.is_some() {
            e.oracle_hits += 1;
        }
        match (*o, k) {
            (Some(t), Some(s)) => {
                let d = s - t;
                if d.abs() <= SAME_SURFACE {
                    e.matched += 1;
                    sum += d.abs();
                    e.max_error = e.max_error.max(d.abs());
                } else if d > 0.0 {
                    e.missed += 1;
                } else {
                    e.false_hits += 1;
                }
            }
            (Some(_), None) => e.missed += 1,
            (None, Some(_)) => e.false_hits += 1,
            (None, None) => {}
        }
    }
    if e.matched > 0 {
        e.mean_error = sum / e.matched as f64;
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane_field(height: f64) -> DenseField {
        // density = height − y (solid below), iso 0: the surface is the plane y = height.
        let dims = [5, 5, 5];
        let mut values = Vec::new();
        for _z in 0..5 {
            for y in 0..5 {
                for _x in 0..5 {
                    values.push((height - y as f64) as f32);
                }
            }
        }
        DenseField {
            origin: [0, 0, 0],
            dims,
            values,
            iso: 0.0,
        }
    }

    #[test]
    fn oracle_finds_a_plane_exactly() {
        let f = plane_field(1.75);
        // Straight down from y = 4.5 at an arbitrary (x, z): hit at t = 4.5 − 1.75.
        let t = f.first_hit([1.3, 4.5, 2.6], [0.0, -1.0, 0.0]).unwrap();
        assert!((t - 2.75).abs() < 1e-12, "{t}");
        // Oblique, with a −0.0 component.
        let d = [0.6, -0.8, -0.0];
        let t = f.first_hit([0.2, 4.0, 1.0], d).unwrap();
        assert!((t - (4.0 - 1.75) / 0.8).abs() < 1e-12, "{t}");
        // Upwards from above the surface: no crossing.
        assert!(f.first_hit([1.0, 3.0, 1.0], [0.0, 1.0, 0.0]).is_none());
    }

    #[test]
    fn hit_errors_classify() {
        let px = |d: f32| PixelOut {
            dist: d,
            ..Default::default()
        };
        let oracle = [Some(10.0), Some(10.0), None, Some(5.0), Some(5.0)];
        let pixels = [px(10.5), px(-1.0), px(3.0), px(7.0), px(2.0)];
        let e = hit_errors(&oracle, &pixels);
        assert_eq!((e.matched, e.missed, e.false_hits), (1, 2, 2));
        assert!((e.mean_error - 0.5).abs() < 1e-12);
    }
}
