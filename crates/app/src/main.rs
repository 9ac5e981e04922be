//! `isoterra`: the command-line tool (and, later, the viewer). It holds no rendering logic: it builds
//! a scene, hands it to a backend, and writes what comes back.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{ArgAction, Parser, Subcommand};
use terrain_core::backend::Backend;
use terrain_core::scene::Scene;
use terrain_core::Precision;

use args::{MethodArg, PrecisionArg, StorageArg};
use backends::{BackendChoice, BackendKind, DEVICE_HELP};
use terrain_core::packed::Storage;

mod accuracy;
mod args;
mod backends;
mod bench;
mod bench_compute;
mod bench_interactive;
mod bench_light;
mod bench_query;
mod bench_sparse;
mod bench_stream;
mod compare_cmd;
mod edit_glue;
mod progress;
mod stream_cmd;
mod viewer;
mod world_cmds;

#[derive(Parser, Debug)]
#[command(
    name = "isoterra",
    version,
    about = "Editable voxel terrain rendered by direct isosurface ray casting",
    after_help = "Defaults shared by every command: the backend is wgpu (Vulkan; `render` and \
                  `edit` fall back to the CPU when no Vulkan device opens), images are 768x768, \
                  and the world is the scene's (12x12 chunks of 128^3 voxels for presets)."
)]
struct Cli {
    /// More messages: -v adds debug messages, -vv the libraries' too (RUST_LOG=... overrides).
    #[arg(short, long, global = true, action = ArgAction::Count)]
    verbose: u8,
    /// Print nothing but errors: no progress, no summaries (a command's product, such as the
    /// TOML of `scene` or the table of `compare`, still goes to stdout).
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

/// The image size every rendering command uses unless told otherwise (the thesis' size).
const DEFAULT_SIZE: &str = "768x768";

/// World and scene options shared by the subcommands.
#[derive(clap::Args, Debug, Clone)]
struct SceneArgs {
    /// Preset (close-up, birds-eye, overview, cave, water) or a scene TOML file (write one with
    /// `isoterra scene --scene NAME > FILE.toml`).
    #[arg(long, default_value = "overview")]
    scene: String,
    /// World size in chunks, WxD (default: the scene's, 12x12 for presets).
    #[arg(long)]
    chunks: Option<String>,
    /// Voxels per chunk edge (default: the scene's, 128 for presets).
    #[arg(long)]
    chunk_size: Option<u32>,
    /// Generator seed, 0..=9223372036854775807: the same seed gives the same world (default: the
    /// scene's, 1 for presets).
    #[arg(long)]
    seed: Option<u64>,
    /// Intersection method: how a ray refines the surface inside a cell (default: the scene's,
    /// neubauer-2 for presets).
    #[arg(long)]
    method: Option<MethodArg>,
    /// Storage precision of the density samples (default: the scene's, f32 for presets).
    #[arg(long)]
    precision: Option<PrecisionArg>,
}

// Parsed once per process: the bench's many flags make its variant large, which costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
enum Cmd {
    /// Render one frame to a PNG.
    #[command(
        after_help = "Example: isoterra render --out picture.png\n         isoterra render --backend cpu --scene cave --chunks 4x4 --chunk-size 32 --out cave.png\n         isoterra render --world my.isoterra --scene close-up --out mine.png"
    )]
    Render {
        /// Where it renders: `auto` is wgpu if a Vulkan device opens, else the CPU.
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
        #[command(flatten)]
        scene: SceneArgs,
        /// Image size WxH, each side 1..=16384. World and image must fit the available memory
        /// (MemAvailable; the environment variable ISOTERRA_MEMORY_LIMIT=BYTES overrides it).
        #[arg(long, default_value = DEFAULT_SIZE)]
        size: String,
        /// The PNG file to write (required; its directory must exist; an existing file is
        /// replaced).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, help = DEVICE_HELP)]
        device: Option<String>,
        /// Render this world file (its size, precision and iso replace the scene's).
        #[arg(long = "world")]
        world_file: Option<PathBuf>,
        /// Sample storage on the backend: `dense` (every sample) or `sparse` (a table of 4³-voxel
        /// bricks of which only those with surface hold samples: the same picture in less memory).
        #[arg(long, value_enum, default_value = "dense")]
        storage: StorageArg,
        #[command(flatten)]
        stream: stream_cmd::StreamArgs,
    },
    /// Open the viewer window.
    #[command(
        after_help = "Keys: WASD fly, Q/E down/up, right-drag look, wheel speed (Shift x4), left click \
                      digs (the brush), G walk mode, F1 or ? this help in the window. A .isoterra \
                      world, a .png heightmap or a .npy volume dropped on the window opens it. \
                      Settings are remembered in $XDG_CONFIG_HOME/isoterra/viewer.toml \
                      (ISOTERRA_VIEWER_CONFIG=FILE overrides the path)."
    )]
    View {
        /// The backend to start with (switchable live in the window's panel).
        #[arg(long, value_enum, default_value = "wgpu")]
        backend: BackendKind,
        #[command(flatten)]
        scene: SceneArgs,
        /// Window size WxH (a window, not an image: wider than tall, with room for the panel).
        #[arg(long, default_value = "1280x800")]
        size: String,
        /// A script of timed actions to replay: one `SECONDS ACTION ARGS` per line; actions preset, camera, move, look, backend, brush, click, stroke, screenshot, save, memory, readback, steps, walk, hold, walker, balls, help, panel, open, resize, quit (see crates/app/src/viewer/script.rs).
        #[arg(long)]
        script: Option<PathBuf>,
        #[arg(long, help = DEVICE_HELP)]
        device: Option<String>,
        /// Open this world file (its size, precision and iso replace the scene's). With --stream:
        /// the file that keeps the streamed world's edits (made at the first save).
        #[arg(long = "world")]
        world_file: Option<PathBuf>,
        #[command(flatten)]
        stream: stream_cmd::StreamArgs,
    },
    /// Make a new world file from a scene (generated: only later edits are stored).
    New(world_cmds::NewArgs),
    /// Import a heightmap or a volume as a world file.
    Import {
        #[command(subcommand)]
        what: world_cmds::ImportCmd,
    },
    /// Apply the strokes of a brush file to a world file (saved atomically).
    #[command(
        after_help = "The brush file format, with an example: isoterra edit --help",
        after_long_help = world_cmds::BRUSH_HELP
    )]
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
        #[arg(long, value_enum, default_value = "wgpu")]
        backend: BackendKind,
        #[command(flatten)]
        scene: SceneArgs,
        #[arg(long, default_value = "1920x1080")]
        size: String,
        #[arg(long)]
        device: Option<String>,
    },
    /// Error against run time of every intersection method × precision × backend (a markdown
    /// report, JSON and a plot; docs/ACCURACY.md is the committed one).
    Accuracy(accuracy::AccuracyArgs),
    /// Render one scene with several backends and report their differences.
    Compare {
        /// Backends, comma separated; the first is the reference.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "cpu,wgpu,ocl"
        )]
        backends: Vec<BackendKind>,
        #[command(flatten)]
        scene: SceneArgs,
        /// Image size WxH that every backend renders (each side 1..=16384).
        #[arg(long, default_value = DEFAULT_SIZE)]
        size: String,
        #[arg(long, help = DEVICE_HELP)]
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

/// Parses `WxH` (both at least 1).
pub(crate) fn parse_pair(s: &str, what: &str) -> Result<(u32, u32)> {
    let (a, b) = s
        .split_once('x')
        .with_context(|| format!("{what} must look like WxH, got `{s}`"))?;
    if what == "--chunks" && b.contains('x') {
        bail!(
            "--chunks {s}: worlds are one chunk high for now; tall worlds (WxHxD) are not built yet \
             (give WxD, and --chunk-size for the height)"
        );
    }
    let (a, b): (u32, u32) = (
        a.trim()
            .parse()
            .with_context(|| format!("bad {what} `{s}`"))?,
        b.trim()
            .parse()
            .with_context(|| format!("bad {what} `{s}`"))?,
    );
    if a == 0 || b == 0 {
        bail!("{what} {s}: each side must be at least 1");
    }
    Ok((a, b))
}

/// Largest image side: what the devices address (wgpu's default 2-D texture limit; the kernels'
/// dispatch sizes stay far inside their limits).
pub(crate) const MAX_IMAGE_SIDE: u32 = 16384;

/// Parses an image size `WxH`: each side 1..=[`MAX_IMAGE_SIDE`].
pub(crate) fn parse_size(s: &str, what: &str) -> Result<(u32, u32)> {
    let (w, h) = parse_pair(s, what)?;
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        bail!("{what} {s}: each side must be 1..={MAX_IMAGE_SIDE}");
    }
    Ok((w, h))
}

/// A count of timed frames (or the like) that must be at least 1.
pub(crate) fn check_count(n: usize, flag: &str) -> Result<()> {
    if n == 0 {
        bail!("{flag} 0: at least 1 is needed (nothing would be measured)");
    }
    Ok(())
}

/// Refuses an output path before any work: a missing directory, a directory itself, or (when
/// `exts` is not empty) an extension other than those listed.
pub(crate) fn check_out_path(p: &Path, exts: &[&str], flag: &str) -> Result<()> {
    if !exts.is_empty() {
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        if !ext.as_deref().is_some_and(|e| exts.contains(&e)) {
            bail!(
                "{flag} {}: unsupported file type {}; it must end in {}",
                p.display(),
                ext.map_or("(no extension)".to_string(), |e| format!(".{e}")),
                exts.iter()
                    .map(|e| format!(".{e}"))
                    .collect::<Vec<_>>()
                    .join(" or ")
            );
        }
    }
    if p.is_dir() {
        bail!("{flag} {} is a directory, not a file", p.display());
    }
    let dir = p
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.is_dir() {
        bail!(
            "{flag} {}: the directory {} does not exist",
            p.display(),
            dir.display()
        );
    }
    Ok(())
}

/// Whether `a` and `b` name the same file (canonicalised; a path that does not exist yet is its
/// canonical directory joined with its name).
pub(crate) fn same_file(a: &Path, b: &Path) -> bool {
    let canon = |p: &Path| -> Option<PathBuf> {
        if let Ok(c) = p.canonicalize() {
            return Some(c);
        }
        let dir = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Some(dir.canonicalize().ok()?.join(p.file_name()?))
    };
    #[cfg(unix)]
    {
        // Hard links too.
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            if x.dev() == y.dev() && x.ino() == y.ino() {
                return true;
            }
        }
    }
    matches!((canon(a), canon(b)), (Some(x), Some(y)) if x == y)
}

/// Refuses `--out` that would overwrite the command's own input.
fn check_not_input(out: &Path, input: &Path, what: &str) -> Result<()> {
    if same_file(out, input) {
        bail!(
            "--out {} is the {what} {} itself; write the result to another file",
            out.display(),
            input.display()
        );
    }
    Ok(())
}

/// `--world` defines the world; the scene's world flags would be silently replaced.
fn check_world_flags(a: &SceneArgs, world_file: Option<&Path>) -> Result<()> {
    let Some(w) = world_file else {
        return Ok(());
    };
    let given = [
        ("--chunks", a.chunks.is_some()),
        ("--chunk-size", a.chunk_size.is_some()),
        ("--precision", a.precision.is_some()),
        ("--seed", a.seed.is_some()),
    ];
    let flags: Vec<&str> = given.iter().filter(|g| g.1).map(|g| g.0).collect();
    if !flags.is_empty() {
        bail!(
            "{} cannot be combined with --world {}: the world file defines the world's chunks, \
             chunk size, precision and seed",
            flags.join(", "),
            w.display()
        );
    }
    Ok(())
}

/// Bytes per pixel of the per-pixel output (`PixelOut`).
const PIXEL_OUT_BYTES: u64 = std::mem::size_of::<terrain_core::layout::PixelOut>() as u64;

/// Host memory a command may plan for, and where the number comes from: `ISOTERRA_MEMORY_LIMIT`
/// (bytes) if set, else `MemAvailable` of /proc/meminfo, else a fixed 4 GiB.
fn available_memory() -> (u64, String) {
    if let Some(v) = std::env::var("ISOTERRA_MEMORY_LIMIT")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
    {
        return (v, "ISOTERRA_MEMORY_LIMIT".into());
    }
    let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
    let avail = meminfo.lines().find_map(|l| {
        let kb = l.strip_prefix("MemAvailable:")?.trim().strip_suffix("kB")?;
        kb.trim().parse::<u64>().ok()
    });
    match avail {
        Some(kb) => (kb * 1024, "MemAvailable in /proc/meminfo".into()),
        None => (
            4 << 30,
            "a fixed cap; this system reports no MemAvailable".into(),
        ),
    }
}

fn human_bytes(b: u64) -> String {
    let units = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} bytes")
    } else {
        format!("{v:.2} {} ({b} bytes)", units[u])
    }
}

/// Upper bound of a scene's generated world in host memory: every chunk dense (samples and
/// occupancy).
fn world_bytes(scene: &Scene) -> u64 {
    let w = &scene.world;
    let n = w.chunk_size as u64;
    let s = n + 1;
    let samples = (s * s * s).div_ceil(w.precision.per_word() as u64) * 4;
    let occ = terrain_core::occupancy::Occupancy::words_for(w.chunk_size) as u64 * 4 + n * 4;
    w.chunks[0] as u64 * w.chunks[1] as u64 * (samples + occ + 256)
}

/// Checks, before anything is generated, that the world (if `world` is given) and `copies` per-pixel
/// outputs of `size` (plus the image) fit the machine's available memory.
fn check_memory(
    what: &str,
    world: Option<&Scene>,
    size: Option<(u32, u32)>,
    copies: u64,
) -> Result<()> {
    let wb = world.map_or(0, world_bytes);
    // PixelOut per copy, the RGBA bytes and the encoded image.
    let ob = size.map_or(0, |(w, h)| {
        w as u64 * h as u64 * (PIXEL_OUT_BYTES * copies.max(1) + 8)
    });
    let need = wb.saturating_add(ob);
    let (avail, source) = available_memory();
    if need <= avail {
        return Ok(());
    }
    let mut parts = Vec::new();
    if let Some(s) = world {
        let ws = &s.world;
        parts.push(format!(
            "world {}x{} chunks of {}^3 at {}: {}",
            ws.chunks[0],
            ws.chunks[1],
            ws.chunk_size,
            ws.precision.label(),
            human_bytes(wb)
        ));
    }
    if let Some((w, h)) = size {
        parts.push(format!("output {w}x{h}: {}", human_bytes(ob)));
    }
    let hint = if wb >= ob {
        "use fewer --chunks, a smaller --chunk-size or a narrower --precision (f16, u16, u8)"
    } else {
        "use a smaller --size"
    };
    bail!(
        "{what} would need about {} of memory ({}), but only {} are available ({source}); {hint}",
        human_bytes(need),
        parts.join(", "),
        human_bytes(avail)
    )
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
    if let Some(m) = a.method {
        s.render.method = m.0;
    }
    if let Some(p) = a.precision {
        s.world.precision = p.0;
    }
    s.validate()?;
    Ok(s)
}

/// Where an imported heightmap lands (for the padding line), if its header reads; the import
/// itself reports any error.
fn heightmap_padding(a: &world_cmds::HeightmapArgs) -> Option<terrain_io::import::HeightmapLayout> {
    let (w, h) = image::image_dimensions(&a.file).ok()?;
    let o = terrain_io::import::HeightmapOptions {
        height_scale: a.height_scale,
        horizontal_scale: a.horizontal_scale,
        base: a.base,
        chunk_size: a.chunk_size,
        ..Default::default()
    };
    terrain_io::import::heightmap_layout(w, h, &o, &a.file.display().to_string()).ok()
}

/// Refuses an iso value that makes the volume entirely solid or entirely empty (the import itself
/// explains bad options and bad files; this reads the volume once more, before any world is built).
fn check_npy_iso(a: &world_cmds::NpyArgs) -> Result<()> {
    use terrain_io::import;
    let (Ok(axes), precision): (_, Precision) = (import::parse_axes(&a.axes), a.precision.0) else {
        return Ok(());
    };
    if !a.iso.is_finite() {
        return Ok(());
    }
    let o = import::NpyOptions {
        iso: a.iso,
        invert: a.invert,
        axes,
        chunk_size: a.chunk_size,
        precision,
    };
    let arr = import::read_npy(&a.file)?;
    import::check_iso(&arr, &o, &a.file.display().to_string())?;
    Ok(())
}

/// The logger: the app's messages at info (plain lines, as the commands always printed them),
/// the libraries' only when they are errors; `-v` / `-vv` / `-q` move both, `RUST_LOG` overrides.
fn init_logging(verbose: u8, quiet: bool) {
    use log::LevelFilter as L;
    let (ours, others) = match (quiet, verbose) {
        (true, _) => (L::Error, L::Error),
        (false, 0) => (L::Info, L::Error),
        (false, 1) => (L::Debug, L::Warn),
        (false, 2) => (L::Trace, L::Info),
        (false, _) => (L::Trace, L::Trace),
    };
    let mut b = env_logger::Builder::new();
    b.filter_level(others);
    for m in ["isoterra", "terrain_core", "render_wgpu", "render_ocl"] {
        b.filter_module(m, ours);
    }
    if let Ok(spec) = std::env::var("RUST_LOG") {
        b.parse_filters(&spec);
    }
    b.format(|buf, r| {
        use std::io::Write;
        match r.level() {
            log::Level::Info => writeln!(buf, "{}", r.args()),
            log::Level::Warn => writeln!(buf, "warning: {}", r.args()),
            log::Level::Error => writeln!(buf, "error: {}", r.args()),
            l => writeln!(
                buf,
                "{} {}: {}",
                l.as_str().to_lowercase(),
                r.target(),
                r.args()
            ),
        }
    });
    b.target(env_logger::Target::Pipe(Box::new(progress::LogWriter)));
    b.init();
}

/// The lines of an error for the user: the message, then each cause that says something the lines
/// before it did not (an error that prints its source, such as `cannot read world file X: No
/// such file or directory (os error 2)`, is not followed by that source again).
fn error_lines(e: &anyhow::Error) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for cause in e.chain() {
        let msg = cause.to_string();
        let msg = msg.trim();
        if msg.is_empty() || lines.iter().any(|l| l.contains(msg)) {
            continue;
        }
        lines.push(msg.to_string());
    }
    lines
}

/// Prints a command's result line (a report, not the product) on stdout, unless `-q`.
pub(crate) fn summary(line: &str) {
    if log::log_enabled!(target: "isoterra", log::Level::Info) {
        println!("{line}");
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let headless = !matches!(cli.cmd, Cmd::View { .. }) && backends::headless_vulkan();
    init_logging(cli.verbose, cli.quiet);
    if headless {
        log::debug!("headless: NODEVICE_SELECT=1 (Mesa's device-select layer stays off)");
    }
    match run(cli.cmd) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let lines = error_lines(&e);
            let mut err = std::io::stderr().lock();
            use std::io::Write;
            let _ = writeln!(
                err,
                "Error: {}",
                lines.first().map_or("(no message)", |l| l)
            );
            for l in lines.iter().skip(1) {
                let _ = writeln!(err, "  caused by: {l}");
            }
            ExitCode::FAILURE
        }
    }
}

fn run(cmd: Cmd) -> Result<()> {
    match cmd {
        Cmd::Render {
            backend,
            scene,
            size,
            out,
            device,
            world_file,
            storage,
            stream,
        } => {
            let storage = storage.storage();
            // Every argument is checked before anything is generated.
            let (w, h) = parse_size(&size, "--size")?;
            check_out_path(&out, &["png"], "--out")?;
            check_world_flags(&scene, world_file.as_deref())?;
            let mut scene = load_scene(&scene)?;
            stream.apply(&mut scene)?;
            if scene.world.stream.is_some() {
                if world_file.is_some() || storage == Storage::Sparse {
                    bail!("render: a streamed world takes neither --world nor --storage sparse");
                }
                let be = backends::open_choice(backend, device.as_deref())?;
                return stream_cmd::render(be, &scene, (w, h), &out);
            }
            // A world file's size is known once it is read (the loader checks it); a generated
            // world's is known now.
            check_memory(
                "render",
                world_file.is_none().then_some(&scene),
                Some((w, h)),
                1,
            )?;
            let mut be: Box<dyn Backend> = backends::open_choice(backend, device.as_deref())?;
            let info = be.info();
            log::info!(
                "backend {}: {} ({})",
                info.backend,
                info.device,
                info.driver
            );
            let t0 = Instant::now();
            // The world is made on the backend in use (the GPU backends generate it on their
            // device); a loaded file, or a cave preset whose world has no cave (it carves a
            // tunnel), is built on the host and uploaded.
            // A world file opens as the viewer opens it: its edited chunks on the host, the rest
            // generated on the backend's device (a generated world is not made twice).
            let mut doc = match &world_file {
                Some(p) => {
                    let d = viewer::document::Document::load(p, &mut scene)?;
                    scene
                        .validate()
                        .with_context(|| format!("world file {}", p.display()))?;
                    log::info!(
                        "loaded {}: {}x{} chunks of {}^3, {}, iso {}, {} edited",
                        p.display(),
                        scene.world.chunks[0],
                        scene.world.chunks[1],
                        scene.world.chunk_size,
                        scene.world.precision.label(),
                        scene.world.iso,
                        d.edited.len()
                    );
                    d
                }
                None => viewer::document::Document::generated(&scene)?,
            };
            let cave_missing = world_file.is_none()
                && scene.camera.framing == terrain_core::scene::Framing::Cave
                && terrain_core::scene::find_cave(&doc).is_none();
            let frame = if cave_missing {
                let world = scene.build_world()?;
                be.upload_world_as(&world, storage)?;
                scene.frame(&world, w, h)
            } else if storage == Storage::Sparse
                && world_file.is_none()
                && be.pack_device().is_some()
            {
                // Generated and packed on the device: only the chunks' headers come back.
                let spec = scene.gen_spec();
                let dev = be.pack_device().expect("checked above");
                let pack = terrain_core::sparse::device_generate_sparse(dev, &spec)?;
                log::info!(
                    "sparse storage packed on the device: {} chunks in {} strips, {:.1} MiB of samples ({:.1} % of bricks stored), {} on the device",
                    pack.chunks,
                    pack.strips,
                    pack.sparse.words as f64 * 4.0 / (1 << 20) as f64,
                    100.0 * pack.sparse.stored as f64 / pack.sparse.bricks.max(1) as f64,
                    be.gpu_memory_bytes()
                        .map_or("?".into(), |b| format!("{:.1} MiB", b as f64 / (1 << 20) as f64))
                );
                scene.frame(&spec, w, h)
            } else {
                let ms = doc.sync_with_progress(be.as_mut())?;
                if let Some(ms) = ms {
                    log::info!("world generated on the device: {ms:.2} ms of kernels");
                }
                if storage == Storage::Sparse {
                    // Sparse regions are packed on the host from the generated world (the CPU
                    // backend; GPU backends pack on the device, above).
                    let dense = be.gpu_memory_bytes();
                    let coords = doc.coords();
                    doc.ensure_host(be.as_mut(), &coords)?;
                    be.upload_world_as(&doc.host, storage)?;
                    if let (Some(d), Some(s)) = (dense, be.gpu_memory_bytes()) {
                        log::info!(
                            "sparse storage: {:.1} MiB on the device (dense: {:.1} MiB)",
                            s as f64 / (1 << 20) as f64,
                            d as f64 / (1 << 20) as f64
                        );
                    }
                }
                scene.frame(&doc, w, h)
            };
            let gen_s = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            let rendered = be.render(&frame, scene.kernel_config())?;
            let render_s = t1.elapsed().as_secs_f64();
            let bytes = terrain_core::compare::rgba_bytes(&rendered.pixels);
            write_png(&out, &bytes, w, h)?;
            let hits = rendered
                .pixels
                .iter()
                .filter(|p| p.chunk != terrain_core::layout::NO_HIT)
                .count();
            log::info!(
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
            stream,
        } => {
            let (w, h) = parse_size(&size, "--size")?;
            // A streamed world's file that does not exist yet is made from the flags.
            let new_stream_file = stream.any() && world_file.as_ref().is_some_and(|p| !p.exists());
            if !new_stream_file {
                check_world_flags(&scene, world_file.as_deref())?;
            }
            let mut scene = load_scene(&scene)?;
            stream.apply(&mut scene)?;
            if let (Some(_), Some(p)) = (scene.world.stream, &world_file) {
                if p.exists() {
                    stream_cmd::apply_stream_file(&mut scene, p)?;
                }
            }
            // A streamed world's memory is its pool, allocated once on the device.
            check_memory(
                "view",
                (world_file.is_none() && scene.world.stream.is_none()).then_some(&scene),
                Some((w, h)),
                1,
            )?;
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
            let size = parse_size(&size, "--size")?;
            bench_interactive::first_frame(backend, device.as_deref(), &scene, size)?;
        }
        Cmd::New(a) => {
            check_out_path(&a.out, &[], "--out")?;
            check_memory("new", Some(&load_scene(&a.scene)?), None, 0)?;
            world_cmds::new(a)?
        }
        Cmd::Import { what } => {
            let (input, out, padding) = match &what {
                world_cmds::ImportCmd::Heightmap(a) => (
                    &a.file,
                    &a.out,
                    heightmap_padding(a).map(|l| l.padding_message()),
                ),
                world_cmds::ImportCmd::Npy(a) => (&a.file, &a.out, None),
            };
            check_out_path(out, &[], "--out")?;
            check_not_input(out, input, "input")?;
            if let world_cmds::ImportCmd::Npy(a) = &what {
                check_npy_iso(a)?;
            }
            let label = format!("importing {}", input.display());
            progress::spinner(label, || world_cmds::import(what))?;
            if let Some(m) = padding {
                log::info!("{m}");
            }
        }
        Cmd::Edit(a) => {
            if let Some(out) = &a.out {
                check_out_path(out, &[], "--out")?;
            }
            world_cmds::edit(a)?
        }
        Cmd::ExportMesh(a) => {
            check_out_path(&a.out, &["glb", "obj"], "--out")?;
            check_not_input(&a.out, &a.world, "world file")?;
            world_cmds::export_mesh(a)?
        }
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
                log::info!("wrote {}", md.display());
                return Ok(());
            }
            let report = bench::run(&args, command)?;
            std::fs::write(&args.out, serde_json::to_string_pretty(&report)?)
                .with_context(|| format!("writing {}", args.out.display()))?;
            log::info!("wrote {}", args.out.display());
            if let Some(md) = &args.md {
                std::fs::write(md, bench::markdown(&report))
                    .with_context(|| format!("writing {}", md.display()))?;
                log::info!("wrote {}", md.display());
            }
        }
        Cmd::Compare {
            backends,
            scene,
            size,
            device,
            diff_dir,
        } => {
            let (w, h) = parse_size(&size, "--size")?;
            let scene = load_scene(&scene)?;
            check_memory("compare", Some(&scene), Some((w, h)), backends.len() as u64)?;
            compare_cmd::run(
                &scene,
                &backends,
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

/// Writes an RGBA8 image as PNG: encoded first, written in one piece, so a failure leaves no empty
/// file behind.
pub(crate) fn write_png(out: &std::path::Path, rgba: &[u8], w: u32, h: u32) -> Result<()> {
    let mut png = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut png),
        rgba,
        w,
        h,
        image::ExtendedColorType::Rgba8,
    )
    .context("encoding the PNG")?;
    if let Err(e) = std::fs::write(out, &png) {
        let _ = std::fs::remove_file(out);
        return Err(e).with_context(|| format!("writing {}", out.display()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;
    use BackendKind::{Cpu, Ocl, Wgpu};

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("isoterra").chain(args.iter().copied()))
    }

    /// The backends of `cmd` with `args`.
    fn backends(cmd: &str, args: &[&str]) -> Vec<BackendKind> {
        match parse(&[&[cmd][..], args].concat()).unwrap().cmd {
            Cmd::Bench(a) => a.backends,
            Cmd::Accuracy(a) => a.backends,
            Cmd::Compare { backends, .. } => backends,
            c => unreachable!("{c:?}"),
        }
    }

    /// `--backends` takes the comma-separated lists that scripts pass, with the defaults the
    /// string flags had; an unknown name is refused by clap, and the help lists the names.
    #[test]
    fn backend_lists_parse_as_they_did() {
        assert_eq!(backends("bench", &[]), [Wgpu, Ocl]);
        assert_eq!(backends("accuracy", &[]), [Cpu, Wgpu, Ocl]);
        assert_eq!(backends("compare", &[]), [Cpu, Wgpu, Ocl]);
        for cmd in ["bench", "accuracy", "compare"] {
            assert_eq!(
                backends(cmd, &["--backends", "cpu,wgpu,ocl"]),
                [Cpu, Wgpu, Ocl]
            );
            assert_eq!(backends(cmd, &["--backends", "wgpu,ocl"]), [Wgpu, Ocl]);
            assert_eq!(backends(cmd, &["--backends=cpu"]), [Cpu]);
            assert_eq!(backends(cmd, &["--backends", "cpu,cpu"]), [Cpu, Cpu]);
            let e = parse(&[cmd, "--backends", "cpu,vulkan"]).unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::InvalidValue, "{cmd}");
            assert!(e.to_string().contains("'vulkan'"), "{cmd}: {e}");
            let help = Cli::command()
                .find_subcommand_mut(cmd)
                .expect("subcommand")
                .render_help()
                .to_string();
            assert!(
                help.contains("[possible values: wgpu, ocl, cpu]"),
                "{cmd}: {help}"
            );
        }
    }
}
