//! Walk mode: ray casts against the renderer and an f64 reference, sweeps and push-out against a
//! dense reference overlap test, and the character controller on hand-built slopes, ledges, holes
//! and tunnels and on generated terrain with random edits.
//!
//! The reference overlap test is independent of the module: trilinear interpolation of
//! `World::sample`, evaluated on a dense pattern of the capsule's surface (600 directions, rings
//! every 0.05 voxels) and at every grid sample inside it (the maximum of a trilinear field over a
//! capsule lies on its surface or at a grid sample, see `collide.rs`).

use std::sync::OnceLock;

use glam::{DVec2, DVec3, Vec3};
use proptest::prelude::*;
use terrain_core::backend::render_reference;
use terrain_core::collide::course::{self, courses, generated_terrain, walk};
use terrain_core::collide::*;
use terrain_core::edit::{apply_stroke, BrushKind, Stroke};
use terrain_core::layout::*;
use terrain_core::packed::{PackedWorld, PagePolicy};
use terrain_core::reference::raygen::primary_ray;
use terrain_core::reference::traverse::{trace_world, Ray};
use terrain_core::reference::SceneView;
use terrain_core::world::World;
use terrain_core::{Method, Precision};

const ISO: f64 = 0.5;

// ------------------------------------------------------------------------------------------------
// Worlds
// ------------------------------------------------------------------------------------------------

use terrain_core::world::sdf_world;

/// Signed distance (positive inside) of the intersection of two half-spaces given by their own
/// signed distances: exact outside near an edge, the smaller inside.
fn inter(a: f64, b: f64) -> f64 {
    if a >= 0.0 && b >= 0.0 {
        a.min(b)
    } else {
        -(a.min(0.0).powi(2) + b.min(0.0).powi(2)).sqrt()
    }
}

/// Floor at `floor` and, for x ≥ 20.5, a ledge whose top is at `top`.
fn ledge_world(floor: f64, top: f64) -> World {
    sdf_world(2, 1, 32, |p| {
        (floor - p.y).max(inter(p.x - 20.5, top - p.y))
    })
}

/// A slope rising along +x at `deg` from the foot at `x0` (height 2), over a floor at 2.5.
fn slope_world(deg: f64, x0: f64) -> World {
    let (t, c) = (deg.to_radians().tan(), deg.to_radians().cos());
    sdf_world(2, 1, 32, move |p| {
        ((2.0 + t * (p.x - x0) - p.y) * c).max(2.5 - p.y)
    })
}

/// Generated terrain of three kinds (the controller's cost course), made once.
fn terrains() -> &'static [World] {
    static W: OnceLock<Vec<World>> = OnceLock::new();
    W.get_or_init(|| {
        vec![
            generated_terrain(11, 32, Precision::F32),
            generated_terrain(12, 32, Precision::F16),
            generated_terrain(13, 16, Precision::U8),
        ]
    })
}

fn extent(w: &World) -> f64 {
    let (lo, hi) = w.chunk_bounds().unwrap();
    ((hi.x - lo.x) as u32 * w.chunk_size()) as f64
}

/// A xorshift64 sequence of uniform numbers in [0, 1) from `seed` (the random walks' and casts'
/// source: the same seed gives the same cases).
fn xorshift(mut rng: u64) -> impl FnMut() -> f64 {
    move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    }
}

// ------------------------------------------------------------------------------------------------
// The reference overlap test
// ------------------------------------------------------------------------------------------------

/// Trilinear density from `World::sample` (f64), `None` outside the world.
fn ref_density(w: &World, p: DVec3) -> Option<f64> {
    let n = w.chunk_size() as i32;
    if !(p.y >= 0.0 && p.y <= n as f64) {
        return None;
    }
    let mut c = [p.x.floor() as i32, p.y.floor() as i32, p.z.floor() as i32];
    if c[1] == n {
        c[1] = n - 1;
    }
    let f = [p.x - c[0] as f64, p.y - c[1] as f64, p.z - c[2] as f64];
    let mut k = [0f64; 8];
    for (i, v) in k.iter_mut().enumerate() {
        let q = [
            c[0] + (i & 1) as i32,
            c[1] + ((i >> 1) & 1) as i32,
            c[2] + (i >> 2) as i32,
        ];
        *v = w.sample(q)? as f64;
    }
    let l = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let y0 = l(l(k[0], k[1], f[0]), l(k[2], k[3], f[0]), f[1]);
    let y1 = l(l(k[4], k[5], f[0]), l(k[6], k[7], f[0]), f[1]);
    Some(l(y0, y1, f[2]))
}

fn fibonacci(n: usize) -> Vec<DVec3> {
    let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).sqrt();
            let a = ga * i as f64;
            DVec3::new(r * a.cos(), y, r * a.sin())
        })
        .collect()
}

/// Largest `density − iso` over the capsule shrunk by `shrink` (dense reference): negative iff it
/// is free.
fn excess(w: &World, c: &Capsule, shrink: f64) -> f64 {
    static DIRS: OnceLock<Vec<DVec3>> = OnceLock::new();
    let dirs = DIRS.get_or_init(|| fibonacci(600));
    let r = c.radius - shrink;
    let top = c.base + DVec3::Y * c.axis;
    let mut g = f64::NEG_INFINITY;
    let mut upd = |p: DVec3| {
        if let Some(f) = ref_density(w, p) {
            g = g.max(f - ISO);
        }
    };
    for d in dirs {
        upd(if d.y < 0.0 { c.base } else { top } + *d * r);
    }
    let rings = (c.axis / 0.05).ceil() as usize;
    for k in 0..=rings {
        let y = if rings == 0 {
            0.0
        } else {
            c.axis * k as f64 / rings as f64
        };
        for j in 0..72 {
            let a = std::f64::consts::TAU * j as f64 / 72.0;
            upd(c.base + DVec3::new(a.cos() * r, y, a.sin() * r));
        }
    }
    let lo = (c.base - DVec3::splat(r)).ceil();
    let hi = (top + DVec3::splat(r)).floor();
    for z in lo.z as i32..=hi.z as i32 {
        for y in lo.y as i32..=hi.y as i32 {
            for x in lo.x as i32..=hi.x as i32 {
                let v = DVec3::new(x as f64, y as f64, z as f64);
                if c.axis_distance(v) <= r {
                    if let Some(f) = w.sample([x, y, z]) {
                        g = g.max(f as f64 - ISO);
                    }
                }
            }
        }
    }
    g
}

fn assert_free(w: &World, c: &Capsule, what: &str) {
    let e = excess(w, c, PENETRATION_TOLERANCE);
    assert!(e < 0.0, "{what}: {c:?} overlaps solid (excess {e})");
}

// ------------------------------------------------------------------------------------------------
// Field queries and ray casts
// ------------------------------------------------------------------------------------------------

#[test]
fn density_gradient_and_normal_on_a_slope() {
    let w = slope_world(30.0, 8.0);
    let n_expected = DVec3::new(-(30f64.to_radians().sin()), 30f64.to_radians().cos(), 0.0);
    for p in [
        DVec3::new(20.3, 8.9, 7.7),
        DVec3::new(31.9, 15.6, 20.25),
        DVec3::new(40.0, 20.3, 3.0),
    ] {
        let d = density(&w, p).unwrap() as f64;
        let r = ref_density(&w, p).unwrap();
        assert!((d - r).abs() < 1e-6, "{p}: {d} vs {r}");
        let n = normal(&w, p).unwrap();
        assert!((n - n_expected).length() < 1e-6, "{p}: normal {n}");
        let g = gradient(&w, p).unwrap();
        assert!((g.length() - 0.25).abs() < 1e-6, "{p}: |∇| {}", g.length());
        let surface = 2.0 + 30f64.to_radians().tan() * (p.x - 8.0);
        assert_eq!(is_solid(&w, p), p.y <= surface, "{p}");
    }
    assert_eq!(density(&w, DVec3::new(10.0, -0.1, 5.0)), None);
    assert_eq!(density(&w, DVec3::new(10.0, 32.5, 5.0)), None);
    assert_eq!(density(&w, DVec3::new(-0.5, 5.0, 5.0)), None);
    assert!(
        density(&w, DVec3::new(64.0, 32.0, 32.0)).is_some(),
        "the far corner is a sample"
    );
}

fn look_at_frame(
    cam: DVec3,
    target: DVec3,
    width: u32,
    height: u32,
    method: Method,
) -> FrameUniform {
    let fo = cam.floor();
    let rel = (cam - fo).as_vec3();
    let fwd = (target - cam).normalize().as_vec3();
    let right = fwd.cross(Vec3::Y).normalize();
    let up = right.cross(fwd);
    let ty = (35f32.to_radians()).tan();
    let aspect = width as f32 / height as f32;
    let v4 = |v: Vec3| [v.x, v.y, v.z, 0.0];
    FrameUniform {
        frame_origin: [fo.x as i32, fo.y as i32, fo.z as i32, 0],
        cam_pos: v4(rel),
        cam_forward: v4(fwd),
        cam_right: v4(right * ty * aspect),
        cam_up: v4(up * ty),
        grid: [0, 0, 2, 2],
        width,
        height,
        chunk_size: 32,
        max_steps: 100_000,
        iso: ISO as f32,
        normal_eps: 1.0,
        method: method.code(),
        neubauer_iters: method.iterations(),
        flags: FLAG_OCCUPANCY | FLAG_TIGHT_BOX | FLAG_BRICKS,
        precision: PRECISION_F32,
        ..Default::default()
    }
}

/// Every pixel of a reference render: the caster (same method) reports the renderer's hit
/// distance from the pixel's ray, re-based to another frame origin.
#[test]
fn raycast_agrees_with_the_renderer() {
    let w = &terrains()[0];
    let mut checked = 0;
    for (cam, target, method) in [
        (
            DVec3::new(-9.7, 37.2, -12.4),
            DVec3::new(32.0, 8.0, 32.0),
            Method::Exact,
        ),
        (
            DVec3::new(50.3, 20.6, 3.1),
            DVec3::new(10.0, 6.0, 50.0),
            Method::Neubauer { iterations: 2 },
        ),
        (
            DVec3::new(31.5, 29.0, 30.5),
            DVec3::new(33.0, 0.0, 34.0),
            Method::Linear,
        ),
    ] {
        let f = look_at_frame(cam, target, 64, 40, method);
        let px = render_reference(w, &f).unwrap();
        let caster = RayCaster::new(w).unwrap().with_method(method);
        let fo = DVec3::new(
            f.frame_origin[0] as f64,
            f.frame_origin[1] as f64,
            f.frame_origin[2] as f64,
        );
        let mut hits = 0;
        let mut faces = 0;
        for y in 0..f.height {
            for x in 0..f.width {
                checked += 1;
                let ray = primary_ray(&f, x, y);
                let o = fo + ray.o.as_dvec3();
                let d = ray.d.as_dvec3();
                let got = caster.cast(o, d, 1e4, false);
                let want = px[(y * f.width + x) as usize].dist;
                // Entering the world through a side cut through solid, the caster reports the face
                // (the renderer, where the ray leaves the solid): checked apart.
                if let Some(h) = got {
                    if on_world_face(w, h.point)
                        && entry_distance(w, o, d.normalize())
                            .is_some_and(|t| (t - h.t).abs() < 1e-6)
                    {
                        assert!(is_solid(w, h.point));
                        faces += 1;
                        continue;
                    }
                }
                match got {
                    None => assert_eq!(want, MISS_DISTANCE, "pixel ({x}, {y}) {method:?}: missed"),
                    Some(h) => {
                        assert_ne!(
                            want, MISS_DISTANCE,
                            "pixel ({x}, {y}) {method:?}: hit {h:?}"
                        );
                        let tol = 1e-3 + 1e-5 * h.t;
                        assert!(
                            (h.t - want as f64).abs() <= tol,
                            "pixel ({x}, {y}) {method:?}: {} vs renderer {want}",
                            h.t
                        );
                        hits += 1;
                    }
                }
            }
        }
        assert!(hits > 300, "{method:?}: only {hits} hits");
        println!("{method:?}: {hits} hits agree with the renderer, {faces} on the world's sides");
    }
    assert_eq!(checked, 3 * 64 * 40);
}

fn world_box(w: &World) -> (DVec3, DVec3) {
    let (lo, hi) = w.chunk_bounds().unwrap();
    let n = w.chunk_size() as f64;
    (
        DVec3::new(lo.x as f64 * n, 0.0, lo.z as f64 * n),
        DVec3::new(hi.x as f64 * n, n, hi.z as f64 * n),
    )
}

fn on_world_face(w: &World, p: DVec3) -> bool {
    let (lo, hi) = world_box(w);
    (0..3).any(|i| (p[i] - lo[i]).abs() < 1e-6 || (p[i] - hi[i]).abs() < 1e-6)
}

/// Where a ray from outside enters the world box, if it does.
fn entry_distance(w: &World, o: DVec3, d: DVec3) -> Option<f64> {
    let (lo, hi) = world_box(w);
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for i in 0..3 {
        if d[i].abs() < 1e-300 {
            if o[i] < lo[i] || o[i] > hi[i] {
                return None;
            }
            continue;
        }
        let (a, b) = ((lo[i] - o[i]) / d[i], (hi[i] - o[i]) / d[i]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 > 0.0 && t0 <= t1).then_some(t0)
}

/// First crossing of the reference field along a ray: march 0.01 voxels, then bisect.
fn ref_ray(w: &World, o: DVec3, d: DVec3, max: f64) -> Option<f64> {
    let inside = |t: f64| ref_density(w, o + d * t).is_some_and(|v| v >= ISO);
    if inside(0.0) {
        return Some(0.0);
    }
    let step = 0.01;
    let mut t = 0.0;
    while t < max {
        let t1 = (t + step).min(max);
        if inside(t1) {
            let (mut a, mut b) = (t, t1);
            for _ in 0..40 {
                let m = 0.5 * (a + b);
                if inside(m) {
                    b = m;
                } else {
                    a = m;
                }
            }
            return Some(b);
        }
        t = t1;
    }
    None
}

/// Random rays from inside and outside the world: the renderer's `trace_world` in the world's
/// own frame (origin 0) gives the same distance within `1e-3 + 1e-5·t` (rays starting in solid or
/// entering through a face cut through solid aside, see `collide.rs`), and an f64 march of the
/// field the same hit within 2e-3 voxels, except grazing rays (where the density along the ray
/// stays within 1e-3 of iso near the disagreement). Any-hit mode reports a hit iff first-hit
/// does, no later.
#[test]
fn random_rays_agree_with_the_renderer_and_an_f64_march() {
    let w = &terrains()[0];
    let caster = RayCaster::new(w).unwrap();
    let packed = PackedWorld::layout(w, PagePolicy::PerChunk).unwrap();
    let occ = packed.occupancy(w);
    let pages = packed.per_chunk_pages(w);
    let view = SceneView {
        records: &packed.records,
        grid: &packed.grid,
        occupancy: &occ,
        pages: &pages,
    };
    let frame = FrameUniform {
        grid: [0, 0, 2, 2],
        chunk_size: 32,
        max_steps: 100_000,
        iso: ISO as f32,
        method: METHOD_EXACT,
        flags: FLAG_OCCUPANCY | FLAG_TIGHT_BOX | FLAG_BRICKS,
        precision: PRECISION_F32,
        ..Default::default()
    };
    let mut renderer_checked = 0;
    let mut next = xorshift(0x9E37_79B9_7F4A_7C15u64);
    let (mut hits, mut grazes) = (0, 0);
    for i in 0..600 {
        let o = DVec3::new(
            next() * 90.0 - 13.0,
            next() * 44.0 - 6.0,
            next() * 90.0 - 13.0,
        );
        let d = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
        if d.length() < 0.05 {
            continue;
        }
        let d = d.normalize();
        let max = 80.0;
        let got = caster.cast(o, d, max, false);
        let want = ref_ray(w, o, d, max);
        let through_solid_face = got.is_some_and(|h| {
            h.t == 0.0 || on_world_face(w, h.point) && entry_distance(w, o, d).is_some()
        });
        if !through_solid_face {
            let ray = Ray {
                o: o.as_vec3(),
                d: d.as_vec3(),
            };
            let mut steps = 0;
            let r = trace_world(&frame, &view, &ray, 0.0, max as f32, false, &mut steps);
            match (got, r) {
                (None, None) => {}
                (Some(g), Some(r)) => assert!(
                    (g.t - r.t as f64).abs() <= 1e-3 + 1e-5 * g.t,
                    "ray {i}: caster {} vs renderer {}",
                    g.t,
                    r.t
                ),
                (g, r) => panic!("ray {i} from {o} along {d}: caster {g:?}, renderer {r:?}"),
            }
            renderer_checked += 1;
        }
        let any = caster.cast(o, d, max, true);
        assert_eq!(any.is_some(), got.is_some(), "ray {i}: any-hit disagrees");
        if let (Some(a), Some(g)) = (any, got) {
            assert!(
                a.t <= g.t + 1e-4,
                "ray {i}: any-hit {} after first hit {}",
                a.t,
                g.t
            );
        }
        match (got.map(|h| h.t), want) {
            (Some(a), Some(b)) if (a - b).abs() <= 2e-3 => hits += 1,
            (None, None) => {}
            (a, b) => {
                // A graze: the reference density near the earlier of the two barely reaches iso.
                let t = a.unwrap_or(f64::MAX).min(b.unwrap_or(f64::MAX));
                let peak = (-20..=20)
                    .filter_map(|k| ref_density(w, o + d * (t + k as f64 * 0.01)))
                    .fold(f64::NEG_INFINITY, f64::max);
                assert!(
                    (peak - ISO).abs() < 1e-3,
                    "ray {i} from {o} along {d}: caster {a:?}, reference {b:?} (peak {peak})"
                );
                grazes += 1;
            }
        }
    }
    assert!(hits > 150, "only {hits} hits");
    println!(
        "{renderer_checked} rays agree with the renderer; {hits} hits agree with the f64 \
         reference, {grazes} grazing rays differ"
    );
    assert!(
        renderer_checked > 400,
        "{renderer_checked} rays compared with the renderer"
    );
    assert!(grazes <= 6, "{grazes} grazing disagreements");
}

#[test]
fn raycast_from_inside_solid_and_outside_the_world() {
    let w = sdf_world(1, 1, 16, |p| 6.5 - p.y);
    let h = raycast(&w, DVec3::new(5.0, 3.0, 5.0), DVec3::X, 10.0, false).unwrap();
    assert_eq!(h.t, 0.0);
    // From far above, straight down: the floor at 6.5.
    let h = raycast(
        &w,
        DVec3::new(5.25, 1000.0, 7.75),
        DVec3::NEG_Y,
        2000.0,
        false,
    )
    .unwrap();
    assert!((h.point.y - 6.5).abs() < 1e-3, "{h:?}");
    assert!((h.normal - DVec3::Y).length() < 1e-6);
    // Too short, and pointing away.
    assert!(raycast(
        &w,
        DVec3::new(5.25, 1000.0, 7.75),
        DVec3::NEG_Y,
        900.0,
        false
    )
    .is_none());
    assert!(raycast(&w, DVec3::new(5.25, 10.0, 7.75), DVec3::Y, 900.0, false).is_none());
}

// ------------------------------------------------------------------------------------------------
// Sweeps and push-out
// ------------------------------------------------------------------------------------------------

/// The pattern's radius: contact is declared at most this far from a plane.
fn reach(r: f64) -> f64 {
    r / PATTERN_COVER_DEG.to_radians().cos()
}

#[test]
fn sphere_cast_stops_at_a_floor_and_a_slope() {
    let floor = sdf_world(2, 2, 32, |p| 10.3 - p.y);
    let r = 0.5;
    let h = sphere_cast(
        &floor,
        DVec3::new(20.2, 25.0, 20.7),
        DVec3::new(20.2, 3.0, 20.7),
        r,
    )
    .unwrap();
    let y = h.position.y;
    assert!(y >= 10.3 + reach(r) - 1e-9, "stopped inside: {y}");
    assert!(
        y <= 10.3 + reach(r) + SWEEP_TOLERANCE + 1e-9,
        "stopped early: {y}"
    );
    assert!((h.normal - DVec3::Y).length() < 1e-6, "{h:?}");
    assert!(
        (h.point.y - 10.3).abs() < 1e-6 && (h.point.x - 20.2).abs() < 1e-6,
        "{h:?}"
    );
    assert!(!h.started_inside);
    // Diagonal and long (several pieces): the stop is free and within tolerance of contact.
    let a = DVec3::new(1.5, 30.0, 2.5);
    let b = DVec3::new(60.0, 0.0, 61.0);
    let h = sphere_cast(&floor, a, b, r).unwrap();
    let gap = h.position.y - 10.3 - reach(r);
    let along = SWEEP_TOLERANCE * (b - a).normalize().y.abs();
    assert!(gap >= -1e-9 && gap <= along + 1e-9, "gap {gap}");
    assert_free(&floor, &Capsule::sphere(h.position, r), "diagonal");
    // Horizontal, parallel to the floor above contact: free.
    assert!(sphere_cast(
        &floor,
        DVec3::new(3.0, 11.0, 3.0),
        DVec3::new(60.0, 11.0, 50.0),
        r
    )
    .is_none());
    // Onto the 30° slope from above: the centre ends between r and the pattern's reach from it.
    let slope = slope_world(30.0, 8.0);
    let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
    let h = sphere_cast(
        &slope,
        DVec3::new(30.0, 30.0, 16.0),
        DVec3::new(30.0, 0.0, 16.0),
        r,
    )
    .unwrap();
    let p = h.position;
    let dist = ((p.y - 2.0 - (p.x - 8.0) * s / c) * c).abs();
    assert!(
        dist >= r - 1e-9 && dist <= reach(r) + SWEEP_TOLERANCE,
        "distance {dist}"
    );
    assert!((h.normal - DVec3::new(-s, c, 0.0)).length() < 1e-3, "{h:?}");
}

#[test]
fn capsule_cast_hits_a_wall_with_its_side() {
    // A wall at x = 30.5.
    let w = sdf_world(2, 1, 32, |p| (p.x - 30.5).max(1.5 - p.y));
    let c = Capsule::standing(DVec3::new(20.0, 4.0, 16.3), 1.8, 0.4);
    let h = capsule_cast(&w, &c, DVec3::new(20.0, 0.0, 0.0)).unwrap();
    let x = h.position.x;
    assert!(
        x <= 30.5 - 0.4 && x >= 30.5 - reach(0.4) - SWEEP_TOLERANCE,
        "x {x}"
    );
    assert!((h.normal - DVec3::NEG_X).length() < 1e-6, "{h:?}");
    assert!(overlaps(
        &w,
        &Capsule {
            base: DVec3::new(30.3, 5.0, 16.0),
            ..c
        }
    ));
    assert!(!overlaps(
        &w,
        &Capsule {
            base: h.position,
            ..c
        }
    ));
}

#[test]
fn push_out_lifts_a_sunken_capsule_out_of_the_floor() {
    let w = sdf_world(2, 2, 32, |p| 10.3 - p.y);
    let c = Capsule::standing(DVec3::new(31.3, 9.5, 30.1), 1.8, 0.4);
    assert!(overlaps(&w, &c));
    let d = push_out(&w, &c).unwrap();
    let want = 10.3 + reach(0.4) - c.base.y;
    assert!(d.x.abs() < 1e-6 && d.z.abs() < 1e-6, "{d}");
    assert!(d.y >= want - 1e-9 && d.y <= want + 0.02, "{d} vs {want}");
    let moved = Capsule {
        base: c.base + d,
        ..c
    };
    assert!(!overlaps(&w, &moved));
    assert_free(&w, &moved, "pushed out");
    assert_eq!(push_out(&w, &moved), Some(DVec3::ZERO));
    // Buried under a solid block: out through the top of the world if need be.
    let mut deep = sdf_world(2, 2, 32, |p| 31.0 - p.y);
    let c = Capsule::standing(DVec3::new(31.3, 12.0, 30.1), 1.8, 0.4);
    let d = push_out(&deep, &c).unwrap();
    assert_free(
        &deep,
        &Capsule {
            base: c.base + d,
            ..c
        },
        "buried",
    );
    // In a cavity dug just beside it: the short way.
    apply_stroke(
        &mut deep,
        &Stroke::sphere(BrushKind::Remove, [33.3, 13.0, 30.1], 3.0),
    )
    .unwrap();
    let d = push_out(&deep, &c).unwrap();
    assert!(d.length() < 4.0, "{d}");
    assert_free(
        &deep,
        &Capsule {
            base: c.base + d,
            ..c
        },
        "cavity",
    );
}

// ------------------------------------------------------------------------------------------------
// The controller on hand-built worlds
// ------------------------------------------------------------------------------------------------

fn run(w: &World, walker: &mut Walker, input: WalkInput, seconds: f64, hz: f64) {
    let steps = (seconds * hz).round() as usize;
    for _ in 0..steps {
        walker.step(w, input, 1.0 / hz);
        assert_free(w, &walker.capsule(), "walker");
    }
}

fn still() -> WalkInput {
    WalkInput::default()
}

fn wish(x: f64, z: f64) -> WalkInput {
    WalkInput {
        wish_dir_xz: DVec2::new(x, z),
        jump: false,
    }
}

#[test]
fn walker_stands_still_on_a_30_degree_slope() {
    let w = slope_world(30.0, 8.0);
    let surface = 2.0 + 30f64.to_radians().tan() * 24.0;
    let mut walker = Walker::new(DVec3::new(32.0, surface + 0.5, 16.0));
    run(&w, &mut walker, still(), 1.0, 60.0);
    assert!(walker.on_ground, "{walker:?}");
    let p = walker.position;
    run(&w, &mut walker, still(), 2.0, 60.0);
    let moved = (walker.position - p).length();
    assert!(moved < 0.01, "crept {moved} voxels: {walker:?}");
    assert!(walker.on_ground);
    // It can walk up it, too.
    run(&w, &mut walker, wish(1.0, 0.0), 1.5, 60.0);
    assert!(
        walker.position.x > p.x + 6.0 && walker.position.y > p.y + 3.0,
        "{walker:?}"
    );
}

#[test]
fn walker_slides_down_a_60_degree_slope() {
    let w = slope_world(60.0, 24.0);
    let surface = 2.0 + 60f64.to_radians().tan() * 6.0;
    let mut walker = Walker::new(DVec3::new(30.0, surface + 0.5, 16.0));
    run(&w, &mut walker, still(), 0.2, 60.0);
    assert!(!walker.on_ground, "stands on a 60° slope: {walker:?}");
    run(&w, &mut walker, still(), 3.0, 60.0);
    assert!(walker.position.y < 4.0, "did not slide down: {walker:?}");
    assert!(walker.position.x < 25.0, "{walker:?}");
    assert!(walker.on_ground, "at the foot it stands: {walker:?}");
    // Walking into it does not climb it.
    run(&w, &mut walker, wish(1.0, 0.0), 2.0, 60.0);
    assert!(walker.position.y < 4.0, "climbed a 60° slope: {walker:?}");
}

#[test]
fn walker_falls_into_a_hole_dug_under_it() {
    let mut w = sdf_world(2, 2, 32, |p| 12.5 - p.y);
    let mut walker = Walker::new(DVec3::new(32.3, 13.0, 32.7));
    run(&w, &mut walker, still(), 0.5, 60.0);
    assert!(walker.on_ground);
    let y0 = walker.position.y;
    assert!((y0 - 12.5).abs() < 0.1, "{walker:?}");
    apply_stroke(
        &mut w,
        &Stroke::sphere(BrushKind::Remove, [32.3, 12.5, 32.7], 4.0),
    )
    .unwrap();
    run(&w, &mut walker, still(), 1.0, 60.0);
    assert!(walker.position.y < y0 - 2.0, "did not fall in: {walker:?}");
    assert!(walker.on_ground, "{walker:?}");
    // Filling the hole again buries it; the next step pushes it out.
    apply_stroke(
        &mut w,
        &Stroke::sphere(BrushKind::Add, [32.3, 11.0, 32.7], 5.0),
    )
    .unwrap();
    let info = walker.step(&w, still(), 1.0 / 60.0);
    assert!(info.pushed_out, "{info:?}");
    assert_free(&w, &walker.capsule(), "after the fill");
}

#[test]
fn walker_steps_up_a_ledge_but_not_a_wall() {
    let ledge = ledge_world(4.5, 5.5);
    let wall = ledge_world(4.5, 8.5);
    let make = |step: f64| {
        let mut wk = Walker::new(DVec3::new(14.0, 5.0, 16.0));
        wk.step_height = step;
        wk.max_slope_deg = 30.0;
        wk
    };
    let mut a = make(1.2);
    run(&ledge, &mut a, still(), 0.3, 60.0);
    run(&ledge, &mut a, wish(1.0, 0.0), 3.0, 60.0);
    assert!(a.position.x > 25.0, "did not step up: {a:?}");
    assert!((a.position.y - 5.5).abs() < 0.1, "{a:?}");
    // The same ledge without a step height: the rounded edge is steeper than 30°, so no climbing.
    let mut b = make(0.0);
    run(&ledge, &mut b, still(), 0.3, 60.0);
    run(&ledge, &mut b, wish(1.0, 0.0), 3.0, 60.0);
    assert!(b.position.x < 21.0, "climbed without stepping: {b:?}");
    // A 4-voxel wall stops it.
    let mut c = make(1.2);
    run(&wall, &mut c, still(), 0.3, 60.0);
    run(&wall, &mut c, wish(1.0, 0.0), 3.0, 60.0);
    assert!(
        c.position.x < 20.5 && c.position.y < 5.0,
        "went over the wall: {c:?}"
    );
    // Sliding along it: wishing diagonally keeps the z component.
    let z0 = c.position.z;
    run(&wall, &mut c, wish(1.0, 1.0), 1.0, 60.0);
    assert!(c.position.z > z0 + 2.0 && c.position.x < 20.5, "{c:?}");
}

#[test]
fn walker_walks_a_dug_tunnel_end_to_end() {
    let mut w = sdf_world(2, 2, 32, |p| 28.5 - p.y);
    let way = [
        [6.0, 12.0, 10.0],
        [24.0, 12.0, 10.0],
        [40.0, 13.0, 26.0],
        [58.0, 13.5, 30.0],
    ];
    for seg in way.windows(2) {
        let mut s = Stroke::line(BrushKind::Remove, seg[0], seg[1], 3.0);
        s.falloff = 0.3;
        apply_stroke(&mut w, &s).unwrap();
    }
    let mut walker = Walker::new(DVec3::new(6.5, 11.0, 10.0));
    let mut target = 1;
    for _ in 0..(20 * 60) {
        let p = walker.position;
        let t = DVec2::new(way[target][0], way[target][2]);
        let to = t - DVec2::new(p.x, p.z);
        if to.length() < 1.5 && target + 1 < way.len() {
            target += 1;
        }
        walker.step(&w, wish(to.x, to.y), 1.0 / 60.0);
        assert_free(&w, &walker.capsule(), "tunnel");
        assert!(
            walker.position.y > 8.0 && walker.position.y < 16.0,
            "left the tunnel: {walker:?}"
        );
    }
    let end = DVec2::new(58.0, 30.0);
    let d = (DVec2::new(walker.position.x, walker.position.z) - end).length();
    assert!(
        target == way.len() - 1 && d < 2.0,
        "stuck {d} from the end: {walker:?}"
    );
}

#[test]
fn walker_does_not_depend_on_the_callers_frame_rate() {
    let w = &terrains()[0];
    let start = DVec3::new(20.0, 30.0, 40.0);
    let mut results = Vec::new();
    // Input changes every tenth of a second, which every rate below samples at the same substeps.
    for hz in [10u32, 20, 30, 60, 120, 240] {
        let mut walker = Walker::new(start);
        let mut substeps = 0;
        for i in 0..4 * hz as usize {
            let window = i * 10 / hz as usize;
            let a = window as f64 * 0.7;
            let input = WalkInput {
                wish_dir_xz: DVec2::new(a.cos(), a.sin()),
                jump: window == 10 || window == 25,
            };
            substeps += walker.step(w, input, 1.0 / hz as f64).substeps;
            assert_free(w, &walker.capsule(), "frame rate");
        }
        assert_eq!(substeps, 960, "{hz} Hz");
        results.push((hz, walker.position));
    }
    let p0 = results[0].1;
    assert!((p0 - start).length() > 5.0, "did not go anywhere: {p0}");
    for (hz, p) in &results {
        assert!(
            (*p - p0).length() < 1e-9,
            "{hz} Hz ends at {p}, 10 Hz at {p0}"
        );
    }
}

// ------------------------------------------------------------------------------------------------
// Properties on generated terrain with edits
// ------------------------------------------------------------------------------------------------

#[derive(Clone, Debug)]
struct Edit {
    at_step: usize,
    add: bool,
    offset: DVec3,
    radius: f32,
}

fn edit_strategy(max_step: usize) -> impl Strategy<Value = Edit> {
    (
        0..max_step,
        any::<bool>(),
        (-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0),
        1.0f32..4.0,
    )
        .prop_map(|(at_step, add, o, radius)| Edit {
            at_step,
            add,
            offset: DVec3::new(o.0, o.1, o.2),
            radius,
        })
}

fn unit3() -> impl Strategy<Value = DVec3> {
    (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
        .prop_filter("direction", |d| d.0 * d.0 + d.1 * d.1 + d.2 * d.2 > 0.01)
        .prop_map(|d| DVec3::new(d.0, d.1, d.2).normalize())
}

fn apply(w: &mut World, e: &Edit, near: DVec3) {
    let c = near + e.offset;
    let kind = if e.add {
        BrushKind::Add
    } else {
        BrushKind::Remove
    };
    apply_stroke(w, &Stroke::sphere(kind, [c.x, c.y, c.z], e.radius)).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// A walker launched at up to 500 voxels/s, stepped at 10–240 Hz with random input, never ends
    /// a step overlapping solid by more than the tolerance, on random terrain and after random
    /// add/remove strokes around it (which may bury it).
    #[test]
    fn walker_never_ends_a_step_in_solid(
        world in 0usize..3,
        start in (0.05f64..0.95, 0.0f64..1.1, 0.05f64..0.95),
        speed in prop_oneof![0.0f64..20.0, 0.0f64..500.0],
        dir in unit3(),
        input in ((-1.0f64..1.0, -1.0f64..1.0), any::<bool>()),
        hz in 10u32..=240,
        steps in 4usize..16,
        edits in proptest::collection::vec(edit_strategy(16), 0..4),
    ) {
        let mut w = terrains()[world].clone();
        let size = extent(&w);
        let n = w.chunk_size() as f64;
        let mut walker = Walker::new(DVec3::new(start.0 * size, start.1 * n, start.2 * size));
        walker.velocity = dir * speed;
        let input = WalkInput { wish_dir_xz: DVec2::new(input.0.0, input.0.1), jump: input.1 };
        for i in 0..steps {
            for e in edits.iter().filter(|e| e.at_step == i) {
                apply(&mut w, e, walker.position);
            }
            walker.step(&w, input, 1.0 / hz as f64);
            let c = walker.capsule();
            let e = excess(&w, &c, PENETRATION_TOLERANCE);
            prop_assert!(e < 0.0, "step {}: {:?} overlaps solid (excess {})", i, walker, e);
        }
    }

    /// Spheres swept at up to 500 voxels/s for one caller frame (10–240 Hz) stop where they are
    /// free; push-out after an edit frees them.
    #[test]
    fn sphere_sweeps_never_end_in_solid(
        world in 0usize..3,
        start in (0.05f64..0.95, 0.0f64..1.0, 0.05f64..0.95),
        radius in 0.2f64..1.0,
        moves in proptest::collection::vec((unit3(), 0.0f64..500.0, 10u32..=240), 1..8),
        edits in proptest::collection::vec(edit_strategy(8), 0..3),
    ) {
        let mut w = terrains()[world].clone();
        let size = extent(&w);
        let n = w.chunk_size() as f64;
        let mut c = Capsule::sphere(DVec3::new(start.0 * size, start.1 * n, start.2 * size), radius);
        for (i, (dir, speed, hz)) in moves.iter().enumerate() {
            for e in edits.iter().filter(|e| e.at_step == i) {
                apply(&mut w, e, c.base);
            }
            let d = push_out(&w, &c).unwrap();
            c.base += d;
            let e = excess(&w, &c, PENETRATION_TOLERANCE);
            prop_assert!(e < 0.0, "move {}: pushed out by {} to {:?}, still in solid (excess {})", i, d, c, e);
            let delta = *dir * (*speed / *hz as f64);
            c.base = match sphere_cast(&w, c.base, c.base + delta, radius) {
                Some(h) => {
                    prop_assert!(!h.started_inside);
                    prop_assert!((0.0..=1.0).contains(&h.toi));
                    h.position
                }
                None => c.base + delta,
            };
            let e = excess(&w, &c, PENETRATION_TOLERANCE);
            prop_assert!(e < 0.0, "move {}: swept by {} into solid at {:?} (excess {})", i, delta, c, e);
        }
    }
}

/// Not a pass/fail test: the cost of one controller step (`cargo test --release -- --ignored
/// --nocapture controller_step_cost`; `SCENE=f32` for one scene) on the course of
/// `terrain_core::collide::course` (also `cargo bench -p isoterra-benches --bench controller` and
/// `isoterra bench --sections queries`, where speed figures are kept).
#[test]
#[ignore]
fn controller_step_cost() {
    let only = std::env::var("SCENE").ok();
    for course in courses() {
        if only.as_deref().is_some_and(|o| !course.name.contains(o)) {
            continue;
        }
        for hz in [60.0, 240.0] {
            let walk = walk(&course, hz);
            println!(
                "{}, {hz} Hz: {:.2} µs per step, {:.2} µs per substep, ends at {}",
                course.name,
                walk.us_per_step(),
                walk.us_per_substep(),
                walk.walker.position
            );
        }
    }
}

/// Every walk of the course stays over the world, on or above its floor, at both caller rates: a
/// walk that leaves the world measures a free fall, not the controller.
#[test]
fn course_walks_stay_on_the_world() {
    for course in courses() {
        let (lo, hi) = course.world.chunk_bounds().unwrap();
        let n = course.world.chunk_size() as f64;
        let (x1, z1) = ((hi.x - lo.x) as f64 * n, (hi.z - lo.z) as f64 * n);
        for hz in [60.0, 240.0] {
            let mut walker = Walker::new(course.start);
            for i in 0..course::steps_at(hz) {
                walker.step(&course.world, course::input_at(i as f64 / hz), 1.0 / hz);
                let p = walker.position;
                assert!(
                    p.x > 1.0 && p.x < x1 - 1.0 && p.z > 1.0 && p.z < z1 - 1.0 && p.y > 0.0,
                    "{} at {hz} Hz, step {i}: the walker at {p} left the world",
                    course.name
                );
            }
        }
    }
}

/// Not a pass/fail test: a fingerprint of every walk of the course (`cargo test --release --
/// --ignored --nocapture course_fingerprint`), for changes that must not change results: the bits
/// of the walker's position, velocity and ground state after every step, hashed (FNV-1a), and the
/// final position's bits. Two builds that print the same lines walked the same course.
#[test]
#[ignore]
fn course_fingerprint() {
    for course in courses() {
        for hz in [30.0, 60.0, 144.0, 240.0] {
            let mut walker = Walker::new(course.start);
            let mut h = 0xcbf2_9ce4_8422_2325u64;
            let mut eat = |x: u64| {
                for b in x.to_le_bytes() {
                    h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
                }
            };
            let steps = (20.0 * hz) as usize;
            for i in 0..steps {
                let info = walker.step(&course.world, course::input_at(i as f64 / hz), 1.0 / hz);
                for v in [walker.position, walker.velocity, walker.ground_normal] {
                    v.to_array().iter().for_each(|x| eat(x.to_bits()));
                }
                eat(walker.on_ground as u64);
                eat(info.contacts as u64 | (info.stepped_up as u64) << 32);
            }
            let p = walker.position.to_array().map(f64::to_bits);
            println!(
                "{} {hz} Hz: hash {h:016x}, ends at {:016x} {:016x} {:016x}",
                course.name, p[0], p[1], p[2]
            );
        }
    }
    // Random walks with edits and random sphere casts on the property tests' terrains (the paths
    // the course does not take: push-out, fast falls, buried starts).
    let mut next = xorshift(0x2545_f491_4f6c_dd1du64);
    for (wi, base_world) in terrains().iter().enumerate() {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |x: u64| {
            for b in x.to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
            }
        };
        for _ in 0..60 {
            let mut w = base_world.clone();
            let size = extent(&w);
            let n = w.chunk_size() as f64;
            let at = DVec3::new(next() * size, 1.1 * next() * n, next() * size);
            let mut wk = Walker::new(at);
            random_walk(&mut w, &mut wk, &mut next, |_, wk| {
                for v in [wk.position, wk.velocity] {
                    v.to_array().iter().for_each(|x| eat(x.to_bits()));
                }
            });
            for _ in 0..10 {
                let r = 0.2 + 0.8 * next();
                let from = DVec3::new(next() * size, next() * n, next() * size);
                let d = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * (8.0 * next());
                match sphere_cast(&w, from, from + d, r) {
                    Some(hit) => {
                        for v in [hit.position, hit.point, hit.normal] {
                            v.to_array().iter().for_each(|x| eat(x.to_bits()));
                        }
                        eat(hit.toi.to_bits() ^ hit.started_inside as u64);
                    }
                    None => eat(1),
                }
                let c = Capsule::sphere(from, r);
                eat(overlaps(&w, &c) as u64);
                if let Some(p) = push_out(&w, &c) {
                    p.to_array().iter().for_each(|x| eat(x.to_bits()));
                }
            }
        }
        println!("world {wi}: walks, casts and push-outs hash {h:016x}");
    }
}

/// Penetration depth of solid into a capsule: `r` minus the smallest distance from the axis of a
/// solid point among 12 shells 4 % of `r` apart (1500 directions, rings every 0.05 voxels).
fn penetration(w: &World, c: &Capsule) -> Option<f64> {
    static DIRS: OnceLock<Vec<DVec3>> = OnceLock::new();
    let dirs = DIRS.get_or_init(|| fibonacci(1500));
    let top = c.base + DVec3::Y * c.axis;
    let solid = |p: DVec3| ref_density(w, p).is_some_and(|f| f >= ISO);
    for layer in (0..12).rev() {
        let rr = c.radius * (1.0 - layer as f64 * 0.04);
        let shell = dirs
            .iter()
            .map(|d| if d.y < 0.0 { c.base } else { top } + *d * rr);
        let rings = (c.axis / 0.05).ceil() as usize;
        let cyl = (0..=rings).flat_map(|k| {
            let y = if rings == 0 {
                0.0
            } else {
                c.axis * k as f64 / rings as f64
            };
            (0..90).map(move |j| {
                let a = std::f64::consts::TAU * j as f64 / 90.0;
                c.base + DVec3::new(a.cos() * rr, y, a.sin() * rr)
            })
        });
        if shell.chain(cyl).any(solid) {
            return Some(c.radius - rr);
        }
    }
    None
}

/// 15 steps of `wk` on `w` at a random rate (10–240 Hz) with a random velocity (up to 500
/// voxels/s) and input, a random stroke near the walker before some of them; `after` sees the
/// world and the walker after each step.
fn random_walk(
    w: &mut World,
    wk: &mut Walker,
    next: &mut impl FnMut() -> f64,
    mut after: impl FnMut(&World, &Walker),
) {
    let dir = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize_or_zero();
    wk.velocity = dir * if next() < 0.5 { 500.0 } else { 20.0 } * next();
    let input = WalkInput {
        wish_dir_xz: DVec2::new(next() * 2.0 - 1.0, next() * 2.0 - 1.0),
        jump: next() < 0.5,
    };
    let hz = 10.0 + 230.0 * next();
    for _ in 0..15 {
        if next() < 0.15 {
            let c = wk.position
                + DVec3::new(next() * 6.0 - 3.0, next() * 6.0 - 3.0, next() * 6.0 - 3.0);
            let kind = if next() < 0.5 {
                BrushKind::Add
            } else {
                BrushKind::Remove
            };
            let r = (1.0 + 3.0 * next()) as f32;
            apply_stroke(w, &Stroke::sphere(kind, [c.x, c.y, c.z], r)).unwrap();
        }
        wk.step(w, input, 1.0 / hz);
        after(w, wk);
    }
}

/// Not a pass/fail test: the deepest penetration over many random walks with edits
/// (`CASES=500 cargo test --release -- --ignored --nocapture penetration_survey`).
#[test]
#[ignore]
fn penetration_survey() {
    let cases: usize = std::env::var("CASES").map_or(150, |v| v.parse().unwrap());
    let mut next = xorshift(0x1234_5678_9abc_def1u64);
    for (wi, base_world) in terrains().iter().enumerate() {
        let (mut worst, mut touching, mut steps) = (0.0f64, 0, 0);
        for _ in 0..cases {
            let mut w = base_world.clone();
            let size = extent(&w);
            let n = w.chunk_size() as f64;
            let mut wk = Walker::new(DVec3::new(
                (0.05 + 0.9 * next()) * size,
                1.1 * next() * n,
                (0.05 + 0.9 * next()) * size,
            ));
            random_walk(&mut w, &mut wk, &mut next, |w, wk| {
                steps += 1;
                if let Some(d) = penetration(w, &wk.capsule()) {
                    touching += 1;
                    worst = worst.max(d);
                }
            });
        }
        println!(
            "world {wi}: {steps} steps, {touching} with solid within r, deepest {worst:.3} voxels"
        );
    }
}
