//! Shared by the GPU tests: one device per test binary (tests take turns on it), loud skipping, the
//! small scenes, and diff images.

#![allow(dead_code, reason = "each test binary uses a different subset")]

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard, OnceLock};

use render_wgpu::{WgpuBackend, WgpuOptions};
use terrain_core::backend::Backend;
use terrain_core::compare::{compare, write_diff_images, CompareStats, Tolerance};
use terrain_core::layout::{FrameUniform, PixelOut};
use terrain_core::scene::Scene;
use terrain_core::world::World;
use terrain_core::Method;

/// Test worlds: 4 x 4 chunks of 32^3 (`--chunks 4x4 --chunk-size 32`), images 96 x 64.
pub const CHUNKS: [u32; 2] = [4, 4];
pub const CHUNK_SIZE: u32 = 32;
pub const WIDTH: u32 = 96;
pub const HEIGHT: u32 = 64;

pub const METHODS: [Method; 3] = [
    Method::Linear,
    Method::Neubauer { iterations: 2 },
    Method::Exact,
];

fn require_gpu() -> bool {
    std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

static BACKEND: OnceLock<Result<Mutex<WgpuBackend>, String>> = OnceLock::new();

/// The shared backend, or `None` (after printing why) when there is no adapter. With
/// `ISOTERRA_REQUIRE_GPU=1` a missing adapter fails the test instead.
pub fn backend(test: &str) -> Option<MutexGuard<'static, WgpuBackend>> {
    let b = BACKEND.get_or_init(|| {
        render_wgpu::ensure_runtime_dir();
        let adapter = std::env::var("ISOTERRA_WGPU_ADAPTER").ok();
        WgpuBackend::new(&WgpuOptions {
            adapter,
            ..Default::default()
        })
        .map(Mutex::new)
        .map_err(|e| e.to_string())
    });
    match b {
        Ok(m) => Some(m.lock().unwrap_or_else(|e| e.into_inner())),
        Err(e) if require_gpu() => panic!("{test}: ISOTERRA_REQUIRE_GPU=1 but no wgpu device: {e}"),
        Err(e) => {
            eprintln!(
                "SKIPPED {test} [no wgpu device]: {e} (set ISOTERRA_REQUIRE_GPU=1 to fail instead)"
            );
            None
        }
    }
}

/// A preset on the small test world.
pub struct Case {
    pub scene: Scene,
    pub world: World,
}

impl Case {
    pub fn new(preset: &str) -> Case {
        let mut scene = Scene::preset(preset).unwrap_or_else(|| panic!("no preset {preset}"));
        scene.set_world_size(CHUNKS, CHUNK_SIZE);
        let world = scene.build_world().unwrap();
        Case { scene, world }
    }

    pub fn with_method(&mut self, method: Method) -> &mut Case {
        self.scene.render.method = method;
        self
    }

    pub fn frame(&self) -> FrameUniform {
        self.scene.frame(&self.world, WIDTH, HEIGHT)
    }
}

/// `target/test-diffs/` of this build.
pub fn diff_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("target dir")
        .join("test-diffs")
}

pub fn file_stem(parts: &[&str]) -> String {
    parts
        .iter()
        .map(|p| {
            p.chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("-")
}

/// Writes reference/actual/diff PNGs under `target/test-diffs/` and returns their paths, for a message.
pub fn write_diffs(
    stem: &str,
    frame: &FrameUniform,
    reference: &[PixelOut],
    actual: &[PixelOut],
) -> String {
    write_diff_images(
        &diff_dir(),
        stem,
        frame.width,
        frame.height,
        reference,
        actual,
    )
    .map(|p| {
        p.iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    })
    .unwrap_or_else(|io| format!("(diff images not written: {io})"))
}

/// Compares; when `tol` is violated, writes diff PNGs and returns the error with their paths.
pub fn check(
    stem: &str,
    frame: &FrameUniform,
    reference: &[PixelOut],
    actual: &[PixelOut],
    tol: &Tolerance,
) -> (CompareStats, Result<(), String>) {
    let stats = compare(reference, actual);
    let r = stats.check(tol).map_err(|e| {
        format!(
            "{stem}: {e}\n  {stats:?}\n  diff images: {}",
            write_diffs(stem, frame, reference, actual)
        )
    });
    (stats, r)
}

/// Renders `frame` with `kernel` after uploading `world`.
pub fn render(
    b: &mut WgpuBackend,
    world: &World,
    frame: &FrameUniform,
    kernel: terrain_core::KernelConfig,
) -> Vec<PixelOut> {
    b.upload_world(world).unwrap();
    let out = b.render(frame, kernel).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(out.pixels.len(), (frame.width * frame.height) as usize);
    out.pixels
}
