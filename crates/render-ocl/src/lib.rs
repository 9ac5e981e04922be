//! isoterra's traversal kernel in OpenCL C 1.2 (`shaders/cl/`), driven through the `ocl` crate.
//!
//! Contract: the kernel computes exactly what `terrain_core::reference::render::render_pixel`
//! computes, operation for operation — the same float operations in the same order, no FMA
//! contraction (`#pragma OPENCL FP_CONTRACT OFF`, no `-cl-mad-enable`, no fast-math options), no
//! precision-relaxed builtins. Division and `sqrt` are correctly rounded (as in Rust) where the
//! device supports `-cl-fp32-correctly-rounded-divide-sqrt`, which [`OclBackend`] then passes; the
//! only remaining differences are the device's `exp`/`cos` (a few ULP), which the tests absorb with
//! named colour tolerances. Hit ids are compared exactly.
//!
//! Variants: one program per [`terrain_core::KernelConfig`] and output kind (`PixelOut` frames, or
//! `DISPLAY` frames of colours and distances), built from the same concatenated source with `-D`
//! options from `KernelConfig::defines()` (plus `-D DISPLAY=1`) and cached ([`source`] has the
//! details).
//!
//! The world on the device: the resident layout of `terrain_core::resident` (a dense slot for every
//! chunk), uploaded from a host world or generated on the device (`generate_chunk`, then the
//! occupancy kernels of `shaders/cl/occupancy.cl`), with chunks fetched and written on request
//! (`resident`, private); brush strokes run there too (gather, brush, scatter, occupancy; `edit`,
//! private). Display frames are double-buffered and read back asynchronously, colours
//! only (`display`, private).
//!
//! Storage: samples live in up to `MAX_SAMPLE_PAGES` = 12 buffers (`PagePolicy::Pooled`, pages of at
//! most `min(CL_DEVICE_MAX_MEM_ALLOC_SIZE, 2 GiB)`). All sample reads go through one kernel
//! function (`decode_sample`) and one host type (the private `SampleStorage`), so a second fetch
//! path (3D images) can be added beside the buffers without touching traversal or shading.

pub mod backend;
pub mod clocks;
pub mod compute;
mod display;
mod edit;
pub mod fetch;
mod pack;
pub mod program_cache;
mod query;
mod resident;
pub mod source;

pub use backend::{list_devices, DeviceListing, OclBackend, OclOptions, UploadStats};
pub use clocks::{hold_clocks, ClockHold};
pub use compute::{
    BrushOutput, ComputeError, GatherOutput, GeneratedChunks, GeneratedSamples, OccupancyOutput,
    OclCompute, ScatterOutput,
};
pub use pack::WorldWords;
pub use program_cache::{BuildOrigin, BuildStats, ProgramBuild};
pub use source::{check_defines, render_source, write_generated_header, SourceFile, SOURCES};
