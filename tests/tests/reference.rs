//! The GPU kernels against the CPU reference where the two backends' suites had the same test:
//! sparse storage and light (AO, soft shadows, the lamp), one body each, expanded for wgpu and
//! OpenCL. Each backend is held to its own named tolerance (`WGPU_VS_REFERENCE`,
//! `OCL_VS_REFERENCE`, justified in the backend's suite) plus the same-id distance and step-count
//! bounds of `render-wgpu/tests/kernel.rs`; on a mismatch, diff images are written under
//! `target/test-diffs/`.

use isoterra_tests::{
    axis_cases, device_of, on_gpu_backends, GpuBackend, AXIS_SIZE, SAME_ID_MAX_REL_DIST,
};
use terrain_core::backend::{render_reference, render_reference_as, BackendError};
use terrain_core::compare::{compare, write_diff_images, Tolerance};
use terrain_core::layout::{PixelOut, NO_HIT};
use terrain_core::packed::{PackedWorld, PagePolicy, Storage};
use terrain_core::scene::{Scene, PRESETS};
use terrain_core::world::{ChunkCoord, World};
use terrain_core::{Features, KernelConfig, Method, Precision};

/// The GPU suites' test worlds and images: 4 × 4 chunks of 32³, 96 × 64.
const W: u32 = 96;
const H: u32 = 64;

fn case(preset: &str) -> (Scene, World) {
    let mut scene = Scene::preset(preset).unwrap_or_else(|| panic!("no preset {preset}"));
    scene.set_world_size([4, 4], 32);
    let world = scene.build_world().unwrap();
    (scene, world)
}

fn diff_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"))
        .join("test-diffs")
}

/// `tol`, the same-id relative distance bound and at most `tol.id_fraction` of the pixels with
/// other step counts (integers: they differ only where the ray's path does); prints the numbers.
fn judge(
    b: &dyn GpuBackend,
    stem: &str,
    reference: &[PixelOut],
    actual: &[PixelOut],
    tol: &Tolerance,
) -> Result<(), String> {
    judge_sized(b, stem, (W, H), reference, actual, tol)
}

/// [`judge`] for frames of `size` pixels.
fn judge_sized(
    b: &dyn GpuBackend,
    stem: &str,
    (w, h): (u32, u32),
    reference: &[PixelOut],
    actual: &[PixelOut],
    tol: &Tolerance,
) -> Result<(), String> {
    assert_eq!(actual.len(), (w * h) as usize, "{stem}: pixel count");
    let stats = compare(reference, actual);
    let mut errors: Vec<String> = stats.check(tol).err().into_iter().collect();
    let (mut same_rel, mut step_diffs) = (0.0f64, 0);
    for (r, a) in reference.iter().zip(actual) {
        if r.chunk != NO_HIT && r.chunk == a.chunk && r.voxel == a.voxel {
            same_rel = same_rel.max(((r.dist - a.dist).abs() / r.dist.abs().max(1.0)) as f64);
        }
        step_diffs += (r.steps != a.steps) as usize;
    }
    if same_rel > SAME_ID_MAX_REL_DIST {
        errors.push(format!(
            "same-id relative distance {same_rel:.3e} > {SAME_ID_MAX_REL_DIST:.1e}"
        ));
    }
    if step_diffs as f64 > tol.id_fraction * stats.pixels as f64 {
        errors.push(format!("{step_diffs} pixels with different step counts"));
    }
    let device = device_of(b);
    println!(
        "{stem} [{device}]: ids differ {} (hit {} voxel {}), max rel dist {:.2e} (same id {same_rel:.2e}), \
         colour max {} mean {:.5}, outliers {}, steps differ {step_diffs}",
        stats.hit_mismatch + stats.voxel_mismatch,
        stats.hit_mismatch,
        stats.voxel_mismatch,
        stats.max_rel_dist,
        stats.max_color,
        stats.mean_color,
        stats.color_outliers,
    );
    if errors.is_empty() {
        return Ok(());
    }
    let name: String = format!("{device}-{stem}")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let paths = write_diff_images(&diff_dir(), &name, w, h, reference, actual)
        .map(|p| format!("{p:?}"))
        .unwrap_or_else(|io| format!("<not written: {io}>"));
    Err(format!(
        "{stem}: {}\n  {stats:?}\n  images {paths}",
        errors.join("; ")
    ))
}

/// Sparse storage (a brick table and the bricks with surface, `terrain_core::sparse`) renders what
/// the reference renders from the same sparse layout, for every preset, in one page and in several;
/// and the reference's sparse image is the dense one (terrain-core's `tests/sparse.rs`), so the
/// kernel draws the dense world's picture from the sparse world. Edits and fetches on the device
/// refuse a sparse world instead of writing dense slots into it.
fn sparse_storage_matches_reference(b: &mut dyn GpuBackend) {
    let tol = b.kernel_vs_reference();
    let mut failures = Vec::new();
    let mut dense = None;
    for preset in PRESETS {
        let (scene, world) = case(preset);
        let frame = scene.frame(&world, W, H);
        let reference = render_reference_as(&world, Storage::Sparse, &frame).unwrap();
        assert_eq!(reference, render_reference(&world, &frame).unwrap());
        // Several chunks' regions per page, several pages.
        let regions =
            PackedWorld::layout_storage(&world, PagePolicy::PerChunk, Storage::Sparse).unwrap();
        let largest = regions.page_words.iter().max().copied().unwrap();
        // Paging is a property of the layout, not of the scene: one preset covers it.
        let page_sizes = if preset == "overview" {
            vec![None, Some(largest * 3)]
        } else {
            vec![None]
        };
        for pages in page_sizes {
            b.set_max_page_words(pages);
            b.upload_world_as(&world, Storage::Sparse).unwrap();
            let actual = b
                .render(&frame, scene.kernel_config())
                .unwrap_or_else(|e| panic!("{e}"))
                .pixels;
            let paged = if pages.is_some() { "paged" } else { "one-page" };
            if let Err(e) = judge(
                b,
                &format!("{preset}-sparse-{paged}"),
                &reference,
                &actual,
                &tol,
            ) {
                failures.push(e);
            }
        }
        if preset == "overview" {
            dense = Some(world);
        }
    }
    let refused = b.fetch_chunks(&[ChunkCoord { x: 0, z: 0 }]);
    // Leave a dense world for the next test on this backend.
    b.set_max_page_words(None);
    b.upload_world(&dense.expect("overview is a preset"))
        .unwrap();
    assert!(
        matches!(refused, Err(BackendError::Unsupported { .. })),
        "{refused:?}"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Light beyond the thesis (AO, soft shadows, the lamp) against the reference, frames 0 and 3 of a
/// progressive sequence (other AO and sun samples, sub-pixel offsets): on the overview with its
/// specialised kernel, and on the water preset (Exact, the default features plus light) with its
/// specialised kernel and with Generic.
fn light_matches_reference(b: &mut dyn GpuBackend) {
    let tol = b.kernel_vs_reference();
    let light = |f: Features| Features {
        ao: true,
        soft_shadows: true,
        lamp: true,
        ..f
    };
    let mut cases = Vec::new();
    let (mut overview, _) = case("overview");
    overview.render.features = light(overview.render.features);
    cases.push(("overview", overview, false));
    let (mut water, _) = case("water");
    water.render.features = light(Features::default());
    water.render.method = Method::Exact;
    water.world.precision = Precision::F32;
    cases.push(("water", water, true));
    let mut failures = Vec::new();
    for (name, scene, generic) in cases {
        let world = scene.build_world().unwrap();
        b.upload_world(&world).unwrap();
        let spec = scene.kernel_config();
        let mut kernels = vec![spec];
        if generic {
            kernels.push(KernelConfig::Generic {
                precision: spec.precision(),
            });
        }
        for index in [0, 3] {
            let mut frame = scene.frame(&world, W, H);
            frame.frame_index = index;
            let reference = render_reference(&world, &frame).unwrap();
            for &kernel in &kernels {
                let actual = b
                    .render(&frame, kernel)
                    .unwrap_or_else(|e| panic!("{e}"))
                    .pixels;
                let stem = format!("{name}-light-f{index}-{}", kernel.label());
                if let Err(e) = judge(b, &stem, &reference, &actual, &tol) {
                    failures.push(e);
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The far view (`features.lod`) against the reference on every preset, dense and sparse, with the
/// levels forced onto most of the 4x4 world (`lod_pixels` 0.1: cells of 2³ voxels from 2 voxels
/// away, of 4³ from 4 at 96×64), with the specialised kernel and with Generic.
fn far_view_matches_reference(b: &mut dyn GpuBackend) {
    let tol = b.kernel_vs_reference();
    let mut failures = Vec::new();
    let mut levelled = 0;
    for preset in PRESETS {
        let (mut scene, world) = case(preset);
        scene.render.features.lod = true;
        scene.render.lod_pixels = 0.1;
        let frame = scene.frame(&world, W, H);
        assert!(
            frame.lod_distance > 0.0 && frame.lod_distance < 8.0,
            "{}",
            frame.lod_distance
        );
        let spec = scene.kernel_config();
        for storage in [Storage::Dense, Storage::Sparse] {
            b.upload_world_as(&world, storage).unwrap();
            let reference = render_reference_as(&world, storage, &frame).unwrap();
            let mut flat = frame;
            flat.flags &= !terrain_core::layout::FLAG_LOD;
            let voxels = render_reference_as(&world, storage, &flat).unwrap();
            levelled += reference.iter().zip(&voxels).any(|(a, v)| a != v) as usize;
            for kernel in [
                spec,
                KernelConfig::Generic {
                    precision: spec.precision(),
                },
            ] {
                let actual = b
                    .render(&frame, kernel)
                    .unwrap_or_else(|e| panic!("{e}"))
                    .pixels;
                let stem = format!("{preset}-lod-{storage:?}-{}", kernel.label());
                if let Err(e) = judge(b, &stem, &reference, &actual, &tol) {
                    failures.push(e);
                }
            }
        }
    }
    assert!(
        levelled >= 6,
        "the far view changed only {levelled} reference images"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Hand-built cameras whose rays are parallel to an axis (zero and −0.0 components) or cross voxel
/// and chunk corners (`isoterra_tests::axis_cases`) render what the reference renders, for every
/// intersection method, within the kernel's tolerance; where the device rounds `/` and `sqrt`
/// correctly the centre ray — the exact degenerate case — has the reference's hit, distance and
/// step count bit for bit.
fn axis_parallel_and_corner_rays_match_reference(b: &mut dyn GpuBackend) {
    let (scene, world) = case("close-up");
    b.upload_world(&world).unwrap();
    let base = scene.frame(&world, AXIS_SIZE, AXIS_SIZE);
    let tol = b.kernel_vs_reference();
    let mut failures = Vec::new();
    for (name, frame) in axis_cases(&base, &world) {
        for method in [
            Method::Linear,
            Method::Neubauer { iterations: 1 },
            Method::Neubauer { iterations: 3 },
            Method::Exact,
        ] {
            let mut scene = scene.clone();
            scene.render.method = method;
            let mut frame = frame;
            frame.method = method.code();
            frame.neubauer_iters = method.iterations();
            let reference = render_reference(&world, &frame).unwrap();
            let hits = reference.iter().filter(|p| p.chunk != NO_HIT).count();
            assert!(
                hits > (AXIS_SIZE * AXIS_SIZE / 10) as usize,
                "{name}: the hand-built camera should see terrain ({hits} hits)"
            );
            let out = b.render(&frame, scene.kernel_config()).unwrap().pixels;
            let stem = format!("axis-{name}-{}", method.label());
            let size = (AXIS_SIZE, AXIS_SIZE);
            if let Err(e) = judge_sized(b, &stem, size, &reference, &out, &tol) {
                failures.push(e);
            }
            let c = (AXIS_SIZE / 2 * AXIS_SIZE + AXIS_SIZE / 2) as usize;
            let (r, a) = (reference[c], out[c]);
            if b.ieee_divide_sqrt()
                && (r.chunk, r.voxel, r.dist.to_bits(), r.steps)
                    != (a.chunk, a.voxel, a.dist.to_bits(), a.steps)
            {
                failures.push(format!("{stem}: centre (axis/corner) ray {r:?} vs {a:?}"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

on_gpu_backends!(
    sparse_storage_matches_reference,
    light_matches_reference,
    far_view_matches_reference,
    axis_parallel_and_corner_rays_match_reference,
);
