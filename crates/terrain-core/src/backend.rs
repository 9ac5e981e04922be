//! The interface every renderer implements (CPU reference, wgpu, OpenCL), so the app and the tests
//! switch between them freely. Backends are thin: upload, dispatch, read back.

use crate::config::KernelConfig;
use crate::layout::{FrameUniform, PixelOut};
use crate::packed::{PackedWorld, PagePolicy};
use crate::reference::render::render_frame;
use crate::reference::SceneView;
use crate::world::{ChunkCoord, World};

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

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("no suitable device: {0}")]
    NoDevice(String),
    #[error("kernel `{kernel}` failed to build:\n{log}")]
    Build { kernel: String, log: String },
    #[error(transparent)]
    Pack(#[from] crate::packed::PackError),
    #[error("frame does not match kernel variant `{0}`")]
    VariantMismatch(String),
    #[error("no world uploaded")]
    NoWorld,
    #[error("{backend} device error: {message}")]
    Device {
        backend: &'static str,
        message: String,
    },
}

pub trait Backend {
    fn info(&self) -> BackendInfo;
    /// Uploads the whole world (replacing any previous one).
    fn upload_world(&mut self, world: &World) -> Result<(), BackendError>;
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
}

/// The CPU reference as a backend (rayon over rows).
#[derive(Debug, Default)]
pub struct CpuBackend {
    world: Option<(World, PackedWorld, Vec<u32>)>,
}

impl CpuBackend {
    pub fn new() -> CpuBackend {
        CpuBackend::default()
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
        let packed = PackedWorld::layout(world, PagePolicy::PerChunk)?;
        let occ = packed.occupancy(world);
        self.world = Some((world.clone(), packed, occ));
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
        let packed = PackedWorld::layout(own, PagePolicy::PerChunk)?;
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
        if !kernel.accepts(frame) {
            return Err(BackendError::VariantMismatch(kernel.label()));
        }
        let (world, packed, occ) = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let pages = packed.per_chunk_pages(world);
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
}

/// Renders with the CPU reference directly (no backend state), for tests and tools.
pub fn render_reference(
    world: &World,
    frame: &FrameUniform,
) -> Result<Vec<PixelOut>, BackendError> {
    let packed = PackedWorld::layout(world, PagePolicy::PerChunk)?;
    let occ = packed.occupancy(world);
    let pages = packed.per_chunk_pages(world);
    let view = SceneView {
        records: &packed.records,
        grid: &packed.grid,
        occupancy: &occ,
        pages: &pages,
    };
    Ok(render_frame(frame, &view))
}
