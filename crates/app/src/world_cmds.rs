//! The world-file subcommands: `new`, `import heightmap|npy`, `edit`, `export-mesh`, and the hidden
//! `save-loop` that the kill test drives. Every command that reads a world file only reads it
//! (a failed load never writes); every command that writes one saves atomically (see README,
//! "File safety"), and `edit` holds the world's lock from its load to its save.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use terrain_core::edit::{apply_stroke, BrushFile, BrushKind, Stroke};
use terrain_core::scene::Scene;
use terrain_core::world::World;
use terrain_io::import::{self, HeightmapOptions, NpyOptions};
use terrain_io::worldfile::{SaveReport, WorldDoc, WorldFileError, WorldLock, LOCK_TIMEOUT};

#[derive(Subcommand, Debug)]
pub enum ImportCmd {
    /// An 8- or 16-bit greyscale PNG heightmap.
    Heightmap(HeightmapArgs),
    /// A NumPy .npy volume (float32, float16, uint8 or uint16; any shape).
    Npy(NpyArgs),
}

#[derive(Args, Debug)]
pub struct HeightmapArgs {
    /// The PNG file.
    pub file: PathBuf,
    /// The world file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Voxels of height from black to white.
    #[arg(long, default_value_t = 64.0)]
    pub height_scale: f32,
    /// Voxels between neighbouring pixels.
    #[arg(long, default_value_t = 1.0)]
    pub horizontal_scale: f32,
    /// Height of black (voxels), so the ground has a floor.
    #[arg(long, default_value_t = 1.0)]
    pub base: f32,
    /// Voxels per chunk edge (default: the smallest multiple of 8 that fits the terrain).
    #[arg(long)]
    pub chunk_size: Option<u32>,
    /// Storage precision of the samples.
    #[arg(long, value_enum, default_value = "f32")]
    pub precision: crate::args::PrecisionArg,
}

#[derive(Args, Debug)]
pub struct NpyArgs {
    /// The .npy file.
    pub file: PathBuf,
    /// The surface value (solid where value >= iso).
    #[arg(long, allow_negative_numbers = true)]
    pub iso: f32,
    /// The world file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// World axis of each array axis, y up (xyz: vol[x, y, z]; zyx: vol[z, y, x]).
    #[arg(long, default_value = "xyz")]
    pub axes: String,
    /// Solid where value <= iso (signed distance fields, negative inside).
    #[arg(long)]
    pub invert: bool,
    /// Voxels per chunk edge (default: the smallest multiple of 8 that fits the volume).
    #[arg(long)]
    pub chunk_size: Option<u32>,
    /// Storage precision of the samples (u16 and u8 need values in [0, 1]).
    #[arg(long, value_enum, default_value = "f32")]
    pub precision: crate::args::PrecisionArg,
}

#[derive(Args, Debug)]
pub struct NewArgs {
    /// The world file to write.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub scene: crate::SceneArgs,
}

/// The brush file's format, for `edit --help` (the README shows the same example; a test runs it).
pub const BRUSH_HELP: &str = "\
BRUSH FILE
  A TOML file of [[stroke]] tables, applied in order. Example (a tunnel through the hill, then a
  mound beside it; it fits the default world and any world at least 4x4 chunks of 128^3):

    [[stroke]]
    kind = \"remove\"                # remove | add | smooth | flatten
    center = [100.0, 40.0, 256.0]  # x, y, z in voxels
    to = [400.0, 40.0, 256.0]      # optional: the stroke is a line (a tunnel)
    radius = 8.0                   # voxels, up to 1024
    strength = 1.0                 # 0..1, default 1
    falloff = 0.5                  # 0..1 of the radius, default 0.5

    [[stroke]]
    kind = \"add\"
    center = [250.0, 60.0, 300.0]
    radius = 12.0

  Kinds: remove digs (pulls the density towards air), add builds (towards solid), smooth blends
  towards the local 3x3x3 mean, flatten towards a level plane at `height` (default: the centre's
  y). Other keys: path = [[x, y, z], ...] (a polyline after center and to), height (flatten),
  air / solid (the values remove / add pull towards; default iso -/+ 0.5).

  Coordinates are world voxels (the density samples): y is up, 0 at the world's floor and the
  chunk size at its top; x and z start at 0 at the first chunk (a world's origin, in chunks, moves
  them by origin x chunk size) and end at chunks x chunk size, so the default world (12x12 chunks
  of 128^3) spans 0..1536 in x and z and 0..128 in y. In the viewer the panel shows where the last
  click hit, in the same coordinates.";

#[derive(Args, Debug)]
pub struct EditArgs {
    /// The world file to edit (saved atomically in place unless --out is given).
    pub world: PathBuf,
    /// A TOML brush file of [[stroke]] tables (kind, center, radius, strength, falloff, to, path;
    /// see BRUSH FILE below, `isoterra edit --help`).
    #[arg(long)]
    pub brush: PathBuf,
    /// Write the edited world here instead.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where the strokes run: on a GPU backend the world is made on the device, the GPU brush
    /// edits it and only edited chunks come back for the save.
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: crate::backends::BackendChoice,
    #[arg(long, help = crate::backends::DEVICE_HELP)]
    pub device: Option<String>,
}

#[derive(Args, Debug)]
pub struct ExportMeshArgs {
    /// The world file.
    pub world: PathBuf,
    /// The mesh to write: .glb (binary glTF) or .obj.
    #[arg(long)]
    pub out: PathBuf,
    /// Units per voxel in the mesh.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
}

#[derive(Args, Debug)]
pub struct SaveLoopArgs {
    /// An existing world file: every chunk is marked edited, then each iteration digs one stroke
    /// and saves. Prints `ready`, then `stroke I JSON` and `saved I` lines.
    pub world: PathBuf,
    #[arg(long, default_value_t = 1000)]
    pub iterations: u32,
}

fn report(r: &SaveReport) -> String {
    format!(
        "wrote {}: {} bytes ({:.2} MiB), {} chunks stored ({} uniform, {:.2} MiB of samples before \
         compression), in {:.1} ms",
        r.path.display(),
        r.bytes,
        r.bytes as f64 / 1048576.0,
        r.chunks_stored,
        r.uniform_chunks,
        r.raw_sample_bytes as f64 / 1048576.0,
        r.seconds * 1e3
    )
}

fn load(path: &Path) -> Result<WorldDoc> {
    let t = Instant::now();
    // A generated world's chunks are regenerated on the host here (minutes for a large one).
    let doc = crate::progress::spinner(format!("loading {}", path.display()), || {
        WorldDoc::load(path)
    })?;
    let w = doc.world();
    log::info!(
        "loaded {}: {}x{} chunks of {}^3, {}, iso {}, in {:.1} ms",
        path.display(),
        doc.extent()[0],
        doc.extent()[1],
        w.chunk_size(),
        w.desc.precision.label(),
        w.desc.iso,
        t.elapsed().as_secs_f64() * 1e3
    );
    Ok(doc)
}

fn imported(world: World, from: String, out: &Path, t: Instant) -> Result<()> {
    let n = world.chunk_size();
    let doc = WorldDoc::imported(world, from);
    let [cw, cd] = doc.extent();
    log::info!(
        "imported {cw}x{cd} chunks of {n}^3 ({}x{}x{n} voxels) in {:.1} ms",
        cw * n,
        cd * n,
        t.elapsed().as_secs_f64() * 1e3
    );
    crate::summary(&report(&doc.save(out)?));
    Ok(())
}

pub fn import(cmd: ImportCmd) -> Result<()> {
    let t = Instant::now();
    match cmd {
        ImportCmd::Heightmap(a) => {
            let o = HeightmapOptions {
                height_scale: a.height_scale,
                horizontal_scale: a.horizontal_scale,
                base: a.base,
                chunk_size: a.chunk_size,
                precision: a.precision.0,
            };
            let world = import::heightmap(&a.file, &o)?;
            let from = format!(
                "heightmap {} (height scale {}, horizontal scale {}, base {})",
                a.file.display(),
                o.height_scale,
                o.horizontal_scale,
                o.base
            );
            imported(world, from, &a.out, t)
        }
        ImportCmd::Npy(a) => {
            let o = NpyOptions {
                iso: a.iso,
                invert: a.invert,
                axes: import::parse_axes(&a.axes)?,
                chunk_size: a.chunk_size,
                precision: a.precision.0,
            };
            let world = import::npy(&a.file, &o)?;
            let from = format!(
                "volume {} (iso {}, axes {}{})",
                a.file.display(),
                a.iso,
                a.axes,
                if a.invert { ", inverted" } else { "" }
            );
            imported(world, from, &a.out, t)
        }
    }
}

/// `isoterra new`: the file of a generated world without edits holds its recipe only (settings,
/// generator, seed, chunk rectangle; chunks are regenerated when it is opened), so nothing is
/// generated here: the file is exactly what saving the generated `WorldDoc` writes, in
/// milliseconds instead of the minutes the default world takes to generate on two cores.
pub fn new(a: NewArgs) -> Result<()> {
    let scene = crate::load_scene(&a.scene)?;
    let w = &scene.world;
    let spec = scene.gen_spec();
    // What generating would check (sizes, generator parameters), without generating.
    spec.validate()?;
    let source = terrain_io::worldfile::WorldSource::Generated {
        seed: spec.seed,
        params: spec.params.clone(),
    };
    let r = terrain_io::worldfile::save_chunks(
        &a.out,
        &spec.desc,
        &source,
        spec.origin,
        spec.extent,
        &[],
    )?;
    log::info!(
        "new world: {}x{} chunks of {}^3 (seed {}), generated when opened",
        w.chunks[0],
        w.chunks[1],
        w.chunk_size,
        w.seed
    );
    crate::summary(&report(&r));
    Ok(())
}

/// Takes the lock of the world at `path` for a read-modify-write, saying so when another writer
/// holds it (then waiting up to [`LOCK_TIMEOUT`]).
fn lock_for_writing(path: &Path) -> Result<WorldLock> {
    match WorldLock::acquire_timeout(path, Duration::ZERO) {
        Err(WorldFileError::Busy { holder, .. }) => {
            log::info!(
                "{} is being written by {holder}; waiting up to {} s",
                path.display(),
                LOCK_TIMEOUT.as_secs()
            );
            Ok(WorldLock::acquire(path)?)
        }
        r => Ok(r?),
    }
}

pub fn edit(a: EditArgs) -> Result<()> {
    // Both inputs are checked before anything is written.
    let brush = BrushFile::load(&a.brush)?;
    // Writers serialise: the output's lock, held from the load to the save, makes a concurrent
    // edit of the same world wait for this one (or fail clearly) instead of being lost. It also
    // refuses an output that is not a regular file before any work is done.
    let out = a.out.as_deref().unwrap_or(&a.world);
    let _lock = lock_for_writing(out)?;
    let mut scene = Scene::preset("overview").expect("preset");
    let mut doc = crate::viewer::document::Document::load(&a.world, &mut scene)
        .with_context(|| format!("loading {}", a.world.display()))?;
    let mut be = crate::backends::open_choice(a.backend, a.device.as_deref())?;
    let t = Instant::now();
    doc.sync_with_progress(be.as_mut())?;
    log::info!(
        "edit: world made on {} in {:.0} ms",
        be.info().backend,
        t.elapsed().as_secs_f64() * 1e3
    );
    for (i, s) in brush.stroke.iter().enumerate() {
        let t = Instant::now();
        let (touched, path) = doc
            .stroke(be.as_mut(), s)
            .with_context(|| format!("{}, stroke {i}", a.brush.display()))?;
        log::info!(
            "stroke {i} ({:?}, radius {}): {} chunks changed in {:.1} ms ({})",
            s.kind,
            s.radius,
            touched.len(),
            t.elapsed().as_secs_f64() * 1e3,
            match path {
                crate::viewer::document::EditPath::Device => "on the device",
                crate::viewer::document::EditPath::Host => "on the host",
            }
        );
    }
    crate::summary(&report(&doc.save(be.as_mut(), out)?));
    Ok(())
}

pub fn export_mesh(a: ExportMeshArgs) -> Result<()> {
    if !(a.scale.is_finite() && a.scale > 0.0) {
        bail!("--scale {} must be positive", a.scale);
    }
    let doc = load(&a.world)?;
    let t = Instant::now();
    let r = crate::progress::spinner(format!("meshing {}", a.world.display()), || {
        terrain_io::mesh::export(doc.world(), &a.out, a.scale)
    })?;
    crate::summary(&format!(
        "wrote {}: {} vertices, {} triangles, {} bytes, in {:.1} ms",
        a.out.display(),
        r.vertices,
        r.triangles,
        r.bytes,
        t.elapsed().as_secs_f64() * 1e3
    ));
    Ok(())
}

/// The kill test's child: digs and saves in a loop, announcing each step on stdout.
pub fn save_loop(a: SaveLoopArgs) -> Result<()> {
    let mut doc = WorldDoc::load(&a.world)?;
    doc.modify(|w| w.chunks().map(|c| c.coord).collect());
    let (lo, hi) = doc
        .world()
        .chunk_bounds()
        .context("the world has no chunks")?;
    let n = doc.world().chunk_size() as f64;
    let span = [(hi.x - lo.x) as f64 * n, (hi.z - lo.z) as f64 * n];
    let mut out = std::io::stdout().lock();
    writeln!(out, "ready")?;
    for i in 0..a.iterations {
        // A deterministic walk over the world, dipping in and out of the ground.
        let f = i as f64;
        let center = [
            lo.x as f64 * n + (f * 7.31).rem_euclid(span[0]),
            n * (0.2 + 0.5 * ((f * 0.37).sin() * 0.5 + 0.5)),
            lo.z as f64 * n + (f * 3.17).rem_euclid(span[1]),
        ];
        let kind = if i % 3 == 2 {
            BrushKind::Add
        } else {
            BrushKind::Remove
        };
        let stroke = Stroke::sphere(kind, center, (n * 0.12).max(2.0) as f32);
        // Exact: the numbers as hexadecimal bits.
        writeln!(
            out,
            "stroke {i} {} {:x} {:x} {:x} {:x}",
            if kind == BrushKind::Add {
                "add"
            } else {
                "remove"
            },
            center[0].to_bits(),
            center[1].to_bits(),
            center[2].to_bits(),
            stroke.radius.to_bits()
        )?;
        doc.modify(|w| {
            apply_stroke(w, &stroke)
                .map(|e| e.touched)
                .unwrap_or_default()
        });
        doc.save(&a.world)?;
        writeln!(out, "saved {i}")?;
    }
    Ok(())
}
