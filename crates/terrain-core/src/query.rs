//! Host side of the batched queries (issue 16), shared by every backend: building queries, checking
//! a batch before it reaches a device, and the batch's result. The kernel's contract (the overlap
//! test, the march, the tolerance) is the CPU twin's, `reference::query`.
//!
//! Contract: [`Backend::query`](crate::backend::Backend::query) answers `queries[i]` with
//! `results[i]`, exactly what `reference::query::query_one` computes on the world the backend holds,
//! up to the device's `sqrt`/division ULPs (the twin's module doc). A batch is checked whole
//! ([`check_queries`]) so that a refused call dispatches nothing.

use crate::error::{check_variant, BackendError};
use crate::layout::*;
use crate::packed::PackedWorld;
use crate::world::WorldDesc;

/// Most queries one call takes (48 bytes in, 64 out each).
pub const MAX_QUERIES: usize = 1 << 22;

/// A batch's results.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryBatch {
    pub results: Vec<QueryOut>,
    /// Kernel time measured on the device (timestamp queries / event profiling), if available.
    pub gpu_ms: Option<f64>,
}

/// Which kinds of query a batch holds, as far as the kernel is specialised to them: a batch of
/// sphere casts alone runs a kernel built without the ray path (`QUERY_SPHERES_ONLY`), as a
/// scene's kernel is without the features it does not use — the same answers, and the traversal a
/// ray query inlines no longer sets the register budget of the casts (H100, 100 000 casts: wgpu
/// 2.43 → 2.17 ms, OpenCL 1.50 → 1.44). Rays alone keep the mixed kernel: built without the
/// sphere path, wgpu's rays ran 22 % slower on the same card (0.386 → 0.473 ms any-hit), OpenCL's
/// 7 % faster (docs/BENCHMARKS.md, session 3 of 2026-12-25).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum QueryKinds {
    /// Any mix (rays alone, or an empty batch, too): both paths.
    Mixed,
    /// Sphere casts only.
    Spheres,
}

impl QueryKinds {
    /// The kernel kinds of `queries` (checked ones: every kind is known).
    pub fn of(queries: &[QueryIn]) -> QueryKinds {
        if !queries.is_empty() && queries.iter().all(|q| q.kind == QUERY_SPHERE) {
            QueryKinds::Spheres
        } else {
            QueryKinds::Mixed
        }
    }

    /// The define the kernel is built with, if any.
    pub fn define(self) -> Option<&'static str> {
        match self {
            QueryKinds::Mixed => None,
            QueryKinds::Spheres => Some("QUERY_SPHERES_ONLY"),
        }
    }

    /// A suffix for kernel labels: empty or `-spheres`.
    pub fn label(self) -> &'static str {
        match self {
            QueryKinds::Mixed => "",
            QueryKinds::Spheres => "-spheres",
        }
    }
}

/// Poison for query output buffers: every word `0xFFFF_FFFF` (`t` is then a NaN, `hit` no code).
pub const QUERY_POISON: u32 = 0xFFFF_FFFF;

impl QueryIn {
    /// A ray from `o` along `d` (normalised here, as the kernels expect a unit direction) up to
    /// distance `t_max`; `any_hit`: the first crossing cell (shadow-ray semantics) instead of the
    /// first hit.
    pub fn ray(o: [f32; 3], d: [f32; 3], t_max: f32, any_hit: bool) -> QueryIn {
        let v = glam::Vec3::from(d);
        let u = crate::reference::raygen::normalize3(v);
        QueryIn {
            origin: [o[0], o[1], o[2], 0.0],
            dir: [u.x, u.y, u.z, t_max],
            kind: if any_hit {
                QUERY_RAY_ANY
            } else {
                QUERY_RAY_FIRST
            },
            ..Default::default()
        }
    }

    /// A sphere of radius `r` at `c` moved by `disp`.
    pub fn sphere(c: [f32; 3], r: f32, disp: [f32; 3]) -> QueryIn {
        QueryIn {
            origin: [c[0], c[1], c[2], r],
            dir: [disp[0], disp[1], disp[2], 0.0],
            kind: QUERY_SPHERE,
            ..Default::default()
        }
    }
}

/// `Err` unless every query is well formed: a known kind, finite numbers, a unit ray direction
/// (within 1e-4 in its squared length) and a non-negative ray length, a positive sphere radius.
pub fn check_queries(queries: &[QueryIn]) -> Result<(), BackendError> {
    if queries.len() > MAX_QUERIES {
        return Err(BackendError::Invalid(format!(
            "{} queries in one call, at most {MAX_QUERIES}",
            queries.len()
        )));
    }
    for (i, q) in queries.iter().enumerate() {
        let bad = |what: &str| BackendError::Invalid(format!("query {i}: {what}"));
        if q.origin[..3].iter().chain(&q.dir).any(|v| !v.is_finite()) {
            return Err(bad("numbers must be finite"));
        }
        match q.kind {
            QUERY_RAY_FIRST | QUERY_RAY_ANY => {
                let d = glam::Vec3::new(q.dir[0], q.dir[1], q.dir[2]);
                if (d.dot(d) - 1.0).abs() > 1.0e-4 {
                    return Err(bad(
                        "a ray's direction must be a unit vector (QueryIn::ray)",
                    ));
                }
                if q.dir[3] < 0.0 {
                    return Err(bad("a ray's length must not be negative"));
                }
            }
            QUERY_SPHERE => {
                if !(q.origin[3] > 0.0 && q.origin[3].is_finite()) {
                    return Err(bad("a sphere's radius must be positive and finite"));
                }
            }
            k => return Err(bad(&format!("unknown kind {k}"))),
        }
    }
    Ok(())
}

/// `Err` unless `frame` describes the world a backend holds (grid, chunk size, precision): the
/// kernel indexes the grid and decodes samples with the frame's values.
pub fn check_query_frame(
    frame: &FrameUniform,
    desc: &WorldDesc,
    packed: &PackedWorld,
) -> Result<(), BackendError> {
    let grid = [
        packed.grid_origin.x,
        packed.grid_origin.z,
        packed.grid_dims[0] as i32,
        packed.grid_dims[1] as i32,
    ];
    if frame.grid != grid
        || frame.chunk_size != desc.chunk_size
        || frame.precision != desc.precision.code()
    {
        return Err(BackendError::Invalid(format!(
            "query frame (grid {:?}, chunk size {}, precision {}) does not match the world \
             (grid {grid:?}, chunk size {}, precision {})",
            frame.grid,
            frame.chunk_size,
            frame.precision,
            desc.chunk_size,
            desc.precision.code()
        )));
    }
    Ok(())
}

/// What every backend's [`Backend::query`](crate::backend::Backend::query) checks before it runs a
/// batch, in this order: the kernel variant fits the frame, every query is well formed
/// ([`check_queries`]), a world is held (`world`: its description and packing, `None` without
/// one) and the frame describes it ([`check_query_frame`]).
pub fn check_query_batch(
    frame: &FrameUniform,
    kernel: crate::config::KernelConfig,
    queries: &[QueryIn],
    world: Option<(&WorldDesc, &PackedWorld)>,
) -> Result<(), BackendError> {
    check_variant(kernel, frame)?;
    check_queries(queries)?;
    let (desc, packed) = world.ok_or(BackendError::NoWorld)?;
    check_query_frame(frame, desc, packed)
}

/// Whether a result was written by the kernel (not the poison) and is internally consistent.
pub fn written(o: &QueryOut) -> bool {
    o.t.is_finite()
        && o.pos.iter().chain(&o.normal).all(|v| v.is_finite())
        && matches!(o.hit, QUERY_MISS | QUERY_HIT | QUERY_STARTED_INSIDE)
}

/// The frame and kernel variant a batch of queries on `world` runs with when the caller has no
/// scene of its own: the `overview` preset's traversal settings (exact intersection, occupancy,
/// bricks, tight boxes) for this world, compiled as the generic variant of its precision.
pub fn query_setup(world: &dyn crate::world::Field) -> (FrameUniform, crate::KernelConfig) {
    let mut scene = crate::scene::Scene::preset("overview").expect("the overview preset exists");
    scene.render.method = crate::Method::Exact;
    let frame = scene.frame(world, 1, 1);
    (
        frame,
        crate::KernelConfig::Generic {
            precision: world.desc().precision,
        },
    )
}

/// A small deterministic generator (splitmix64) for query batches and ball scenes in tests,
/// benchmarks and demos: the same seed gives the same batch on every backend.
#[derive(Clone, Debug)]
pub struct QueryRng(pub u64);

impl QueryRng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0);
        lo + (hi - lo) * u
    }
    /// A direction uniform on the sphere.
    pub fn dir(&mut self) -> [f32; 3] {
        loop {
            let v = glam::Vec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l2 = v.length_squared();
            if (0.01..=1.0).contains(&l2) {
                return (v / l2.sqrt()).into();
            }
        }
    }
}

/// `n` queries spread over the world box of `frame` (`reference::traverse::world_box`), a third
/// each first-hit rays, any-hit rays and sphere casts: origins anywhere in the box grown by 8
/// voxels (inside solid included), rays up to 1.5 box diagonals long, spheres of radius
/// `QUERY_MIN_RADIUS..QUERY_MAX_RADIUS` moved up to 12 voxels, one in 16 by 100 (cut short).
pub fn random_queries(frame: &FrameUniform, n: usize, seed: u64) -> Vec<QueryIn> {
    let (lo, hi) = crate::reference::traverse::world_box(frame);
    let (lo, hi) = (lo - glam::Vec3::splat(8.0), hi + glam::Vec3::splat(8.0));
    let diag = (hi - lo).length();
    let mut rng = QueryRng(seed);
    (0..n)
        .map(|i| {
            let o = [
                rng.range(lo.x, hi.x),
                rng.range(lo.y, hi.y),
                rng.range(lo.z, hi.z),
            ];
            match i % 3 {
                0 | 1 => QueryIn::ray(o, rng.dir(), rng.range(0.0, 1.5 * diag), i % 3 == 1),
                _ => {
                    let r = rng.range(QUERY_MIN_RADIUS, QUERY_MAX_RADIUS);
                    let len = if rng.next_u64().is_multiple_of(16) {
                        100.0
                    } else {
                        rng.range(0.0, 12.0)
                    };
                    let d = glam::Vec3::from(rng.dir()) * len;
                    QueryIn::sphere(o, r, d.into())
                }
            }
        })
        .collect()
}

/// How two answers to the same batch differ (reference against a backend).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QueryDiff {
    pub queries: usize,
    /// Results never written (poison) or not finite.
    pub unwritten: usize,
    /// Different `hit` codes.
    pub hit_mismatch: usize,
    /// Rays that hit in both: different chunk slot or cell.
    pub id_mismatch: usize,
    /// Of the results that agree on `hit`: largest |Δt| (relative to max(1, t) for rays; the
    /// fraction for spheres), |Δpos| (max norm) and |Δnormal| (max norm, where both have one).
    pub max_t: f32,
    pub max_pos: f32,
    pub max_normal: f32,
    /// Results equal bit for bit.
    pub identical: usize,
}

/// Compares `actual` with `reference` (same batch `queries`).
pub fn compare_queries(
    queries: &[QueryIn],
    reference: &[QueryOut],
    actual: &[QueryOut],
) -> QueryDiff {
    assert_eq!(reference.len(), actual.len(), "batches of different sizes");
    let mut d = QueryDiff {
        queries: reference.len(),
        ..Default::default()
    };
    let max3 = |a: [f32; 4], b: [f32; 4]| (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f32::max);
    for ((q, r), a) in queries.iter().zip(reference).zip(actual) {
        if !written(a) || !written(r) {
            d.unwritten += 1;
            continue;
        }
        if bytemuck::bytes_of(r) == bytemuck::bytes_of(a) {
            d.identical += 1;
        }
        if r.hit != a.hit {
            d.hit_mismatch += 1;
            continue;
        }
        if q.kind != QUERY_SPHERE && r.hit == QUERY_HIT && (r.slot != a.slot || r.voxel != a.voxel)
        {
            d.id_mismatch += 1;
        }
        let dt = if q.kind == QUERY_SPHERE {
            (r.t - a.t).abs()
        } else {
            (r.t - a.t).abs() / r.t.abs().max(1.0)
        };
        d.max_t = d.max_t.max(dt);
        d.max_pos = d.max_pos.max(max3(r.pos, a.pos));
        if r.hit != QUERY_MISS {
            d.max_normal = d.max_normal.max(max3(r.normal, a.normal));
        }
    }
    d
}

/// Named bounds for [`QueryDiff::check`]; the callers say why they chose them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueryTolerance {
    /// Fraction of queries allowed a different `hit` code or hit cell.
    pub id_fraction: f64,
    pub max_t: f32,
    pub max_pos: f32,
    pub max_normal: f32,
}

impl QueryDiff {
    /// `Ok` within `tol`, else every violated bound.
    pub fn check(&self, tol: &QueryTolerance) -> Result<(), String> {
        let mut errs = Vec::new();
        if self.unwritten > 0 {
            errs.push(format!(
                "{} results unwritten or not finite",
                self.unwritten
            ));
        }
        let ids = (self.hit_mismatch + self.id_mismatch) as f64 / self.queries.max(1) as f64;
        if ids > tol.id_fraction {
            errs.push(format!(
                "hit/cell mismatches {:.4}% > {:.4}% (hit {}, cell {})",
                100.0 * ids,
                100.0 * tol.id_fraction,
                self.hit_mismatch,
                self.id_mismatch
            ));
        }
        for (name, v, t) in [
            ("t", self.max_t, tol.max_t),
            ("pos", self.max_pos, tol.max_pos),
            ("normal", self.max_normal, tol.max_normal),
        ] {
            if v > t {
                errs.push(format!("max |Δ{name}| {v:e} > {t:e}"));
            }
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(errs.join("; "))
        }
    }
}

/// One simulated ball (positions relative to the frame origin, voxels and seconds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    pub pos: [f32; 3],
    pub vel: [f32; 3],
    pub radius: f32,
}

/// Balls under gravity stepped by one batched sphere cast per ball and step: the cast's free end
/// is the new position (so a ball never ends a step overlapping solid by the twin's test), and
/// on a contact the velocity loses its component into the surface (`restitution` of it comes
/// back) and `friction` of the tangential part per second. A ball that starts a step overlapping
/// (an edit buried it) stays where it is (`QUERY_STARTED_INSIDE`: the cast does not move it) until
/// the solid around it is removed.
#[derive(Clone, Debug, PartialEq)]
pub struct BallSim {
    pub balls: Vec<Ball>,
    /// Acceleration along −y, voxels/s².
    pub gravity: f32,
    pub restitution: f32,
    pub friction: f32,
    /// Speeds are clamped to this (voxels/s).
    pub max_speed: f32,
}

/// What one [`BallSim::step`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct BallStep {
    /// The casts of the step (start, radius, displacement) and their results.
    pub queries: Vec<QueryIn>,
    pub results: Vec<QueryOut>,
    pub gpu_ms: Option<f64>,
}

impl BallSim {
    /// `count` balls of radius `radius` at rest, spread uniformly over the world box's x/z at height
    /// `y` (frame-relative).
    pub fn scatter(frame: &FrameUniform, count: usize, radius: f32, y: f32, seed: u64) -> BallSim {
        let (lo, hi) = crate::reference::traverse::world_box(frame);
        let mut rng = QueryRng(seed);
        let m = radius + 1.0;
        let balls = (0..count)
            .map(|_| Ball {
                pos: [
                    rng.range(lo.x + m, hi.x - m),
                    y,
                    rng.range(lo.z + m, hi.z - m),
                ],
                vel: [0.0; 3],
                radius,
            })
            .collect();
        BallSim {
            balls,
            gravity: 60.0,
            restitution: 0.3,
            friction: 0.5,
            max_speed: 500.0,
        }
    }

    /// Advances every ball by `dt` seconds with one batched query on `backend`.
    pub fn step(
        &mut self,
        backend: &mut dyn crate::backend::Backend,
        frame: &FrameUniform,
        kernel: crate::KernelConfig,
        dt: f32,
    ) -> Result<BallStep, BackendError> {
        use glam::Vec3;
        let queries: Vec<QueryIn> = self
            .balls
            .iter_mut()
            .map(|b| {
                let mut v = Vec3::from(b.vel) - Vec3::Y * (self.gravity * dt);
                let s = v.length();
                if s > self.max_speed {
                    v *= self.max_speed / s;
                }
                b.vel = v.into();
                QueryIn::sphere(b.pos, b.radius, (v * dt).into())
            })
            .collect();
        let batch = backend.query(frame, kernel, &queries)?;
        for (b, o) in self.balls.iter_mut().zip(&batch.results) {
            let mut v = Vec3::from(b.vel);
            b.pos = [o.pos[0], o.pos[1], o.pos[2]];
            if o.hit != QUERY_MISS {
                let n = Vec3::new(o.normal[0], o.normal[1], o.normal[2]);
                let vn = v.dot(n);
                if vn < 0.0 {
                    v -= n * ((1.0 + self.restitution) * vn);
                }
                let vt = v - n * v.dot(n);
                v -= vt * (self.friction * dt).min(1.0);
            }
            b.vel = v.into();
        }
        Ok(BallStep {
            queries,
            results: batch.results,
            gpu_ms: batch.gpu_ms,
        })
    }
}

/// Checks one [`BallSim::step`] against the world the backend held (`world`, host copy): every ball
/// that started the step free ends it (1) free by the twin's overlap test, evaluated here on the
/// CPU reference, (2) with its centre outside the solid by an independent f64 trilinear field
/// (`collide::Sampler`), and (3) without tunnelling: the f64 field stays below iso along the
/// centre's path, sampled every 1/32 voxel. `slack` is the f64-vs-f32 rounding allowance on
/// the density (1e-5 is far above f32 trilinear rounding of O(1) values). Returns the violations.
pub fn check_ball_step(
    world: &crate::world::World,
    frame: &FrameUniform,
    step: &BallStep,
    slack: f64,
) -> Result<Vec<String>, BackendError> {
    use crate::reference::query::sphere_overlaps;
    let sampler = crate::collide::Sampler::new(world);
    let iso = world.desc.iso as f64;
    let origin = glam::DVec3::new(
        frame.frame_origin[0] as f64,
        frame.frame_origin[1] as f64,
        frame.frame_origin[2] as f64,
    );
    let at = |p: [f32; 4]| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) + origin;
    crate::backend::with_reference_view(world, |view| {
        let mut errs = Vec::new();
        for (i, (q, o)) in step.queries.iter().zip(&step.results).enumerate() {
            if !written(o) {
                errs.push(format!("ball {i}: result not written"));
                continue;
            }
            if o.hit == QUERY_STARTED_INSIDE {
                continue;
            }
            let r = q.origin[3].clamp(QUERY_MIN_RADIUS, QUERY_MAX_RADIUS);
            let end = glam::Vec3::new(o.pos[0], o.pos[1], o.pos[2]);
            if sphere_overlaps(frame, view, end, r) {
                errs.push(format!(
                    "ball {i}: ends overlapping by the twin's test at {end:?} r {r}"
                ));
            }
            let (a, b) = (at(q.origin), at(o.pos));
            let steps = ((b - a).length() * 32.0).ceil().max(1.0) as usize;
            for k in 0..=steps {
                let p = a + (b - a) * (k as f64 / steps as f64);
                if let Some(d) = sampler.density(p) {
                    if d >= iso + slack {
                        errs.push(format!(
                            "ball {i}: centre path {a:?} -> {b:?} passes solid at {p:?} (density {d} >= iso {iso})"
                        ));
                        break;
                    }
                }
            }
        }
        errs
    })
}

/// A random stroke inside the world box `lo..hi` (world voxels): add, remove or smooth, a sphere
/// or a short line, radius 1.5–5 (the property cases' edits).
pub fn random_stroke(rng: &mut QueryRng, lo: [f64; 3], hi: [f64; 3]) -> crate::edit::Stroke {
    use crate::edit::{BrushKind, Stroke};
    let c = [
        rng.range(lo[0] as f32 + 2.0, hi[0] as f32 - 2.0) as f64,
        rng.range(lo[1] as f32 + 2.0, hi[1] as f32 - 2.0) as f64,
        rng.range(lo[2] as f32 + 2.0, hi[2] as f32 - 2.0) as f64,
    ];
    let kind =
        [BrushKind::Add, BrushKind::Remove, BrushKind::Smooth][(rng.next_u64() % 3) as usize];
    let radius = rng.range(1.5, 5.0);
    if rng.next_u64().is_multiple_of(2) {
        Stroke::sphere(kind, c, radius)
    } else {
        let d = rng.dir();
        let l = rng.range(2.0, 10.0) as f64;
        let to = [
            c[0] + d[0] as f64 * l,
            c[1] + d[1] as f64 * l,
            c[2] + d[2] as f64 * l,
        ];
        Stroke::line(kind, c, to, radius)
    }
}

/// A generated world of `chunks` chunks of `n` voxels (seed `seed`, u16 samples, origin chunk
/// (−1, 1) so that world and frame coordinates differ), then `edits` random strokes: the worlds of
/// the property cases (3×3 of 16) and of the GPU comparisons (4×4 of 32).
pub fn edited_world(seed: u64, chunks: [u32; 2], n: u32, edits: usize) -> crate::world::World {
    use crate::world::{ChunkCoord, World, WorldDesc};
    let origin = ChunkCoord { x: -1, z: 1 };
    let mut world = World::generate(
        WorldDesc {
            chunk_size: n,
            precision: crate::Precision::U16,
            iso: 0.5,
        },
        &crate::generator::GeneratorParams::for_height(n),
        seed,
        origin,
        chunks[0],
        chunks[1],
    )
    .expect("valid world settings");
    let mut rng = QueryRng(seed ^ 0xED17);
    let nf = n as f64;
    let lo = [origin.x as f64 * nf, 0.0, origin.z as f64 * nf];
    let hi = [
        lo[0] + chunks[0] as f64 * nf,
        nf,
        lo[2] + chunks[1] as f64 * nf,
    ];
    for _ in 0..edits {
        let s = random_stroke(&mut rng, lo, hi);
        crate::edit::apply_stroke(&mut world, &s).expect("valid stroke");
    }
    world
}

/// One case of the no-tunnelling property on `backend`, which holds `world`: `balls` balls of
/// random radius at random places with random velocities of up to 500 voxels/s (mostly downwards),
/// `steps` steps at random step rates in 10–240 Hz; every 6 steps a random stroke edits `world`
/// and the backend (`update_chunks`), and a ball that left the world box is put back at a random
/// place. Every step is checked with [`check_ball_step`]; the first violation is the error.
/// Returns (ball steps checked, contacts).
pub fn run_property_case(
    backend: &mut dyn crate::backend::Backend,
    world: &mut crate::world::World,
    seed: u64,
    balls: usize,
    steps: usize,
) -> Result<(usize, usize), String> {
    let (f, k) = query_setup(world);
    let (lo, hi) = crate::reference::traverse::world_box(&f);
    let mut rng = QueryRng(seed);
    let mut sim = BallSim::scatter(&f, balls, 1.0, hi.y - 2.0, seed);
    let place = |rng: &mut QueryRng, b: &mut Ball| {
        b.radius = rng.range(QUERY_MIN_RADIUS, QUERY_MAX_RADIUS);
        b.pos = [
            rng.range(lo.x + 2.0, hi.x - 2.0),
            rng.range(lo.y + 2.0, hi.y - 2.0),
            rng.range(lo.z + 2.0, hi.z - 2.0),
        ];
        let mut d = rng.dir();
        d[1] = -d[1].abs();
        let v = glam::Vec3::from(d) * rng.range(0.0, 500.0);
        b.vel = v.into();
    };
    for b in &mut sim.balls {
        place(&mut rng, b);
    }
    let o = [
        f.frame_origin[0] as f64,
        f.frame_origin[1] as f64,
        f.frame_origin[2] as f64,
    ];
    let (wlo, whi) = (
        [lo.x as f64 + o[0], lo.y as f64 + o[1], lo.z as f64 + o[2]],
        [hi.x as f64 + o[0], hi.y as f64 + o[1], hi.z as f64 + o[2]],
    );
    let (mut checked, mut contacts) = (0, 0);
    for s in 0..steps {
        if s > 0 && s % 6 == 0 {
            let stroke = random_stroke(&mut rng, wlo, whi);
            let edit = crate::edit::apply_stroke(world, &stroke).map_err(|e| e.to_string())?;
            backend
                .update_chunks(world, &edit.touched)
                .map_err(|e| e.to_string())?;
        }
        let dt = 1.0 / rng.range(10.0, 240.0);
        let step = sim.step(backend, &f, k, dt).map_err(|e| e.to_string())?;
        let errs = check_ball_step(world, &f, &step, 1e-5).map_err(|e| e.to_string())?;
        if !errs.is_empty() {
            return Err(format!(
                "seed {seed} step {s} (dt {dt}):\n{}",
                errs.join("\n")
            ));
        }
        checked += step
            .results
            .iter()
            .filter(|o| o.hit != QUERY_STARTED_INSIDE)
            .count();
        contacts += step.results.iter().filter(|o| o.hit == QUERY_HIT).count();
        for b in &mut sim.balls {
            let p = b.pos;
            if p[0] < lo.x || p[0] > hi.x || p[2] < lo.z || p[2] > hi.z || p[1] < lo.y - 4.0 {
                place(&mut rng, b);
            }
        }
    }
    Ok((checked, contacts))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_kinds_name_the_batch() {
        let ray = QueryIn::ray([0.0; 3], [0.0, -1.0, 0.0], 4.0, false);
        let any = QueryIn::ray([0.0; 3], [0.0, -1.0, 0.0], 4.0, true);
        let ball = QueryIn::sphere([0.0; 3], 1.0, [1.0, 0.0, 0.0]);
        assert_eq!(QueryKinds::of(&[ray, any]), QueryKinds::Mixed);
        assert_eq!(QueryKinds::of(&[ball, ball]), QueryKinds::Spheres);
        assert_eq!(QueryKinds::of(&[ray, ball]), QueryKinds::Mixed);
        assert_eq!(QueryKinds::of(&[]), QueryKinds::Mixed);
        assert_eq!(QueryKinds::Spheres.define(), Some("QUERY_SPHERES_ONLY"));
        assert_eq!(QueryKinds::Mixed.define(), None);
    }

    #[test]
    fn malformed_queries_are_refused() {
        let good = [
            QueryIn::ray([1.0, 2.0, 3.0], [0.0, -2.0, 0.0], 10.0, false),
            QueryIn::sphere([1.0, 2.0, 3.0], 0.5, [0.0, -1.0, 0.0]),
        ];
        check_queries(&good).unwrap();
        assert_eq!(good[0].dir, [0.0, -1.0, 0.0, 10.0]);
        let mut q = good;
        q[0].dir[0] = 0.5;
        assert!(check_queries(&q).is_err(), "not a unit direction");
        let mut q = good;
        q[1].origin[3] = 0.0;
        assert!(check_queries(&q).is_err(), "zero radius");
        let mut q = good;
        q[1].dir[2] = f32::NAN;
        assert!(check_queries(&q).is_err(), "NaN");
        let mut q = good;
        q[1].kind = 7;
        let e = check_queries(&q).unwrap_err().to_string();
        assert!(e.contains("query 1: unknown kind 7"), "{e}");
    }

    #[test]
    fn the_poison_is_not_a_result() {
        let p: QueryOut = bytemuck::cast([QUERY_POISON; 16]);
        assert!(!written(&p));
        assert!(written(&QueryOut::default()));
    }
}
