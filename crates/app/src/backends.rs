//! Constructing the GPU backends by name.

use anyhow::{bail, Result};
use terrain_core::backend::Backend;

pub fn gpu_backend(name: &str, _device: Option<&str>) -> Result<Box<dyn Backend>> {
    bail!("backend `{name}` is not available in this build (cpu only so far)")
}

pub fn gen_headers() -> Result<()> {
    bail!("gen-headers: not wired yet")
}
