//! isoterra's traversal kernel as a WGSL compute shader through wgpu.
//!
//! - [`shaders`]: the kernel sources (`shaders/wgsl/*.wgsl`, one file per stage, each the twin of the
//!   module with the same stem in `terrain_core::reference`), the generated shared header, composition
//!   of a [`KernelConfig`](terrain_core::KernelConfig) variant and naga validation (no GPU needed).
//! - [`preprocess`]: the `#ifdef`/`#if` preprocessor that specialises the kernel.
//! - [`WgpuBackend`]: the `terrain_core::backend::Backend` implementation.
//! - `resident`: the world made and kept on the device (generation, occupancy, boxes, chunk fetches
//!   and writes), after `terrain_core::resident`'s recipe.
//! - `pack`: sparse packing on the device (`terrain_core::sparse::PackDevice`, kernels
//!   `pack.wgsl`, CPU twin `terrain_core::reference::pack`).
//! - `query`: the batched ray and sphere queries on the resident world (`Backend::query`, CPU twin
//!   `terrain_core::reference::query`).
//! - [`spirv`]: kernels as naga's SPIR-V with Vulkan float controls (`DenormPreserve`) through
//!   wgpu's passthrough, where the driver offers them ([`ShaderFactory`]).
//! - [`compute`]: GPU chunk generation and the brush kernel ([`GpuCompute`]), on the backend's device.
//!
//! Contract: for every pixel the kernel computes what `terrain_core::reference::render::render_pixel`
//! computes, operation for operation; differences come only from the device's float arithmetic
//! (contraction into FMA, `cos`/`exp`/division ULP), which the tests bound with named tolerances.

pub mod backend;
pub mod compute;
pub mod fetch;
mod pack;
pub mod preprocess;
mod query;
mod resident;
pub mod shaders;
pub mod spirv;

pub use backend::{UploadStats, WgpuBackend, WgpuOptions};
pub use compute::{BrushOutput, ComputeError, GeneratedChunks, GeneratedSamples, GpuCompute};
pub use pack::WorldWords;
pub use preprocess::{Composed, PreprocessError};
pub use shaders::{generated_header, write_generated_header, ShaderError};
pub use spirv::{FloatControls, ShaderFactory};

/// Gives the process a private `XDG_RUNTIME_DIR` (mode 700) where it has none: the wgpu/Vulkan
/// loaders warn without one. Call it before wgpu starts any thread (the tests call it once, inside
/// the `OnceLock` that opens their shared backend).
pub fn ensure_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("isoterra-xdg-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_ok() {
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
        }
        std::env::set_var("XDG_RUNTIME_DIR", &dir);
    }
}
