//! The interface every renderer implements (CPU reference, wgpu, OpenCL), so the app and the tests
//! switch between them freely. Backends are thin: upload, dispatch, read back.

use crate::config::KernelConfig;
use crate::edit::Stroke;
use crate::layout::QueryIn;
use crate::layout::{FrameUniform, PixelOut, MISS_DISTANCE};
use crate::packed::{PackedWorld, PagePolicy, Storage};
use crate::query::{check_query_batch, QueryBatch};
use crate::reference::query::query_batch;
use crate::reference::render::render_frame;
use crate::reference::SceneView;
use crate::resident::GenSpec;
use crate::stream::{StreamSource, StreamUpdate};
use crate::world::{Chunk, ChunkCoord, World};

/// What a backend runs on, for logs, benchmarks and file names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BackendInfo {
    /// `cpu`, `wgpu` or `ocl`.
    pub backend: &'static str,
    pub device: String,
    pub driver: String,
}

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    pub pixels: Vec<PixelOut>,
    /// Kernel time measured on the device (timestamp queries / event profiling), if available.
    pub gpu_ms: Option<f64>,
}

pub use crate::error::BackendError;

/// One displayed frame (a `DISPLAY` kernel: colour and hit distance per pixel, no `PixelOut`).
#[derive(Clone, Debug, Default)]
pub struct DisplayFrame {
    /// RGBA8 per pixel, row-major, when the frame came to the host; `None` when it stays on the
    /// device for the presenter to read there (the wgpu backend on the presenter's device).
    /// Shared, not copied: the OpenCL backend hands over its read-back buffer itself.
    pub colors: Option<std::sync::Arc<[u32]>>,
    /// Kernel time measured on the device, if available.
    pub gpu_ms: Option<f64>,
    /// Bytes this frame read back from the device (colours, timestamps).
    pub bytes_read_back: u64,
    /// The index of the frame whose colours these are (the OpenCL backend hands over frame n − 1
    /// while frame n renders); equal to the frame counter where the result is immediate.
    pub frame_index: u64,
}

/// Counters for tests, logs and the viewer's statistics: how the world reached the device. One
/// type for every backend (the CPU backend reports zeros).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UploadStats {
    /// Whole-world allocations: `upload_world`, `generate_world`, and `update_chunks` when the
    /// chunk set or the world settings changed.
    pub full_uploads: u64,
    /// `update_chunks` calls and device edits that wrote the touched chunks into their slots.
    pub partial_uploads: u64,
    /// Bytes written from the host by the last upload, generation, update or `write_chunks`
    /// (samples, occupancy, records and grid; device-side fills and generation do not count).
    pub last_bytes: u64,
}

pub use crate::resident::DeviceEdit;

/// What a display frame left for picking: the hit distance of a pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pick {
    /// Distance along the unit primary ray, `None` for a miss.
    pub dist: Option<f32>,
    pub bytes_read_back: u64,
}

impl Pick {
    /// The pick of a distance word read back from a display buffer (4 bytes).
    pub fn from_dist_bits(bits: u32) -> Pick {
        let d = f32::from_bits(bits);
        Pick {
            dist: (d != MISS_DISTANCE).then_some(d),
            bytes_read_back: 4,
        }
    }
}

pub trait Backend {
    fn info(&self) -> BackendInfo;
    /// Uploads the whole world (replacing any previous one).
    fn upload_world(&mut self, world: &World) -> Result<(), BackendError>;
    /// Uploads the whole world with its dense chunks stored as `storage` says (`Storage::Sparse`:
    /// a brick table and the bricks with surface, `sparse.rs`). A sparse world renders the same
    /// image as a dense one; edits re-upload it whole. The default supports dense storage only.
    fn upload_world_as(&mut self, world: &World, storage: Storage) -> Result<(), BackendError> {
        match storage {
            Storage::Dense => self.upload_world(world),
            Storage::Sparse => Err(BackendError::Unsupported {
                backend: "this",
                what: "store a world sparsely",
            }),
        }
    }
    /// What the last [`Backend::upload_world_as`] packed on the host (so a report of the sparse
    /// layout need not pack the world a second time); `None` after a dense upload and where the
    /// backend does not say.
    fn last_pack(&self) -> Option<HostPack> {
        None
    }
    /// Re-uploads the data of chunks an edit touched (falls back to a full upload when the layout
    /// changed, e.g. a uniform chunk became dense).
    fn update_chunks(&mut self, world: &World, touched: &[ChunkCoord]) -> Result<(), BackendError>;
    /// Renders one frame with the given kernel variant.
    fn render(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<RenderedFrame, BackendError>;
    /// Device memory the backend holds for the world and its outputs, if it can tell.
    fn gpu_memory_bytes(&self) -> Option<u64> {
        None
    }
    /// How the world reached the device so far ([`UploadStats`]; zeros where the backend does not
    /// count).
    fn upload_stats(&self) -> UploadStats {
        UploadStats::default()
    }

    /// Makes the world `spec` describes on the device (replacing any previous one). The GPU
    /// backends generate it there (`resident::plan_generation`); the default generates on the host
    /// and uploads, which is what the CPU backend does. Returns the device time, if measured.
    fn generate_world(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
        spec.validate()
            .map_err(|e| BackendError::Invalid(e.to_string()))?;
        let world = spec
            .generate_host()
            .map_err(|e| BackendError::Invalid(e.to_string()))?;
        self.upload_world(&world)?;
        Ok(None)
    }

    /// Makes the world `spec` describes with its dense chunks stored as `storage` says. Sparse
    /// storage is made on the device where the backend packs there ([`Backend::pack_device`]:
    /// `sparse::device_generate_sparse`, only 8 header words a chunk read back); otherwise the
    /// world is generated on the host and uploaded sparsely. Returns the generation's device time,
    /// if measured.
    fn generate_world_as(
        &mut self,
        spec: &GenSpec,
        storage: Storage,
    ) -> Result<Option<f64>, BackendError> {
        if storage == Storage::Dense {
            return self.generate_world(spec);
        }
        if let Some(d) = self.pack_device() {
            return Ok(crate::sparse::device_generate_sparse(d, spec)?.generate_gpu_ms);
        }
        spec.validate()
            .map_err(|e| BackendError::Invalid(e.to_string()))?;
        let world = spec
            .generate_host()
            .map_err(|e| BackendError::Invalid(e.to_string()))?;
        self.upload_world_as(&world, Storage::Sparse)?;
        Ok(None)
    }

    /// The device half of packing a generated world sparsely (GPU backends; `None`: the backend
    /// packs on the host).
    fn pack_device(&mut self) -> Option<&mut dyn crate::sparse::PackDevice> {
        None
    }

    /// Starts making `spec` on the device a few chunks at a time, nearest to `near` (world voxels
    /// x, z) first, so that frames can show the world while it grows; [`Backend::step_generation`]
    /// makes the next chunks. The default makes everything at once (then there is nothing to step).
    fn begin_generation(&mut self, spec: &GenSpec, near: [f64; 2]) -> Result<(), BackendError> {
        let _ = near;
        self.generate_world(spec).map(|_| ())
    }

    /// Makes up to `max_chunks` more chunks of the generation `begin_generation` started (queued
    /// on the device, not waited for); returns `(chunks made, chunks in the world)`.
    fn step_generation(&mut self, max_chunks: usize) -> Result<(usize, usize), BackendError> {
        let _ = max_chunks;
        Ok((1, 1))
    }

    /// Streaming (`stream.rs`): replaces any world with a pool of `slots` empty chunk slots (fewer
    /// where the device has less room) and a `window`-sized grid with no chunk; returns the slots
    /// allocated. Device memory stays as allocated here for the whole stream.
    fn stream_begin(
        &mut self,
        source: &StreamSource,
        slots: usize,
        window: [u32; 2],
    ) -> Result<usize, BackendError> {
        match self.device_stream() {
            Some(d) => crate::stream::device_begin(d, source, slots, window),
            None => Err(no_streaming()),
        }
    }

    /// Streaming: points the grid at `up`'s window, gives its slots their new chunks, makes the
    /// generated ones on the device and writes the restored ones (queued, not waited for).
    fn stream_apply(
        &mut self,
        source: &StreamSource,
        up: &StreamUpdate,
    ) -> Result<(), BackendError> {
        match self.device_stream() {
            Some(d) => crate::stream::device_apply(d, source, up),
            None => Err(no_streaming()),
        }
    }

    /// The device half of streaming (GPU backends; `None`: the backend streams itself or not at
    /// all).
    fn device_stream(&mut self) -> Option<&mut dyn crate::stream::StreamDevice> {
        None
    }

    /// Host copies of the resident chunks `coords` (read back from the device by GPU backends);
    /// chunks that are not resident are left out.
    fn fetch_chunks(&mut self, coords: &[ChunkCoord]) -> Result<Vec<Chunk>, BackendError>;

    /// Replaces resident chunks with `chunks` (same world rectangle; a chunk outside it is an
    /// error), e.g. after a host edit or to carry edits over to another backend.
    fn write_chunks(&mut self, chunks: &[&Chunk]) -> Result<(), BackendError>;

    /// Renders a frame for display. The default renders the full `PixelOut` frame and keeps its
    /// colours and distances (what the CPU backend has anyway); GPU backends run `DISPLAY`
    /// kernels and read back at most 4 bytes a pixel.
    fn render_display(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<DisplayFrame, BackendError>;

    /// The hit distance at pixel `(x, y)` of the frame `render_display` last handed over.
    fn pick(&mut self, x: u32, y: u32) -> Result<Pick, BackendError>;

    /// How many frames the colours `render_display` hands over lag behind the frame it was asked
    /// for (1 for a double-buffered read-back: frame n − 1 arrives while frame n renders).
    fn display_lag(&self) -> u64 {
        0
    }

    /// Bytes read back from the device since the backend was made.
    fn bytes_read_back(&self) -> u64 {
        0
    }

    /// Applies `stroke` to the world on the device: gather, brush, scatter, occupancy and boxes run
    /// there (`resident::plan_stroke`), and the replaced values come back off the critical path for
    /// undo. `Ok(None)`: the stroke misses the world. Provided through [`Backend::device_world`];
    /// without one — the CPU backend — it reports [`BackendError::Unsupported`], and the caller
    /// edits host copies and writes them.
    fn device_stroke(&mut self, stroke: &Stroke) -> Result<Option<DeviceEdit>, BackendError> {
        match self.device_world() {
            Some(d) => crate::resident::device_stroke(d, stroke),
            None => Err(no_device_edits()),
        }
    }

    /// The values a device edit replaced (the box grown by one, x fastest), for its undo; waits
    /// for their read-back if it has not arrived yet. Each ticket can be taken once.
    fn take_undo(&mut self, ticket: u64) -> Result<Vec<f32>, BackendError> {
        match self.device_world() {
            Some(d) => d.take_undo(ticket),
            None => Err(no_device_edits()),
        }
    }

    /// Writes `values` (as [`Backend::take_undo`] returned them) back into the box `lo..lo + dims`
    /// on the device; returns the chunks written.
    fn device_restore(
        &mut self,
        lo: [i32; 3],
        dims: [u32; 3],
        values: &[f32],
    ) -> Result<Vec<ChunkCoord>, BackendError> {
        match self.device_world() {
            Some(d) => crate::resident::device_restore(d, lo, dims, values),
            None => Err(no_device_edits()),
        }
    }

    /// Device time of the device edit `ticket`, once its read-back has arrived.
    fn edit_gpu_ms(&mut self, ticket: u64) -> Option<f64> {
        self.device_world()?.edit_gpu_ms(ticket)
    }

    /// The colours of the frame `render_display` last handed over, read back on request (a
    /// screenshot, a test): `(width, height, RGBA8 words)`.
    fn read_display(&mut self) -> Result<(u32, u32, Vec<u32>), BackendError> {
        Err(BackendError::Unsupported {
            backend: "this",
            what: "read back its display frame",
        })
    }

    /// Answers a batch of ray and sphere queries against the world the backend holds, with the
    /// traversal settings of `frame` (method, flags, iso, step bound, normal offset; its grid,
    /// chunk size and precision must be the world's) compiled as `kernel`: one dispatch, only the
    /// results read back (`crate::query`, CPU twin `reference::query`).
    fn query(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
        queries: &[QueryIn],
    ) -> Result<QueryBatch, BackendError> {
        match self.device_world() {
            Some(d) => crate::resident::device_query(d, frame, kernel, queries),
            None => Err(BackendError::Unsupported {
                backend: "this",
                what: "answer batched queries",
            }),
        }
    }

    /// The device half of the resident world's edits and queries (GPU backends; `None`: the
    /// backend edits host copies, and answers queries itself or not at all).
    fn device_world(&mut self) -> Option<&mut dyn crate::resident::DeviceWorld> {
        None
    }
}

fn no_streaming() -> BackendError {
    BackendError::Unsupported {
        backend: "this",
        what: "stream a world",
    }
}

fn no_device_edits() -> BackendError {
    BackendError::Unsupported {
        backend: "this",
        what: "edit on the device",
    }
}

pub use crate::error::{check_variant, refuse_sparse};

/// What a GPU backend uploads for `world` stored as `storage`, in pages of at most
/// `max_page_words`: the layout, its records, the occupancy buffer and every page's words.
#[derive(Debug)]
pub struct WorldUpload {
    pub packed: PackedWorld,
    pub records: Vec<crate::layout::ChunkRecord>,
    pub occupancy: Vec<u32>,
    pub pages: Vec<Vec<u32>>,
    /// What making it cost on the host.
    pub pack: HostPack,
}

/// The host side of an upload, for reports ([`Backend::last_pack`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HostPack {
    /// The layout's sparse statistics (zero for dense storage).
    pub sparse: crate::sparse::SparseStats,
    /// Host time of the layout, the occupancy buffer and the pages (ms).
    pub ms: f64,
}

impl WorldUpload {
    pub fn new(
        world: &World,
        storage: Storage,
        max_page_words: usize,
    ) -> Result<WorldUpload, BackendError> {
        let t = std::time::Instant::now();
        let policy = PagePolicy::Pooled { max_page_words };
        let packed = PackedWorld::layout_storage(world, policy, storage)?;
        let records = packed.records.clone();
        let occupancy = packed.occupancy(world);
        let pages = (0..packed.page_words.len())
            .map(|p| packed.page(world, p))
            .collect();
        let pack = HostPack {
            sparse: packed.sparse_stats,
            ms: t.elapsed().as_secs_f64() * 1e3,
        };
        Ok(WorldUpload {
            packed,
            records,
            occupancy,
            pages,
            pack,
        })
    }

    /// Words written from the host: occupancy and pages.
    pub fn words(&self) -> usize {
        self.occupancy.len() + self.pages.iter().map(Vec::len).sum::<usize>()
    }
}

/// The CPU backend's stream: each slot's chunk, the window origin and size.
type CpuStream = (Vec<Option<ChunkCoord>>, ChunkCoord, [u32; 2]);

/// The CPU reference as a backend (rayon over rows).
#[derive(Debug, Default)]
pub struct CpuBackend {
    world: Option<(World, PackedWorld, Vec<u32>)>,
    storage: Storage,
    /// Streaming: each slot's chunk and the window (the CPU's pool is its world's chunks).
    stream: Option<CpuStream>,
    /// The last display frame's size, colours and hit distances (for `pick`, `read_display`).
    last_display: Option<(u32, u32, Vec<u32>, Vec<f32>)>,
    frames: u64,
}

impl CpuBackend {
    pub fn new() -> CpuBackend {
        CpuBackend::default()
    }

    /// The layout of the backend's world after a change: the stream's window when streaming.
    fn relayout(
        stream: &Option<CpuStream>,
        world: &World,
        storage: Storage,
    ) -> Result<PackedWorld, BackendError> {
        Ok(match stream {
            Some((_, origin, window)) => crate::stream::window_layout(world, *origin, *window)?,
            None => PackedWorld::layout_storage(world, PagePolicy::PerChunk, storage)?,
        })
    }
}

impl Backend for CpuBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "cpu",
            device: format!("CPU reference ({} threads)", rayon::current_num_threads()),
            driver: "rust".into(),
        }
    }
    fn upload_world(&mut self, world: &World) -> Result<(), BackendError> {
        self.upload_world_as(world, Storage::Dense)
    }
    fn upload_world_as(&mut self, world: &World, storage: Storage) -> Result<(), BackendError> {
        let packed = PackedWorld::layout_storage(world, PagePolicy::PerChunk, storage)?;
        let occ = packed.occupancy(world);
        self.world = Some((world.clone(), packed, occ));
        self.storage = storage;
        self.stream = None;
        Ok(())
    }
    fn update_chunks(&mut self, world: &World, touched: &[ChunkCoord]) -> Result<(), BackendError> {
        // Copy only the touched chunks into the backend's own world, then redo the (cheap) layout.
        let Some((own, _, _)) = self.world.as_mut() else {
            return self.upload_world(world);
        };
        if own.desc != world.desc {
            return self.upload_world(world);
        }
        for c in touched {
            if let Some(chunk) = world.chunk(*c) {
                own.insert_chunk(chunk.clone());
            }
        }
        let packed = Self::relayout(&self.stream, own, self.storage)?;
        let occ = packed.occupancy(own);
        let (_, p, o) = self.world.as_mut().expect("checked above");
        *p = packed;
        *o = occ;
        Ok(())
    }
    fn render(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<RenderedFrame, BackendError> {
        check_variant(kernel, frame)?;
        let (world, packed, occ) = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let pages = packed.pages(world);
        let view = SceneView {
            records: &packed.records,
            grid: &packed.grid,
            occupancy: occ,
            pages: &pages,
        };
        Ok(RenderedFrame {
            pixels: render_frame(frame, &view),
            gpu_ms: None,
        })
    }

    fn stream_begin(
        &mut self,
        source: &StreamSource,
        slots: usize,
        window: [u32; 2],
    ) -> Result<usize, BackendError> {
        let world = World::new(source.desc).map_err(|e| BackendError::Invalid(e.to_string()))?;
        let origin = ChunkCoord { x: 0, z: 0 };
        let packed = crate::stream::window_layout(&world, origin, window)?;
        self.world = Some((world, packed, vec![0]));
        self.storage = Storage::Dense;
        self.stream = Some((vec![None; slots], origin, window));
        Ok(slots)
    }

    fn stream_apply(
        &mut self,
        source: &StreamSource,
        up: &StreamUpdate,
    ) -> Result<(), BackendError> {
        let (slots, origin, window) = self.stream.as_mut().ok_or(BackendError::NoWorld)?;
        let (world, _, _) = self.world.as_mut().ok_or(BackendError::NoWorld)?;
        if up.grid_dims != *window || world.desc != source.desc {
            return Err(BackendError::Invalid(
                "stream: the update is for another stream".into(),
            ));
        }
        for c in &up.restore {
            crate::stream::check_restore(&world.desc, c)?;
        }
        for &(s, c) in &up.assign {
            let count = slots.len();
            let slot = slots
                .get_mut(s as usize)
                .ok_or_else(|| BackendError::Invalid(format!("stream: slot {s} of {count}")))?;
            if let Some(old) = slot.replace(c) {
                world.remove_chunk(old);
            }
        }
        for &s in &up.generate {
            if let Some(c) = slots.get(s as usize).copied().flatten() {
                world.insert_chunk(source.chunk(c));
            }
        }
        for c in &up.restore {
            world.insert_chunk(c.clone());
        }
        *origin = up.grid_origin;
        let packed = crate::stream::window_layout(world, up.grid_origin, *window)?;
        let occ = packed.occupancy(world);
        let (_, p, o) = self.world.as_mut().expect("checked above");
        *p = packed;
        *o = occ;
        Ok(())
    }

    fn fetch_chunks(&mut self, coords: &[ChunkCoord]) -> Result<Vec<Chunk>, BackendError> {
        let (world, _, _) = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        Ok(coords
            .iter()
            .filter_map(|c| world.chunk(*c).cloned())
            .collect())
    }

    fn write_chunks(&mut self, chunks: &[&Chunk]) -> Result<(), BackendError> {
        let (world, _, _) = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        for c in chunks {
            if world.chunk(c.coord).is_none() {
                return Err(BackendError::Invalid(format!(
                    "chunk ({}, {}) is not part of the world",
                    c.coord.x, c.coord.z
                )));
            }
            c.check_finite(&world.desc)
                .map_err(|e| BackendError::Invalid(e.to_string()))?;
        }
        let (mut world, _, _) = self.world.take().expect("checked above");
        for c in chunks {
            world.insert_chunk((*c).clone());
        }
        let packed = Self::relayout(&self.stream, &world, self.storage)?;
        let occ = packed.occupancy(&world);
        self.world = Some((world, packed, occ));
        Ok(())
    }

    fn render_display(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<DisplayFrame, BackendError> {
        let r = self.render(frame, kernel)?;
        self.frames += 1;
        let colors: Vec<u32> = r.pixels.iter().map(|p| p.color).collect();
        let dists = r.pixels.iter().map(|p| p.dist).collect();
        self.last_display = Some((frame.width, frame.height, colors.clone(), dists));
        Ok(DisplayFrame {
            colors: Some(colors.into()),
            gpu_ms: None,
            bytes_read_back: 0,
            frame_index: self.frames,
        })
    }

    fn pick(&mut self, x: u32, y: u32) -> Result<Pick, BackendError> {
        let (w, h, _, dists) = self.last_display.as_ref().ok_or(BackendError::NoWorld)?;
        if x >= *w || y >= *h {
            return Err(BackendError::Invalid(format!(
                "pixel ({x}, {y}) outside the {w}x{h} frame"
            )));
        }
        let d = dists[(y * w + x) as usize];
        Ok(Pick {
            dist: (d != MISS_DISTANCE).then_some(d),
            bytes_read_back: 0,
        })
    }

    fn read_display(&mut self) -> Result<(u32, u32, Vec<u32>), BackendError> {
        let (w, h, colors, _) = self.last_display.as_ref().ok_or(BackendError::NoWorld)?;
        Ok((*w, *h, colors.clone()))
    }

    fn query(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
        queries: &[QueryIn],
    ) -> Result<QueryBatch, BackendError> {
        let held = self.world.as_ref().map(|(w, p, _)| (&w.desc, p));
        check_query_batch(frame, kernel, queries, held)?;
        let (world, packed, occ) = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let pages = packed.pages(world);
        let view = SceneView {
            records: &packed.records,
            grid: &packed.grid,
            occupancy: occ,
            pages: &pages,
        };
        Ok(QueryBatch {
            results: query_batch(frame, &view, queries),
            gpu_ms: None,
        })
    }
}

/// Calls `f` with the CPU reference's view of `world` (one page per chunk), for tests and tools
/// that call reference functions directly.
pub fn with_reference_view<R>(
    world: &World,
    f: impl FnOnce(&SceneView) -> R,
) -> Result<R, BackendError> {
    with_reference_view_as(world, Storage::Dense, f)
}

/// [`with_reference_view`] with the dense chunks stored as `storage` says.
pub fn with_reference_view_as<R>(
    world: &World,
    storage: Storage,
    f: impl FnOnce(&SceneView) -> R,
) -> Result<R, BackendError> {
    let packed = PackedWorld::layout_storage(world, PagePolicy::PerChunk, storage)?;
    let occ = packed.occupancy(world);
    let pages = packed.pages(world);
    let view = SceneView {
        records: &packed.records,
        grid: &packed.grid,
        occupancy: &occ,
        pages: &pages,
    };
    Ok(f(&view))
}

/// Renders with the CPU reference directly (no backend state), for tests and tools.
pub fn render_reference(
    world: &World,
    frame: &FrameUniform,
) -> Result<Vec<PixelOut>, BackendError> {
    with_reference_view(world, |view| render_frame(frame, view))
}

/// [`render_reference`] with the dense chunks stored as `storage` says.
pub fn render_reference_as(
    world: &World,
    storage: Storage,
    frame: &FrameUniform,
) -> Result<Vec<PixelOut>, BackendError> {
    with_reference_view_as(world, storage, |view| render_frame(frame, view))
}
