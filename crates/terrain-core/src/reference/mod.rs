//! The CPU reference of the whole pipeline: what both GPU kernels compute, function by function.
//!
//! Each module has a twin with the same stem in `shaders/wgsl/` and `shaders/cl/`, with the same
//! function names; deviations are stated at the top of each module. The reference is GPU-shaped on
//! purpose (per-invocation functions, explicit loops, flat buffers through [`SceneView`]).

pub mod brush;
pub mod edit;
pub mod fetch;
pub mod generate;
pub mod intersect;
pub mod occupancy;
pub mod oracle;
pub mod pack;
pub mod query;
pub mod raygen;
pub mod render;
pub mod sample;
pub mod shade;
pub mod traverse;

use crate::layout::ChunkRecord;
use crate::Precision;

/// The precision of a kernel parameter's `PRECISION_*` code (f32 for an unknown one, as the
/// kernels' `default:` branches read it).
pub(crate) fn precision(code: u32) -> Precision {
    Precision::ALL
        .into_iter()
        .find(|p| p.code() == code)
        .unwrap_or(Precision::F32)
}

/// The buffers a kernel binds, as slices.
#[derive(Clone, Copy, Debug)]
pub struct SceneView<'a> {
    pub records: &'a [ChunkRecord],
    /// Grid slot → record index or `NO_CHUNK`.
    pub grid: &'a [u32],
    pub occupancy: &'a [u32],
    pub pages: &'a [&'a [u32]],
}
