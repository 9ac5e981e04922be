//! isoterra's core: density generation, chunk layout, occupancy bitfields, the GPU data layout, and
//! the CPU reference of the whole rendering pipeline that both GPU backends are tested against.
//!
//! The crate owns the truth. Shared structs and constants live in [`layout`] and are generated into
//! the WGSL and OpenCL C headers; [`reference`] renders exactly what the kernels render. World files,
//! import and mesh export live in the `terrain-io` crate.

pub mod accuracy;
pub mod backend;
pub mod camera;
pub mod codec;
pub mod collide;
pub mod compare;
pub mod compute;
pub mod config;
pub mod edit;
pub mod error;
pub mod generator;
pub mod kernels;
pub mod layout;
pub mod occupancy;
pub mod packed;
pub mod query;
pub mod reference;
pub mod resident;
pub mod scene;
mod scene_toml;
pub mod sparse;
pub mod stats;
pub mod stream;
pub mod world;

pub use config::{Feature, Features, KernelConfig, Method, Precision};
pub use layout::{ChunkRecord, FrameUniform, PixelOut};
