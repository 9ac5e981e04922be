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

    /// The field minus iso at a field-local point (trilinear in f64 of the f32 samples), `None`
    /// outside the field or next to a missing sample.
    pub fn g_at(&self, p: [f64; 3]) -> Option<f64> {
        let mut c = [0usize; 3];
        let mut q = [0.0f64; 3];
        for i in 0..3 {
            let hi = (self.dims[i] - 1) as f64;
            if !(0.0..=hi).contains(&p[i]) {
                return None;
            }
            let f = p[i].floor().min(hi - 1.0);
            c[i] = f as usize;
            q[i] = p[i] - f;
        }
        let k = self.corners(c);
        let l = |a: f32, b: f32, t: f64| a as f64 + (b as f64 - a as f64) * t;
        let y0 = {
            let (x00, x10) = (l(k[0], k[1], q[0]), l(k[2], k[3], q[0]));
            x00 + (x10 - x00) * q[1]
        };
        let y1 = {
            let (x01, x11) = (l(k[4], k[5], q[0]), l(k[6], k[7], q[0]));
            x01 + (x11 - x01) * q[1]
        };
        let v = y0 + (y1 - y0) * q[2];
        v.is_finite().then_some(v - self.iso as f64)
    }

    /// The first crossing along `a + t d` (as [`Self::first_hit`]) and the first one that is not a
    /// *graze*: a crossing whose ray leaves the other side again within [`GRAZE_LENGTH`] (a
    /// tangential touch; the field along it differs from iso by a few f32 ulps at most, below what
    /// any f32 kernel resolves). Grazes are stepped over, at most [`MAX_GRAZES`] of them.
    pub fn first_solid_hit(&self, a: [f64; 3], d: [f64; 3]) -> OracleHit {
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let at = |t: f64| [a[0] + d[0] * t, a[1] + d[1] * t, a[2] + d[2] * t];
        let first = self.first_hit(a, d);
        let mut hit = OracleHit {
            first,
            solid: first,
            grazes: 0,
        };
        let Some(mut t) = first else {
            return hit;
        };
        // Steps along the ray in units of t: `GRAZE_LENGTH` voxels, and a nudge off a root.
        let graze = GRAZE_LENGTH / len;
        let nudge = 1e-9 / len;
        for _ in 0..MAX_GRAZES {
            // Just past the crossing at t (on the side it entered), the next change is the way back.
            let p = at(t + nudge);
            if self.g_at(p).is_none() {
                return hit;
            }
            let back = self.first_hit(p, d).map(|s| s + nudge);
            match back {
                Some(b) if b <= graze => {
                    hit.grazes += 1;
                    let resume = t + b + nudge;
                    match self.first_hit(at(resume), d) {
                        Some(n) => {
                            t = resume + n;
                            hit.solid = Some(t);
                        }
                        None => {
                            hit.solid = None;
                            return hit;
                        }
                    }
                }
                _ => return hit,
            }
        }
        hit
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
        if t0 > 0.0 {
            // Outside the field is air (the renderers' `border_hit`): a ray that enters the field
            // where it is solid hits the face it enters through.
            let mut p = [0.0f64; 3];
            let mut c = [0usize; 3];
            for i in 0..3 {
                p[i] = (a[i] + d[i] * t0).clamp(0.0, hi[i]);
                c[i] = p[i].floor().min(hi[i] - 1.0) as usize;
            }
            if self.g_at(p).is_some_and(|g| g > 0.0) {
                return Some((t0, c, 0.0));
            }
        }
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

/// Length (voxels) below which a crossing that is left again at once counts as a graze.
pub const GRAZE_LENGTH: f64 = 1e-3;
/// Most grazes one oracle ray steps over before it reports what it has.
pub const MAX_GRAZES: usize = 8;

/// The oracle's answer for one ray: its first crossing and its first crossing that is not a graze
/// (`DenseField::first_solid_hit`), as distances along the unit ray.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OracleHit {
    pub first: Option<f64>,
    pub solid: Option<f64>,
    /// Grazes between `first` and `solid`.
    pub grazes: u32,
}

/// The oracle's hits for every pixel of `frame`.
pub fn oracle_frame(field: &DenseField, frame: &FrameUniform) -> Vec<OracleHit> {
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
            let h = field.first_solid_hit(a, d);
            OracleHit {
                first: h.first.map(|t| t * len),
                solid: h.solid.map(|t| t * len),
                grazes: h.grazes,
            }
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
    /// Rays whose first crossing is a graze (`OracleHit`) that the kernel stepped over, matched
    /// against the oracle's first solid hit instead (or a miss where there is none): reported, not
    /// counted as missed.
    #[serde(default)]
    pub grazes: usize,
}

/// Largest distance (voxels) between two hits that still counts as the same surface.
pub const SAME_SURFACE: f64 = 1.0;

pub fn hit_errors(oracle: &[OracleHit], pixels: &[PixelOut]) -> HitErrors {
    let mut e = HitErrors {
        pixels: pixels.len(),
        ..Default::default()
    };
    let mut sum = 0.0;
    for (o, p) in oracle.iter().zip(pixels) {
        let k = (p.dist >= 0.0).then_some(p.dist as f64);
        if o.first.is_some() {
            e.oracle_hits += 1;
        }
        // A kernel that steps over a graze is measured against the first solid hit.
        let near =
            |a: Option<f64>| matches!((a, k), (Some(t), Some(s)) if (s - t).abs() <= SAME_SURFACE);
        let o = if o.grazes > 0
            && !near(o.first)
            && (near(o.solid) || (o.solid.is_none() && k.is_none()))
        {
            e.grazes += 1;
            if o.solid.is_none() {
                continue;
            }
            o.solid
        } else {
            o.first
        };
        match (o, k) {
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
        let hit = |t: Option<f64>| OracleHit {
            first: t,
            solid: t,
            grazes: 0,
        };
        let oracle = [
            hit(Some(10.0)),
            hit(Some(10.0)),
            hit(None),
            hit(Some(5.0)),
            hit(Some(5.0)),
        ];
        let pixels = [px(10.5), px(-1.0), px(3.0), px(7.0), px(2.0)];
        let e = hit_errors(&oracle, &pixels);
        assert_eq!((e.matched, e.missed, e.false_hits, e.grazes), (1, 2, 2, 0));
        assert!((e.mean_error - 0.5).abs() < 1e-12);
        // A graze at 5 before the solid hit at 7: stepping over it is not a miss, hitting it is
        // fine, missing both is.
        let graze = OracleHit {
            first: Some(5.0),
            solid: Some(7.0),
            grazes: 1,
        };
        let e = hit_errors(&[graze; 3], &[px(7.2), px(5.0), px(-1.0)]);
        assert_eq!((e.matched, e.missed, e.false_hits, e.grazes), (2, 1, 0, 1));
    }

    #[test]
    fn a_tangential_touch_is_a_graze_and_a_real_crossing_is_not() {
        // density = 1 − |y − 2| (a ridge along y = 2 peaking at 1 − ...): iso just below the peak
        // makes a thin slab; a horizontal ray through it at y = 2 crosses solidly (it runs inside).
        let dims = [6, 5, 6];
        let mut values = Vec::new();
        for z in 0..6 {
            for _y in 0..5 {
                for _x in 0..6 {
                    // A bump in z: peak at z = 3.
                    values.push(1.0 - (z as f32 - 3.0).abs());
                }
            }
        }
        let f = DenseField {
            origin: [0, 0, 0],
            dims,
            values,
            iso: 0.9999999,
        };
        // Along z through the peak: in at z ≈ 3 − 1e-7 and out at 3 + 1e-7: a graze, no solid hit.
        let h = f.first_solid_hit([2.5, 2.0, 0.5], [0.0, 0.0, 1.0]);
        assert!(h.first.is_some(), "{h:?}");
        assert_eq!((h.grazes, h.solid), (1, None), "{h:?}");
        // The same ray against iso 0.5: in at z = 2.5, out at 3.5: a solid hit.
        let f = DenseField { iso: 0.5, ..f };
        let h = f.first_solid_hit([2.5, 2.0, 0.5], [0.0, 0.0, 1.0]);
        assert_eq!(h.grazes, 0, "{h:?}");
        assert!((h.solid.unwrap() - 2.0).abs() < 1e-9, "{h:?}");
    }
}

/// Error of the stochastic lighting terms against a many-ray reference, over a frame's hits.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LightErrors {
    /// Primary hits measured.
    pub hits: usize,
    /// Mean and max |Δ| of the unoccluded fraction (AO visibility, 0..1) of the row's AO rays
    /// against the 1024-ray reference.
    pub ao_mean: f64,
    pub ao_max: f64,
    /// Mean |Δ| of the lit fraction of one soft-shadow ray (0 or 1) against 1024 sun samples,
    /// over hits facing the sun.
    pub shadow_mean: f64,
}

/// [`LightErrors`] of `frame` (its world and camera; frame 0's primary rays) for each AO ray count
/// of `rays`, against a reference of `64 × MAX_AO_RAYS = 1024` AO rays and 1024 sun samples per
/// hit, all on the CPU reference. The kernels trace exactly these rays (same sample sequences,
/// compared image for image), so this is also the error of their images' AO and soft shadows; only
/// their run time is theirs. Every `stride`-th pixel in x and y is measured (the reference costs
/// 2048 secondary rays a hit).
pub fn light_errors(
    world: &World,
    frame: &FrameUniform,
    rays: &[u32],
    stride: u32,
) -> Option<Vec<LightErrors>> {
    crate::backend::with_reference_view(world, |view| light_errors_in(view, frame, rays, stride))
        .ok()
}

fn light_errors_in(
    view: &crate::reference::SceneView,
    frame: &FrameUniform,
    rays: &[u32],
    stride: u32,
) -> Vec<LightErrors> {
    use crate::layout::*;
    use crate::reference::generate::hash_u32;
    use crate::reference::raygen::{pixel_seed, v3};
    use crate::reference::shade::{ambient_occlusion, sun_sample, surface_normal, RayCounts};
    use crate::reference::traverse::{trace_world, Ray};
    const REFERENCE_ROUNDS: u32 = 64;
    let f = FrameUniform {
        frame_index: 0,
        ao_strength: 1.0,
        ..*frame
    };
    let with_rays = |r: u32| FrameUniform {
        ao_rays: r.clamp(1, MAX_AO_RAYS),
        ..f
    };
    let full = with_rays(MAX_AO_RAYS);
    // Per hit: |Δ AO| for each entry of `rays`, and |Δ lit| where the hit faces the sun.
    let stride = stride.max(1);
    let (sw, sh) = (f.width.div_ceil(stride), f.height.div_ceil(stride));
    let per_pixel: Vec<Option<(Vec<f64>, Option<f64>)>> = (0..sw * sh)
        .into_par_iter()
        .map(|i| {
            let (px, py) = ((i % sw) * stride, (i / sw) * stride);
            let ray = primary_ray(&f, px, py);
            let mut steps = 0;
            let hit = trace_world(&f, view, &ray, 0.0, BIG, false, &mut steps)?;
            let n = surface_normal(&f, view, &hit, ray.d);
            let p = ray.o + ray.d * hit.t + n * 0.05;
            let seed = pixel_seed(&f, px, py);
            let mut counts = RayCounts::default();
            let lit = |d: glam::Vec3| {
                let mut s = 0;
                let r = Ray { o: p, d };
                (n.dot(d) > 0.0 && trace_world(&f, view, &r, 0.0, BIG, true, &mut s).is_none())
                    as u32 as f64
            };
            let facing = n.dot(v3(f.sun_dir)) > 0.0;
            let mut ao_ref = 0.0;
            let mut lit_ref = 0.0;
            for j in 0..REFERENCE_ROUNDS {
                let sj = hash_u32(seed ^ (0xA5A5_0000 + j));
                ao_ref += ambient_occlusion(&full, view, p, n, sj, &mut counts) as f64;
                if facing {
                    for k in 0..MAX_AO_RAYS {
                        lit_ref += lit(sun_sample(&f, sj, k));
                    }
                }
            }
            ao_ref /= REFERENCE_ROUNDS as f64;
            lit_ref /= (REFERENCE_ROUNDS * MAX_AO_RAYS) as f64;
            let ao: Vec<f64> = rays
                .iter()
                .map(|&r| {
                    let est = ambient_occlusion(&with_rays(r), view, p, n, seed, &mut counts);
                    (est as f64 - ao_ref).abs()
                })
                .collect();
            let shadow = facing.then(|| (lit(sun_sample(&f, seed, MAX_AO_RAYS)) - lit_ref).abs());
            Some((ao, shadow))
        })
        .collect();
    let mut out = vec![LightErrors::default(); rays.len()];
    let (mut shadow_sum, mut shadows) = (0.0, 0usize);
    for (ao, s) in per_pixel.into_iter().flatten() {
        for (e, a) in out.iter_mut().zip(ao) {
            e.hits += 1;
            e.ao_mean += a;
            e.ao_max = e.ao_max.max(a);
        }
        if let Some(s) = s {
            shadows += 1;
            shadow_sum += s;
        }
    }
    for e in &mut out {
        e.ao_mean /= e.hits.max(1) as f64;
        e.shadow_mean = shadow_sum / shadows.max(1) as f64;
    }
    out
}
