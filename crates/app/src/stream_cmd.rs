//! Streamed worlds on the command line and in the viewer (issue 13): `--stream` and the scene's
//! `[world.stream]` table turn the scene's generator into a world without edges
//! (`terrain_core::stream`), its chunks made on the backend's device around the camera.

use anyhow::{bail, Result};
use terrain_core::backend::Backend;
use terrain_core::camera::Camera;
use terrain_core::scene::{Scene, StreamSpec};
use terrain_core::stream::{ChunkStore, MemoryStore, StreamSource, StreamStats, Streamer};

/// The streaming flags of `render` and `view`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct StreamArgs {
    /// Stream the scene's generator as a world without edges: chunks are made on the device
    /// around the camera (the scene's `[world.stream]` table sets the same).
    #[arg(long)]
    pub stream: bool,
    /// Window radius in chunks (the window is 2r+1 chunks a side; implies --stream).
    #[arg(long)]
    pub stream_radius: Option<u32>,
    /// Chunk slots on the device (default: the window plus one ring; implies --stream).
    #[arg(long)]
    pub stream_pool: Option<usize>,
    /// Chunks made per frame at most (implies --stream).
    #[arg(long)]
    pub stream_budget: Option<usize>,
}

impl StreamArgs {
    /// Whether a flag asks for streaming.
    pub fn any(&self) -> bool {
        self.stream
            || self.stream_radius.is_some()
            || self.stream_pool.is_some()
            || self.stream_budget.is_some()
    }

    /// Writes the flags into `scene.world.stream` (a flag given turns streaming on).
    pub fn apply(&self, scene: &mut Scene) -> Result<()> {
        if !self.any() {
            return Ok(());
        }
        let mut s = scene.world.stream.unwrap_or_default();
        if let Some(r) = self.stream_radius {
            s.radius = r;
        }
        if self.stream_pool.is_some() {
            s.pool = self.stream_pool;
        }
        if let Some(b) = self.stream_budget {
            s.budget = b;
        }
        scene.world.stream = Some(s);
        scene.validate()?;
        Ok(())
    }
}

/// What the stream of `scene` is made from.
pub fn source(scene: &Scene) -> StreamSource {
    StreamSource {
        desc: scene.world_desc(),
        params: scene.generator(),
        seed: scene.world.seed,
    }
}

/// The scene's camera, framed on its `chunks` × `origin` rectangle (where the flight starts).
pub fn start_camera(scene: &Scene) -> Camera {
    scene.camera_for(&scene.gen_spec())
}

/// Starts the stream of `scene` on `be` (its `[world.stream]` settings; edits kept in `store`).
pub fn begin(be: &mut dyn Backend, scene: &Scene, store: Box<dyn ChunkStore>) -> Result<Streamer> {
    let Some(spec): Option<StreamSpec> = scene.world.stream else {
        bail!("scene {} is not streamed", scene.name);
    };
    Ok(Streamer::begin(be, source(scene), spec.config(), store)?)
}

/// Updates until the window around `cam` is complete (a headless render wants every chunk).
pub fn fill(
    be: &mut dyn Backend,
    st: &mut Streamer,
    cam: &Camera,
    aspect: f64,
) -> Result<StreamStats> {
    let cfg = st.config();
    let rounds = cfg.pool.div_ceil(cfg.budget) + 2;
    let mut last = st.update(be, cam, aspect)?;
    for _ in 0..rounds {
        if last.missing == 0 {
            break;
        }
        last = st.update(be, cam, aspect)?;
    }
    Ok(last)
}

/// The frame over the stream's window. Unless the scene sets a fog distance, the haze is complete
/// at the window's nearest edge (radius × chunk size from the camera's chunk), so the window's
/// border never shows: the world has no visible edge.
pub fn frame(
    scene: &Scene,
    st: &Streamer,
    cam: &Camera,
    (w, h): (u32, u32),
    water: f32,
) -> terrain_core::layout::FrameUniform {
    let mut f = scene.frame_with_water(st, cam, w, h, water);
    if scene.render.fog_distance.is_none() {
        f.fog_distance = (st.radius().max(1) * scene.world.chunk_size) as f32;
    }
    f
}

/// A memory store (the headless render keeps no edits).
pub fn memory_store() -> Box<dyn ChunkStore> {
    Box::new(MemoryStore::default())
}

/// `render --stream`: the window around the scene's camera made on `be`, then one frame.
pub fn render(
    mut be: Box<dyn Backend>,
    scene: &Scene,
    (w, h): (u32, u32),
    out: &std::path::Path,
) -> Result<()> {
    let t0 = std::time::Instant::now();
    let cam = start_camera(scene);
    let mut st = begin(be.as_mut(), scene, memory_store())?;
    let s = fill(be.as_mut(), &mut st, &cam, w as f64 / h as f64)?;
    let made = t0.elapsed().as_secs_f64();
    let frame = frame(scene, &st, &cam, (w, h), scene.water_level(&st));
    let rendered = be.render(&frame, scene.kernel_config())?;
    let bytes = terrain_core::compare::rgba_bytes(&rendered.pixels);
    crate::write_png(out, &bytes, w, h)?;
    let hits = rendered
        .pixels
        .iter()
        .filter(|p| p.chunk != terrain_core::layout::NO_HIT)
        .count();
    let (o, d) = st.window();
    log::info!(
        "scene {} streamed: a window of {}x{} chunks of {}^3 at ({}, {}) ({} of {} slots, {} missing) made in {made:.2} s on {}; {:.1}% terrain; wrote {}",
        scene.name,
        d[0],
        d[1],
        scene.world.chunk_size,
        o.x,
        o.z,
        s.resident,
        s.pool,
        s.missing,
        be.info().backend,
        100.0 * hits as f64 / rendered.pixels.len().max(1) as f64,
        out.display()
    );
    Ok(())
}

/// A streamed world's file (`view --stream --world FILE`) that exists defines the world: its chunk
/// size, precision, iso, seed and generator replace the scene's.
pub fn apply_stream_file(scene: &mut Scene, path: &std::path::Path) -> Result<()> {
    use terrain_io::worldfile::{load_stored, WorldSource};
    let stored = load_stored(path)?;
    let WorldSource::Generated { seed, params } = stored.source else {
        bail!(
            "{}: an imported world cannot be streamed (streaming generates the chunks it does not store)",
            path.display()
        );
    };
    let w = &mut scene.world;
    w.chunk_size = stored.desc.chunk_size;
    w.precision = stored.desc.precision;
    w.iso = stored.desc.iso;
    w.seed = seed;
    w.generator = Some(params);
    scene.validate()?;
    Ok(())
}
