//! Constructing backends by name, and the header generator.

use std::path::Path;

use anyhow::{bail, Context, Result};
use terrain_core::backend::{Backend, CpuBackend};

/// The backend names every command accepts.
pub const NAMES: [&str; 3] = ["wgpu", "ocl", "cpu"];

/// Builds backend `name`. `device` is a case-insensitive substring of the adapter (wgpu) or device
/// (OpenCL) name; for OpenCL it may be `PLATFORM/DEVICE`. The chosen device is printed on stderr.
pub fn make(name: &str, device: Option<&str>) -> Result<Box<dyn Backend>> {
    match name {
        "cpu" => Ok(Box::new(CpuBackend::new())),
        "wgpu" => {
            let opts = render_wgpu::WgpuOptions {
                adapter: device.map(str::to_string),
                ..Default::default()
            };
            Ok(Box::new(
                render_wgpu::WgpuBackend::new(&opts).context("starting the wgpu backend")?,
            ))
        }
        "ocl" => {
            let (platform, device) = match device {
                Some(d) => match d.split_once('/') {
                    Some((p, d)) => (Some(p.to_string()), Some(d.to_string())),
                    None => (None, Some(d.to_string())),
                },
                None => (None, None),
            };
            let opts = render_ocl::OclOptions { platform, device };
            Ok(Box::new(
                render_ocl::OclBackend::new(&opts).context("starting the OpenCL backend")?,
            ))
        }
        other => bail!(
            "unknown backend `{other}` (expected one of {})",
            NAMES.join(", ")
        ),
    }
}

/// Regenerates `shaders/wgsl/shared.wgsl` and `shaders/cl/shared.h` below `root`.
pub fn gen_headers(root: &Path) -> Result<()> {
    let w = render_wgpu::write_generated_header(root).context("writing the WGSL header")?;
    let c = render_ocl::write_generated_header(root).context("writing the OpenCL header")?;
    eprintln!(
        "wrote {} and {} (rebuild to embed them)",
        w.display(),
        c.display()
    );
    Ok(())
}
