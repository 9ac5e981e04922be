//! `isoterra bench`: the thesis scenes per backend, timed on the device, written as JSON and as a
//! markdown table (`docs/BENCHMARKS.md`) with device, driver and date.
//!
//! What is measured (per backend, one process, one world per scene):
//! - Table 6.2 analogue: each scene × resolution × {none, tight box, bit check, both} with all
//!   effects on (Phong, shadows, triplanar, bump, water, reflections), kernel time from the device's
//!   own clock (wgpu timestamp queries, OpenCL event profiling) — median of `--frames` frames after
//!   `--warmup` frames. FPS = 1000 / median kernel ms (the ray casting alone, as in the thesis);
//!   the wall-clock time of a whole `render` call (upload of the uniform, dispatch, read-back of the
//!   32-byte-per-pixel `PixelOut` buffer) is reported next to it.
//! - Specialisation (issue 7): a scene without water and shadows, its specialised kernel against the
//!   generic all-features kernel with those features off at run time.
//! - Memory: device bytes the backend holds, and the world's sample storage with and without
//!   uniform-chunk elision.
//! - GPU generation per 129³ chunk and one brush edit (kernel + re-upload of the touched chunks).
//! - Batched queries: `--queries` rays or sphere casts per dispatch (`bench_query`).
//!
//! Timing lives here, never in tests.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use terrain_core::backend::Backend;
use terrain_core::compare::StepStats;
use terrain_core::config::{Features, KernelConfig, Precision};
use terrain_core::layout::NO_HIT;
use terrain_core::scene::Scene;
use terrain_core::world::{words_for, World};

use crate::backends::BackendKind;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// JSON output. The default is in the ignored `out/` folder (created if missing).
    #[arg(long, default_value = DEFAULT_OUT)]
    pub out: PathBuf,
    /// Markdown report; none unless given (`--md docs/BENCHMARKS.md` refreshes the committed one).
    #[arg(long)]
    pub md: Option<PathBuf>,
    /// Backends, comma separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "wgpu,ocl")]
    pub backends: Vec<BackendKind>,
    /// Scenes, comma separated.
    #[arg(long, default_value = "close-up,birds-eye,overview")]
    pub scenes: String,
    /// Resolutions, comma separated WxH.
    #[arg(long, default_value = "768x768,1920x1080,3840x2160")]
    pub sizes: String,
    /// World size in chunks, WxD (the thesis' world: 12x12 chunks of 128^3 voxels; smaller
    /// worlds such as 4x4 with --chunk-size 32 make a quick run).
    #[arg(long, default_value = "12x12")]
    pub chunks: String,
    /// Voxels per chunk edge.
    #[arg(long, default_value_t = 128)]
    pub chunk_size: u32,
    /// `render` section: the walk variants to time, comma separated (none, tight-box, bit-check,
    /// both, bricks; default all five).
    #[arg(long, default_value = "none,tight-box,bit-check,both,bricks")]
    pub variants: String,
    /// `render` section: only the variant rows, without the specialisation, light and sparse rows
    /// (a quick A/B of builds on a card lent for minutes).
    #[arg(long)]
    pub variants_only: bool,
    /// Timed frames per configuration (median reported).
    #[arg(long, default_value_t = 15)]
    pub frames: usize,
    /// Untimed frames first.
    #[arg(long, default_value_t = 3)]
    pub warmup: usize,
    #[arg(long, help = crate::backends::DEVICE_HELP)]
    pub device: Option<String>,
    /// Do not run: re-render the markdown (`--md`) from an earlier run's JSON.
    #[arg(long)]
    pub from_json: Option<PathBuf>,
    /// Sections to run, comma separated: `render` (thesis tables, specialisation, light, sparse
    /// storage, memory), `compute` (generation, brush), `interactive` (presented frames, first
    /// frame, strokes), `queries` (batched ray and sphere queries), `sparse` (dense and sparse
    /// samples of --sparse-worlds; not in the default), `flight` (a streamed flight, --flight-*;
    /// not in the default).
    #[arg(long, default_value = "render,compute,interactive,queries")]
    pub sections: String,
    /// Queries per dispatch in the queries section.
    #[arg(long, default_value_t = 100_000)]
    pub queries: usize,
    /// Worlds of the queries section, each `STORAGE-PRECISION` (storage `dense` or `sparse`,
    /// precision `f32`, `f16`, `u16` or `u8`): the overview preset's world stored that way.
    #[arg(long, default_value = "dense-f32")]
    pub query_worlds: String,
    /// Presented frames per size in the interactive section (median and p99 reported).
    #[arg(long, default_value_t = 200)]
    pub interactive_frames: usize,
    /// Brush strokes timed in the interactive section.
    #[arg(long, default_value_t = 20)]
    pub strokes: usize,
    /// Process launches timed for "launch to first frame".
    #[arg(long, default_value_t = 3)]
    pub launches: usize,
    /// Merge the rows of an earlier run's JSON that this run does not produce (sections not run).
    #[arg(long)]
    pub merge_json: Option<PathBuf>,
    /// World sizes of the `sparse` section, comma separated WxD (chunks of --chunk-size).
    #[arg(long, default_value = "12x12,32x32,64x64")]
    pub sparse_worlds: String,
    /// Sample precisions of the `sparse` section, comma separated (f32, f16, u16, u8): every world
    /// size at each (the 3 GiB at 64×64 needs fewer bytes a sample than f32).
    #[arg(long, default_value = "f32,u8")]
    pub sparse_precisions: String,
    /// Samples (MiB) one strip of the `sparse` section may take on the device densely.
    #[arg(long, default_value_t = 4096)]
    pub strip_mib: u64,
    /// `flight` section: simulated seconds of the streamed flight.
    #[arg(long, default_value_t = 300.0)]
    pub flight_seconds: f64,
    /// `flight` section: frames per simulated second.
    #[arg(long, default_value_t = 60.0)]
    pub flight_hz: f64,
    /// `flight` section: camera speed in voxels per second.
    #[arg(long, default_value_t = 256.0)]
    pub flight_speed: f64,
    /// `flight` section: frame size WxH.
    #[arg(long, default_value = "1920x1080")]
    pub flight_size: String,
    /// `flight` section: frames compared against a dense render of the same chunks.
    #[arg(long, default_value_t = 10)]
    pub flight_checks: usize,
    /// `flight` section: window radius in chunks (the window is 2r + 1 chunks a side).
    #[arg(long, default_value_t = 6)]
    pub stream_radius: u32,
    /// `flight` section: chunks made per frame at most.
    #[arg(long, default_value_t = 8)]
    pub stream_budget: usize,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct DeviceRow {
    pub backend: String,
    pub device: String,
    pub driver: String,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct RenderRow {
    pub backend: String,
    pub scene: String,
    pub width: u32,
    pub height: u32,
    /// none, tight-box, bit-check, both.
    pub variant: String,
    pub gpu_ms_median: Option<f64>,
    pub gpu_ms_min: Option<f64>,
    pub wall_ms_median: f64,
    /// 1000 / gpu_ms_median (or wall-clock where the device has no timer).
    pub fps: f64,
    /// Primary rays per second of kernel time.
    pub rays_per_s: f64,
    pub hit_fraction: f64,
    /// Traversal steps (cell visits + brick skips) per primary ray: mean and max over the frame.
    pub mean_steps: f64,
    #[serde(default)]
    pub max_steps: u32,
    /// Steps per shadow ray and per reflected ray (means over the rays traced), and the rays per
    /// pixel of each kind.
    #[serde(default)]
    pub mean_shadow_steps: f64,
    #[serde(default)]
    pub max_shadow_steps: u32,
    #[serde(default)]
    pub mean_reflect_steps: f64,
    #[serde(default)]
    pub max_reflect_steps: u32,
    #[serde(default)]
    pub shadow_rays_per_pixel: f64,
    #[serde(default)]
    pub reflect_rays_per_pixel: f64,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct SpecRow {
    pub backend: String,
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub specialised_ms: Option<f64>,
    pub generic_ms: Option<f64>,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct MemoryRow {
    pub backend: String,
    pub scene: String,
    pub device_bytes: Option<u64>,
    pub chunks: usize,
    pub dense_chunks: usize,
    pub samples_bytes_elided: usize,
    pub samples_bytes_without_elision: usize,
    pub occupancy_bytes: usize,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct ComputeRow {
    pub backend: String,
    /// generate-chunk, brush-kernel, brush-upload.
    pub what: String,
    pub detail: String,
    pub gpu_ms: Option<f64>,
    pub wall_ms: f64,
}

#[derive(Serialize, Deserialize, Clone, Debug, Default)]
pub struct BenchReport {
    pub date: String,
    pub command: String,
    pub chunks: [u32; 2],
    pub chunk_size: u32,
    pub devices: Vec<DeviceRow>,
    pub render: Vec<RenderRow>,
    pub specialisation: Vec<SpecRow>,
    pub memory: Vec<MemoryRow>,
    pub compute: Vec<ComputeRow>,
    /// Presented frames, first frame, strokes (issue 11).
    #[serde(default)]
    pub interactive: Vec<crate::bench_interactive::InteractiveRow>,
    /// Ambient occlusion and soft shadows (issue 15).
    #[serde(default)]
    pub light: Vec<crate::bench_light::LightRow>,
    /// Sparse storage against dense (issue 13).
    #[serde(default)]
    pub sparse: Vec<crate::bench_sparse::SparseRow>,
    /// Sparse storage by world size (issue 13, `--sections sparse`).
    #[serde(default)]
    pub sparse_worlds: Vec<crate::bench_sparse::SparseWorldRow>,
    /// Batched ray and sphere queries (issue 16).
    #[serde(default)]
    pub queries: Vec<crate::bench_query::QueryRow>,
    /// The character controller's step on the CPU (issue 16, with the queries).
    #[serde(default)]
    pub controller: Vec<crate::bench_query::ControllerRow>,
    /// The streamed flight (issue 13, `--sections flight`).
    #[serde(default)]
    pub flight: Vec<crate::bench_stream::FlightRow>,
    pub notes: Vec<String>,
}

/// The four columns of thesis Table 6.2.
/// (name, occupancy bits, tight box, brick skipping): the thesis' four columns, then ours.
pub const VARIANTS: [(&str, bool, bool, bool); 5] = [
    ("none", false, false, false),
    ("tight-box", false, true, false),
    ("bit-check", true, false, false),
    ("both", true, true, false),
    ("bricks", true, true, true),
];

/// Thesis Table 6.2 (GTX 670, 768×768, FPS): none / tight box / bit check / both.
pub const THESIS_FPS: [(&str, [f64; 4]); 3] = [
    ("close-up", [94.0, 94.0, 113.0, 113.0]),
    ("birds-eye", [49.0, 55.0, 55.0, 56.0]),
    ("overview", [16.0, 22.0, 29.0, 30.0]),
];

use terrain_core::stats::median;

/// Where the JSON goes unless `--out` says otherwise: the ignored `out/` folder.
pub const DEFAULT_OUT: &str = "out/bench.json";

pub fn parse_list(s: &str) -> Vec<String> {
    s.split(',')
        .map(|x| x.trim().to_string())
        .filter(|x| !x.is_empty())
        .collect()
}

/// Times `frames` renders after `warmup`; returns (gpu median, gpu min, wall median, last frame).
pub fn time_frames(
    be: &mut dyn Backend,
    frame: &terrain_core::FrameUniform,
    kernel: KernelConfig,
    warmup: usize,
    frames: usize,
) -> Result<(
    Option<f64>,
    Option<f64>,
    f64,
    terrain_core::backend::RenderedFrame,
)> {
    let mut last = None;
    for _ in 0..warmup {
        last = Some(be.render(frame, kernel)?);
    }
    let mut gpu = Vec::new();
    let mut wall = Vec::new();
    for _ in 0..frames.max(1) {
        let t = Instant::now();
        let r = be.render(frame, kernel)?;
        wall.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(g) = r.gpu_ms {
            gpu.push(g);
        }
        last = Some(r);
    }
    let gmin = gpu.iter().copied().reduce(f64::min);
    let gmed = if gpu.is_empty() {
        None
    } else {
        Some(median(&mut gpu))
    };
    Ok((
        gmed,
        gmin,
        median(&mut wall),
        last.expect("at least one frame"),
    ))
}

fn all_effects(mut f: Features, occupancy: bool, tight: bool, bricks: bool) -> Features {
    f.phong = true;
    f.shadows = true;
    f.triplanar = true;
    f.bump = true;
    f.water = true;
    f.reflections = true;
    f.cube = false;
    f.occupancy = occupancy;
    f.tight_box = tight;
    f.bricks = bricks;
    f
}

pub fn memory_row(backend: &str, scene: &str, be: &dyn Backend, world: &World) -> MemoryRow {
    let (samples, occ) = world.storage_bytes();
    let n = world.samples_per_edge();
    let per_chunk = words_for(world.desc.precision, n * n * n) * 4;
    let dense = world
        .chunks()
        .filter(|c| matches!(c.data, terrain_core::world::ChunkData::Dense { .. }))
        .count();
    MemoryRow {
        backend: backend.into(),
        scene: scene.into(),
        device_bytes: be.gpu_memory_bytes(),
        chunks: world.chunk_count(),
        dense_chunks: dense,
        samples_bytes_elided: samples,
        samples_bytes_without_elision: per_chunk * world.chunk_count(),
        occupancy_bytes: occ,
    }
}

pub fn run(args: &BenchArgs, command: String) -> Result<BenchReport> {
    let backends = &args.backends;
    let scenes = parse_list(&args.scenes);
    let sizes: Vec<(u32, u32)> = parse_list(&args.sizes)
        .iter()
        .map(|s| crate::parse_size(s, "--sizes"))
        .collect::<Result<_>>()?;
    let chunks = crate::parse_pair(&args.chunks, "--chunks")?;
    let variants: Vec<(&str, bool, bool, bool)> = parse_list(&args.variants)
        .iter()
        .map(|v| {
            VARIANTS
                .iter()
                .find(|x| x.0 == v.as_str())
                .copied()
                .with_context(|| {
                    format!("--variants: `{v}` is not none, tight-box, bit-check, both or bricks")
                })
        })
        .collect::<Result<_>>()?;
    crate::check_count(args.frames, "--frames")?;
    crate::check_count(args.interactive_frames, "--interactive-frames")?;
    if args.out == std::path::Path::new(DEFAULT_OUT) {
        std::fs::create_dir_all("out").context("creating out/ for the results")?;
    }
    crate::check_out_path(&args.out, &[], "--out")?;
    if let Some(md) = &args.md {
        crate::check_out_path(md, &[], "--md")?;
    }
    if backends.is_empty() || scenes.is_empty() || sizes.is_empty() {
        bail!("bench: --backends, --scenes and --sizes must each name at least one item");
    }
    let mut report = BenchReport {
        date: crate::today(),
        command,
        chunks: [chunks.0, chunks.1],
        chunk_size: args.chunk_size,
        ..Default::default()
    };
    let sections = parse_list(&args.sections);
    for s in &sections {
        if ![
            "render",
            "compute",
            "interactive",
            "queries",
            "sparse",
            "flight",
        ]
        .contains(&s.as_str())
        {
            bail!("bench: unknown section `{s}` (render, compute, interactive, queries, sparse, flight)");
        }
    }
    let run_render = sections.iter().any(|s| s == "render");
    // Launch to first frame first, while this process holds no device (`bench_interactive::launch_rows`).
    let launches = if sections.iter().any(|s| s == "interactive") {
        crate::bench_interactive::launch_rows(args, backends)?
    } else {
        Vec::new()
    };
    let mut bes: Vec<(BackendKind, Box<dyn Backend>)> = Vec::new();
    for &b in backends {
        let be = crate::backends::open(b, args.device.as_deref())?;
        let info = be.info();
        log::info!("bench: backend {b}: {} ({})", info.device, info.driver);
        report.devices.push(DeviceRow {
            backend: b.to_string(),
            device: info.device,
            driver: info.driver,
        });
        bes.push((b, be));
    }
    let mut cached: Option<(terrain_core::scene::WorldSpec, std::sync::Arc<World>)> = None;
    for name in scenes.iter().filter(|_| run_render) {
        let mut scene = Scene::load(name)?;
        scene.set_world_size([chunks.0, chunks.1], args.chunk_size);
        scene.validate()?;
        let t = Instant::now();
        // Presets share their world spec: generate once, reuse for the next scene.
        let world = match &cached {
            Some((spec, w)) if *spec == scene.world => std::sync::Arc::clone(w),
            _ => {
                let total = (chunks.0 * chunks.1) as usize;
                std::sync::Arc::new(crate::progress::counted(
                    format!("bench: generating {total} chunks for {name}"),
                    total,
                    |done| scene.build_world_with_progress(done),
                )?)
            }
        };
        cached = Some((scene.world.clone(), std::sync::Arc::clone(&world)));
        let world: &World = &world;
        log::info!(
            "bench: scene {name}: world of {} chunks ready (generated on the CPU or reused) in {:.1} s",
            world.chunk_count(),
            t.elapsed().as_secs_f64()
        );
        let extra = usize::from(!args.variants_only);
        let configs = (bes.len() * sizes.len() * (variants.len() + extra)) as u64;
        let mut progress = crate::progress::Progress::new(format!("bench: scene {name}"), configs);
        let mut configs_done = 0;
        for (bname, be) in bes.iter_mut() {
            be.upload_world(world)
                .with_context(|| format!("{bname}: uploading the {name} world"))?;
            report
                .memory
                .push(memory_row(bname.name(), name, be.as_ref(), world));
            for &(w, h) in &sizes {
                let frame0 = scene.frame(world, w, h);
                for &(variant, occ, tight, bricks) in &variants {
                    let mut s = scene.clone();
                    s.render.features = all_effects(s.render.features, occ, tight, bricks);
                    let frame = s.frame(world, w, h);
                    let _ = frame0;
                    let (gmed, gmin, wall, last) = time_frames(
                        be.as_mut(),
                        &frame,
                        s.kernel_config(),
                        args.warmup,
                        args.frames,
                    )
                    .with_context(|| format!("{bname}: {name} {w}x{h} {variant}"))?;
                    let ms = gmed.unwrap_or(wall);
                    let hits = last.pixels.iter().filter(|p| p.chunk != NO_HIT).count();
                    let st = StepStats::of(&last.pixels);
                    let row = RenderRow {
                        backend: bname.to_string(),
                        scene: name.clone(),
                        width: w,
                        height: h,
                        variant: variant.into(),
                        gpu_ms_median: gmed,
                        gpu_ms_min: gmin,
                        wall_ms_median: wall,
                        fps: 1000.0 / ms,
                        rays_per_s: (w as f64 * h as f64) / (ms * 1e-3),
                        hit_fraction: hits as f64 / last.pixels.len() as f64,
                        mean_steps: st.mean,
                        max_steps: st.max,
                        mean_shadow_steps: st.shadow_mean,
                        max_shadow_steps: st.shadow_max,
                        mean_reflect_steps: st.reflect_mean,
                        max_reflect_steps: st.reflect_max,
                        shadow_rays_per_pixel: st.shadow_rays,
                        reflect_rays_per_pixel: st.reflect_rays,
                    };
                    log::info!(
                        "bench: {bname:5} {name:10} {w}x{h} {variant:9}: {:8.3} ms kernel ({:7.1} FPS), {:8.2} ms wall, steps/ray {:.1} primary, {:.1} shadow, {:.1} reflected",
                        ms, row.fps, wall, st.mean, st.shadow_mean, st.reflect_mean
                    );
                    report.render.push(row);
                    configs_done += 1;
                    progress.set(configs_done);
                }
                if args.variants_only {
                    continue;
                }
                // Specialisation: no water, no shadows (and so no reflections).
                let mut s = scene.clone();
                s.render.features = all_effects(s.render.features, true, true, true);
                s.render.features.water = false;
                s.render.features.reflections = false;
                s.render.features.shadows = false;
                let frame = s.frame(world, w, h);
                let (spec, _, spec_wall, _) = time_frames(
                    be.as_mut(),
                    &frame,
                    s.kernel_config(),
                    args.warmup,
                    args.frames,
                )?;
                let generic = KernelConfig::Generic {
                    precision: s.world.precision,
                };
                let (gen, _, gen_wall, _) =
                    time_frames(be.as_mut(), &frame, generic, args.warmup, args.frames)?;
                log::info!(
                    "bench: {bname:5} {name:10} {w}x{h} no water/shadows: specialised {:.3} ms, generic {:.3} ms",
                    spec.unwrap_or(spec_wall),
                    gen.unwrap_or(gen_wall)
                );
                configs_done += 1;
                progress.set(configs_done);
                report.specialisation.push(SpecRow {
                    backend: bname.to_string(),
                    scene: name.clone(),
                    width: w,
                    height: h,
                    specialised_ms: Some(spec.unwrap_or(spec_wall)),
                    generic_ms: Some(gen.unwrap_or(gen_wall)),
                });
                let light = crate::bench_light::rows(
                    be.as_mut(),
                    bname.name(),
                    name,
                    &scene,
                    world,
                    (w, h),
                    args.warmup,
                    args.frames,
                )
                .with_context(|| format!("{bname}: {name} {w}x{h} light"))?;
                report.light.push(light);
            }
            if args.variants_only {
                continue;
            }
            let mut bricks = scene.clone();
            bricks.render.features = all_effects(bricks.render.features, true, true, true);
            let sparse = crate::bench_sparse::rows(
                be.as_mut(),
                bname.name(),
                name,
                &bricks,
                world,
                &sizes,
                args.warmup,
                args.frames,
            )
            .with_context(|| format!("{bname}: {name} sparse storage"))?;
            report.sparse.push(sparse);
        }
        progress.finish();
    }
    if sections.iter().any(|s| s == "sparse") {
        let worlds: Vec<(u32, u32)> = parse_list(&args.sparse_worlds)
            .iter()
            .map(|s| crate::parse_pair(s, "--sparse-worlds"))
            .collect::<Result<_>>()?;
        let precisions: Vec<Precision> = parse_list(&args.sparse_precisions)
            .iter()
            .map(|s| {
                Precision::parse(s).with_context(|| {
                    format!("--sparse-precisions: `{s}` is not f32, f16, u16 or u8")
                })
            })
            .collect::<Result<_>>()?;
        let mut scene = Scene::load(scenes.first().map_or("overview", |s| s.as_str()))?;
        scene.set_world_size([chunks.0, chunks.1], args.chunk_size);
        for (bname, be) in bes.iter_mut() {
            for &p in &precisions {
                let mut scene = scene.clone();
                scene.world.precision = p;
                let rows = crate::bench_sparse::world_rows(
                    be.as_mut(),
                    bname.name(),
                    &scene,
                    &worlds,
                    args.strip_mib << 20,
                )
                .with_context(|| format!("{bname}: sparse worlds at {}", p.label()))?;
                report.sparse_worlds.extend(rows);
            }
        }
    }
    drop(bes);
    if sections.iter().any(|s| s == "compute") {
        crate::bench_compute::run(args, backends, &mut report)?;
    }
    if sections.iter().any(|s| s == "interactive") {
        crate::bench_interactive::run(args, backends, launches, &mut report)?;
    }
    if sections.iter().any(|s| s == "queries") {
        crate::check_count(args.queries, "--queries")?;
        crate::bench_query::run(args, backends, &mut report)?;
        crate::bench_query::run_controller(args, &mut report);
    }
    if sections.iter().any(|s| s == "flight") {
        crate::bench_stream::run(args, backends, &mut report)?;
    }
    if let Some(path) = &args.merge_json {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let old: BenchReport = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a bench report", path.display()))?;
        if report.render.is_empty() {
            report.render = old.render;
            report.specialisation = old.specialisation;
            report.memory = old.memory;
            report.light = old.light;
            report.sparse = old.sparse;
        }
        if report.compute.is_empty() {
            report.compute = old.compute;
        }
        if report.sparse_worlds.is_empty() {
            report.sparse_worlds = old.sparse_worlds;
        }
        if report.interactive.is_empty() {
            report.interactive = old.interactive;
        }
        if report.queries.is_empty() {
            report.queries = old.queries;
        }
        if report.controller.is_empty() {
            report.controller = old.controller;
        }
        if report.flight.is_empty() {
            report.flight = old.flight;
        }
        report.notes.push(format!(
            "Sections not run by this command are merged from {} (its date: {}).",
            path.display(),
            old.date
        ));
    }
    Ok(report)
}

fn fmt_ms(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "–".into())
}

fn mib(b: usize) -> String {
    format!("{:.1}", b as f64 / (1024.0 * 1024.0))
}

pub fn markdown(r: &BenchReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Benchmarks\n");
    let _ = writeln!(
        s,
        "Generated by `{}` on {}. World: {}×{} chunks of {}³ voxels ({}³ samples).\n",
        r.command,
        r.date,
        r.chunks[0],
        r.chunks[1],
        r.chunk_size,
        r.chunk_size + 1
    );
    let _ = writeln!(s, "| backend | device | driver |\n|---|---|---|");
    for d in &r.devices {
        let _ = writeln!(s, "| {} | {} | {} |", d.backend, d.device, d.driver);
    }
    let _ = writeln!(
        s,
        "\n## Table 6.2 analogue: FPS from kernel time, all effects on\n\n\
         Columns as in the thesis: no extension / tight box / bit check / both; then `bricks`, both\n\
         with the hierarchical walk (empty 4³ bricks stepped over whole, any-hit shadow rays). Kernel\n\
         time is the device's own clock (wgpu timestamp queries, OpenCL event profiling), median of the\n\
         timed frames; `wall` is a whole `render` call including read-back of the per-pixel output.\n\
         Steps (of the `bricks` column) are cell visits plus brick skips per ray: primary mean / max,\n\
         shadow and reflected means per ray traced.\n"
    );
    let _ = writeln!(
        s,
        "| scene | size | backend | none | tight box | bit check | both | bricks | bricks: kernel ms | wall ms | Mrays/s | steps primary (mean / max) | shadow | reflected | thesis (GTX 670, 768²) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let mut keys: Vec<(String, u32, u32, String)> = Vec::new();
    for row in &r.render {
        let k = (
            row.scene.clone(),
            row.width,
            row.height,
            row.backend.clone(),
        );
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (scene, w, h, be) in &keys {
        let get = |v: &str| {
            r.render.iter().find(|x| {
                &x.scene == scene
                    && x.width == *w
                    && x.height == *h
                    && &x.backend == be
                    && x.variant == v
            })
        };
        let fps = |v: &str| {
            get(v)
                .map(|x| format!("{:.0}", x.fps))
                .unwrap_or_else(|| "–".into())
        };
        let both = get("bricks").or_else(|| get("both"));
        let thesis = if (*w, *h) == (768, 768) {
            THESIS_FPS
                .iter()
                .find(|(n, _)| n == scene)
                .map(|(_, t)| format!("{} / {} / {} / {}", t[0], t[1], t[2], t[3]))
                .unwrap_or_default()
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "| {scene} | {w}×{h} | {be} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {thesis} |",
            fps("none"),
            fps("tight-box"),
            fps("bit-check"),
            fps("both"),
            fps("bricks"),
            fmt_ms(both.and_then(|x| x.gpu_ms_median)),
            both.map(|x| format!("{:.2}", x.wall_ms_median))
                .unwrap_or_default(),
            both.map(|x| format!("{:.1}", x.rays_per_s / 1e6))
                .unwrap_or_default(),
            both.map(|x| format!("{:.1} / {}", x.mean_steps, x.max_steps))
                .unwrap_or_default(),
            both.map(|x| format!("{:.1}", x.mean_shadow_steps))
                .unwrap_or_default(),
            both.map(|x| format!("{:.1}", x.mean_reflect_steps))
                .unwrap_or_default(),
        );
    }
    let _ = writeln!(
        s,
        "\n## Specialisation: no water, no shadows — kernel ms\n\n\
         `specialised`: the kernel compiled for exactly this feature set; `generic`: every feature\n\
         compiled in, the same features switched off at run time.\n\n\
         | scene | size | backend | specialised | generic | generic / specialised |\n|---|---|---|---|---|---|"
    );
    for x in &r.specialisation {
        let ratio = match (x.specialised_ms, x.generic_ms) {
            (Some(a), Some(b)) if a > 0.0 => format!("{:.2}×", b / a),
            _ => "–".into(),
        };
        let _ = writeln!(
            s,
            "| {} | {}×{} | {} | {} | {} | {ratio} |",
            x.scene,
            x.width,
            x.height,
            x.backend,
            fmt_ms(x.specialised_ms),
            fmt_ms(x.generic_ms)
        );
    }
    s += &crate::bench_light::markdown(&r.light);
    s += &crate::bench_sparse::markdown(&r.sparse, &r.render);
    s += &crate::bench_sparse::world_markdown(&r.sparse_worlds);
    let _ = writeln!(
        s,
        "\n## Memory\n\n| scene | backend | device MiB | chunks (dense) | samples MiB with elision | without | occupancy MiB |\n|---|---|---|---|---|---|---|"
    );
    for m in &r.memory {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} ({}) | {} | {} | {} |",
            m.scene,
            m.backend,
            m.device_bytes
                .map(|b| mib(b as usize))
                .unwrap_or_else(|| "–".into()),
            m.chunks,
            m.dense_chunks,
            mib(m.samples_bytes_elided),
            mib(m.samples_bytes_without_elision),
            mib(m.occupancy_bytes)
        );
    }
    if !r.compute.is_empty() {
        let _ = writeln!(
            s,
            "\n## Generation and brush edits\n\n| backend | what | detail | kernel ms | wall ms |\n|---|---|---|---|---|"
        );
        for c in r.compute.iter().filter(|c| !c.what.starts_with("fetch-")) {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.3} |",
                c.backend,
                c.what,
                c.detail,
                fmt_ms(c.gpu_ms),
                c.wall_ms
            );
        }
    }
    let fetch: Vec<&ComputeRow> = r
        .compute
        .iter()
        .filter(|c| c.what.starts_with("fetch-"))
        .collect();
    if !fetch.is_empty() {
        let _ = writeln!(
            s,
            "\n## Table 6.1 analogue: buffer vs 3D texture/image, kernel ms\n\n\
             A kernel reads the 8 corners of every voxel of one chunk, threads mapped to voxels in the\n\
             given order (i, j, k = x, y, z; the last letter varies fastest across threads; x is\n\
             contiguous in memory). Thesis (GTX 670, ms): ijk 112 / 4.8, ikj 101 / 4.7, jik 102 / 10.1,\n\
             jki 2.5 / 45, kij 91 / 11.1, kji 2.5 / 35.8 (buffer / texture).\n\n\
             | backend | order | buffer | texture / image | thesis buffer | thesis texture |\n|---|---|---|---|---|---|"
        );
        const THESIS_61: [(&str, f64, f64); 6] = [
            ("ijk", 112.0, 4.8),
            ("ikj", 101.0, 4.7),
            ("jik", 102.0, 10.1),
            ("jki", 2.5, 45.0),
            ("kij", 91.0, 11.1),
            ("kji", 2.5, 35.8),
        ];
        let mut bes: Vec<&str> = Vec::new();
        for c in &fetch {
            if !bes.contains(&c.backend.as_str()) {
                bes.push(&c.backend);
            }
        }
        for b in bes {
            for (order, tb, tt) in THESIS_61 {
                let get = |buffer: bool| {
                    fetch
                        .iter()
                        .find(|c| {
                            c.backend == b
                                && c.detail.starts_with(&format!("order {order},"))
                                && (c.what == "fetch-buffer") == buffer
                        })
                        .and_then(|c| c.gpu_ms.or(Some(c.wall_ms)))
                };
                let _ = writeln!(
                    s,
                    "| {b} | {order} | {} | {} | {tb} | {tt} |",
                    fmt_ms(get(true)),
                    fmt_ms(get(false))
                );
            }
        }
    }
    if !r.interactive.is_empty() {
        let _ = writeln!(
            s,
            "\n## What the viewer's user sees (issue 11)\n\n\
             The viewer's own path, headless: the world made on the backend's device (`Document::sync`), \
             display frames (`DISPLAY` kernels: colour + hit distance, no `PixelOut`) shown by the viewer's \
             blit into an offscreen `Bgra8Unorm` target; wgpu renders and blits in one submission on one \
             device, OpenCL hands over RGBA8 through its double-buffered read-back and the colours are \
             uploaded. Each `presented-frame` is submitted and waited for (an upper bound of a two-frame \
             swapchain); `frame-interval` rows keep two frames in flight as a swapchain does and time the \
             interval between completions (the frame rate the window shows). `presented − kernel` is the \
             cost of presentation. A stroke is timed from the click's pick until the \
             frame rendered after it is shown (for a stroke that column is what the stroke adds: the median \
             of stroke to visible minus the same frames presented just before without a stroke), its kernel column is the stroke's device work (gather, brush, \
             scatter, occupancy, boxes; timestamps / event profiling); launch is a fresh `isoterra first-frame` \
             process (device, kernels, world, one frame).\n"
        );
        let _ = writeln!(
            s,
            "| backend | what | size | samples | kernel ms (median) | ms median | ms p99 | ms max | presented − kernel | read back B/frame | uploaded B/frame |\n|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for row in &r.interactive {
            let over = match row.added_ms_median {
                Some(a) if row.what == "stroke" => format!("{a:.3} (stroke − frames)"),
                _ => row
                    .kernel_ms_median
                    .filter(|_| row.what == "presented-frame" || row.what == "frame-interval")
                    .map(|k| format!("{:.3}", row.ms_median - k))
                    .unwrap_or("–".into()),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {}×{} | {} | {} | {:.3} | {:.3} | {:.3} | {over} | {} | {} |",
                row.backend,
                row.what,
                row.width,
                row.height,
                row.samples,
                fmt_ms(row.kernel_ms_median),
                row.ms_median,
                row.ms_p99,
                row.ms_max,
                row.read_back_per_frame,
                row.uploaded_per_frame
            );
        }
        for row in &r.interactive {
            let _ = writeln!(s, "\n- {} {}: {}", row.backend, row.what, row.detail);
        }
    }
    s += &crate::bench_query::markdown(&r.queries, &r.controller);
    s += &crate::bench_stream::markdown(&r.flight);
    if !r.notes.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for n in &r.notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    s
}
