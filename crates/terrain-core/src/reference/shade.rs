//! Shading: central-difference normals (thesis Alg. 8), height colour ramp, triplanar colour and
//! procedural bump (Alg. 9), Phong with shadow rays, implicit water (depth tint, Fresnel-weighted
//! reflection, time-animated waves), sky with sun disc and matching haze, cube-mode face normals,
//! and beyond the thesis: ambient occlusion, soft sun shadows and a lamp at the camera, with
//! per-pixel sample sequences that are a hash of pixel, frame and ray index (so every twin traces
//! the same rays, and a resting viewer accumulates frames towards the converged image).
//!
//! Cross-backend notes: `sin`, `exp` and `sqrt` differ by a few ULP between Rust, WGSL and OpenCL,
//! which is why images are compared with a tolerance while hit ids are compared exactly. Powers are
//! repeated squarings, not `pow`. The bump lattice is integer (chunk origin + floor of the local
//! position), so it is continuous across chunks and exact far from the origin.
//!
//! Twins: `shaders/wgsl/shade.wgsl`, `shaders/cl/shade.cl`.

use glam::Vec3;

use crate::layout::*;
use crate::reference::generate::hash3;

use super::raygen::{normalize3, sample2, v3};
use super::sample::{brick_empty, density_in_brick};
use super::traverse::{trace_world, world_box, Hit, Ray};
use super::SceneView;

/// Gradient of the interpolated density at `p` in cell `cell` by central differences (6 trilinear
/// fetches), each divided by the length of its interval. The ends of an interval are clamped into
/// the chunk, and into the cell's 4³ brick where they would fall in an empty neighbouring brick (no
/// surface there; in sparse storage a flag without samples, `sparse.rs`): a one-sided difference
/// there. Every fetch reads a brick with surface (the cell's or that neighbour), so dense and sparse
/// storage give the same normal. `normal_eps ≤ 4` keeps every end within one brick of the cell's.
pub fn density_gradient(
    f: &FrameUniform,
    view: &SceneView,
    rec: &ChunkRecord,
    p: Vec3,
    cell: [u32; 3],
) -> Vec3 {
    let h = f.normal_eps;
    let n = f.chunk_size;
    let nf = n as f32;
    let q = p.clamp(Vec3::ZERO, Vec3::splat(nf));
    let brick = |x: f32| (x.floor() as u32).min(n - 1) >> 2;
    let b = [cell[0] >> 2, cell[1] >> 2, cell[2] >> 2];
    let mut g = Vec3::ZERO;
    for a in 0..3 {
        let mut hi = (q[a] + h).min(nf);
        let mut lo = (q[a] - h).max(0.0);
        let (mut bh, mut bl) = (b, b);
        bh[a] = brick(hi);
        if bh[a] != b[a] && brick_empty(view, rec, n, bh) {
            hi = hi.min((4 * b[a] + 4) as f32);
            bh[a] = b[a];
        }
        bl[a] = brick(lo);
        if bl[a] != b[a] && brick_empty(view, rec, n, bl) {
            lo = lo.max((4 * b[a]) as f32);
            bl[a] = b[a];
        }
        let (mut ph, mut pl) = (q, q);
        ph[a] = hi;
        pl[a] = lo;
        let d = density_in_brick(view, rec, n, f.precision, ph, bh)
            - density_in_brick(view, rec, n, f.precision, pl, bl);
        g[a] = d / (hi - lo);
    }
    g
}

/// Outward surface normal at a hit; density grows into the solid, so it is −∇/|∇|. Cube mode and
/// the world's cut border ([`Hit::cut`]) have the face's normal, facing the ray.
pub fn surface_normal(f: &FrameUniform, view: &SceneView, hit: &Hit, d: Vec3) -> Vec3 {
    if hit.cut || f.flags & FLAG_CUBE != 0 {
        let mut n = Vec3::ZERO;
        let a = hit.face_axis as usize;
        n[a] = if d[a] > 0.0 { -1.0 } else { 1.0 };
        return n;
    }
    let g = density_gradient(
        f,
        view,
        &view.records[hit.rec as usize],
        hit.local,
        hit.cell,
    );
    let len2 = g.dot(g);
    if len2 < 1.0e-24 {
        return -d;
    }
    -g * (1.0 / len2.sqrt())
}

/// Piecewise-linear height ramp at normalised height `h` ∈ [0, 1] (stops at 0, ¼, ½, ¾, 1).
pub fn height_color(h: f32) -> Vec3 {
    let stops = [
        Vec3::new(RAMP0_R, RAMP0_G, RAMP0_B),
        Vec3::new(RAMP1_R, RAMP1_G, RAMP1_B),
        Vec3::new(RAMP2_R, RAMP2_G, RAMP2_B),
        Vec3::new(RAMP3_R, RAMP3_G, RAMP3_B),
        Vec3::new(RAMP4_R, RAMP4_G, RAMP4_B),
    ];
    let x = h.clamp(0.0, 1.0) * 4.0;
    let i = (x.floor() as usize).min(3);
    let t = x - i as f32;
    stops[i] + (stops[i + 1] - stops[i]) * t
}

/// Triplanar weights of thesis Alg. 9: `max((|n| − 0.2)·7, 0)`, normalised.
pub fn triplanar_weights(n: Vec3) -> Vec3 {
    let w = ((n.abs() - Vec3::splat(0.2)) * 7.0).max(Vec3::ZERO);
    w * (1.0 / (w.x + w.y + w.z))
}

/// Value noise on the integer lattice `(iu, iv)` with fraction `(fu, fv)`: its gradient.
pub fn bump_gradient(iu: i32, iv: i32, fu: f32, fv: f32, plane: u32) -> (f32, f32) {
    let val =
        |a: i32, b: i32| (hash3(a, b, plane as i32, 0xB0B) >> 8) as f32 * (1.0 / 16_777_216.0);
    let a = val(iu, iv);
    let b = val(iu + 1, iv);
    let c = val(iu, iv + 1);
    let d = val(iu + 1, iv + 1);
    let su = fu * fu * (3.0 - 2.0 * fu);
    let sv = fv * fv * (3.0 - 2.0 * fv);
    let du = 6.0 * fu * (1.0 - fu);
    let dv = 6.0 * fv * (1.0 - fv);
    let k = a - b - c + d;
    (du * ((b - a) + k * sv), dv * ((c - a) + k * su))
}

/// Bump-mapped normal: each planar projection's noise gradient tilts the normal, weighted by `w`.
pub fn bump_normal(f: &FrameUniform, rec: &ChunkRecord, local: Vec3, n: Vec3, w: Vec3) -> Vec3 {
    // Two lattice cells per voxel; the integer part includes the chunk origin (exact).
    let q = local * 2.0;
    let fl = q.floor();
    let fr = q - fl;
    let ix = fl.x as i32 + rec.origin_x * 2;
    let iy = fl.y as i32;
    let iz = fl.z as i32 + rec.origin_z * 2;
    let (yx, zx) = bump_gradient(iy, iz, fr.y, fr.z, 0);
    let (xy, zy) = bump_gradient(ix, iz, fr.x, fr.z, 1);
    let (xz, yz) = bump_gradient(ix, iy, fr.x, fr.y, 2);
    let t =
        Vec3::new(0.0, yx, zx) * w.x + Vec3::new(xy, 0.0, zy) * w.y + Vec3::new(xz, yz, 0.0) * w.z;
    normalize3(n - t * f.bump_strength)
}

/// The sun's colour (glow, disc and the haze's forward scattering).
pub const SUN_COLOR: Vec3 = Vec3::new(1.0, 0.9, 0.7);

/// Haze colour in direction `d`: the horizon colour brightened towards the sun (forward
/// scattering, `g^8`). Distant terrain fades into exactly the sky at the horizon behind it.
pub fn haze_color(f: &FrameUniform, d: Vec3) -> Vec3 {
    let g = d.dot(v3(f.sun_dir)).max(0.0);
    let g2 = g * g;
    let g4 = g2 * g2;
    v3(f.sky_horizon) + SUN_COLOR * (0.25 * (g4 * g4))
}

/// Sky colour for a miss: the haze at the horizon rising to the zenith colour (`1 − (1 − y)²`, so
/// the haze band stays low), a glow around the sun (`g^256`) and the sun's disc (angular radius
/// `acos(sun_cos_radius)`, with a darkened limb).
pub fn sky_color(f: &FrameUniform, d: Vec3) -> Vec3 {
    let up = 1.0 - d.y.clamp(0.0, 1.0);
    let rise = 1.0 - up * up;
    let haze = haze_color(f, d);
    let base = haze + (v3(f.sky_zenith) - haze) * rise;
    let c = d.dot(v3(f.sun_dir)).max(0.0);
    let mut g = c;
    for _ in 0..8 {
        g *= g; // g^256
    }
    // Disc: 0 at the rim, 1 a quarter radius inside it (1 − cos grows with the angle squared).
    let rim = 1.0 - f.sun_cos_radius;
    let disc = if rim > 0.0 {
        ((c - f.sun_cos_radius) * (4.0 / rim)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    base + SUN_COLOR * g + Vec3::new(4.0, 3.6, 3.0) * disc
}

/// `x^16` by squaring.
#[inline]
pub fn pow16(x: f32) -> f32 {
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    x8 * x8
}

#[inline]
pub fn reflect3(d: Vec3, n: Vec3) -> Vec3 {
    d - n * (2.0 * d.dot(n))
}

/// Steps and rays of one pixel's secondary rays, stored in `PixelOut::shadow_steps`,
/// `reflect_steps`, `secondary_rays`. "Shadow" rays are every any-hit ray: the sun's shadow rays of
/// the primary and of a reflected hit, and the AO rays; "reflect" is the reflected ray.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RayCounts {
    pub shadow_steps: u32,
    pub reflect_steps: u32,
    pub shadow_rays: u32,
    pub reflect_rays: u32,
}

/// `(cos 2πt, sin 2πt)` for `t` in `[0, 1)`: the quadrant, then Taylor polynomials of degree 12
/// and 11 in `x = π/2 · f` (`f` the fraction of the quadrant; error below 2e-7), each product
/// rounded before the sum it feeds. A driver's `cos`/`sin` need not be correctly rounded (NVIDIA's
/// Vulkan ones are not: AO rays then leave in other directions and a few cave pixels differ by up to
/// 17 levels from the CPU, H100 2026-12-24), so the twins compute these bits themselves.
pub fn turn_cos_sin(t: f32) -> (f32, f32) {
    let t4 = 4.0 * t;
    let q = (t4.floor() as u32).min(3);
    // Exact: `4t` and the quadrant share their leading bits.
    let f = t4 - q as f32;
    let x = f * core::f32::consts::FRAC_PI_2;
    let x2 = x * x;
    let mut ps = -2.5052108e-8f32;
    ps = 2.7557319e-6 + ps * x2;
    ps = -1.984127e-4 + ps * x2;
    ps = 8.333334e-3 + ps * x2;
    ps = -1.6666667e-1 + ps * x2;
    let sin = x + (x * x2) * ps;
    let mut pc = 2.0876756e-9f32;
    pc = -2.755732e-7 + pc * x2;
    pc = 2.4801588e-5 + pc * x2;
    pc = -1.3888889e-3 + pc * x2;
    pc = 4.1666668e-2 + pc * x2;
    pc = -0.5 + pc * x2;
    let cos = 1.0 + x2 * pc;
    match q {
        0 => (cos, sin),
        1 => (-sin, cos),
        2 => (-cos, -sin),
        _ => (sin, -cos),
    }
}

/// `e^x` for `x` in `[-80, 0]` (clamped to it): `2^(x log2 e)` as the power of two of the integer
/// part times a Taylor polynomial of degree 8 in the fraction (relative error below 3e-7 for
/// `|x| <= 1`, 5e-6 at -80, where the rounding of `x log2 e` dominates), each
/// product rounded before the sum it feeds. Like [`turn_cos_sin`], the twins compute these bits
/// themselves: a driver's `exp` need not be the CPU's (one water pixel 1 level off on lavapipe and
/// PoCL, whose `exp` agree with each other but not with the CPU's libm).
pub fn exp_down(x: f32) -> f32 {
    let y = x.clamp(-80.0, 0.0) * core::f32::consts::LOG2_E;
    let n = y.floor();
    let fr = y - n;
    let mut p = 1.3215487e-6f32;
    p = 1.5252734e-5 + p * fr;
    p = 1.540353e-4 + p * fr;
    p = 1.3333558e-3 + p * fr;
    p = 9.618129e-3 + p * fr;
    p = 5.550411e-2 + p * fr;
    p = 0.2402265 + p * fr;
    p = core::f32::consts::LN_2 + p * fr;
    p = 1.0 + p * fr;
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// A point of the unit disc, uniform in area: radius `sqrt(u1)`, angle `2π u2` (`u2` in `[0, 1)`).
pub fn disc_point(u1: f32, u2: f32) -> (f32, f32) {
    let r = u1.sqrt();
    let (c, s) = turn_cos_sin(u2);
    (r * c, r * s)
}

/// Two unit vectors that make an orthonormal basis with the unit vector `n` (Duff et al. 2017,
/// branch-free but for the sign of `n.z`).
pub fn basis(n: Vec3) -> (Vec3, Vec3) {
    let s = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x),
        Vec3::new(b, s + n.y * n.y * a, -n.y),
    )
}

/// A cosine-weighted direction of the hemisphere around `n` (Malley: the disc point lifted).
pub fn cosine_direction(n: Vec3, u1: f32, u2: f32) -> Vec3 {
    let (x, y) = disc_point(u1, u2);
    let z = (1.0 - u1).max(0.0).sqrt();
    let (t, b) = basis(n);
    t * x + b * y + n * z
}

/// Direction towards a point of the sun's disc (uniform over the disc of angular radius
/// `atan(sun_tan_radius)`) for sample `k` of the pixel's sequence.
pub fn sun_sample(f: &FrameUniform, seed: u32, k: u32) -> Vec3 {
    let l = v3(f.sun_dir);
    let (u1, u2) = sample2(seed, k);
    let (x, y) = disc_point(u1, u2);
    let (t, b) = basis(l);
    normalize3(l + (t * x + b * y) * f.sun_tan_radius)
}

/// AO ray `k` from `p` (already off the surface) around the geometric normal `n`.
pub fn ao_ray(p: Vec3, n: Vec3, seed: u32, k: u32) -> Ray {
    let (u1, u2) = sample2(seed, k);
    Ray {
        o: p,
        d: cosine_direction(n, u1, u2),
    }
}

/// The fraction of the ambient light that reaches a point `occluded` of whose `rays` AO rays hit
/// something: `1 − strength · (occluded / rays)`, 1 without rays.
pub fn ao_factor(f: &FrameUniform, occluded: u32, rays: u32) -> f32 {
    if rays == 0 {
        return 1.0;
    }
    1.0 - f.ao_strength * (occluded as f32 / rays as f32)
}

/// Ambient occlusion at `p` (already off the surface) around the geometric normal `n`: the fraction
/// of the ambient light that reaches it, [`ao_factor`] of the frame's AO rays. The renderer traces
/// the same rays inside [`shade_hit`]'s one loop of any-hit rays; the accuracy report calls this.
pub fn ambient_occlusion(
    f: &FrameUniform,
    view: &SceneView,
    p: Vec3,
    n: Vec3,
    seed: u32,
    counts: &mut RayCounts,
) -> f32 {
    let rays = f.ao_rays.min(MAX_AO_RAYS);
    let mut occluded = 0u32;
    for k in 0..rays {
        let mut steps = 0;
        let ray = ao_ray(p, n, seed, k);
        if trace_world(f, view, &ray, 0.0, f.ao_length, true, &mut steps).is_some() {
            occluded += 1;
        }
        counts.shadow_rays += 1;
        counts.shadow_steps += steps;
    }
    ao_factor(f, occluded, rays)
}

/// Colour of a terrain hit seen along `ray`: ramp/triplanar colour, bump, Phong, shadow ray (soft:
/// towards a point of the sun's disc), and for a primary hit (`primary`) ambient occlusion; the
/// lamp at the camera lights every hit. `seed` is the pixel's sample seed ([`pixel_seed`]).
///
/// The shadow ray and the AO rays are one loop of any-hit rays (ray 0 the shadow ray, rays
/// `1..=ao` the AO rays) around one traversal call: the kernels then hold one inlined copy of
/// the walk for all of them instead of one per kind (fewer live values and instructions).
pub fn shade_hit(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    hit: &Hit,
    seed: u32,
    primary: bool,
    counts: &mut RayCounts,
) -> Vec3 {
    let rec = &view.records[hit.rec as usize];
    let ng = surface_normal(f, view, hit, ray.d);
    let mut n = ng;
    let base = height_color(hit.local.y / f.chunk_size as f32);
    let mut color = base;
    if f.flags & FLAG_TRIPLANAR != 0 {
        let w = triplanar_weights(n);
        if f.flags & FLAG_BUMP != 0 {
            n = bump_normal(f, rec, hit.local, n, w);
        }
        let rock = Vec3::new(ROCK_R, ROCK_G, ROCK_B);
        color = rock * w.x + base * w.y + rock * w.z;
    }
    if f.flags & FLAG_PHONG == 0 {
        return color;
    }
    let ph = ray.o + ray.d * hit.t;
    let mut l = v3(f.sun_dir);
    if f.flags & FLAG_SOFT_SHADOWS != 0 && f.flags & FLAG_SHADOWS != 0 {
        l = sun_sample(f, seed, MAX_AO_RAYS + if primary { 0 } else { 1 });
    }
    let ndl = n.dot(l).max(0.0);
    let mut lit = 1.0;
    let shadow = f.flags & FLAG_SHADOWS != 0 && ndl > 0.0;
    let ao = f.flags & FLAG_AO != 0 && primary;
    let ao_rays = if ao { f.ao_rays.min(MAX_AO_RAYS) } else { 0 };
    let mut occluded = 0u32;
    for j in 0..1 + ao_rays {
        if j == 0 && !shadow {
            continue;
        }
        // Any-hit: the first crossing cell decides, its root is not refined. Secondary rays count
        // their own steps (`PixelOut::steps` is the primary ray's), each its own `max_steps`.
        let (r, t_max) = if j == 0 {
            (
                Ray {
                    o: ph + n * 0.05,
                    d: l,
                },
                BIG,
            )
        } else {
            (ao_ray(ph + ng * 0.05, ng, seed, j - 1), f.ao_length)
        };
        let mut steps = 0;
        let found = trace_world(f, view, &r, 0.0, t_max, true, &mut steps).is_some();
        if j == 0 {
            if found {
                lit = 0.0;
            }
        } else if found {
            occluded += 1;
        }
        counts.shadow_rays += 1;
        counts.shadow_steps += steps;
    }
    let mut ambient = f.ambient;
    if ao {
        ambient *= ao_factor(f, occluded, ao_rays);
    }
    let mut lamp = 0.0;
    if f.flags & FLAG_LAMP != 0 {
        // Unshadowed (the lamp's shadows fall behind what the camera sees), falling to half at
        // `lamp_range`.
        let to = v3(f.cam_pos) - ph;
        let d2 = to.dot(to).max(1.0e-12);
        let ndl_lamp = (n.dot(to) * (1.0 / d2.sqrt())).max(0.0);
        let q = d2 * (1.0 / (f.lamp_range * f.lamp_range));
        lamp = ndl_lamp * (f.lamp / (1.0 + q));
    }
    let r = reflect3(-l, n);
    let spec = pow16(r.dot(-ray.d).max(0.0));
    color * (ambient + f.diffuse * ndl * lit + lamp) + Vec3::splat(f.specular * spec * lit)
}

/// `1 / τ` in f32, the time term's turns per radian in `wave_slope`.
pub const WAVE_INV_TAU: f32 = 0.15915494;

/// Height field of the waves (three travelling sines, periods dividing 1024 voxels so the
/// `frame_origin mod 1024` rebasing is seamless) and its slope: returns (dh/dx, dh/dz).
pub fn wave_slope(f: &FrameUniform, x: f32, z: f32) -> (f32, f32) {
    const K: f32 = core::f32::consts::TAU / 1024.0;
    let waves = [
        (40.0f32, 12.0f32, 1.3f32),
        (-23.0, 37.0, 1.7),
        (61.0, -17.0, 2.3),
    ];
    let mut sx = 0.0;
    let mut sz = 0.0;
    for (kx, kz, w) in waves {
        // The phase `K (kx x + kz z) + w t` in turns, its fraction to `turn_cos_sin` (a driver's
        // `cos` of a phase of hundreds of radians is not the CPU's: H100 water pixels 2 levels off).
        let a = (kx * x + kz * z) * (1.0 / 1024.0) + (w * f.time) * WAVE_INV_TAU;
        let c = turn_cos_sin(a - a.floor()).0 * f.wave_amplitude;
        sx += c * K * kx;
        sz += c * K * kz;
    }
    (sx, sz)
}

/// Where a primary ray looks at the water surface: the distance to it, its wave normal and the
/// reflected ray (reference of the kernels' `WaterSurface`).
#[derive(Clone, Copy, Debug)]
pub struct WaterSurface {
    pub tw: f32,
    pub nw: Vec3,
    pub reflected: Ray,
}

/// The water surface `ray` looks at in front of the terrain hit at `seen_t`, if any: the ray comes
/// from above the water level, goes down, and meets the plane inside the world's box before the
/// terrain.
pub fn water_surface(f: &FrameUniform, ray: &Ray, seen_t: f32) -> Option<WaterSurface> {
    let wl = f.water_level + (-f.frame_origin[1]) as f32;
    if !(ray.o.y > wl && ray.d.y < -DIR_EPS) {
        return None;
    }
    let tw = (wl - ray.o.y) / ray.d.y;
    let pw = ray.o + ray.d * tw;
    let (lo, hi) = world_box(f);
    // The lake is bounded by the world's box: no water plane beyond its edges.
    let inside_box = pw.x >= lo.x && pw.x <= hi.x && pw.z >= lo.z && pw.z <= hi.z;
    if !(tw < seen_t && inside_box) {
        return None;
    }
    let ox = (f.frame_origin[0] & 1023) as f32;
    let oz = (f.frame_origin[2] & 1023) as f32;
    let (sx, sz) = wave_slope(f, pw.x + ox, pw.z + oz);
    // Waves flatten with distance so that they do not alias into moiré far away.
    let k = 1.0 / (1.0 + tw * (1.0 / 128.0));
    let nw = normalize3(Vec3::new(-sx * k, 1.0, -sz * k));
    let rd = reflect3(ray.d, nw);
    let rd = Vec3::new(rd.x, rd.y.abs(), rd.z);
    Some(WaterSurface {
        tw,
        nw,
        reflected: Ray {
            o: pw + Vec3::new(0.0, 0.01, 0.0),
            d: rd,
        },
    })
}

/// The first-hit rays of a pixel: how many were traced (`passes`: 1, or 2 with the reflected ray),
/// the primary ray's hit and steps, the water surface it looks at, and the reflected ray's hit.
#[derive(Clone, Copy, Debug)]
pub struct FirstHits {
    pub passes: u32,
    pub hit: Option<Hit>,
    pub steps: u32,
    pub surface: Option<WaterSurface>,
    pub reflected: Option<Hit>,
}

/// Traces the first-hit rays of a pixel — the primary ray, then, where it looks at water with
/// reflections on, the reflected ray — through one traversal call (a loop of one or two passes),
/// so the kernels inline the walk once for both. The reflected ray counts into `counts`.
pub fn first_hits(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    counts: &mut RayCounts,
) -> FirstHits {
    let mut out = FirstHits {
        passes: 1,
        hit: None,
        steps: 0,
        surface: None,
        reflected: None,
    };
    // Bounded: `passes` is 1 or 2.
    let mut pass = 0;
    while pass < out.passes {
        let r = match (pass, out.surface) {
            (0, _) | (_, None) => *ray,
            (_, Some(s)) => s.reflected,
        };
        let mut steps = 0;
        let h = trace_world(f, view, &r, 0.0, BIG, false, &mut steps);
        if pass == 0 {
            out.hit = h;
            out.steps = steps;
            if f.flags & FLAG_WATER != 0 {
                out.surface = water_surface(f, ray, h.map_or(BIG, |h| h.t));
            }
            if out.surface.is_some() && f.flags & FLAG_REFLECTIONS != 0 {
                out.passes = 2;
            }
        } else {
            out.reflected = h;
            counts.reflect_rays += 1;
            counts.reflect_steps += steps;
        }
        pass += 1;
    }
    out
}

/// Final colour of a primary ray, with water and haze, from its [`first_hits`].
///
/// The terrain hits it shades — the primary one and, looking at water with reflections, the
/// reflected ray's — go through one [`shade_hit`] call (a loop of one or two layers), so the
/// kernels inline the shading and its secondary rays once, not once per layer.
pub fn shade_primary(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    fh: &FirstHits,
    seed: u32,
    counts: &mut RayCounts,
) -> Vec3 {
    let wl = f.water_level + (-f.frame_origin[1]) as f32;
    let water = f.flags & FLAG_WATER != 0;
    let hit = fh.hit;
    let surface = fh.surface;
    let mut seen_t = hit.map_or(BIG, |h| h.t);
    let mut color = sky_color(f, ray.d);
    let mut refl = surface.map_or(Vec3::ZERO, |s| sky_color(f, s.reflected.d));
    // One layer a traced first-hit ray: the primary hit, then the reflected one.
    for layer in 0..fh.passes {
        let (r, h) = if layer == 0 {
            (*ray, hit)
        } else {
            (surface.map_or(*ray, |s| s.reflected), fh.reflected)
        };
        if let Some(h) = h {
            let c = shade_hit(f, view, &r, &h, seed, layer == 0, counts);
            if layer == 0 {
                color = c;
            } else {
                refl = c;
            }
        }
    }
    let wc = v3(f.water_color);
    if let Some(s) = surface {
        // Looking at the water surface: tinted terrain below, reflection above.
        let depth = hit.map_or(BIG, |h| h.t - s.tw);
        let a = exp_down((-depth * (1.0 / f.water_extinction)).max(-80.0));
        let under = wc + (color - wc) * a;
        let c = 1.0 - (-ray.d.dot(s.nw)).clamp(0.0, 1.0);
        let c2 = c * c;
        let fresnel = 0.02 + 0.98 * c2 * c2 * c;
        color = under + (refl - under) * fresnel;
        seen_t = s.tw;
    } else if water && ray.o.y <= wl {
        // Camera under water: everything is seen through water.
        let a = exp_down((-seen_t * (1.0 / f.water_extinction)).max(-80.0));
        color = wc + (color - wc) * a;
    }
    if seen_t < BIG {
        let h = (seen_t * (1.0 / f.fog_distance)).min(1.0);
        color = color + (haze_color(f, ray.d) - color) * (h * h);
    }
    color
}

/// RGBA8 packing as WGSL's `pack4x8unorm`: `floor(0.5 + 255·clamp(c, 0, 1))`, alpha 255.
pub fn pack_rgba8(c: Vec3) -> u32 {
    let q = |x: f32| (0.5 + 255.0 * x.clamp(0.0, 1.0)).floor() as u32;
    q(c.x) | (q(c.y) << 8) | (q(c.z) << 16) | (255 << 24)
}

#[cfg(test)]
mod tests {
    /// `turn_cos_sin` is within 2e-7 of the f64 functions over the whole turn, including the
    /// quadrant seams, and continuous across them.
    #[test]
    fn turn_cos_sin_is_accurate_over_the_turn() {
        let mut worst = 0.0f64;
        for i in 0..=(1u32 << 16) {
            let t = (i as f32 / 65536.0).min(1.0 - f32::EPSILON / 2.0);
            let (c, s) = super::turn_cos_sin(t);
            let a = std::f64::consts::TAU * t as f64;
            worst = worst
                .max((c as f64 - a.cos()).abs())
                .max((s as f64 - a.sin()).abs());
        }
        assert!(worst < 2e-7, "worst error {worst:e}");
        // A wrong quadrant or sign is off by ~1, not 1e-7.
        let (c, s) = super::turn_cos_sin(0.375);
        assert!(
            (c + std::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6 && (s - 0.70710677).abs() < 1e-6
        );
    }

    /// `exp_down` is within 3e-7 relative of the f64 `exp` on `[-1, 0]` and 5e-6 (the rounding of
    /// `x log2 e`) over `[-80, 0]`, dense near 0 and at every power-of-two seam of the reduction;
    /// it clamps.
    #[test]
    fn exp_down_is_accurate_over_its_range() {
        let mut worst = 0.0f64;
        for i in 0..=200_000u32 {
            let x = -80.0 * (i as f32 / 200_000.0).powi(2);
            let e = (x as f64).exp();
            let err = ((super::exp_down(x) as f64) - e).abs() / e;
            assert!(x < -1.0 || err < 3e-7, "exp_down({x}) off by {err:e}");
            worst = worst.max(err);
        }
        for k in 0..=115 {
            let x = -(k as f32) * std::f32::consts::LN_2;
            for x in [
                x,
                f32::from_bits(x.to_bits() + 1),
                f32::from_bits(x.to_bits().max(1) - 1),
            ] {
                let e = (x.clamp(-80.0, 0.0) as f64).exp();
                worst = worst.max(((super::exp_down(x) as f64) - e).abs() / e);
            }
        }
        assert!(worst < 5e-6, "worst relative error {worst:e}");
        assert_eq!(super::exp_down(0.0), 1.0);
        assert_eq!(super::exp_down(-100.0), super::exp_down(-80.0));
    }
}
