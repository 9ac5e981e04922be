//! Numerical stability on every backend (issue 7, part 2).
//!
//! Each case is written once and rendered by the CPU reference (`render_reference`, the truth), the
//! WGSL kernel (wgpu) and the OpenCL kernel, with Linear, Neubauer-2 and Exact. Every render must:
//! - write every pixel, with no NaN and consistent hit fields (`faults`: the backends poison their
//!   outputs before the dispatch, so an unwritten pixel still holds `compare::POISON`);
//! - stay within the step bound (`PixelOut::steps ≤ frame.max_steps`; the maximum is reported);
//! - agree with the reference within the kernels' own named tolerances (copied below from the
//!   backends' test suites) plus the same-id distance and step-count bounds of
//!   `render-wgpu/tests/kernel.rs`;
//! - with Exact, miss no crossing that the f64 oracle finds (`oracle_first_hit`: an independent f64
//!   cell walk calling `first_root_f64`, tangencies below `DEPTH_EPS` excluded as in
//!   `terrain-core/tests/intersect.rs`).
//!
//! Cases: direction components exactly 0 and −0.0; rays along voxel faces, edges, surface edges and
//! through lattice corners; the camera on chunk/voxel/world-box boundaries and inside solid; worlds
//! 1e5 and 1e7 voxels from the origin (same picture as at the origin); grazing rays and
//! near-zero direction components; tangent (double-root) cells; samples exactly at iso; iso outside
//! the data range; stiff fields (step, box, thin sheets, Nyquist checkerboard, white noise); fov near
//! 0° and 180°; tiny step bounds; 1×1 and 7680×4320 images; NaN/Inf densities at the World boundary.
//!
//! Run with `--nocapture` to see the measured numbers of every case (`STAB_DEBUG=1` also prints
//! every pixel judged an oracle miss). Measured on lavapipe and PoCL (2 cores): ~25 s in release.

use std::sync::OnceLock;

use isoterra_tests::{ocl, wgpu, OCL_VS_REFERENCE, SAME_ID_MAX_REL_DIST, WGPU_VS_REFERENCE};
use terrain_core::backend::{render_reference, Backend};
use terrain_core::camera::Camera;
use terrain_core::compare::{compare, Tolerance, POISON};
use terrain_core::layout::*;
use terrain_core::reference::generate::hash3;
use terrain_core::reference::oracle::{crossing_depth_f64, first_root_f64};
use terrain_core::reference::raygen::primary_ray;
use terrain_core::scene::Scene;
use terrain_core::world::{
    chunk_from_samples, store_sample, words_for, Chunk, ChunkCoord, ChunkData, World, WorldDesc,
    WorldError,
};
use terrain_core::{Features, KernelConfig, Method, Precision};

/// Crossings shallower than this (density units) are tangencies at f32 rounding level that an f32
/// method may see either way (as in `terrain-core/tests/intersect.rs`).
const DEPTH_EPS: f64 = 1e-5;

/// An Exact hit later than the oracle's first crossing by more than this (voxels, relative beyond
/// one voxel of distance) may have skipped it (see `oracle_misses`). Exact's own error on
/// well-conditioned roots is below 1e-4 voxel.
const LATE_TOL: f64 = 1e-3;

const METHODS: [Method; 3] = [
    Method::Linear,
    Method::Neubauer { iterations: 2 },
    Method::Exact,
];

/// Odd, so the centre row and column carry exactly the forward/right/up combinations with 0.
const S: u32 = 33;

// ---------------------------------------------------------------------------------------------
// Worlds

/// A world of `chunks` chunks of `n³` whose samples are `f(p)`, `p` relative to the world's first
/// chunk `origin` (so a shifted world holds exactly the same samples).
fn world_from(
    n: u32,
    chunks: [u32; 2],
    origin: ChunkCoord,
    precision: Precision,
    iso: f32,
    f: impl Fn([i32; 3]) -> f32,
) -> World {
    let desc = WorldDesc {
        chunk_size: n,
        precision,
        iso,
    };
    let mut w = World::new(desc).unwrap();
    let s = n as usize + 1;
    for cz in 0..chunks[1] as i32 {
        for cx in 0..chunks[0] as i32 {
            let mut samples = vec![0u32; words_for(precision, s * s * s)];
            for z in 0..s {
                for y in 0..s {
                    for x in 0..s {
                        let p = [cx * n as i32 + x as i32, y as i32, cz * n as i32 + z as i32];
                        store_sample(precision, &mut samples, x + s * (y + s * z), f(p));
                    }
                }
            }
            let c = ChunkCoord {
                x: origin.x + cx,
                z: origin.z + cz,
            };
            w.insert_chunk(chunk_from_samples(&desc, c, samples, None));
        }
    }
    w
}

const O: ChunkCoord = ChunkCoord { x: 0, z: 0 };

/// Generated terrain, 2×2 chunks of 32³ (the `close-up` preset's generator).
fn terrain() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let mut s = Scene::preset("close-up").unwrap();
        s.set_world_size([2, 2], 32);
        s.build_world().unwrap()
    })
}

/// The same chunks moved by `by` chunks.
fn shifted(w: &World, by: ChunkCoord) -> World {
    let mut out = World::new(w.desc).unwrap();
    for c in w.chunks() {
        let mut c = c.clone();
        c.coord = ChunkCoord {
            x: c.coord.x + by.x,
            z: c.coord.z + by.z,
        };
        out.insert_chunk(c);
    }
    out
}

/// Step functions: a floor (samples y ≤ 3 solid, surface y = 3.5) and a box across both chunk
/// faces (samples x 5..=20, y ≤ 9, z 8..=24: faces at x 4.5/20.5, y 9.5, z 7.5/24.5).
fn box_world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        world_from(16, [2, 2], O, Precision::F32, 0.5, |[x, y, z]| {
            let b = (5..=20).contains(&x) && y <= 9 && (8..=24).contains(&z);
            (y <= 3 || b) as u8 as f32
        })
    })
}

/// One-voxel-thin sheets: horizontal y = 8, vertical x = 20, diagonal x + z = 24 (below y 12).
fn sheet_world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        world_from(16, [2, 2], O, Precision::F32, 0.5, |[x, y, z]| {
            (y == 8 || x == 20 || (x + z == 24 && y < 12)) as u8 as f32
        })
    })
}

/// 3D checkerboard of 0 and 1: the grid's Nyquist frequency on every axis (every cell is a
/// saddle whose iso surface is three planes through its centre).
fn checker_world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        world_from(16, [2, 2], O, Precision::F32, 0.5, |[x, y, z]| {
            ((x + y + z) & 1 == 0) as u8 as f32
        })
    })
}

/// White noise in [0, 1) (all frequencies up to Nyquist), at the given precision.
fn noise_world(p: Precision) -> World {
    world_from(16, [2, 2], O, p, 0.5, |[x, y, z]| {
        (hash3(x, y, z, 7) >> 8) as f32 * (1.0 / 16_777_216.0)
    })
}

/// Vertical posts at odd x and odd z, iso 0.25: each cell's density is `x·z` (or a mirror), so a
/// horizontal ray along (1, 0, −1) through cell centres on x + z odd touches iso exactly (a double
/// root), and rays beside it cross twice within one cell.
fn posts_world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        world_from(16, [2, 2], O, Precision::F32, 0.25, |[x, _, z]| {
            (x & 1 == 1 && z & 1 == 1) as u8 as f32
        })
    })
}

/// Samples exactly at iso: ground samples y < 6 are 1, the layer y = 6 is exactly 0.5 (the surface
/// lies on the lattice plane), and the plane x = 10 above it is 0.5 too (a sheet of zero thickness).
fn iso_exact_world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        world_from(16, [2, 2], O, Precision::F32, 0.5, |[x, y, _]| {
            if y < 6 {
                1.0
            } else if y == 6 || x == 10 {
                0.5
            } else {
                0.0
            }
        })
    })
}

// ---------------------------------------------------------------------------------------------
// Frames

fn no_water() -> Features {
    Features {
        water: false,
        reflections: false,
        ..Features::default()
    }
}

/// Few features: traversal accelerations only (the colour is the height ramp).
fn bare() -> Features {
    Features {
        occupancy: true,
        bricks: true,
        tight_box: true,
        ..Features::none()
    }
}

fn scene(features: Features) -> Scene {
    let mut s = Scene::preset("close-up").unwrap();
    s.render.features = features;
    s
}

/// The scene's frame (all shading parameters) for `cam`.
fn cam_frame(world: &World, features: Features, cam: Camera, w: u32, h: u32) -> FrameUniform {
    scene(features).frame_for_camera(world, &cam, w, h)
}

fn camera(pos: [f64; 3], yaw: f64, pitch: f64, fov: f64) -> Camera {
    Camera {
        position: pos,
        yaw_deg: yaw,
        pitch_deg: pitch,
        fov_y_deg: fov,
    }
}

/// A hand-built frame: camera at world `pos` (frame origin its floor), basis as given (`right`
/// and `up` already scaled by the field of view).
fn hand(
    world: &World,
    features: Features,
    size: [u32; 2],
    pos: [f64; 3],
    fwd: [f32; 3],
    right: [f32; 3],
    up: [f32; 3],
) -> FrameUniform {
    let mut f = cam_frame(
        world,
        features,
        camera(pos, 0.0, 0.0, 60.0),
        size[0],
        size[1],
    );
    let o = [pos[0].floor(), pos[1].floor(), pos[2].floor()];
    f.frame_origin = [o[0] as i32, o[1] as i32, o[2] as i32, 0];
    let cam = [
        (pos[0] - o[0]) as f32,
        (pos[1] - o[1]) as f32,
        (pos[2] - o[2]) as f32,
    ];
    isoterra_tests::aim(&mut f, cam, fwd, right, up);
    f
}

// ---------------------------------------------------------------------------------------------
// Checks

/// What a case must show in the reference render, so that no case passes vacuously.
#[derive(Clone, Copy, Debug)]
enum Expect {
    /// At least this fraction of the pixels hit terrain.
    Hits(f64),
    /// No pixel hits terrain.
    NoHits,
    /// The world is solid throughout: exactly the rays that enter its box from outside hit, at
    /// the box (its border is a closed cut, issue 15).
    Block,
    /// Anything (the case is about not breaking).
    Any,
}

struct Case<'w> {
    name: String,
    world: &'w World,
    frame: FrameUniform,
    features: Features,
    expect: Expect,
}

fn case<'w>(
    name: &str,
    world: &'w World,
    frame: FrameUniform,
    features: Features,
    expect: Expect,
) -> Case<'w> {
    Case {
        name: name.into(),
        world,
        frame,
        features,
        expect,
    }
}

fn is_hit(p: &PixelOut) -> bool {
    p.chunk != NO_HIT
}

/// Unwritten, NaN, inconsistent or out-of-bound pixels (count, first few described).
fn faults(f: &FrameUniform, px: &[PixelOut]) -> (usize, Vec<String>) {
    let mut count = 0;
    let mut first = Vec::new();
    let expected = f.width as usize * f.height as usize;
    if px.len() != expected {
        return (1, vec![format!("{} pixels, expected {expected}", px.len())]);
    }
    let n = f.chunk_size;
    let slots = (f.grid[2] * f.grid[3]) as u32;
    for (i, p) in px.iter().enumerate() {
        let why = if bytemuck_eq(p, &POISON) {
            Some("unwritten (poison)")
        } else if !p.dist.is_finite() {
            Some("distance not finite")
        } else if p.steps > f.max_steps {
            Some("steps above max_steps")
        } else if (p.chunk == NO_HIT) != (p.voxel == NO_HIT)
            || (p.chunk == NO_HIT) != (p.dist == MISS_DISTANCE)
        {
            Some("hit fields inconsistent")
        } else if is_hit(p) && (p.dist < 0.0 || p.chunk >= slots || p.voxel >= n * n * n) {
            Some("hit out of range")
        } else if p.color >> 24 != 255 {
            Some("alpha not 255")
        } else {
            None
        };
        if let Some(w) = why {
            count += 1;
            if first.len() < 4 {
                first.push(format!(
                    "pixel ({}, {}): {w}: {p:?}",
                    i % f.width as usize,
                    i / f.width as usize
                ));
            }
        }
    }
    (count, first)
}

fn bytemuck_eq(a: &PixelOut, b: &PixelOut) -> bool {
    (a.color, a.dist.to_bits(), a.chunk, a.voxel, a.steps)
        == (b.color, b.dist.to_bits(), b.chunk, b.voxel, b.steps)
}

/// The first crossing along the primary ray of pixel `(px, py)`, in f64: an Amanatides–Woo walk of
/// the world box (independent of the kernels' traversal: exact f64 divisions, no sentinels), each
/// cell's corners read from the world, `first_root_f64` on the cell's segment; cells whose
/// crossing is shallower than `DEPTH_EPS` are tangencies and skipped.
fn oracle_first_hit(world: &World, f: &FrameUniform, px: u32, py: u32) -> Option<f64> {
    let ray = primary_ray(f, px, py);
    let o = [ray.o.x as f64, ray.o.y as f64, ray.o.z as f64];
    let d = [ray.d.x as f64, ray.d.y as f64, ray.d.z as f64];
    let n = f.chunk_size as i64;
    let fo = [
        f.frame_origin[0] as i64,
        f.frame_origin[1] as i64,
        f.frame_origin[2] as i64,
    ];
    let lo = [
        f.grid[0] as i64 * n - fo[0],
        -fo[1],
        f.grid[1] as i64 * n - fo[2],
    ];
    let hi = [
        lo[0] + f.grid[2] as i64 * n,
        lo[1] + n,
        lo[2] + f.grid[3] as i64 * n,
    ];
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for i in 0..3 {
        if d[i] == 0.0 {
            if o[i] < lo[i] as f64 || o[i] > hi[i] as f64 {
                return None;
            }
        } else {
            let a = (lo[i] as f64 - o[i]) / d[i];
            let b = (hi[i] as f64 - o[i]) / d[i];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    if t0 > t1 {
        return None;
    }
    let mut cell = [0i64; 3];
    let mut step = [0i64; 3];
    let mut t_next = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    for i in 0..3 {
        let p = o[i] + d[i] * t0;
        cell[i] = (p.floor() as i64).clamp(lo[i], hi[i] - 1);
        if d[i] != 0.0 {
            step[i] = if d[i] > 0.0 { 1 } else { -1 };
            let edge = (cell[i] + (d[i] > 0.0) as i64) as f64;
            t_next[i] = (edge - o[i]) / d[i];
            t_delta[i] = 1.0 / d[i].abs();
        }
    }
    let iso = f.iso as f64;
    let mut t_in = t0;
    let bound = (hi[0] - lo[0]) + (hi[1] - lo[1]) + (hi[2] - lo[2]) + 8;
    for _ in 0..bound {
        let t_out = t_next[0].min(t_next[1]).min(t_next[2]).min(t1);
        if t_out > t_in {
            let mut c = [0.0f32; 8];
            let mut all = true;
            for (k, v) in c.iter_mut().enumerate() {
                let w = [
                    (fo[0] + cell[0] + (k & 1) as i64) as i32,
                    (fo[1] + cell[1] + ((k >> 1) & 1) as i64) as i32,
                    (fo[2] + cell[2] + (k >> 2) as i64) as i32,
                ];
                match world.sample(w) {
                    Some(s) => *v = s,
                    None => all = false,
                }
            }
            let inside = c.iter().filter(|&&v| v >= f.iso).count();
            if all && inside != 0 && inside != 8 {
                let at = |t: f64| {
                    [
                        o[0] + d[0] * t - cell[0] as f64,
                        o[1] + d[1] * t - cell[1] as f64,
                        o[2] + d[2] * t - cell[2] as f64,
                    ]
                };
                let (qa, qb) = (at(t_in), at(t_out));
                if let Some(s) = first_root_f64(&c, qa, qb, iso) {
                    if crossing_depth_f64(&c, qa, qb, iso) >= DEPTH_EPS {
                        return Some(t_in + (t_out - t_in) * s);
                    }
                }
            }
        }
        if t_out >= t1 {
            return None;
        }
        let a = if t_next[0] <= t_next[1] && t_next[0] <= t_next[2] {
            0
        } else if t_next[1] <= t_next[2] {
            1
        } else {
            2
        };
        cell[a] += step[a];
        if cell[a] < lo[a] || cell[a] >= hi[a] {
            return None;
        }
        t_in = t_next[a];
        t_next[a] += t_delta[a];
    }
    None
}

/// Oracle crossings of every pixel (`None` where the oracle finds none).
fn oracle_image(world: &World, f: &FrameUniform) -> Vec<Option<f64>> {
    (0..f.height)
        .flat_map(|y| (0..f.width).map(move |x| (x, y)))
        .map(|(x, y)| oracle_first_hit(world, f, x, y))
        .collect()
}

/// The f64 trilinear density at frame-relative point `p` (cells clamped into the world), or `None`
/// outside resident chunks.
fn field_f64(world: &World, f: &FrameUniform, p: [f64; 3]) -> Option<f64> {
    let n = f.chunk_size as i64;
    let mut cell = [0i64; 3];
    let mut fr = [0f64; 3];
    for i in 0..3 {
        let w = p[i] + f.frame_origin[i] as f64;
        let c = w.floor() as i64;
        let c = if i == 1 { c.clamp(0, n - 1) } else { c };
        cell[i] = c;
        fr[i] = w - c as f64;
    }
    let mut v = 0.0;
    for k in 0..8 {
        let o = [k & 1, (k >> 1) & 1, k >> 2];
        let s = world.sample([
            (cell[0] + o[0]) as i32,
            (cell[1] + o[1]) as i32,
            (cell[2] + o[2]) as i32,
        ])? as f64;
        let mut wgt = 1.0;
        for i in 0..3 {
            wgt *= if o[i] == 1 { fr[i] } else { 1.0 - fr[i] };
        }
        v += wgt * s;
    }
    Some(v)
}

/// Whether the f64 field along the primary ray of pixel `i` moves at least `DEPTH_EPS` away from
/// iso strictly between `ta` and `tb` (sampled every 0.01 voxel, at most 4096 points).
fn leaves_iso_band(world: &World, f: &FrameUniform, i: usize, ta: f64, tb: f64) -> bool {
    let ray = primary_ray(f, i as u32 % f.width, i as u32 / f.width);
    let steps = (((tb - ta) / 0.01).ceil() as usize).clamp(8, 4096);
    (1..steps).any(|j| {
        let t = ta + (tb - ta) * j as f64 / steps as f64;
        let p = [
            ray.o.x as f64 + ray.d.x as f64 * t,
            ray.o.y as f64 + ray.d.y as f64 * t,
            ray.o.z as f64 + ray.d.z as f64 * t,
        ];
        field_f64(world, f, p).is_some_and(|v| (v - f.iso as f64).abs() >= DEPTH_EPS)
    })
}

/// Pixels where a render misses the oracle's first crossing: no hit, or a hit so far beyond it
/// that the field leaves the iso band (±`DEPTH_EPS`) in between — so a root misplaced within the
/// band, as f32 must near a multiple root, is not a miss. Rays that ran out of steps are not
/// judged. Returns (crossings judged, missed).
fn oracle_misses(
    world: &World,
    f: &FrameUniform,
    oracle: &[Option<f64>],
    px: &[PixelOut],
) -> (usize, usize) {
    let mut missed = 0;
    let mut found = 0;
    for (i, (o, p)) in oracle.iter().zip(px).enumerate() {
        let Some(t) = *o else { continue };
        if p.steps >= f.max_steps {
            continue;
        }
        found += 1;
        let late = |tk: f64| tk > t + LATE_TOL * t.max(1.0) && leaves_iso_band(world, f, i, t, tk);
        let miss = if is_hit(p) {
            late(p.dist as f64)
        } else {
            late(t + 2.0)
        };
        if miss {
            missed += 1;
            if std::env::var_os("STAB_DEBUG").is_some() {
                let (x, y) = (i % f.width as usize, i / f.width as usize);
                println!("DEBUG miss pixel ({x}, {y}): oracle t {t}, {p:?}");
            }
        }
    }
    (found, missed)
}

/// Kernel against reference: the tolerance, the same-id distance bound and the step-count bound.
fn judge(reference: &[PixelOut], actual: &[PixelOut], tol: &Tolerance) -> (String, Option<String>) {
    let s = compare(reference, actual);
    let mut errs: Vec<String> = s.check(tol).err().into_iter().collect();
    let mut same = 0.0f64;
    let mut steps = 0;
    for (r, a) in reference.iter().zip(actual) {
        if is_hit(r) && r.chunk == a.chunk && r.voxel == a.voxel {
            same = same.max(((r.dist - a.dist).abs() / r.dist.abs().max(1.0)) as f64);
        }
        steps += (r.steps != a.steps) as usize;
    }
    if same > SAME_ID_MAX_REL_DIST {
        errs.push(format!("same-id relative distance {same:.3e}"));
    }
    if steps as f64 > tol.id_fraction * s.pixels as f64 {
        errs.push(format!("{steps} pixels with different step counts"));
    }
    let equal = reference
        .iter()
        .zip(actual)
        .filter(|(r, a)| bytemuck_eq(r, a))
        .count();
    let line = format!(
        "identical {equal}/{}, ids differ {}, max rel dist {:.1e} (same id {same:.1e}), colour max {} mean {:.3}, steps differ {steps}",
        s.pixels,
        s.hit_mismatch + s.voxel_mismatch,
        s.max_rel_dist,
        s.max_color,
        s.mean_color
    );
    (line, (!errs.is_empty()).then(|| errs.join("; ")))
}

/// Uploads `world` to GPU backend `name` and renders `frame`; `None` when the backend is absent
/// (skipped loudly by `isoterra_tests`, a failure with `ISOTERRA_REQUIRE_GPU=1`).
fn gpu_render(
    test: &str,
    name: &str,
    world: &World,
    frame: &FrameUniform,
    kernel: KernelConfig,
) -> Option<Result<Vec<PixelOut>, String>> {
    fn go(
        b: &mut dyn Backend,
        w: &World,
        f: &FrameUniform,
        k: KernelConfig,
    ) -> Result<Vec<PixelOut>, String> {
        b.upload_world(w).map_err(|e| e.to_string())?;
        b.render(f, k).map(|r| r.pixels).map_err(|e| e.to_string())
    }
    match name {
        "wgpu" => wgpu(test).map(|mut b| go(&mut *b, world, frame, kernel)),
        _ => ocl(test).map(|mut b| go(&mut *b, world, frame, kernel)),
    }
}

/// Renders one case with every method on every backend; returns the report lines and failures.
/// `renders` receives each (backend, method, pixels) for cases that compare renders further.
fn run_case(
    test: &str,
    c: &Case,
    renders: &mut Vec<(&'static str, Method, Vec<PixelOut>)>,
) -> (Vec<String>, Vec<String>) {
    let mut lines = Vec::new();
    let mut fails = Vec::new();
    for method in METHODS {
        let mut f = c.frame;
        f.method = method.code();
        f.neubauer_iters = method.iterations();
        let kernel = KernelConfig::Specialised {
            method,
            precision: c.world.desc.precision,
            features: c.features,
        };
        assert!(kernel.accepts(&f), "{}: frame and kernel disagree", c.name);
        let stem = format!("{} [{}]", c.name, method.label());
        let reference = render_reference(c.world, &f).expect("reference render");
        let oracle = oracle_image(c.world, &f);
        let hits = reference.iter().filter(|p| is_hit(p)).count();
        let ok = match c.expect {
            Expect::Hits(frac) => hits as f64 >= frac * reference.len() as f64,
            Expect::NoHits => hits == 0,
            Expect::Block => {
                let (lo, hi) = terrain_core::reference::traverse::world_box(&f);
                reference.iter().enumerate().all(|(i, p)| {
                    let ray = primary_ray(&f, i as u32 % f.width, i as u32 / f.width);
                    let (t0, t1, _) =
                        terrain_core::reference::traverse::ray_box_entry(ray.o, ray.d, lo, hi);
                    let enters = t0 <= t1 && t0 >= 0.0;
                    is_hit(p) == enters && (!enters || p.dist == t0)
                })
            }
            Expect::Any => true,
        };
        if !ok {
            fails.push(format!(
                "{stem}: reference has {hits}/{} hits, expected {:?}",
                reference.len(),
                c.expect
            ));
        }
        let mut results: Vec<(&'static str, Vec<PixelOut>)> = vec![("cpu", reference.clone())];
        let mut line = format!("{stem}: hits {hits}/{}", reference.len());
        for (name, tol) in [("wgpu", WGPU_VS_REFERENCE), ("ocl", OCL_VS_REFERENCE)] {
            let Some(r) = gpu_render(test, name, c.world, &f, kernel) else {
                continue;
            };
            let px = r.unwrap_or_else(|e| panic!("{stem}: {name}: {e}"));
            let (l, e) = judge(&reference, &px, &tol);
            line += &format!("\n    {name}: {l}");
            if let Some(e) = e {
                fails.push(format!("{stem}: {name} vs reference: {e}"));
            }
            results.push((name, px));
        }
        for (name, px) in &results {
            let (n, first) = faults(&f, px);
            if n > 0 {
                fails.push(format!("{stem}: {name}: {n} faulty pixels: {first:?}"));
            }
            let max = px.iter().map(|p| p.steps).max().unwrap_or(0);
            line += &format!("\n    {name}: max steps {max}/{}", f.max_steps);
            // Every method is measured against the oracle; only Exact promises to miss nothing.
            // (Linear/Neubauer "misses" include roots off by more than `LATE_TOL` outside the band.)
            let (found, missed) = oracle_misses(c.world, &f, &oracle, px);
            line += &format!(", oracle crossings {found}, missed {missed}");
            if missed > 0 && method == Method::Exact {
                fails.push(format!(
                    "{stem}: {name}: Exact missed {missed} of {found} oracle crossings"
                ));
            }
            renders.push((name, method, px.clone()));
        }
        lines.push(line);
    }
    (lines, fails)
}

/// Runs every case of a test and fails with every violation at once.
fn run_all(test: &str, cases: &[Case]) {
    let mut fails = Vec::new();
    for c in cases {
        let (lines, f) = run_case(test, c, &mut Vec::new());
        for l in lines {
            println!("{test}: {l}");
        }
        fails.extend(f);
    }
    assert!(fails.is_empty(), "{test}:\n{}", fails.join("\n"));
}

// ---------------------------------------------------------------------------------------------
// Cases

const T: f32 = 0.6;

#[test]
fn zero_and_negative_zero_directions() {
    let w = terrain();
    let b = box_world();
    let all = Features::default();
    let cube = Features {
        cube: true,
        ..Features::default()
    };
    let d = std::f32::consts::FRAC_1_SQRT_2;
    let cases = [
        case(
            "terrain +x",
            w,
            hand(
                w,
                all,
                [S, S],
                [0.5, 16.0, 32.0],
                [1.0, 0.0, 0.0],
                [0.0, 0.0, T],
                [0.0, T, 0.0],
            ),
            all,
            Expect::Hits(0.3),
        ),
        case(
            "terrain -z, -0.0 components",
            w,
            hand(
                w,
                all,
                [S, S],
                [32.0, 18.0, 63.5],
                [-0.0, -0.0, -1.0],
                [-T, 0.0, -0.0],
                [-0.0, T, 0.0],
            ),
            all,
            Expect::Hits(0.3),
        ),
        case(
            "terrain straight down, -0.0 basis",
            w,
            hand(
                w,
                all,
                [S, S],
                [20.5, 32.0, 40.5],
                [0.0, -1.0, -0.0],
                [-0.0, 0.0, 0.25],
                [0.25, -0.0, 0.0],
            ),
            all,
            Expect::Hits(0.9),
        ),
        case(
            "terrain straight up from below the world",
            w,
            hand(
                w,
                all,
                [S, S],
                [20.5, -4.0, 40.5],
                [-0.0, 1.0, 0.0],
                [0.25, 0.0, -0.0],
                [0.0, -0.0, 0.25],
            ),
            all,
            Expect::Hits(0.9),
        ),
        case(
            "box -x, cube normals, -0.0",
            b,
            hand(
                b,
                cube,
                [S, S],
                [31.5, 6.0, 16.0],
                [-1.0, -0.0, 0.0],
                [0.0, -0.0, -T],
                [-0.0, T, -0.0],
            ),
            cube,
            Expect::Hits(0.3),
        ),
        case(
            "box horizontal diagonal (x = z), zero y",
            b,
            hand(
                b,
                all,
                [S, S],
                [0.0, 6.0, 0.0],
                [d, 0.0, d],
                [d * T, -0.0, -d * T],
                [0.0, T, 0.0],
            ),
            all,
            Expect::Hits(0.3),
        ),
    ];
    run_all("zero_and_negative_zero_directions", &cases);
}

#[test]
fn rays_along_faces_edges_and_corners() {
    let b = box_world();
    let w = terrain();
    let f = no_water();
    let d3 = 0.577_350_26f32;
    let cases = [
        // Centre ray along the lattice edge y = 6, z = 16 (the chunk face z = 16).
        case(
            "lattice edge on a chunk face",
            b,
            hand(
                b,
                f,
                [S, S],
                [0.0, 6.0, 16.0],
                [1.0, 0.0, 0.0],
                [0.0, 0.0, T],
                [0.0, T, 0.0],
            ),
            f,
            Expect::Hits(0.3),
        ),
        // Centre ray along the box's surface edge (faces x = 4.5 and y = 9.5 meet), other rays
        // along the faces.
        case(
            "surface edge of the box",
            b,
            hand(
                b,
                f,
                [S, S],
                [4.5, 9.5, 0.0],
                [0.0, 0.0, 1.0],
                [-T, 0.0, 0.0],
                [0.0, T, 0.0],
            ),
            f,
            Expect::Hits(0.2),
        ),
        // In the plane of the box's top face: rays in y = 9.5 exactly.
        case(
            "in the plane of a surface face",
            b,
            hand(
                b,
                f,
                [S, S],
                [0.5, 9.5, 16.5],
                [1.0, 0.0, 0.0],
                [0.0, 0.0, T],
                [0.0, 0.0, 0.0],
            ),
            f,
            Expect::Any,
        ),
        // Through lattice corners: (1, −1, 1)/√3 from a lattice point.
        case(
            "box diagonal through corners",
            b,
            hand(
                b,
                f,
                [S, S],
                [0.0, 16.0, 0.0],
                [d3, -d3, d3],
                [T * 0.7, 0.0, -T * 0.7],
                [-T * 0.4, T * 0.8, -T * 0.4],
            ),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "terrain diagonal through chunk corner",
            w,
            hand(
                w,
                f,
                [S, S],
                [8.0, 32.0, 8.0],
                [d3, -d3, d3],
                [T * 0.7, 0.0, -T * 0.7],
                [-T * 0.4, T * 0.8, -T * 0.4],
            ),
            f,
            Expect::Hits(0.5),
        ),
        // Exactly through the chunk grid's corner (32, y, 32) on the face diagonal.
        case(
            "face diagonal through the chunk corner",
            w,
            hand(
                w,
                f,
                [S, S],
                [0.0, 20.0, 0.0],
                [0.707_106_77, 0.0, 0.707_106_77],
                [T * 0.7, 0.0, -T * 0.7],
                [0.0, T, 0.0],
            ),
            f,
            Expect::Hits(0.3),
        ),
    ];
    run_all("rays_along_faces_edges_and_corners", &cases);
}

#[test]
fn camera_on_chunk_voxel_and_world_boundaries() {
    let w = terrain();
    let f = Features::default();
    let c = |pos, yaw, pitch| cam_frame(w, f, camera(pos, yaw, pitch, 70.0), S, S);
    let cases = [
        case(
            "on the chunk corner",
            w,
            c([32.0, 30.0, 32.0], 30.0, -40.0),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "on a chunk face",
            w,
            c([32.0, 28.0, 40.5], 90.0, -35.0),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "on a voxel corner",
            w,
            c([17.0, 29.0, 45.0], 200.0, -30.0),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "on the world face looking in",
            w,
            c([0.0, 26.0, 20.5], 90.0, -25.0),
            f,
            Expect::Hits(0.3),
        ),
        case(
            "on the world face looking out",
            w,
            c([0.0, 26.0, 20.5], -90.0, -25.0),
            f,
            Expect::NoHits,
        ),
        case(
            "on the world's top corner",
            w,
            c([0.0, 32.0, 0.0], 45.0, -45.0),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "on the world's top face",
            w,
            c([40.0, 32.0, 24.0], 0.0, -89.9),
            f,
            Expect::Hits(0.9),
        ),
    ];
    run_all("camera_on_chunk_voxel_and_world_boundaries", &cases);
}

#[test]
fn camera_inside_solid() {
    let w = terrain();
    let b = box_world();
    let f = Features::default();
    let p = [21.5, 2.5, 37.5];
    assert!(
        w.sample([21, 2, 37]).unwrap() >= w.desc.iso,
        "the camera should stand in solid"
    );
    let cases = [
        case(
            "terrain, deep underground, looking across",
            w,
            cam_frame(w, f, camera(p, 60.0, 10.0, 70.0), S, S),
            f,
            Expect::Hits(0.4),
        ),
        case(
            "terrain, deep underground, looking up",
            w,
            cam_frame(w, f, camera(p, 0.0, 80.0, 70.0), S, S),
            f,
            Expect::Hits(0.9),
        ),
        case(
            "box interior, looking up through the top face",
            b,
            hand(
                b,
                f,
                [S, S],
                [12.5, 6.5, 16.5],
                [0.0, 1.0, 0.0],
                [T, 0.0, 0.0],
                [0.0, 0.0, T],
            ),
            f,
            Expect::Hits(0.9),
        ),
    ];
    run_all("camera_inside_solid", &cases);
}

#[test]
fn far_from_origin_renders_the_origin_picture() {
    let test = "far_from_origin_renders_the_origin_picture";
    let w = terrain();
    let n = w.chunk_size() as i32;
    // Bump and waves depend on world position by design (bump lattice, wave phase of
    // frame_origin mod 1024): off for the picture comparison, on in the plain reference cases.
    let plain = Features {
        bump: false,
        water: false,
        reflections: false,
        ..Features::default()
    };
    let all = Features::default();
    let cams = [
        camera([20.5, 27.25, 6.75], 20.0, -30.0, 60.0),
        camera([32.0, 26.0, 32.0], 225.0, -25.0, 60.0),
    ];
    let mut fails = Vec::new();
    for voxels in [100_000, 10_000_000] {
        let by = ChunkCoord {
            x: voxels / n,
            z: -voxels / n,
        };
        let far = shifted(w, by);
        for (k, cam) in cams.iter().enumerate() {
            for features in [plain, all] {
                let base = cam_frame(w, features, *cam, 48, 32);
                let mut moved = base;
                moved.frame_origin[0] += by.x * n;
                moved.frame_origin[2] += by.z * n;
                moved.grid[0] += by.x;
                moved.grid[1] += by.z;
                let name = format!("offset {voxels}, camera {k}, flags {:#x}", features.flags());
                let mut at_origin = Vec::new();
                let (_, f0) = run_case(
                    test,
                    &case(&name, w, base, features, Expect::Hits(0.3)),
                    &mut at_origin,
                );
                let mut far_away = Vec::new();
                let (lines, f1) = run_case(
                    test,
                    &case(&name, &far, moved, features, Expect::Hits(0.3)),
                    &mut far_away,
                );
                for l in lines {
                    println!("{test}: {l}");
                }
                fails.extend(f0);
                fails.extend(f1);
                if features == plain {
                    for ((be, m, a), (_, _, b)) in at_origin.iter().zip(&far_away) {
                        let same = a.iter().zip(b).filter(|(p, q)| bytemuck_eq(p, q)).count();
                        println!(
                            "{test}: {name} [{}] {be}: identical to the origin render {same}/{}",
                            m.label(),
                            a.len()
                        );
                        if same != a.len() {
                            fails.push(format!(
                                "{name} [{}] {be}: {} pixels differ from the same world at the origin",
                                m.label(),
                                a.len() - same
                            ));
                        }
                    }
                }
            }
        }
    }
    assert!(fails.is_empty(), "{test}:\n{}", fails.join("\n"));
}

#[test]
fn grazing_rays() {
    let b = box_world();
    let s = sheet_world();
    let w = terrain();
    let f = no_water();
    let cases = [
        // Floor surface at y = 3.5: the camera just above it, rays within ±0.3° of horizontal.
        case(
            "1e-3 above the floor, near-horizontal",
            b,
            hand(
                b,
                f,
                [S, S],
                [0.5, 3.501, 1.5],
                [0.0, 0.0, 1.0],
                [-T, 0.0, 0.0],
                [0.0, 0.005, 0.0],
            ),
            f,
            Expect::Hits(0.3),
        ),
        // Exactly in the iso plane of a linear field: g = 0 along whole rays.
        case(
            "exactly in the floor's iso plane",
            b,
            hand(
                b,
                f,
                [S, S],
                [0.5, 3.5, 1.5],
                [0.0, 0.0, 1.0],
                [-T, 0.0, 0.0],
                [0.0, 0.005, 0.0],
            ),
            f,
            Expect::Any,
        ),
        // 2^-10 above the top of the sheet y = 8 (surface 8.5), vertical components of 1e-8 (above
        // DIR_EPS), 1e-13 (below it) and a denormal; the rays meet the sheets x = 20, x + z = 24.
        case(
            "vertical components ~1e-8",
            s,
            hand(
                s,
                f,
                [S, S],
                [0.5, 8.500_976_562_5, 0.5],
                [0.0, 1e-8, 1.0],
                [-T, 0.0, 0.0],
                [0.0, 1e-9, 0.0],
            ),
            f,
            Expect::Any,
        ),
        case(
            "vertical components ~1e-13 (below DIR_EPS)",
            s,
            hand(
                s,
                f,
                [S, S],
                [0.5, 8.500_976_562_5, 0.5],
                [0.0, 1e-13, 1.0],
                [-T, 0.0, 0.0],
                [0.0, 1e-14, 0.0],
            ),
            f,
            Expect::Any,
        ),
        case(
            "vertical components denormal",
            s,
            hand(
                s,
                f,
                [S, S],
                [0.5, 8.500_976_562_5, 0.5],
                [0.0, 1e-40, 1.0],
                [-T, 0.0, 0.0],
                [0.0, 1e-41, 0.0],
            ),
            f,
            Expect::Any,
        ),
        case(
            "terrain at a grazing angle",
            w,
            cam_frame(w, f, camera([0.5, 24.0, 0.5], 45.0, -2.0, 8.0), 48, 32),
            f,
            Expect::Any,
        ),
    ];
    run_all("grazing_rays", &cases);
}

#[test]
fn tangent_cells_and_samples_at_iso() {
    let p = posts_world();
    let e = iso_exact_world();
    let f = no_water();
    let d = std::f32::consts::FRAC_1_SQRT_2;
    let cases = [
        // From outside the world along x + z = 31: the centre column touches iso exactly in every
        // cell it crosses, its neighbours cross twice within one cell (Linear misses those).
        case(
            "posts: tangent rays along x + z = 31",
            p,
            hand(
                p,
                f,
                [S, S],
                [-3.5, 8.0, 34.5],
                [d, 0.0, -d],
                [-0.02 * d, 0.0, -0.02 * d],
                [0.0, T, 0.0],
            ),
            f,
            Expect::Any,
        ),
        case(
            "posts: oblique view",
            p,
            cam_frame(p, f, camera([-4.5, 12.0, -3.5], 40.0, -20.0, 50.0), S, S),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "iso on the lattice plane y = 6, from above",
            e,
            cam_frame(e, f, camera([3.5, 14.0, 2.5], 30.0, -35.0, 70.0), S, S),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "iso on the lattice plane y = 6, straight down on lattice points",
            e,
            hand(
                e,
                f,
                [S, S],
                [4.0, 12.0, 4.0],
                [0.0, -1.0, 0.0],
                [0.5, 0.0, 0.0],
                [0.0, 0.0, 0.5],
            ),
            f,
            Expect::Hits(0.9),
        ),
        case(
            "zero-thickness sheet x = 10 at iso",
            e,
            hand(
                e,
                f,
                [S, S],
                [0.5, 10.0, 16.0],
                [1.0, 0.0, 0.0],
                [0.0, 0.0, T],
                [0.0, T, 0.0],
            ),
            f,
            Expect::Any,
        ),
    ];
    run_all("tangent_cells_and_samples_at_iso", &cases);
}

#[test]
fn iso_outside_the_data_range() {
    let mut above = terrain().clone();
    above.set_iso(1.5).unwrap();
    let mut below = terrain().clone();
    below.set_iso(-0.5).unwrap();
    let on = Features::default();
    let off = Features {
        occupancy: false,
        tight_box: false,
        ..Features::default()
    };
    let cam = camera([20.5, 40.0, 6.75], 20.0, -30.0, 60.0);
    let cases = [
        case(
            "iso 1.5, occupancy",
            &above,
            cam_frame(&above, on, cam, S, S),
            on,
            Expect::NoHits,
        ),
        case(
            "iso 1.5, no occupancy",
            &above,
            cam_frame(&above, off, cam, S, S),
            off,
            Expect::NoHits,
        ),
        case(
            "iso -0.5, occupancy",
            &below,
            cam_frame(&below, on, cam, S, S),
            on,
            Expect::Block,
        ),
        case(
            "iso -0.5, no occupancy",
            &below,
            cam_frame(&below, off, cam, S, S),
            off,
            Expect::Block,
        ),
    ];
    run_all("iso_outside_the_data_range", &cases);
}

#[test]
fn stiff_fields() {
    let f = no_water();
    let all = Features::default();
    let noise = noise_world(Precision::F32);
    let noise8 = noise_world(Precision::U8);
    let (b, s, c) = (box_world(), sheet_world(), checker_world());
    let view = |w: &World, feat| {
        cam_frame(
            w,
            feat,
            camera([-6.5, 22.0, -5.5], 42.0, -28.0, 55.0),
            48,
            32,
        )
    };
    let inside = |w: &World| cam_frame(w, f, camera([9.3, 7.7, 11.1], 33.0, 12.0, 80.0), S, S);
    let cases = [
        case("step box", b, view(b, all), all, Expect::Hits(0.3)),
        case("thin sheets", s, view(s, all), all, Expect::Hits(0.3)),
        case(
            "thin sheets edge-on",
            s,
            hand(
                s,
                f,
                [S, S],
                [0.5, 8.0, 0.5],
                [0.0, 0.0, 1.0],
                [-T, 0.0, 0.0],
                [0.0, T, 0.0],
            ),
            f,
            Expect::Any,
        ),
        case("Nyquist checkerboard", c, view(c, f), f, Expect::Hits(0.5)),
        case(
            "Nyquist checkerboard through cell centres",
            c,
            hand(
                c,
                f,
                [S, S],
                [0.5, 8.5, 0.5],
                [0.577_350_26, 0.0, 0.816_496_6],
                [T * 0.8, 0.0, -T * 0.57],
                [0.0, T, 0.0],
            ),
            f,
            Expect::Hits(0.9),
        ),
        case(
            "Nyquist checkerboard from inside",
            c,
            inside(c),
            f,
            Expect::Hits(0.9),
        ),
        case(
            "white noise f32",
            &noise,
            view(&noise, f),
            f,
            Expect::Hits(0.5),
        ),
        case(
            "white noise f32 from inside",
            &noise,
            inside(&noise),
            f,
            Expect::Hits(0.9),
        ),
        case(
            "white noise u8",
            &noise8,
            view(&noise8, f),
            f,
            Expect::Hits(0.5),
        ),
    ];
    run_all("stiff_fields", &cases);
}

#[test]
fn extreme_fields_of_view() {
    let w = terrain();
    let f = Features::default();
    let pos = [20.5, 30.0, 6.75];
    let c = |fov| cam_frame(w, f, camera(pos, 20.0, -30.0, fov), S, S);
    let mut zero = c(60.0);
    zero.cam_right = [0.0; 4];
    zero.cam_up = [0.0; 4];
    let cases = [
        case("fov 1e-4 degrees", w, c(1e-4), f, Expect::Hits(0.9)),
        case("fov 0.01 degrees", w, c(0.01), f, Expect::Hits(0.9)),
        case(
            "fov exactly 0 (all rays equal)",
            w,
            zero,
            f,
            Expect::Hits(0.9),
        ),
        case("fov 179 degrees", w, c(179.0), f, Expect::Hits(0.1)),
        case("fov 179.99 degrees", w, c(179.99), f, Expect::Hits(0.1)),
    ];
    run_all("extreme_fields_of_view", &cases);
}

#[test]
fn step_bound_is_respected() {
    let w = terrain();
    let f = Features::default();
    let cam = camera([0.5, 30.0, 0.5], 45.0, -12.0, 60.0);
    let mut cases = Vec::new();
    for max in [1, 7, 40] {
        let mut frame = cam_frame(w, f, cam, S, S);
        frame.max_steps = max;
        cases.push(case(&format!("max_steps {max}"), w, frame, f, Expect::Any));
    }
    run_all("step_bound_is_respected", &cases);
    // The bound must actually bind: with 1 step most rays give up before they reach the ground.
    let mut frame = cam_frame(w, f, cam, S, S);
    frame.max_steps = 1;
    let px = render_reference(w, &frame).unwrap();
    assert!(px.iter().all(|p| p.steps <= 1));
    assert!(
        px.iter().filter(|p| p.steps == 1 && !is_hit(p)).count() > px.len() / 2,
        "max_steps 1 should stop most rays"
    );
}

#[test]
fn one_by_one_image() {
    let w = terrain();
    let f = Features::default();
    let cases = [
        case(
            "1x1 looking down",
            w,
            cam_frame(w, f, camera([20.5, 30.0, 6.75], 20.0, -60.0, 60.0), 1, 1),
            f,
            Expect::Hits(1.0),
        ),
        case(
            "1x1 sky",
            w,
            cam_frame(w, f, camera([20.5, 30.0, 6.75], 20.0, 60.0, 60.0), 1, 1),
            f,
            Expect::NoHits,
        ),
        case(
            "1x1 straight down on a lattice point",
            w,
            hand(
                w,
                f,
                [1, 1],
                [32.0, 32.0, 32.0],
                [0.0, -1.0, 0.0],
                [0.5, 0.0, 0.0],
                [0.0, 0.0, 0.5],
            ),
            f,
            Expect::Hits(1.0),
        ),
    ];
    run_all("one_by_one_image", &cases);
}

/// 7680×4320 (33 M pixels) on a 1×1-chunk world of 8³ with the bare kernel (Linear, no shading):
/// the CPU reference renders the whole frame (every pixel checked); each GPU backend renders the
/// whole frame too where it can bind the 1 GiB output (lavapipe binds at most 128 MiB and refuses
/// with an error, which is checked to be an error and not a hang or a panic), and otherwise full
/// 7680-pixel rows of the frame, as 7680×1 frames whose forward vector is tilted to the row.
#[test]
fn uhd_8k_image() {
    let test = "uhd_8k_image";
    let w = world_from(8, [1, 1], O, Precision::F32, 0.5, |[x, y, z]| {
        let (dx, dy, dz) = (x - 4, y - 3, z - 4);
        (dx * dx + dy * dy + dz * dz <= 9) as u8 as f32
    });
    let f = bare();
    let (width, height) = (7680u32, 4320u32);
    let mut frame = cam_frame(
        &w,
        f,
        camera([4.0, 8.0, -12.0], 0.0, -15.0, 40.0),
        width,
        height,
    );
    frame.method = Method::Linear.code();
    frame.neubauer_iters = 0;
    let kernel = KernelConfig::Specialised {
        method: Method::Linear,
        precision: Precision::F32,
        features: f,
    };
    let t0 = std::time::Instant::now();
    let reference = render_reference(&w, &frame).unwrap();
    let cpu_s = t0.elapsed().as_secs_f64();
    let (n, first) = faults(&frame, &reference);
    assert_eq!(n, 0, "cpu 8K: {first:?}");
    let hits = reference.iter().filter(|p| is_hit(p)).count();
    let max = reference.iter().map(|p| p.steps).max().unwrap();
    println!(
        "{test}: cpu 7680x4320 in {cpu_s:.1} s: hits {hits}, max steps {max}/{}",
        frame.max_steps
    );
    assert!(
        hits > reference.len() / 20,
        "the ball should fill part of the frame"
    );
    // Rows of the frame as 7680×1 frames: v of row `py` folded into the forward vector.
    let rows = [0u32, 1, 1500, height / 2, 2600, height - 1];
    let row_frame = |py: u32| {
        let v = 1.0 - (2.0 * (py as f32 + 0.5)) / height as f32;
        let mut r = frame;
        r.height = 1;
        for i in 0..3 {
            r.cam_forward[i] = frame.cam_forward[i] + frame.cam_up[i] * v;
        }
        r
    };
    let mut fails = Vec::new();
    for (name, tol) in [("wgpu", WGPU_VS_REFERENCE), ("ocl", OCL_VS_REFERENCE)] {
        let t0 = std::time::Instant::now();
        let Some(full) = gpu_render(test, name, &w, &frame, kernel) else {
            continue;
        };
        match full {
            Ok(px) => {
                let (n, first) = faults(&frame, &px);
                if n > 0 {
                    fails.push(format!("{name} 8K: {n} faulty pixels: {first:?}"));
                }
                let (l, e) = judge(&reference, &px, &tol);
                println!(
                    "{test}: {name} full 7680x4320 in {:.1} s: {l}",
                    t0.elapsed().as_secs_f64()
                );
                fails.extend(e.map(|e| format!("{name} 8K: {e}")));
            }
            Err(e) => {
                println!(
                    "{test}: {name} cannot render 7680x4320 here ({e}); rows {rows:?} instead"
                );
                for &py in &rows {
                    let rf = row_frame(py);
                    let rref = render_reference(&w, &rf).unwrap();
                    match gpu_render(test, name, &w, &rf, kernel).expect("backend present") {
                        Ok(px) => {
                            let (n, first) = faults(&rf, &px);
                            if n > 0 {
                                fails.push(format!(
                                    "{name} 8K row {py}: {n} faulty pixels: {first:?}"
                                ));
                            }
                            let (l, e) = judge(&rref, &px, &tol);
                            let rh = rref.iter().filter(|p| is_hit(p)).count();
                            println!("{test}: {name} row {py}: hits {rh}, {l}");
                            fails.extend(e.map(|e| format!("{name} 8K row {py}: {e}")));
                        }
                        Err(e) => fails.push(format!("{name} 8K row {py}: {e}")),
                    }
                }
            }
        }
    }
    assert!(fails.is_empty(), "{test}:\n{}", fails.join("\n"));
}

#[test]
fn non_finite_densities_are_rejected() {
    let desc = WorldDesc {
        chunk_size: 4,
        precision: Precision::F32,
        iso: 0.5,
    };
    let s = 5usize;
    for (p, bad) in [
        (Precision::F32, f32::NAN),
        (Precision::F32, f32::INFINITY),
        (Precision::F32, f32::NEG_INFINITY),
        (Precision::F16, f32::NAN),
        (Precision::F16, f32::INFINITY),
    ] {
        let desc = WorldDesc {
            precision: p,
            ..desc
        };
        let mut samples = vec![0u32; words_for(p, s * s * s)];
        for i in 0..s * s * s {
            store_sample(p, &mut samples, i, (i % 2) as f32);
        }
        // Sample (1, 2, 3).
        store_sample(p, &mut samples, 1 + s * (2 + s * 3), bad);
        let coord = ChunkCoord { x: -3, z: 7 };
        let chunk = chunk_from_samples(&desc, coord, samples, None);
        let mut w = World::new(desc).unwrap();
        let e = w.try_insert_chunk(chunk.clone()).unwrap_err();
        assert!(
            matches!(
                e,
                WorldError::NotFinite {
                    x: -3,
                    z: 7,
                    sample: [1, 2, 3],
                    ..
                }
            ),
            "{p:?} {bad}: {e:?}"
        );
        let msg = e.to_string();
        assert!(msg.contains("(-3, 7)") && msg.contains("finite"), "{msg}");
        assert_eq!(w.chunk_count(), 0, "a rejected chunk must not be inserted");
        let panicked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let mut w = World::new(desc).unwrap();
            w.insert_chunk(chunk.clone());
        }));
        assert!(panicked.is_err(), "{p:?} {bad}: insert_chunk accepted it");
        let uniform = Chunk {
            coord,
            data: ChunkData::Uniform { value: bad },
        };
        assert!(
            w.try_insert_chunk(uniform).is_err(),
            "{p:?} {bad}: uniform chunk accepted"
        );
    }
    // u8/u16 storage cannot hold a non-finite value: encoding makes it finite.
    for p in [Precision::U8, Precision::U16] {
        let mut words = vec![0u32; 1];
        store_sample(p, &mut words, 0, f32::NAN);
        assert!(terrain_core::world::load_sample(p, &words, 0).is_finite());
    }
    // Edits: a NaN from a modify_box closure never lands in the world.
    let mut w = box_world().clone();
    let before = w.sample([3, 3, 3]);
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        w.modify_box([3, 3, 3], [3, 3, 3], |_, _| f32::NAN);
    }));
    assert!(r.is_err(), "modify_box stored a NaN");
    assert_eq!(w.sample([3, 3, 3]), before);
    // Finite worlds pass.
    let ok = chunk_from_samples(&desc, O, vec![0.25f32.to_bits(); s * s * s], None);
    World::new(desc).unwrap().try_insert_chunk(ok).unwrap();
    // Import: .npy volumes with NaN or Inf are rejected naming the index.
    let npy = |v: f32| {
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }          \n";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        for x in [0.0f32, v, 1.0, 0.5] {
            b.extend_from_slice(&x.to_le_bytes());
        }
        b
    };
    for v in [f32::NAN, f32::INFINITY] {
        let e = terrain_io::import::parse_npy(&npy(v), "v.npy").unwrap_err();
        assert!(
            matches!(&e, terrain_io::import::ImportError::NotFinite { index, .. } if index == &vec![0, 1]),
            "{e}"
        );
    }
    assert!(terrain_io::import::parse_npy(&npy(0.25), "v.npy").is_ok());
}

#[test]
fn world_files_with_non_finite_samples_never_load() {
    use terrain_io::worldfile::{save_chunks, WorldDoc, WorldSource};
    let desc = WorldDesc {
        chunk_size: 4,
        precision: Precision::F32,
        iso: 0.5,
    };
    let mut samples = vec![0.25f32.to_bits(); 125];
    samples[7] = f32::NAN.to_bits();
    let chunk = chunk_from_samples(&desc, O, samples, None);
    let path = std::env::temp_dir().join(format!(
        "isoterra-stability-nan-{}.isoterra",
        std::process::id()
    ));
    let source = WorldSource::Imported {
        from: "stability test".into(),
    };
    save_chunks(&path, &desc, &source, O, [1, 1], &[&chunk]).unwrap();
    let loaded = std::panic::catch_unwind(|| WorldDoc::load(&path));
    let _ = std::fs::remove_file(&path);
    // An error or a panic (`World::insert_chunk` refuses non-finite densities): never a world.
    match loaded {
        Ok(Ok(_)) => panic!("a world file holding a NaN sample loaded"),
        Ok(Err(e)) => println!("world file with NaN: error: {e}"),
        Err(p) => {
            let msg = p.downcast_ref::<String>().cloned().unwrap_or_default();
            println!("world file with NaN: panicked: {msg}");
            assert!(msg.contains("finite"), "{msg}");
        }
    }
}

/// The checks above can fail: poison, NaN and step overruns are seen, a nudged camera fails the
/// comparison, a shifted frame origin changes the picture, and the oracle sees Linear's misses of
/// double crossings.
#[test]
fn negative_controls() {
    let w = terrain();
    let f = Features::default();
    let frame = cam_frame(w, f, camera([20.5, 30.0, 6.75], 20.0, -30.0, 60.0), S, S);
    let good = render_reference(w, &frame).unwrap();
    assert_eq!(faults(&frame, &good).0, 0);
    let mut bad = good.clone();
    bad[5] = POISON;
    bad[6].dist = f32::NAN;
    bad[7].steps = frame.max_steps + 1;
    let first_hit = good.iter().position(is_hit).expect("terrain in view");
    assert!(first_hit > 7);
    bad[first_hit].chunk = NO_HIT;
    assert_eq!(faults(&frame, &bad).0, 4, "{:?}", faults(&frame, &bad).1);
    let mut nudged = frame;
    nudged.cam_pos[0] += 0.5;
    let other = render_reference(w, &nudged).unwrap();
    assert!(judge(&good, &other, &OCL_VS_REFERENCE).1.is_some());
    assert!(judge(&good, &other, &WGPU_VS_REFERENCE).1.is_some());
    // A frame origin one voxel off (the camera stays relative to it) is a different picture.
    let mut moved = frame;
    moved.frame_origin[2] += 1;
    let px = render_reference(w, &moved).unwrap();
    assert!(px.iter().zip(&good).any(|(a, b)| !bytemuck_eq(a, b)));
    // Linear misses the double crossings beside the tangent rays; the oracle must see that.
    let p = posts_world();
    let d = std::f32::consts::FRAC_1_SQRT_2;
    let mut tf = hand(
        p,
        no_water(),
        [S, S],
        [-3.5, 8.0, 34.5],
        [d, 0.0, -d],
        [-0.02 * d, 0.0, -0.02 * d],
        [0.0, T, 0.0],
    );
    tf.method = Method::Linear.code();
    tf.neubauer_iters = 0;
    let lin = render_reference(p, &tf).unwrap();
    let (found, missed) = oracle_misses(p, &tf, &oracle_image(p, &tf), &lin);
    println!(
        "negative_controls: Linear on tangent posts: {missed} of {found} oracle crossings missed"
    );
    assert!(missed > 0, "the oracle check should catch Linear's misses");
}
