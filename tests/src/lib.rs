//! Shared by the cross-backend tests: the three backends, opened once per test binary, the GPU
//! backends' compute objects, the macros that expand one test body per backend, and loud skipping
//! when a device is missing (a failure with `ISOTERRA_REQUIRE_GPU=1`).

use std::sync::{Mutex, MutexGuard, OnceLock};

use render_ocl::compute::OclCompute;
use render_ocl::{OclBackend, OclOptions};
use render_wgpu::compute::GpuCompute;
use render_wgpu::{WgpuBackend, WgpuOptions};
use terrain_core::backend::Backend;
use terrain_core::compare::Tolerance;
use terrain_core::compute::ComputeDevice;
use terrain_core::layout::FrameUniform;
use terrain_core::world::World;

pub fn require_gpu() -> bool {
    std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1")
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
        render_wgpu::ensure_runtime_dir();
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

/// The OpenCL kernel against the reference: `KERNEL_VS_REFERENCE` of
/// `crates/render-ocl/tests/common/mod.rs`, where every bound is justified (PoCL: 0 differences).
pub const OCL_VS_REFERENCE: Tolerance = Tolerance {
    id_fraction: 0.002,
    max_rel_dist: 1e-4,
    mean_color: 0.5,
    color_outlier_fraction: 0.005,
};

/// The WGSL kernel against the reference: `KERNEL_VS_REFERENCE` of
/// `crates/render-wgpu/tests/kernel.rs` (justified there; lavapipe: bit-identical ids).
pub const WGPU_VS_REFERENCE: Tolerance = Tolerance {
    id_fraction: 0.001,
    max_rel_dist: 2.0,
    mean_color: 0.1,
    color_outlier_fraction: 0.002,
};

/// Relative distance bound where reference and kernel hit the same voxel (`SAME_ID_MAX_REL_DIST`
/// of `render-wgpu/tests/kernel.rs`); applied to both kernels.
pub const SAME_ID_MAX_REL_DIST: f64 = 1e-4;

/// What the test bodies shared by the GPU backends need beyond [`Backend`]: each backend's own way
/// of saying the same thing.
pub trait GpuBackend: Backend {
    /// Whether the device rounds `/` and `sqrt` correctly (IEEE), so that a kernel avoiding
    /// implementation-rounded builtins equals its CPU twin bit for bit: always on wgpu (a CPU
    /// adapter's are IEEE, elsewhere the kernels correct them, `CR_DIVIDE`),
    /// `-cl-fp32-correctly-rounded-divide-sqrt` on OpenCL (PoCL, NVIDIA).
    fn ieee_divide_sqrt(&self) -> bool;
    /// Caps sample pages at `words` 32-bit words, or restores the device's size with `None`;
    /// applies from the next upload.
    fn set_max_page_words(&mut self, words: Option<usize>);
    /// The kernel's tolerance against the CPU reference (`WGPU_VS_REFERENCE`, `OCL_VS_REFERENCE`).
    fn kernel_vs_reference(&self) -> Tolerance;
    /// Sample pages of the world on the device (0: none).
    fn page_count(&self) -> usize;
}

impl GpuBackend for WgpuBackend {
    fn ieee_divide_sqrt(&self) -> bool {
        // Corrected in the kernels where the adapter's are not (`CR_DIVIDE`).
        true
    }
    fn set_max_page_words(&mut self, words: Option<usize>) {
        self.set_max_page_bytes(words.map(|w| w as u64 * 4));
    }
    fn kernel_vs_reference(&self) -> Tolerance {
        WGPU_VS_REFERENCE
    }
    fn page_count(&self) -> usize {
        self.packed().map_or(0, |p| p.page_words.len())
    }
}

impl GpuBackend for OclBackend {
    fn ieee_divide_sqrt(&self) -> bool {
        self.correctly_rounded_divide_sqrt()
    }
    fn set_max_page_words(&mut self, words: Option<usize>) {
        OclBackend::set_max_page_words(self, words);
    }
    fn kernel_vs_reference(&self) -> Tolerance {
        OCL_VS_REFERENCE
    }
    fn page_count(&self) -> usize {
        self.packed().map_or(0, |p| p.page_words.len())
    }
}

/// For each test body `name` (a function of `&mut dyn GpuBackend`, or of any `&mut dyn` trait the
/// backends coerce to, in the calling module), the tests `gpu_wgpu::name` and `gpu_ocl::name`
/// (skipped loudly without the device, see [`wgpu`] and [`ocl`]). Attributes before a name
/// (`#[ignore = "why"]`) go on both of its tests.
#[macro_export]
macro_rules! on_gpu_backends {
    ($($(#[$m:meta])* $name:ident),* $(,)?) => {
        mod gpu_wgpu {
            $(#[test] $(#[$m])* fn $name() {
                let Some(mut b) = $crate::wgpu(concat!(stringify!($name), "_wgpu")) else { return };
                super::$name(&mut *b);
            })*
        }
        mod gpu_ocl {
            $(#[test] $(#[$m])* fn $name() {
                let Some(mut b) = $crate::ocl(concat!(stringify!($name), "_ocl")) else { return };
                super::$name(&mut *b);
            })*
        }
    };
}

/// What the compute test bodies need beyond [`ComputeDevice`]: each compute object's own way of
/// saying it.
pub trait GpuComputeDevice: ComputeDevice {
    /// Whether kernel calls report `gpu_ms` (wgpu timestamp queries, an OpenCL profiling queue).
    fn has_timestamps(&self) -> bool;
}

impl GpuComputeDevice for GpuCompute {
    fn has_timestamps(&self) -> bool {
        GpuCompute::has_timestamps(self)
    }
}

impl GpuComputeDevice for OclCompute {
    fn has_timestamps(&self) -> bool {
        OclCompute::has_timestamps(self)
    }
}

/// The compute kernels on the binary's wgpu device (`GpuCompute::new`); a build error fails `test`.
pub fn wgpu_compute(b: &WgpuBackend, test: &str) -> GpuCompute {
    GpuCompute::new(b).unwrap_or_else(|e| panic!("{test}: GpuCompute::new: {e}"))
}

/// The compute program on the binary's OpenCL device (`OclCompute::new`); a build error fails `test`.
pub fn ocl_compute(b: &OclBackend, test: &str) -> OclCompute {
    OclCompute::new(b).unwrap_or_else(|e| panic!("{test}: OclCompute::new: {e}"))
}

/// For each test body `name` (a function of `(&dyn GpuComputeDevice, device: &str)` in the calling
/// module), the tests `compute_wgpu::name` (on [`GpuCompute`]) and `compute_ocl::name` (on
/// [`OclCompute`]), each with its backend locked for the test's length and skipped loudly without
/// the device (see [`wgpu`] and [`ocl`]). Attributes before a name go on both of its tests.
#[macro_export]
macro_rules! on_compute_devices {
    ($($(#[$m:meta])* $name:ident),* $(,)?) => {
        mod compute_wgpu {
            $(#[test] $(#[$m])* fn $name() {
                let test = concat!(stringify!($name), "_wgpu");
                let Some(b) = $crate::wgpu(test) else { return };
                let c = $crate::wgpu_compute(&b, test);
                super::$name(&c, &$crate::device_of(&*b));
            })*
        }
        mod compute_ocl {
            $(#[test] $(#[$m])* fn $name() {
                let test = concat!(stringify!($name), "_ocl");
                let Some(b) = $crate::ocl(test) else { return };
                let c = $crate::ocl_compute(&b, test);
                super::$name(&c, &$crate::device_of(&*b));
            })*
        }
    };
}

/// Prints past libtest's output capture (which only catches `print!`/`eprint!`), so that a
/// device's missing feature is seen in a plain `cargo test` run.
pub fn loud(msg: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{msg}");
}

/// Names the device of a backend, for messages.
pub fn device_of(b: &dyn Backend) -> String {
    let i = b.info();
    format!("{} {}", i.backend, i.device)
}

/// Expands `fn name(b: &mut dyn Backend)` test bodies into `cpu::name`, `gpu_wgpu::name` and
/// `gpu_ocl::name` tests (a missing device skips loudly, or fails with `ISOTERRA_REQUIRE_GPU=1`);
/// attributes before a name go on all three.
#[macro_export]
macro_rules! on_every_backend {
    ($($(#[$m:meta])* $name:ident),* $(,)?) => {
        mod cpu {
            $(#[test] $(#[$m])* fn $name() {
                super::$name(&mut ::terrain_core::backend::CpuBackend::new());
            })*
        }
        $crate::on_gpu_backends!($($(#[$m])* $name),*);
    };
}

/// Side of the axis tests' frames: odd, so that the centre column has u = 0 and the centre row
/// v = 0 exactly, and the centre ray is exactly the forward vector.
pub const AXIS_SIZE: u32 = 33;

/// A hand-built camera on `base`: world position (integer: on voxel corners), forward, right and
/// up vectors (already scaled by the field of view).
pub fn hand_frame(
    base: &FrameUniform,
    pos: [i32; 3],
    fwd: [f32; 3],
    right: [f32; 3],
    up: [f32; 3],
) -> FrameUniform {
    let mut f = *base;
    let o = f.frame_origin;
    // Integer differences: the camera sits exactly on a voxel corner in frame coordinates too.
    let cam = [
        (pos[0] - o[0]) as f32,
        (pos[1] - o[1]) as f32,
        (pos[2] - o[2]) as f32,
    ];
    aim(&mut f, cam, fwd, right, up);
    f
}

/// Puts `f`'s camera at `cam` (frame coordinates) with the given forward, right and up vectors
/// (already scaled by the field of view).
pub fn aim(f: &mut FrameUniform, cam: [f32; 3], fwd: [f32; 3], right: [f32; 3], up: [f32; 3]) {
    f.cam_pos = [cam[0], cam[1], cam[2], 0.0];
    f.cam_forward = [fwd[0], fwd[1], fwd[2], 0.0];
    f.cam_right = [right[0], right[1], right[2], 0.0];
    f.cam_up = [up[0], up[1], up[2], 0.0];
}

/// The axis tests' cameras over `world` (frames of [`AXIS_SIZE`]² from `base`): rays parallel to
/// an axis (zero direction components, −0.0 among them, which must behave exactly like +0.0),
/// straight down onto a chunk corner, and a diagonal whose centre ray crosses voxel corners. The
/// centre ray of each is the exact degenerate case.
pub fn axis_cases(base: &FrameUniform, world: &World) -> Vec<(&'static str, FrameUniform)> {
    let t = 0.6f32; // tan(fov / 2): a wide view so that rays fan across many cells
    let d = 0.577_350_26f32; // 1/sqrt(3): equal components, the centre ray crosses voxel corners
    let n = world.chunk_size() as i32;
    let (lo, hi) = world.chunk_bounds().expect("a world with chunks");
    let (x0, z0, x1, z1) = (lo.x * n, lo.z * n, hi.x * n, hi.z * n);
    let (xm, zm) = ((x0 + x1) / 2, (z0 + z1) / 2); // on a chunk corner for an even chunk count
    let down = [0.0, -1.0, 0.0];
    vec![
        (
            "plus-x",
            hand_frame(
                base,
                [x0, n / 2, zm],
                [1.0, 0.0, 0.0],
                [0.0, 0.0, t],
                [0.0, t, 0.0],
            ),
        ),
        (
            "minus-z",
            hand_frame(
                base,
                [xm, n / 2 + 2, z1],
                [0.0, 0.0, -1.0],
                [-t, 0.0, 0.0],
                [0.0, t, 0.0],
            ),
        ),
        (
            "minus-z-negzero",
            hand_frame(
                base,
                [xm, n / 2 + 2, z1],
                [-0.0, -0.0, -1.0],
                [-t, 0.0, -0.0],
                [-0.0, t, 0.0],
            ),
        ),
        (
            "straight-down",
            hand_frame(base, [xm, n + 8, zm], down, [t, 0.0, 0.0], [0.0, 0.0, t]),
        ),
        (
            "straight-down-on-chunk-corner",
            hand_frame(base, [xm, n, zm], down, [0.25, 0.0, 0.0], [0.0, 0.0, 0.25]),
        ),
        (
            "diagonal-through-corners",
            hand_frame(
                base,
                [x0 + 8, n, z0 + 8],
                [d, -d, d],
                [t * 0.7, 0.0, -t * 0.7],
                [-t * 0.4, t * 0.8, -t * 0.4],
            ),
        ),
    ]
}
