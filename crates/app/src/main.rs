//! `isoterra`: the command-line tool (and, later, the viewer). It holds no rendering logic: it builds
//! a scene, hands it to a backend, and writes what comes back.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use terrain_core::backend::Backend;
use terrain_core::scene::Scene;
use terrain_core::{Method, Precision};

mod accuracy;
mod backends;
mod bench;
mod bench_compute;
mod bench_interactive;
mod compare_cmd;
mod edit_glue;
mod viewer;
mod world_cmds;

#[derive(Parser, Debug)]
#[command(
    name = "isoterra",
    version,
    about = "Editable voxel terrain rendered by direct isosurface ray casting"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// World and scene options shared by the subcommands.
#[derive(clap::Args, Debug, Clone)]
struct SceneArgs {
    /// Preset (close-up, birds-eye, overview, cave, water) or a scene TOML file.
    #[arg(long, default_value = "overview")]
    scene: String,
    /// World size in chunks, WxD (default: the scene's, 12x12 for presets).
    #[arg(long)]
    chunks: Option<String>,
    /// Voxels per chunk edge (default: the scene's, 128 for presets).
    #[arg(long)]
    chunk_size: Option<u32>,
    #[arg(long)]
    seed: Option<u64>,
    /// Intersection method: linear, neubauer-N, exact.
    #[arg(long)]
    method: Option<String>,
    /// Storage precision: f32, f16, u16, u8.
    #[arg(long)]
    precision: Option<String>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Render one frame to a PNG.
    Render {
        #[arg(long, default_value = "cpu")]
        backend: String,
        #[command(flatten)]
        scene: SceneArgs,
        /// Image size WxH.
        #[arg(long, default_value = "768x768")]
        size: String,
        #[arg(long)]
        out: PathBuf,
        /// Adapter / device name substring for the GPU backends.
        #[arg(long)]
        device: Option<String>,
        /// Render this world file (its size, precision and iso replace the scene's).
        #[arg(long = "world")]
        world_file: Option<PathBuf>,
    },
    /// Open the viewer window.
    View {
        /// wgpu, ocl or cpu (switchable live in the window).
        #[arg(long, default_value = "wgpu")]
        backend: String,
        #[command(flatten)]
        scene: SceneArgs,
        /// Window size WxH.
        #[arg(long, default_value = "1280x800")]
        size: String,
        /// A script of timed actions to replay: one `SECONDS ACTION ARGS` per line; actions preset, camera, move, look, backend, brush, click, screenshot, save, memory, readback, steps, quit (see crates/app/src/viewer/script.rs).
        #[arg(long)]
        script: Option<PathBuf>,
        /// Adapter / device name substring for the GPU backends.
        #[arg(long)]
        device: Option<String>,
        /// Open this world file (its size, precision and iso replace the scene's).
        #[arg(long = "world")]
        world_file: Option<PathBuf>,
    },
    /// Make a new world file from a scene (generated: only later edits are stored).
    New(world_cmds::NewArgs),
    /// Import a heightmap or a volume as a world file.
    Import {
        #[command(subcommand)]
        what: world_cmds::ImportCmd,
    },
    /// Apply the strokes of a brush file to a world file (saved atomically).
    Edit(world_cmds::EditArgs),
    /// Export a world's isosurface as a mesh (.glb or .obj) for Blender, Godot and the like.
    ExportMesh(world_cmds::ExportMeshArgs),
    /// Test helper: dig and save in a loop (the kill -9 test's child).
    #[command(hide = true)]
    SaveLoop(world_cmds::SaveLoopArgs),
    /// Print a scene (preset or file, with overrides applied) as TOML.
    Scene {
        #[command(flatten)]
        scene: SceneArgs,
    },
    /// Benchmark the backends on the thesis scenes (JSON + markdown report).
    Bench(bench::BenchArgs),
    /// Open a backend, make the scene's world on it and render one display frame (the bench's
    /// launch-to-first-frame child; prints the phases).
    #[command(hide = true)]
    FirstFrame {
        #[arg(long, default_value = "wgpu")]
        backend: String,
        #[command(flatten)]
        scene: SceneArgs,
        #[arg(long, default_value = "1920x1080")]
        size: String,
        #[arg(long)]
        device: Option<String>,
    },
    /// Error against run time of every intersection method × precision × backend (docs/ACCURACY.md).
    Accuracy(accuracy::AccuracyArgs),
    /// Render one scene with several backends and report their differences.
    Compare {
        /// Backends, comma separated; the first is the reference.
        #[arg(long, default_value = "cpu,wgpu,ocl")]
        backends: String,
        #[command(flatten)]
        scene: SceneArgs,
        #[arg(long, default_value = "512x512")]
        size: String,
        /// Adapter / device name substring for the GPU backends.
        #[arg(long)]
        device: Option<String>,
        /// Where to write reference/actual/diff PNGs when a pair differs.
        #[arg(long)]
        diff_dir: Option<PathBuf>,
    },
    /// Regenerate the WGSL and OpenCL headers from the Rust definitions.
    GenHeaders {
        /// Repository root (where `shaders/` is).
        #[arg(long, default_value = ".")]
        root: PathBuf,
    },
}

/// Today's date (UTC) as YYYY-MM-DD, from the system clock (no date crate needed).
pub(crate) fn today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    // Civil-from-days (H. Hinnant).
    let z = (secs / 86400) as i64 + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

pub(crate) fn parse_pair(s: &str, what: &str) -> Result<(u32, u32)> {
    let (a, b) = s
        .split_once('x')
        .with_context(|| format!("{what} must look like WxH, got `{s}`"))?;
    Ok((
        a.trim()
            .parse()
            .with_context(|| format!("bad {what} `{s}`"))?,
        b.trim()
            .parse()
            .with_context(|| format!("bad {what} `{s}`"))?,
    ))
}

fn load_scene(a: &SceneArgs) -> Result<Scene> {
    let mut s = Scene::load(&a.scene)?;
    if let Some(c) = &a.chunks {
        let (w, d) = parse_pair(c, "--chunks")?;
        s.world.chunks = [w, d];
    }
    if let Some(n) = a.chunk_size {
        s.world.chunk_size = n;
    }
    if let Some(seed) = a.seed {
        s.world.seed = seed;
    }
    if let Some(m) = &a.method {
        s.render.method = Method::parse(m)
            .with_context(|| format!("unknown method `{m}` (linear, neubauer-1..16, exact)"))?;
    }
    if let Some(p) = &a.precision {
        s.world.precision = Precision::parse(p)
            .with_context(|| format!("unknown precision `{p}` (f32, f16, u16, u8)"))?;
    }
    s.validate()?;
    Ok(s)
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Render {
            backend,
            scene,
            size,
            out,
            device,
            world_file,
        } => {
            let (w, h) = parse_pair(&size, "--size")?;
            if w == 0 || h == 0 || w > 16384 || h > 16384 {
                bail!("--size {size}: each side must be 1..=16384");
            }
            let mut scene = load_scene(&scene)?;
            let mut be: Box<dyn Backend> = backends::make(&backend, device.as_deref())?;
            let info = be.info();
            eprintln!(
                "backend {}: {} ({})",
                info.backend, info.device, info.driver
            );
            let t0 = Instant::now();
            // The world is made on the backend in use (the GPU backends generate it on their
            // device); a loaded file, or a cave preset whose world has no cave (it carves a
            // tunnel), is built on the host and uploaded.
            let mut doc = viewer::document::Document::generated(&scene)?;
            let cave_missing = world_file.is_none()
                && scene.camera.framing == terrain_core::scene::Framing::Cave
                && terrain_core::scene::find_cave(&doc).is_none();
            let host_world = match &world_file {
                Some(p) => Some(world_cmds::load_into_scene(p, &mut scene)?),
                None if cave_missing => Some(scene.build_world()?),
                None => None,
            };
            let frame = match &host_world {
                Some(world) => {
                    be.upload_world(world)?;
                    scene.frame(world, w, h)
                }
                None => {
                    let ms = doc.sync(be.as_mut())?;
                    if let Some(ms) = ms {
                        eprintln!("world generated on the device: {ms:.2} ms of kernels");
                    }
                    scene.frame(&doc, w, h)
                }
            };
            let gen_s = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            let rendered = be.render(&frame, scene.kernel_config())?;
            let render_s = t1.elapsed().as_secs_f64();
            let bytes = terrain_core::compare::rgba_bytes(&rendered.pixels);
            image::save_buffer(&out, &bytes, w, h, image::ExtendedColorType::Rgba8)
                .with_context(|| format!("writing {}", out.display()))?;
            let hits = rendered
                .pixels
                .iter()
                .filter(|p| p.chunk != terrain_core::layout::NO_HIT)
                .count();
            eprintln!(
                "scene {} ({}x{} chunks of {}^3, {}): generated in {gen_s:.2} s, rendered {w}x{h} in {render_s:.2} s{}; {:.1}% terrain; wrote {}",
                scene.name,
                scene.world.chunks[0],
                scene.world.chunks[1],
                scene.world.chunk_size,
                scene.render.method.label(),
                rendered.gpu_ms.map(|g| format!(" (GPU {g:.3} ms)")).unwrap_or_default(),
                100.0 * hits as f64 / rendered.pixels.len() as f64,
                out.display()
            );
        }
        Cmd::View {
            backend,
            scene,
            size,
            script,
            device,
            world_file,
        } => {
            let (w, h) = parse_pair(&size, "--size")?;
            let scene = load_scene(&scene)?;
            let script = match script {
                Some(p) => viewer::script::parse(
                    &std::fs::read_to_string(&p)
                        .with_context(|| format!("reading script {}", p.display()))?,
                )
                .with_context(|| format!("script {}", p.display()))?,
                None => Vec::new(),
            };
            viewer::run(viewer::ViewOptions {
                backend,
                device,
                scene,
                world_file,
                script,
                size: (w.max(64), h.max(64)),
            })?;
        }
        Cmd::Scene { scene } => print!("{}", load_scene(&scene)?.to_toml()),
        Cmd::FirstFrame {
            backend,
            scene,
            size,
            device,
        } => {
            let scene = load_scene(&scene)?;
            let size = parse_pair(&size, "--size")?;
            bench_interactive::first_frame(&backend, device.as_deref(), &scene, size)?;
        }
        Cmd::New(a) => world_cmds::new(a)?,
        Cmd::Import { what } => world_cmds::import(what)?,
        Cmd::Edit(a) => world_cmds::edit(a)?,
        Cmd::ExportMesh(a) => world_cmds::export_mesh(a)?,
        Cmd::SaveLoop(a) => world_cmds::save_loop(a)?,
        Cmd::Accuracy(args) => {
            let command = std::env::args().collect::<Vec<_>>().join(" ");
            let report = accuracy::run(&args, command)?;
            accuracy::write_outputs(&args, &report)?;
        }
        Cmd::Bench(args) => {
            let command = std::env::args().collect::<Vec<_>>().join(" ");
            if let Some(from) = &args.from_json {
                let text = std::fs::read_to_string(from)
                    .with_context(|| format!("reading {}", from.display()))?;
                let report: bench::BenchReport = serde_json::from_str(&text)
                    .with_context(|| format!("{} is not a bench report", from.display()))?;
                let md = args.md.as_ref().context("--from-json needs --md")?;
                std::fs::write(md, bench::markdown(&report))
                    .with_context(|| format!("writing {}", md.display()))?;
                eprintln!("wrote {}", md.display());
                return Ok(());
            }
            let report = bench::run(&args, command)?;
            std::fs::write(&args.out, serde_json::to_string_pretty(&report)?)
                .with_context(|| format!("writing {}", args.out.display()))?;
            eprintln!("wrote {}", args.out.display());
            if let Some(md) = &args.md {
                std::fs::write(md, bench::markdown(&report))
                    .with_context(|| format!("writing {}", md.display()))?;
                eprintln!("wrote {}", md.display());
            }
        }
        Cmd::Compare {
            backends,
            scene,
            size,
            device,
            diff_dir,
        } => {
            let (w, h) = parse_pair(&size, "--size")?;
            let scene = load_scene(&scene)?;
            compare_cmd::run(
                &scene,
                &bench::parse_list(&backends),
                w,
                h,
                device.as_deref(),
                diff_dir.as_deref(),
            )?;
        }
        Cmd::GenHeaders { root } => backends::gen_headers(&root)?,
    }
    Ok(())
}
