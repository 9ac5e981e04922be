//! Shading: central-difference normals (thesis Alg. 8), height colour ramp, triplanar colour and
//! procedural bump (Alg. 9), Phong with shadow rays, implicit water (depth tint, Fresnel-weighted
//! reflection, time-animated waves), sky, haze, and cube-mode face normals.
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

use super::raygen::{normalize3, v3};
use super::sample::density_at;
use super::traverse::{trace_world, world_box, Hit, Ray};
use super::SceneView;

/// Gradient of the interpolated density by central differences (6 trilinear fetches).
pub fn density_gradient(f: &FrameUniform, view: &SceneView, rec: &ChunkRecord, p: Vec3) -> Vec3 {
    let h = f.normal_eps;
    let n = f.chunk_size;
    let s = |q: Vec3| density_at(view, rec, n, f.precision, q);
    let gx = s(p + Vec3::new(h, 0.0, 0.0)) - s(p - Vec3::new(h, 0.0, 0.0));
    let gy = s(p + Vec3::new(0.0, h, 0.0)) - s(p - Vec3::new(0.0, h, 0.0));
    let gz = s(p + Vec3::new(0.0, 0.0, h)) - s(p - Vec3::new(0.0, 0.0, h));
    Vec3::new(gx, gy, gz)
}

/// Outward surface normal at a hit; density grows into the solid, so it is −∇/|∇|.
pub fn surface_normal(f: &FrameUniform, view: &SceneView, hit: &Hit, d: Vec3) -> Vec3 {
    if f.flags & FLAG_CUBE != 0 {
        let mut n = Vec3::ZERO;
        let a = hit.face_axis as usize;
        n[a] = if d[a] > 0.0 { -1.0 } else { 1.0 };
        return n;
    }
    let g = density_gradient(f, view, &view.records[hit.rec as usize], hit.local);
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

/// Sky colour for a miss: horizon-to-zenith gradient plus a sun glow.
pub fn sky_color(f: &FrameUniform, d: Vec3) -> Vec3 {
    let up = d.y.clamp(0.0, 1.0);
    let base = v3(f.sky_horizon) + (v3(f.sky_zenith) - v3(f.sky_horizon)) * up;
    let mut g = d.dot(v3(f.sun_dir)).max(0.0);
    for _ in 0..8 {
        g *= g; // g^256
    }
    base + Vec3::new(1.0, 0.9, 0.7) * g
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

/// Steps and rays of one pixel's secondary rays (shadow rays of the primary hit and of a reflected
/// hit; the reflected ray), stored in `PixelOut::shadow_steps`, `reflect_steps`, `secondary_rays`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RayCounts {
    pub shadow_steps: u32,
    pub reflect_steps: u32,
    pub shadow_rays: u32,
    pub reflect_rays: u32,
}

/// Colour of a terrain hit seen along `ray`: ramp/triplanar colour, bump, Phong, shadow ray.
pub fn shade_hit(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    hit: &Hit,
    counts: &mut RayCounts,
) -> Vec3 {
    let rec = &view.records[hit.rec as usize];
    let mut n = surface_normal(f, view, hit, ray.d);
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
    let l = v3(f.sun_dir);
    let ndl = n.dot(l).max(0.0);
    let mut lit = 1.0;
    if f.flags & FLAG_SHADOWS != 0 && ndl > 0.0 {
        let p = ray.o + ray.d * hit.t + n * 0.05;
        let shadow = Ray { o: p, d: l };
        // Any-hit: the first crossing cell decides, its root is not refined. Secondary rays count
        // their own steps: `PixelOut::steps` is the primary ray's.
        // Each ray has its own `max_steps` budget.
        let mut shadow_steps = 0;
        if trace_world(f, view, &shadow, 0.0, BIG, true, &mut shadow_steps).is_some() {
            lit = 0.0;
        }
        counts.shadow_rays += 1;
        counts.shadow_steps += shadow_steps;
    }
    let r = reflect3(-l, n);
    let spec = pow16(r.dot(-ray.d).max(0.0));
    color * (f.ambient + f.diffuse * ndl * lit) + Vec3::splat(f.specular * spec * lit)
}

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
        let ph = K * (kx * x + kz * z) + w * f.time;
        let c = ph.cos() * f.wave_amplitude;
        sx += c * K * kx;
        sz += c * K * kz;
    }
    (sx, sz)
}

/// Final colour of a primary ray, with water and haze; `hit` is the primary terrain hit.
pub fn shade_primary(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    hit: Option<Hit>,
    counts: &mut RayCounts,
) -> Vec3 {
    let wl = f.water_level + (-f.frame_origin[1]) as f32;
    let water = f.flags & FLAG_WATER != 0;
    let mut seen_t = hit.map_or(BIG, |h| h.t);
    let mut color = match &hit {
        Some(h) => shade_hit(f, view, ray, h, counts),
        None => sky_color(f, ray.d),
    };
    let wc = v3(f.water_color);
    if water && ray.o.y > wl && ray.d.y < -DIR_EPS {
        let tw = (wl - ray.o.y) / ray.d.y;
        let pw = ray.o + ray.d * tw;
        let (lo, hi) = world_box(f);
        // The lake is bounded by the world's box: no water plane beyond its edges.
        let inside_box = pw.x >= lo.x && pw.x <= hi.x && pw.z >= lo.z && pw.z <= hi.z;
        if tw < seen_t && inside_box {
            // Looking at the water surface: tinted terrain below, reflection above.
            let depth = hit.map_or(BIG, |h| h.t - tw);
            let a = (-depth * (1.0 / f.water_extinction)).max(-80.0).exp();
            let under = wc + (color - wc) * a;
            let ox = (f.frame_origin[0] & 1023) as f32;
            let oz = (f.frame_origin[2] & 1023) as f32;
            let (sx, sz) = wave_slope(f, pw.x + ox, pw.z + oz);
            // Waves flatten with distance so that they do not alias into moiré far away.
            let k = 1.0 / (1.0 + tw * (1.0 / 128.0));
            let nw = normalize3(Vec3::new(-sx * k, 1.0, -sz * k));
            let rd = reflect3(ray.d, nw);
            let rd = Vec3::new(rd.x, rd.y.abs(), rd.z);
            let mut refl = sky_color(f, rd);
            if f.flags & FLAG_REFLECTIONS != 0 {
                let rr = Ray {
                    o: pw + Vec3::new(0.0, 0.01, 0.0),
                    d: rd,
                };
                let mut rs = 0;
                let h = trace_world(f, view, &rr, 0.0, BIG, false, &mut rs);
                counts.reflect_rays += 1;
                counts.reflect_steps += rs;
                if let Some(h) = h {
                    refl = shade_hit(f, view, &rr, &h, counts);
                }
            }
            let c = 1.0 - (-ray.d.dot(nw)).clamp(0.0, 1.0);
            let c2 = c * c;
            let fresnel = 0.02 + 0.98 * c2 * c2 * c;
            color = under + (refl - under) * fresnel;
            seen_t = tw;
        }
    } else if water && ray.o.y <= wl {
        // Camera under water: everything is seen through water.
        let a = (-seen_t * (1.0 / f.water_extinction)).max(-80.0).exp();
        color = wc + (color - wc) * a;
    }
    if seen_t < BIG {
        let h = (seen_t * (1.0 / f.fog_distance)).min(1.0);
        color = color + (v3(f.sky_horizon) - color) * (h * h);
    }
    color
}

/// RGBA8 packing as WGSL's `pack4x8unorm`: `floor(0.5 + 255·clamp(c, 0, 1))`, alpha 255.
pub fn pack_rgba8(c: Vec3) -> u32 {
    let q = |x: f32| (0.5 + 255.0 * x.clamp(0.0, 1.0)).floor() as u32;
    q(c.x) | (q(c.y) << 8) | (q(c.z) << 16) | (255 << 24)
}
