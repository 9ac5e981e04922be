//! Shared test scaffolding: one OpenCL backend per test binary (kernel builds on PoCL take seconds,
//! so every test of a binary reuses the programs it has built), loud skipping, named tolerances,
//! diff images.
#![allow(dead_code, reason = "each test binary uses a different subset")]

use std::io::Write;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard, OnceLock};

use render_ocl::{list_devices, OclBackend, OclOptions};
use terrain_core::compare::{compare, write_diff_images, CompareStats, Tolerance};
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::{FrameUniform, PixelOut};
use terrain_core::resident::GenSpec;
use terrain_core::scene::Scene;
use terrain_core::world::{ChunkCoord, WorldDesc};
use terrain_core::Precision;

/// Whether CI demands a device (`ISOTERRA_REQUIRE_GPU=1`): then a missing device fails the test.
pub fn require_device() -> bool {
    std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// Selection from the environment, so the same tests can be pointed at another driver:
/// `ISOTERRA_OCL_PLATFORM`, `ISOTERRA_OCL_DEVICE` (name substrings).
pub fn options() -> OclOptions {
    OclOptions {
        platform: std::env::var("ISOTERRA_OCL_PLATFORM").ok(),
        device: std::env::var("ISOTERRA_OCL_DEVICE").ok(),
    }
}

static BACKEND: OnceLock<Mutex<Result<OclBackend, String>>> = OnceLock::new();

/// Prints past libtest's output capture (which only catches `print!`/`eprint!`), so a skip is
/// visible in a plain `cargo test` run.
pub fn loud(msg: &str) {
    let _ = writeln!(std::io::stderr(), "{msg}");
}

/// A backend on the selected device, or why there is none.
fn open() -> Result<OclBackend, String> {
    let devices = list_devices();
    loud(&format!("render-ocl tests: OpenCL devices: {devices:?}"));
    if devices.is_empty() {
        return Err("no OpenCL platform or device is listed".to_string());
    }
    OclBackend::new(&options()).map_err(|e| e.to_string())
}

/// Prints why `test` is skipped, or panics with `ISOTERRA_REQUIRE_GPU=1`.
fn skip(test: &str, why: &str) {
    if require_device() {
        panic!("{test}: ISOTERRA_REQUIRE_GPU=1 but there is no usable OpenCL device: {why}");
    }
    loud(&format!(
        "SKIPPED [no OpenCL device: {why}] {test} (ISOTERRA_REQUIRE_GPU=1 makes this a failure)"
    ));
}

/// The binary's backend, or `None` after printing why there is none; with `ISOTERRA_REQUIRE_GPU=1`
/// a missing device panics instead. Its program cache is off: the kernel tests build from source
/// (and write nothing into the user's cache directory).
pub fn backend(test: &str) -> Option<MappedBackend> {
    let cell = BACKEND.get_or_init(|| {
        Mutex::new(open().map(|mut b| {
            b.set_program_cache(None);
            b
        }))
    });
    // A test that panicked while holding the lock leaves the backend usable.
    let guard = cell.lock().unwrap_or_else(|e| e.into_inner());
    if let Err(why) = guard.as_ref() {
        skip(test, why);
        return None;
    }
    Some(MappedBackend(guard))
}

/// A backend of `test`'s own (a fresh process's view: no program built yet) with its program
/// cache in `cache` (`None`: off), or `None` after printing why there is none (a panic with
/// `ISOTERRA_REQUIRE_GPU=1`).
pub fn fresh_backend(test: &str, cache: Option<PathBuf>) -> Option<OclBackend> {
    match open() {
        Ok(mut b) => {
            b.set_program_cache(cache);
            Some(b)
        }
        Err(why) => {
            skip(test, &why);
            None
        }
    }
}

/// The world of the display and program-cache tests: 3×2 chunks of 16³ in f32.
pub fn world_spec() -> GenSpec {
    GenSpec {
        desc: WorldDesc {
            chunk_size: 16,
            precision: Precision::F32,
            iso: 0.5,
        },
        params: GeneratorParams::for_height(16),
        seed: 1,
        origin: ChunkCoord { x: -1, z: 2 },
        extent: [3, 2],
    }
}

/// A scene framing `s`'s world.
pub fn frame_for(s: &GenSpec, w: u32, h: u32) -> (Scene, FrameUniform) {
    let scene = s.overview_scene();
    let frame = scene.frame(s, w, h);
    (scene, frame)
}

/// The locked backend of a test.
pub struct MappedBackend(MutexGuard<'static, Result<OclBackend, String>>);

impl std::ops::Deref for MappedBackend {
    type Target = OclBackend;
    fn deref(&self) -> &OclBackend {
        self.0.as_ref().expect("checked in backend()")
    }
}

impl std::ops::DerefMut for MappedBackend {
    fn deref_mut(&mut self) -> &mut OclBackend {
        self.0.as_mut().expect("checked in backend()")
    }
}

/// Image size of the comparison tests: small (PoCL on 2 cores) but wide enough for every preset's
/// framing; odd-sized frames elsewhere put exact axis rays on the centre row and column.
pub const WIDTH: u32 = 96;
pub const HEIGHT: u32 = 64;

/// Tolerances of the OpenCL kernel against the CPU reference.
///
/// Primary-ray ids and distances depend only on `+ - * /`, `sqrt`, `floor`, comparisons and
/// conversions, which are exact or correctly rounded on both sides (no contraction,
/// `-cl-fp32-correctly-rounded-divide-sqrt`), so they agree bit for bit on a conforming device
/// (PoCL: exactly 0 mismatches). The allowances below only cover devices without correctly rounded
/// division, where a 2.5-ULP quotient can move a ray across a cell face in a few pixels.
pub const KERNEL_VS_REFERENCE: Tolerance = Tolerance {
    // 0.2 %: 12 pixels of 96×64. A wrong cell, method or traversal bug breaks whole regions.
    id_fraction: 0.002,
    // Relative distance: 1e-4 is ~1000 ULP at the distances here; a root found in the wrong cell
    // or by the wrong method is off by ≥ 1e-2.
    max_rel_dist: 1e-4,
    // Colours go through the device's `cos` (waves) and `exp` (water, up to 4 and 3 ULP in OpenCL
    // 1.2 vs glibc's < 1 ULP): under 0.5 levels on average.
    mean_color: 0.5,
    // A 1–2 ULP wave-normal difference can flip a grazing reflected or shadow ray's hit: 0.5 % of
    // the pixels may differ by more than 8 levels.
    color_outlier_fraction: 0.005,
};

/// Where mismatch images go: `<target>/test-diffs/`.
pub fn diff_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target"));
    target.join("test-diffs")
}

/// File-name-safe form of a device name.
pub fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect()
}

/// Compares, and on a violation writes reference/actual/diff PNGs and returns the error with their
/// paths. `Ok` carries the statistics for the report.
pub fn check_against(
    stem: &str,
    device: &str,
    width: u32,
    height: u32,
    reference: &[PixelOut],
    actual: &[PixelOut],
    tol: &Tolerance,
) -> Result<CompareStats, String> {
    let stats = compare(reference, actual);
    match stats.check(tol) {
        Ok(()) => Ok(stats),
        Err(e) => {
            let name = format!("ocl-{}-{}", slug(device), slug(stem));
            let paths =
                match write_diff_images(&diff_dir(), &name, width, height, reference, actual) {
                    Ok(p) => p
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                    Err(io) => format!("<diff images not written: {io}>"),
                };
            Err(format!(
                "{stem}: {e}\n  stats: {stats:?}\n  images: {paths}"
            ))
        }
    }
}
