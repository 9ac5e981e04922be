//! `isoterra accuracy`: error against run time for every intersection method × storage precision ×
//! backend, against the f64 ray oracle (`terrain_core::accuracy`).
//!
//! Views: the presets close-up, birds-eye, overview and cave on one world, primary rays only (water,
//! shadows and shading effects off — they do not move the primary hit; occupancy bits and tight
//! boxes on — they must not move it either, which the reference tests prove). The oracle is computed
//! once per view on the **f32** world, so the f16/u16/u8 rows show the total error of quantised
//! storage plus the method. Frame times: device clock for wgpu/OpenCL, wall clock for the CPU,
//! median of `--frames` frames, summed over the views.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use plotters::prelude::*;
use serde::Serialize;
use terrain_core::accuracy::{hit_errors, oracle_frame, DenseField, HitErrors};
use terrain_core::config::{Features, KernelConfig};
use terrain_core::scene::Scene;
use terrain_core::{Method, Precision};

use crate::backends::BackendKind;

#[derive(clap::Args, Debug, Clone)]
pub struct AccuracyArgs {
    /// Markdown report; the JSON and the plot go beside it (same stem, .json / .png) unless
    /// given. The default is in the ignored `out/` folder (created if missing), so a run never
    /// touches the committed report; pass `--out docs/ACCURACY.md` to refresh that one.
    #[arg(long, default_value = DEFAULT_OUT)]
    pub out: PathBuf,
    /// Machine-readable results: every row (backend, precision, method, errors, frame time) as
    /// JSON [default: beside --out, with the extension .json].
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Plot of error against frame time, one panel per backend, as PNG [default: beside --out,
    /// with the extension .png].
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Backends to measure, comma separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "cpu,wgpu,ocl"
    )]
    pub backends: Vec<BackendKind>,
    /// Image size per view, WxH (small: every method x precision x backend renders each view).
    #[arg(long, default_value = "192x128")]
    pub size: String,
    /// World size in chunks, WxD (small by default: the f64 oracle traces every pixel).
    #[arg(long, default_value = "4x4")]
    pub chunks: String,
    /// Voxels per chunk edge.
    #[arg(long, default_value_t = 32)]
    pub chunk_size: u32,
    /// Timed frames per configuration and view (median).
    #[arg(long, default_value_t = 3)]
    pub frames: usize,
    #[arg(long, help = crate::backends::DEVICE_HELP)]
    pub device: Option<String>,
}

/// Where the report goes unless `--out` says otherwise: the ignored `out/` folder.
pub const DEFAULT_OUT: &str = "out/ACCURACY.md";

pub const VIEWS: [&str; 4] = ["close-up", "birds-eye", "overview", "cave"];

pub fn methods() -> Vec<Method> {
    let mut m = vec![Method::Linear];
    m.extend((1..=4).map(|iterations| Method::Neubauer { iterations }));
    m.push(Method::Exact);
    m
}

pub const PRECISIONS: [Precision; 4] = [
    Precision::F32,
    Precision::F16,
    Precision::U16,
    Precision::U8,
];

#[derive(Serialize, Clone, Debug)]
pub struct Row {
    pub backend: String,
    pub device: String,
    pub precision: String,
    pub method: String,
    /// Summed over the views.
    pub frame_ms: f64,
    #[serde(flatten)]
    pub errors: HitErrors,
    pub missed_pct: f64,
    pub false_pct: f64,
}

#[derive(Serialize, Clone, Debug, Default)]
pub struct Report {
    pub date: String,
    pub command: String,
    pub size: [u32; 2],
    pub chunks: [u32; 2],
    pub chunk_size: u32,
    pub rows: Vec<Row>,
    /// AO and soft shadows against a 1024-ray reference, per backend and AO ray count.
    pub light: Vec<LightRow>,
}

/// AO ray counts of the lighting rows.
pub const LIGHT_RAYS: [u32; 5] = [1, 2, 4, 8, 16];

#[derive(Serialize, Clone, Debug)]
pub struct LightRow {
    pub backend: String,
    pub device: String,
    pub ao_rays: u32,
    /// The overview with every effect, AO and one soft-shadow ray (median frame).
    pub frame_ms: f64,
    #[serde(flatten)]
    pub errors: terrain_core::accuracy::LightErrors,
}

fn primary_only(mut f: Features) -> Features {
    f.phong = false;
    f.shadows = false;
    f.triplanar = false;
    f.bump = false;
    f.water = false;
    f.reflections = false;
    f.cube = false;
    f.occupancy = true;
    f.tight_box = true;
    f
}

pub fn run(args: &AccuracyArgs, command: String) -> Result<Report> {
    let (w, h) = crate::parse_size(&args.size, "--size")?;
    let chunks = crate::parse_pair(&args.chunks, "--chunks")?;
    crate::check_count(args.frames, "--frames")?;
    if args.out == Path::new(DEFAULT_OUT) {
        std::fs::create_dir_all("out").context("creating out/ for the report")?;
    }
    for (p, flag) in [
        (Some(&args.out), "--out"),
        (args.json.as_ref(), "--json"),
        (args.plot.as_ref(), "--plot"),
    ] {
        if let Some(p) = p {
            crate::check_out_path(p, &[], flag)?;
        }
    }
    let backends = &args.backends;
    if backends.is_empty() {
        bail!("accuracy: --backends names no backend");
    }
    let mut report = Report {
        date: crate::today(),
        command,
        size: [w, h],
        chunks: [chunks.0, chunks.1],
        chunk_size: args.chunk_size,
        ..Default::default()
    };
    // Scenes, the f32 world, its frames and their oracle.
    let mut base = Scene::preset("overview").expect("preset");
    base.set_world_size([chunks.0, chunks.1], args.chunk_size);
    base.world.precision = Precision::F32;
    base.validate()?;
    let t = Instant::now();
    let total = (chunks.0 * chunks.1) as usize;
    let world32 = crate::progress::counted(
        format!("accuracy: generating {total} chunks"),
        total,
        |done| base.build_world_with_progress(done),
    )?;
    let field = DenseField::from_world(&world32).context("empty world")?;
    let mut views = Vec::new();
    for v in VIEWS {
        let mut s = Scene::preset(v).expect("preset");
        s.world = base.world.clone();
        s.render.features = primary_only(s.render.features);
        let frame = s.frame(&world32, w, h);
        let oracle = oracle_frame(&field, &frame);
        views.push((s, frame, oracle));
    }
    log::info!(
        "accuracy: world and oracle for {} views in {:.1} s",
        views.len(),
        t.elapsed().as_secs_f64()
    );
    let mut bes = Vec::new();
    for &b in backends {
        let be = crate::backends::open(b, args.device.as_deref())?;
        let device = be.info().device;
        bes.push((b, device, be));
    }
    let mut progress = crate::progress::Progress::new(
        "accuracy: configurations",
        (PRECISIONS.len() * bes.len() * methods().len()) as u64,
    );
    let mut configs_done = 0;
    for p in PRECISIONS {
        let mut sp = base.clone();
        sp.world.precision = p;
        let world = if p == Precision::F32 {
            world32.clone()
        } else {
            sp.build_world()?
        };
        for (bname, device, be) in bes.iter_mut() {
            be.upload_world(&world)?;
            for m in methods() {
                let mut total = HitErrors::default();
                let mut sum_err = 0.0;
                let mut ms = 0.0;
                for (s, frame, oracle) in &views {
                    let mut frame = *frame;
                    frame.method = m.code();
                    frame.neubauer_iters = m.iterations();
                    frame.precision = p.code();
                    let kernel = KernelConfig::Specialised {
                        method: m,
                        precision: p,
                        features: s.render.features,
                    };
                    let (gpu, _, wall, last) =
                        crate::bench::time_frames(be.as_mut(), &frame, kernel, 1, args.frames)
                            .with_context(|| format!("{bname} {} {}", p.label(), m.label()))?;
                    ms += gpu.unwrap_or(wall);
                    let e = hit_errors(oracle, &last.pixels);
                    total.pixels += e.pixels;
                    total.oracle_hits += e.oracle_hits;
                    total.matched += e.matched;
                    total.missed += e.missed;
                    total.false_hits += e.false_hits;
                    total.grazes += e.grazes;
                    total.max_error = total.max_error.max(e.max_error);
                    sum_err += e.mean_error * e.matched as f64;
                }
                if total.matched > 0 {
                    total.mean_error = sum_err / total.matched as f64;
                }
                let row = Row {
                    backend: bname.to_string(),
                    device: device.clone(),
                    precision: p.label().into(),
                    method: m.label(),
                    frame_ms: ms,
                    errors: total,
                    missed_pct: 100.0 * total.missed as f64 / total.oracle_hits.max(1) as f64,
                    false_pct: 100.0 * total.false_hits as f64 / total.pixels.max(1) as f64,
                };
                log::info!(
                    "accuracy: {bname:5} {:4} {:11}: mean {:.2e} max {:.2e} voxel, missed {:.3}%, false {:.3}%, {:.2} ms",
                    row.precision, row.method, total.mean_error, total.max_error, row.missed_pct, row.false_pct, ms
                );
                report.rows.push(row);
                configs_done += 1;
                progress.set(configs_done);
            }
        }
    }
    progress.finish();
    light_rows(&mut report, &base, &world32, (w, h), args.frames, &mut bes)?;
    Ok(report)
}

/// The lighting rows: the overview (every effect, AO and soft shadows) with each AO ray count of
/// [`LIGHT_RAYS`], timed per backend; the errors (CPU reference, the rays every twin traces)
/// against 1024 AO rays and 1024 sun samples per hit.
fn light_rows(
    report: &mut Report,
    base: &Scene,
    world: &terrain_core::world::World,
    (w, h): (u32, u32),
    frames: usize,
    bes: &mut [(BackendKind, String, Box<dyn terrain_core::backend::Backend>)],
) -> Result<()> {
    let mut s = base.clone();
    s.render.features.ao = true;
    s.render.features.shadows = true;
    s.render.features.soft_shadows = true;
    let frame = s.frame(world, w, h);
    let t = Instant::now();
    // About 200 × 130 measured pixels whatever the frame size.
    let stride = (w / 192).max(1);
    let errors = terrain_core::accuracy::light_errors(world, &frame, &LIGHT_RAYS, stride)
        .context("lighting reference")?;
    log::info!(
        "accuracy: lighting reference (1024 AO rays and sun samples per hit) in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    for (bname, device, be) in bes.iter_mut() {
        be.upload_world(world)?;
        for (&rays, e) in LIGHT_RAYS.iter().zip(&errors) {
            let mut sr = s.clone();
            sr.render.ao_rays = rays;
            let f = sr.frame(world, w, h);
            let (gpu, _, wall, _) =
                crate::bench::time_frames(be.as_mut(), &f, sr.kernel_config(), 1, frames)
                    .with_context(|| format!("{bname} light {rays} AO rays"))?;
            let ms = gpu.unwrap_or(wall);
            log::info!(
                "accuracy: {bname:5} light {rays:2} AO rays: AO error mean {:.4} max {:.3}, soft shadow {:.4}, {ms:.2} ms",
                e.ao_mean, e.ao_max, e.shadow_mean
            );
            report.light.push(LightRow {
                backend: bname.to_string(),
                device: device.clone(),
                ao_rays: rays,
                frame_ms: ms,
                errors: *e,
            });
        }
    }
    Ok(())
}

pub fn write_outputs(args: &AccuracyArgs, r: &Report) -> Result<()> {
    let json = args
        .json
        .clone()
        .unwrap_or_else(|| args.out.with_extension("json"));
    let plot = args
        .plot
        .clone()
        .unwrap_or_else(|| args.out.with_extension("png"));
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(&json, serde_json::to_string_pretty(r)?)
        .with_context(|| format!("writing {}", json.display()))?;
    draw_plot(r, &plot)?;
    let rel = plot
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    std::fs::write(&args.out, markdown(r, &rel))
        .with_context(|| format!("writing {}", args.out.display()))?;
    log::info!(
        "wrote {}, {}, {}",
        args.out.display(),
        json.display(),
        plot.display()
    );
    Ok(())
}

fn find<'a>(r: &'a Report, b: &str, p: &str, m: &str) -> Option<&'a Row> {
    r.rows
        .iter()
        .find(|x| x.backend == b && x.precision == p && x.method == m)
}

/// Why the presets use the method they use (measured on the H100; see docs/ACCURACY-H100.md).
pub const DEFAULT_METHOD: &str = "\n## Default method\n\
\n\
The presets use `neubauer-2` (two secant steps after the linear guess, thesis Alg. 5). On the H100\n\
([`ACCURACY-H100.md`](ACCURACY-H100.md), 12×12 chunks of 128³ at 768², 2026-12-25) it misses\n\
0.011 % of the oracle's hits (double crossings inside one cell, i.e. features thinner than a\n\
voxel) at a mean error of 3.9e-4 voxel, far below a pixel's footprint at every preset distance;\n\
`exact` costs 1.29× (wgpu) / 1.16× (OpenCL) its primary-ray time for 14× less error and no\n\
misses. For\n\
sculpting thin sheets and tunnels, use `--method exact` (or the viewer's toggle); the presets\n\
favour frame rate because secondary rays dominate their frames (docs/BENCHMARKS.md).\n\
";

pub fn markdown(r: &Report, plot: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Accuracy: error against run time\n");
    let _ = writeln!(
        s,
        "Generated by `{}` on {}. Views: {} at {}×{} each, world {}×{} chunks of {}³. Errors are\n\
         against the f64 oracle of the exact first crossing of the trilinear field of the **f32**\n\
         samples (so the f16/u16/u8 rows include the storage error). Position error in voxels over\n\
         the pixels where kernel and oracle hit the same surface (within {} voxel); *missed*: the\n\
         oracle hits and the kernel misses or hits behind it (percent of oracle hits); *false*: the\n\
         kernel hits where the oracle does not, or in front of it (percent of pixels); *grazes*: rays\n\
         whose first crossing the oracle finds is a tangential touch left again within {} voxel\n\
         (below f32 resolution) that the kernel stepped over, measured against the oracle's next\n\
         crossing instead (not counted as missed). Time: the four views' frames, device clock on the\n\
         GPU backends, wall clock on the CPU.\n",
        r.command,
        r.date,
        VIEWS.join(", "),
        r.size[0],
        r.size[1],
        r.chunks[0],
        r.chunks[1],
        r.chunk_size,
        terrain_core::accuracy::SAME_SURFACE,
        terrain_core::accuracy::GRAZE_LENGTH
    );
    let _ = writeln!(s, "![error against time]({plot})\n");
    // Verdict on the Exact goals, per backend.
    let _ = writeln!(s, "## Goals for `Exact` (f32)\n");
    let _ = writeln!(
        s,
        "| backend | device | missed hits | grazes | mean error (≤ 1e-4 voxel) | time / Neubauer-2 (≤ 1.3) |\n|---|---|---|---|---|---|"
    );
    let mut backends: Vec<&str> = Vec::new();
    for x in &r.rows {
        if !backends.contains(&x.backend.as_str()) {
            backends.push(&x.backend);
        }
    }
    for b in &backends {
        if let (Some(e), Some(n2)) = (find(r, b, "f32", "exact"), find(r, b, "f32", "neubauer-2")) {
            let ratio = e.frame_ms / n2.frame_ms.max(1e-9);
            let _ = writeln!(
                s,
                "| {b} | {} | {} {} | {} | {:.2e} {} | {:.2} {} |",
                e.device,
                e.errors.missed,
                if e.errors.missed == 0 { "✓" } else { "✗" },
                e.errors.grazes,
                e.errors.mean_error,
                if e.errors.mean_error <= 1e-4 {
                    "✓"
                } else {
                    "✗"
                },
                ratio,
                if ratio <= 1.3 { "✓" } else { "✗" }
            );
        }
    }
    s.push_str(DEFAULT_METHOD);
    let _ = writeln!(s, "\n## All rows\n");
    let _ = writeln!(
        s,
        "| backend | precision | method | mean error | max error | missed % | false % | grazes | time ms |\n|---|---|---|---|---|---|---|---|---|"
    );
    for x in &r.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2e} | {:.2e} | {:.3} | {:.3} | {} | {:.2} |",
            x.backend,
            x.precision,
            x.method,
            x.errors.mean_error,
            x.errors.max_error,
            x.missed_pct,
            x.false_pct,
            x.errors.grazes,
            x.frame_ms
        );
    }
    if !r.light.is_empty() {
        let _ = writeln!(
            s,
            "\n## Lighting: AO and soft shadows against 1024 rays\n\n\
             The overview with every effect plus AO and one soft-shadow ray per hit, frame 0 of its\n\
             sequence. Errors (CPU reference; every backend traces these same rays): |Δ| of the\n\
             unoccluded fraction of N AO rays against 1024 (64 × 16, other seeds) at the same hit, and\n\
             |Δ| of one sun sample's lit fraction (0 or 1) against 1024 samples of the sun's disc,\n\
             over hits facing the sun. A resting viewer averages frames, so its error after k frames\n\
             is about that of N·k rays. Time: the whole frame (median), device clock on the GPUs.\n\n\
             | backend | AO rays | AO error mean | AO error max | soft-shadow error mean | frame ms |\n|---|---|---|---|---|---|"
        );
        for x in &r.light {
            let _ = writeln!(
                s,
                "| {} | {} | {:.4} | {:.3} | {:.4} | {:.2} |",
                x.backend,
                x.ao_rays,
                x.errors.ao_mean,
                x.errors.ao_max,
                x.errors.shadow_mean,
                x.frame_ms
            );
        }
    }
    s
}

fn method_color(m: &str) -> RGBColor {
    match m {
        "linear" => RGBColor(220, 50, 47),
        "neubauer-1" => RGBColor(203, 75, 22),
        "neubauer-2" => RGBColor(181, 137, 0),
        "neubauer-3" => RGBColor(133, 153, 0),
        "neubauer-4" => RGBColor(42, 161, 152),
        _ => RGBColor(38, 89, 210),
    }
}

/// Error (mean, voxels) against time (ms), log–log, one panel per backend; colour = method,
/// marker = precision.
pub fn draw_plot(r: &Report, path: &Path) -> Result<()> {
    plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        epaint_default_fonts::HACK_REGULAR,
    )
    .map_err(|_| anyhow::anyhow!("font registration failed"))?;
    let mut backends: Vec<String> = Vec::new();
    for x in &r.rows {
        if !backends.contains(&x.backend) {
            backends.push(x.backend.clone());
        }
    }
    let panel_w = 520u32;
    let width = panel_w * backends.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, backends.len().max(1)));
    let floor = 1e-7f64;
    for (area, b) in panels.iter().zip(&backends) {
        let rows: Vec<&Row> = r.rows.iter().filter(|x| &x.backend == b).collect();
        let (mut t0, mut t1) = (f64::MAX, f64::MIN);
        for x in &rows {
            t0 = t0.min(x.frame_ms);
            t1 = t1.max(x.frame_ms);
        }
        let (t0, t1) = (t0.max(1e-4) / 1.3, t1.max(1e-3) * 1.3);
        let device = rows.first().map(|x| x.device.as_str()).unwrap_or("");
        let short: String = device.chars().take(28).collect();
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{b}: {short}"), ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((t0..t1).log_scale(), (floor..1.0f64).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("frame time, ms (log)")
            .y_desc("mean hit error, voxels (log)")
            .label_style(("sans-serif", 12))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .x_label_formatter(&|v| {
                if *v >= 10.0 {
                    format!("{v:.0}")
                } else if *v >= 1.0 {
                    format!("{v:.1}")
                } else {
                    format!("{v:.3}")
                }
            })
            .draw()?;
        for p in ["f32", "f16", "u16", "u8"] {
            for x in rows.iter().filter(|x| x.precision == p) {
                let c = method_color(&x.method);
                let pt = (x.frame_ms, x.errors.mean_error.max(floor));
                match p {
                    "f32" => chart.draw_series(std::iter::once(Circle::new(pt, 5, c.filled())))?,
                    "f16" => chart.draw_series(std::iter::once(TriangleMarker::new(
                        pt,
                        6,
                        c.filled(),
                    )))?,
                    "u16" => {
                        chart.draw_series(std::iter::once(Cross::new(pt, 5, c.stroke_width(2))))?
                    }
                    _ => {
                        chart.draw_series(std::iter::once(Circle::new(pt, 5, c.stroke_width(2))))?
                    }
                };
            }
        }
        // Legend: methods (colours) as labelled series.
        for m in methods() {
            let l = m.label();
            let c = method_color(&l);
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                .label(l)
                .legend(move |(x, y)| Circle::new((x, y), 4, c.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 11))
            .draw()?;
    }
    root.draw(&Text::new(
        "markers: filled circle f32, triangle f16, cross u16, ring u8",
        (10, 466),
        ("sans-serif", 12),
    ))?;
    root.present()?;
    Ok(())
}
