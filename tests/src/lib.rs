//! Shared by the cross-backend tests: the three backends, opened once per test binary, and loud
//! skipping when a device is missing (a failure with `ISOTERRA_REQUIRE_GPU=1`).

use std::sync::{Mutex, MutexGuard, OnceLock};

use render_ocl::{OclBackend, OclOptions};
use render_wgpu::{WgpuBackend, WgpuOptions};
use terrain_core::backend::Backend;
use terrain_core::world::{Chunk, ChunkData};

pub fn require_gpu() -> bool {
    std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// wgpu/Vulkan loaders warn without XDG_RUNTIME_DIR; give them a private one.
fn set_runtime_dir() {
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
        // Called once, before wgpu starts any thread (inside the OnceLock of `wgpu()`).
        std::env::set_var("XDG_RUNTIME_DIR", &dir);
    }
}

static WGPU: OnceLock<Result<Mutex<WgpuBackend>, String>> = OnceLock::new();
static OCL: OnceLock<Result<Mutex<OclBackend>, String>> = OnceLock::new();

fn skip_or_fail(test: &str, what: &str, e: &str) {
    assert!(
        !require_gpu(),
        "{test}: ISOTERRA_REQUIRE_GPU=1 but {what} is unavailable: {e}"
    );
    eprintln!("SKIPPED {test}: {what} unavailable: {e}");
}

pub fn wgpu(test: &str) -> Option<MutexGuard<'static, WgpuBackend>> {
    let b = WGPU.get_or_init(|| {
        set_runtime_dir();
        WgpuBackend::new(&WgpuOptions {
            adapter: std::env::var("ISOTERRA_WGPU_ADAPTER").ok(),
            verbose: false,
            ..Default::default()
        })
        .map(Mutex::new)
        .map_err(|e| e.to_string())
    });
    match b {
        Ok(m) => Some(m.lock().unwrap_or_else(|p| p.into_inner())),
        Err(e) => {
            skip_or_fail(test, "a wgpu adapter", e);
            None
        }
    }
}

pub fn ocl(test: &str) -> Option<MutexGuard<'static, OclBackend>> {
    let b = OCL.get_or_init(|| {
        OclBackend::new(&OclOptions {
            platform: None,
            device: std::env::var("ISOTERRA_OCL_DEVICE").ok(),
        })
        .map(Mutex::new)
        .map_err(|e| e.to_string())
    });
    match b {
        Ok(m) => Some(m.lock().unwrap_or_else(|p| p.into_inner())),
        Err(e) => {
            skip_or_fail(test, "an OpenCL device", e);
            None
        }
    }
}

/// Names the device of a backend, for messages.
pub fn device_of(b: &dyn Backend) -> String {
    let i = b.info();
    format!("{} {}", i.backend, i.device)
}

/// Expands `fn name(b: &mut dyn Backend)` test bodies into `cpu::name`, `gpu_wgpu::name` and
/// `gpu_ocl::name` tests (a missing device skips loudly, or fails with `ISOTERRA_REQUIRE_GPU=1`).
#[macro_export]
macro_rules! on_every_backend {
    ($($name:ident),* $(,)?) => {
        mod cpu {
            $(#[test] fn $name() {
                super::$name(&mut ::terrain_core::backend::CpuBackend::new());
            })*
        }
        mod gpu_wgpu {
            $(#[test] fn $name() {
                let Some(mut b) = $crate::wgpu(concat!(stringify!($name), "_wgpu")) else { return };
                super::$name(&mut *b);
            })*
        }
        mod gpu_ocl {
            $(#[test] fn $name() {
                let Some(mut b) = $crate::ocl(concat!(stringify!($name), "_ocl")) else { return };
                super::$name(&mut *b);
            })*
        }
    };
}

/// The first difference between two chunks, for messages (`None`: equal).
pub fn chunk_diff(a: &Chunk, b: &Chunk) -> Option<String> {
    if a == b {
        return None;
    }
    let what = match (&a.data, &b.data) {
        (
            ChunkData::Dense {
                samples: s1,
                occupancy: o1,
            },
            ChunkData::Dense {
                samples: s2,
                occupancy: o2,
            },
        ) => {
            if let Some(i) = s1.iter().zip(s2).position(|(x, y)| x != y) {
                format!("sample word {i}: {:#x} vs {:#x}", s1[i], s2[i])
            } else if let Some(i) = o1.words.iter().zip(&o2.words).position(|(x, y)| x != y) {
                format!(
                    "occupancy word {i}: {:#x} vs {:#x}",
                    o1.words[i], o2.words[i]
                )
            } else {
                format!(
                    "box {}..{} vs {}..{}",
                    o1.y_min, o1.y_max, o2.y_min, o2.y_max
                )
            }
        }
        (x, y) => format!("{} vs {}", kind(x), kind(y)),
    };
    Some(format!("chunk ({}, {}): {what}", a.coord.x, a.coord.z))
}

fn kind(d: &ChunkData) -> String {
    match d {
        ChunkData::Dense { .. } => "dense".into(),
        ChunkData::Uniform { value } => format!("uniform {value}"),
    }
}
