//! `bench --sections queries` (issue 16): batched GPU queries, N per dispatch, kernel time from the
//! device's clock (wgpu timestamp queries, OpenCL event profiling), median of `--frames`
//! dispatches after `--warmup`.
//!
//! The world is the `overview` preset at the bench's `--chunks` / `--chunk-size`, made on each
//! backend's device (`Backend::generate_world_as`) once per `--query-worlds` entry (storage and
//! precision; default dense f32). Four batches of `--queries` queries each:
//! - `rays-down`: first-hit rays straight down from the top of the world at uniform x/z (what
//!   placing things on the ground asks);
//! - `rays-any`: any-hit rays of length 64 in uniform directions from the points 2 voxels above
//!   those hits (occlusion and line-of-sight tests);
//! - `sphere-casts`: balls of radius 1 resting 0.25 above those hits, each moved by a uniform
//!   direction times a speed up to 500 voxels/s over one 60 Hz step (the target row:
//!   100 000 casts in ≤ 1 ms on the H100);
//! - `sphere-casts-sorted`: the same casts in Morton order of their start points (what the order
//!   of a batch costs: neighbours in a warp read neighbouring samples).
//!
//! And on the CPU, whatever `--backends` says: the character controller (`collide::Walker::step`,
//! one thread) on the course of `terrain_core::collide::course`, at 60 Hz (four substeps a step)
//! and 240 Hz (one); µs per step, median of `--frames` walks of the course after one untimed walk
//! (issue 16's target: one step ≤ 20 µs).
//!
//! Timing lives here, never in tests.

use std::fmt::Write as _;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use terrain_core::backend::Backend;
use terrain_core::layout::{QueryIn, QUERY_HIT, QUERY_STARTED_INSIDE};
use terrain_core::packed::Storage;
use terrain_core::query::{query_setup, QueryRng};
use terrain_core::scene::Scene;
use terrain_core::Precision;

use crate::backends::BackendKind;
use crate::bench::{BenchArgs, BenchReport};

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct QueryRow {
    pub backend: String,
    /// `STORAGE-PRECISION` of the world (`--query-worlds`; rows before it: `dense-f32`).
    #[serde(default = "dense_f32")]
    pub world: String,
    /// rays-down, rays-any, sphere-casts.
    pub what: String,
    /// Queries per dispatch.
    pub queries: usize,
    pub gpu_ms_median: Option<f64>,
    pub gpu_ms_min: Option<f64>,
    /// A whole `query` call: upload, dispatch, read-back of the results.
    pub wall_ms_median: f64,
    /// Queries per second of kernel time (wall time where the device has no timer).
    pub queries_per_s: f64,
    /// Mean `QueryOut::steps` (ray traversal steps; overlap tests per sphere cast).
    pub mean_steps: f64,
    /// Fraction with `QUERY_HIT` (rays: a hit; spheres: a contact), and spheres that started
    /// overlapping.
    pub hit_fraction: f64,
    pub started_inside_fraction: f64,
}

/// One scene of the controller course at one caller rate (CPU, one thread).
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct ControllerRow {
    pub scene: String,
    /// `Walker::step` calls per second.
    pub hz: f64,
    /// Steps per walk of the course.
    pub steps: usize,
    pub substeps_per_step: f64,
    /// Median and fastest over the timed walks.
    pub us_per_step_median: f64,
    pub us_per_step_min: f64,
    pub us_per_substep_median: f64,
}

/// The controller rows: every course scene at 60 and 240 Hz.
pub fn run_controller(args: &BenchArgs, report: &mut BenchReport) {
    for course in terrain_core::collide::course::courses() {
        for hz in [60.0, 240.0] {
            let _ = terrain_core::collide::course::walk(&course, hz);
            let walks: Vec<_> = (0..args.frames.max(1))
                .map(|_| terrain_core::collide::course::walk(&course, hz))
                .collect();
            let mut per_step: Vec<f64> = walks.iter().map(|w| w.us_per_step()).collect();
            let mut per_sub: Vec<f64> = walks.iter().map(|w| w.us_per_substep()).collect();
            let row = ControllerRow {
                scene: course.name.into(),
                hz,
                steps: walks[0].steps,
                substeps_per_step: walks[0].substeps as f64 / walks[0].steps as f64,
                us_per_step_min: per_step.iter().copied().fold(f64::INFINITY, f64::min),
                us_per_step_median: median(&mut per_step),
                us_per_substep_median: median(&mut per_sub),
            };
            log::info!(
                "bench: cpu   controller {:12} {hz:3} Hz: {:.2} µs per step (min {:.2}), {:.2} µs per substep",
                row.scene,
                row.us_per_step_median,
                row.us_per_step_min,
                row.us_per_substep_median
            );
            report.controller.push(row);
        }
    }
}

use terrain_core::stats::median;

fn dense_f32() -> String {
    "dense-f32".into()
}

/// `--query-worlds`: `(label, storage, precision)` of each `STORAGE-PRECISION` entry.
fn query_worlds(list: &str) -> Result<Vec<(String, Storage, Precision)>> {
    list.split(',')
        .map(|w| {
            let w = w.trim();
            let (s, p) = w
                .split_once('-')
                .with_context(|| format!("--query-worlds: `{w}` is not STORAGE-PRECISION"))?;
            let storage = Storage::parse(s)
                .with_context(|| format!("--query-worlds: storage `{s}` is not dense or sparse"))?;
            let precision = Precision::parse(p)
                .with_context(|| format!("--query-worlds: precision `{p}` of `{w}`"))?;
            Ok((w.to_string(), storage, precision))
        })
        .collect()
}

pub fn run(args: &BenchArgs, backends: &[BackendKind], report: &mut BenchReport) -> Result<()> {
    let chunks = crate::parse_pair(&args.chunks, "--chunks")?;
    let worlds = query_worlds(&args.query_worlds)?;
    let n = args.queries;
    for &b in backends {
        let mut be = crate::backends::open(b, args.device.as_deref())?;
        for (label, storage, precision) in &worlds {
            let mut scene = Scene::load("overview")?;
            scene.set_world_size([chunks.0, chunks.1], args.chunk_size);
            scene.world.precision = *precision;
            scene.validate()?;
            let spec = scene.gen_spec();
            let t = Instant::now();
            be.generate_world_as(&spec, *storage)
                .with_context(|| format!("{b}: generating the queries world ({label})"))?;
            log::info!(
                "bench: {b}: queries world of {}x{} chunks ({label}) made in {:.1} s",
                chunks.0,
                chunks.1,
                t.elapsed().as_secs_f64()
            );
            run_batches(args, be.as_mut(), b, label, &spec, n, report)?;
        }
    }
    Ok(())
}

/// The four batches of the module doc on the world `be` holds (`spec`, labelled `world`).
fn run_batches(
    args: &BenchArgs,
    be: &mut dyn Backend,
    b: BackendKind,
    world: &str,
    spec: &terrain_core::resident::GenSpec,
    n: usize,
    report: &mut BenchReport,
) -> Result<()> {
    // The frame only carries traversal settings and the grid: a 1x1 frame of the preset.
    let (frame, kernel) = query_setup(spec);
    let (lo, hi) = terrain_core::reference::traverse::world_box(&frame);
    let mut rng = QueryRng(0x16);
    let down: Vec<QueryIn> = (0..n)
        .map(|_| {
            let o = [
                rng.range(lo.x + 1.0, hi.x - 1.0),
                hi.y - 0.5,
                rng.range(lo.z + 1.0, hi.z - 1.0),
            ];
            QueryIn::ray(o, [0.0, -1.0, 0.0], hi.y - lo.y, false)
        })
        .collect();
    let ground = be.query(&frame, kernel, &down)?.results;
    let surface: Vec<[f32; 3]> = down
        .iter()
        .zip(&ground)
        .map(|(q, o)| {
            if o.hit == QUERY_HIT {
                [o.pos[0], o.pos[1], o.pos[2]]
            } else {
                [q.origin[0], lo.y, q.origin[2]]
            }
        })
        .collect();
    let any: Vec<QueryIn> = surface
        .iter()
        .map(|p| QueryIn::ray([p[0], p[1] + 2.0, p[2]], rng.dir(), 64.0, true))
        .collect();
    let spheres: Vec<QueryIn> = surface
        .iter()
        .map(|p| {
            let d = glam::Vec3::from(rng.dir()) * (rng.range(0.0, 500.0) / 60.0);
            QueryIn::sphere([p[0], p[1] + 1.25, p[2]], 1.0, d.into())
        })
        .collect();
    let sorted = morton_sorted(&spheres, lo);
    for (what, batch) in [
        ("rays-down", &down),
        ("rays-any", &any),
        ("sphere-casts", &spheres),
        ("sphere-casts-sorted", &sorted),
    ] {
        for _ in 0..args.warmup {
            be.query(&frame, kernel, batch)?;
        }
        let (mut gpu, mut wall) = (Vec::new(), Vec::new());
        let mut last = Vec::new();
        for _ in 0..args.frames {
            let t = Instant::now();
            let r = be.query(&frame, kernel, batch)?;
            wall.push(t.elapsed().as_secs_f64() * 1e3);
            gpu.extend(r.gpu_ms);
            last = r.results;
        }
        let gmin = gpu.iter().copied().reduce(f64::min);
        let gmed = (gpu.len() == args.frames).then(|| median(&mut gpu));
        let wmed = median(&mut wall);
        let count = |c: u32| last.iter().filter(|o| o.hit == c).count() as f64 / n as f64;
        let row = QueryRow {
            backend: b.to_string(),
            world: world.into(),
            what: what.into(),
            queries: n,
            gpu_ms_median: gmed,
            gpu_ms_min: gmin,
            wall_ms_median: wmed,
            queries_per_s: n as f64 / (gmed.unwrap_or(wmed) * 1e-3),
            mean_steps: last.iter().map(|o| o.steps as f64).sum::<f64>() / n as f64,
            hit_fraction: count(QUERY_HIT),
            started_inside_fraction: count(QUERY_STARTED_INSIDE),
        };
        log::info!(
                "bench: {b:5} queries {world} {what:12} x{n}: {} ms kernel, {:.3} ms wall, {:.1} M/s, {:.1} steps, {:.1} % hit",
                row.gpu_ms_median.map(|v| format!("{v:.3}")).unwrap_or("–".into()),
                wmed,
                row.queries_per_s / 1e6,
                row.mean_steps,
                100.0 * row.hit_fraction
            );
        report.queries.push(row);
    }
    Ok(())
}

/// `batch` in Morton (Z-) order of the queries' start points, voxel by voxel from `lo`: queries
/// next to each other in the batch start next to each other in the world, as a particle system that
/// keeps its particles sorted submits them (the same casts as the unsorted batch, so the two rows
/// show what the order of a batch costs).
fn morton_sorted(batch: &[QueryIn], lo: glam::Vec3) -> Vec<QueryIn> {
    let spread = |v: f32| -> u64 {
        let v = (v.max(0.0) as u64).min(0xFFFF);
        (0..16).fold(0u64, |k, b| k | (((v >> b) & 1) << (3 * b)))
    };
    let key = |q: &QueryIn| {
        spread(q.origin[0] - lo.x)
            | spread(q.origin[1] - lo.y) << 1
            | spread(q.origin[2] - lo.z) << 2
    };
    let mut out = batch.to_vec();
    out.sort_by_key(key);
    out
}

/// The markdown section of the query and controller rows (empty when there are none).
pub fn markdown(rows: &[QueryRow], controller: &[ControllerRow]) -> String {
    let mut s = String::new();
    if rows.is_empty() && controller.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "\n## Batched queries (issue 16) — N per dispatch, kernel ms\n\n\
         `rays-down`: first-hit rays from the top of the world; `rays-any`: any-hit rays of 64 voxels\n\
         in random directions from 2 voxels above the ground; `sphere-casts`: balls of radius 1 resting\n\
         on the ground moved by up to 500 voxels/s over a 60 Hz step (target: 100 000 in ≤ 1 ms on the\n\
         H100); `sphere-casts-sorted`: the same casts in Morton order of their starts. Kernel time\n\
         from the device's clock; wall: upload, dispatch and read-back of the results.\n\
         World: the overview preset's world stored as named (`--query-worlds`). Steps: traversal steps per\n\
         ray, overlap tests per sphere cast.\n\n\
         | backend | world | batch | N | kernel ms | wall ms | M queries/s | steps | hit | started inside |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.3} | {:.2} | {:.1} | {:.1} % | {:.1} % |",
            r.backend,
            r.world,
            r.what,
            r.queries,
            r.gpu_ms_median
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "–".into()),
            r.wall_ms_median,
            r.queries_per_s / 1e6,
            r.mean_steps,
            100.0 * r.hit_fraction,
            100.0 * r.started_inside_fraction
        );
    }
    if !controller.is_empty() {
        let _ = writeln!(
            s,
            "\n### Controller step on the CPU (`collide::Walker::step`, one thread)\n\n\
             The course of `collide::course`: a walker walking circles and jumping for 20 s of simulated\n\
             time; median of the timed walks (target: one step ≤ 20 µs).\n\n\
             | scene | caller Hz | substeps per step | µs per step | min µs | µs per substep |\n|---|---|---|---|---|---|"
        );
        for r in controller {
            let figures = [
                r.substeps_per_step,
                r.us_per_step_median,
                r.us_per_step_min,
                r.us_per_substep_median,
            ]
            .map(|v| format!("{v:.2}"));
            let _ = writeln!(s, "| {} | {} | {} |", r.scene, r.hz, figures.join(" | "));
        }
    }
    s
}
