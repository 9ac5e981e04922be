//! `isoterra`: the command-line tool (and, later, the viewer). It holds no rendering logic: it builds
//! a scene, hands it to a backend, and writes what comes back.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use terrain_core::backend::Backend;
use terrain_core::scene::Scene;
use terrain_core::{Method, Precision};

mod backends;
mod edit_glue;
mod viewer;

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
        /// A script of timed actions to replay (see `isoterra view --help-script`).
        #[arg(long)]
        script: Option<PathBuf>,
        /// Adapter / device name substring for the GPU backends.
        #[arg(long)]
        device: Option<String>,
    },
    /// Print a scene (preset or file, with overrides applied) as TOML.
    Scene {
        #[command(flatten)]
        scene: SceneArgs,
    },
    /// Regenerate the WGSL and OpenCL headers from the Rust definitions.
    GenHeaders {
        /// Repository root (where `shaders/` is).
        #[arg(long, default_value = ".")]
        root: PathBuf,
    },
}

fn parse_pair(s: &str, what: &str) -> Result<(u32, u32)> {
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
        } => {
            let (w, h) = parse_pair(&size, "--size")?;
            if w == 0 || h == 0 || w > 16384 || h > 16384 {
                bail!("--size {size}: each side must be 1..=16384");
            }
            let scene = load_scene(&scene)?;
            let t0 = Instant::now();
            let world = scene.build_world()?;
            let gen_s = t0.elapsed().as_secs_f64();
            let mut be: Box<dyn Backend> = backends::make(&backend, device.as_deref())?;
            let info = be.info();
            eprintln!(
                "backend {}: {} ({})",
                info.backend, info.device, info.driver
            );
            be.upload_world(&world)?;
            let frame = scene.frame(&world, w, h);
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
                world: None,
                script,
                size: (w.max(64), h.max(64)),
            })?;
        }
        Cmd::Scene { scene } => print!("{}", load_scene(&scene)?.to_toml()),
        Cmd::GenHeaders { root } => backends::gen_headers(&root)?,
    }
    Ok(())
}
