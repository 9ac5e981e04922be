//! The WGSL kernel against the CPU reference on a device (lavapipe in CI): every preset x method,
//! feature sets and precisions, Generic against Specialised, chunk updates and paging — and negative
//! controls showing that the comparison fails when the GPU's data or camera differ by one bit or half
//! a voxel.
//!
//! Skips (printing why) when there is no adapter, unless `ISOTERRA_REQUIRE_GPU=1`.

mod common;

use common::*;
use render_wgpu::WgpuBackend;
use terrain_core::backend::{render_reference, Backend, BackendError};
use terrain_core::compare::{CompareStats, Tolerance};
use terrain_core::layout::{FrameUniform, PixelOut, NO_HIT};
use terrain_core::packed::{PackError, MAX_SAMPLE_PAGES};
use terrain_core::scene::PRESETS;
use terrain_core::world::{ChunkCoord, ChunkData, World};
use terrain_core::{Features, KernelConfig, Method, Precision};

/// The kernel against the CPU reference. The kernel performs the reference's float operations in the
/// same order (no `normalize`/`pow`/`dot` builtins), so differences come only from the device:
/// - it may contract `a * b + c` into one FMA (naga cannot mark SPIR-V `NoContraction`) and round
///   division and `sqrt` within Vulkan's 2.5 ULP; a few ULP can move a grazing ray across a cell face,
///   flip a Linear/Neubauer sign test at a root on a cell corner, or let a shadow ray graze past a
///   silhouette, so a few pixels may change ids or light;
/// - `cos` (waves) and `exp` (water depth) are not correctly rounded on GPUs: a 1-level colour change
///   where a channel sits on a rounding boundary.
///
/// Measured on lavapipe (Mesa 22.3.6, LLVM 15): ids and distances bit-identical for all 15
/// preset x method cases, colour off by one level in one pixel (water, `cos`).
const KERNEL_VS_REFERENCE: Tolerance = Tolerance {
    // 0.1% = 6 of the 6144 test pixels: the grazing-ray cases above, never a pattern.
    id_fraction: 0.001,
    // Over every pixel hit in both renders, including those whose id legitimately flipped at a
    // silhouette and now hit terrain far behind (bounded in number by `id_fraction`). Pixels with
    // equal ids get the much tighter `SAME_ID_MAX_REL_DIST` below.
    max_rel_dist: 2.0,
    // 1-level rounding flips of up to a tenth of all channels (lavapipe: 4e-5).
    mean_color: 0.1,
    // Shadow/reflection rays that graze differently: lighting changes by more than 8 levels; like ids,
    // a handful (0.2% = 12 pixels).
    color_outlier_fraction: 0.002,
};

/// Relative distance error where reference and kernel hit the same voxel: a few ULP of a distance
/// accumulated over ~100 DDA steps (t_next += t_delta), plus FMA in the root's secant; 1e-4 is far
/// above that and far below a voxel at the test distances (a wrong root moves t by ~1e-2 relative).
const SAME_ID_MAX_REL_DIST: f64 = 1.0e-4;

/// Generic against Specialised on the same device: the same operations compiled twice, where the
/// compiler may contract differently once constants are folded; the same bounds as against the
/// reference (measured on lavapipe: every pixel bit-identical).
const GENERIC_VS_SPECIALISED: Tolerance = KERNEL_VS_REFERENCE;

fn hit(p: &PixelOut) -> bool {
    p.chunk != NO_HIT
}

/// Max relative |Δdist| over pixels with equal (chunk, voxel) ids, and pixels whose step counts differ.
fn same_id_stats(reference: &[PixelOut], actual: &[PixelOut]) -> (f64, usize) {
    let mut worst = 0.0f64;
    let mut steps = 0;
    for (r, a) in reference.iter().zip(actual) {
        if hit(r) && r.chunk == a.chunk && r.voxel == a.voxel {
            worst = worst.max(((r.dist - a.dist).abs() / r.dist.abs().max(1.0)) as f64);
        }
        steps += (r.steps != a.steps) as usize;
    }
    (worst, steps)
}

fn device_name(b: &WgpuBackend) -> String {
    b.adapter_info()
        .name
        .split_whitespace()
        .next()
        .unwrap_or("gpu")
        .to_string()
}

/// Compares with `tol` plus the same-id distance and step-count bounds; returns the stats line and
/// any failure (with diff image paths).
fn judge(
    stem: &str,
    frame: &FrameUniform,
    reference: &[PixelOut],
    actual: &[PixelOut],
    tol: &Tolerance,
) -> (CompareStats, String, Result<(), String>) {
    let (stats, mut result) = check(stem, frame, reference, actual, tol);
    let (same_rel, step_diffs) = same_id_stats(reference, actual);
    let equal = reference.iter().zip(actual).filter(|(r, a)| r == a).count();
    let line = format!(
        "{stem}: bit-identical {equal}/{}, ids differ {} (hit {} voxel {}), max rel dist {:.2e} (same id {:.2e}), \
         mean rel dist {:.2e}, colour max {} mean {:.5}, outliers {}, steps differ {step_diffs}",
        stats.pixels,
        stats.hit_mismatch + stats.voxel_mismatch,
        stats.hit_mismatch,
        stats.voxel_mismatch,
        stats.max_rel_dist,
        same_rel,
        stats.mean_rel_dist,
        stats.max_color,
        stats.mean_color,
        stats.color_outliers,
    );
    let mut extra = Vec::new();
    if same_rel > SAME_ID_MAX_REL_DIST {
        extra.push(format!(
            "same-id relative distance {same_rel:.3e} > {SAME_ID_MAX_REL_DIST:.1e}"
        ));
    }
    // Step counts are integers: they differ only where the ray's path differs, as bounded by ids.
    if step_diffs as f64 > tol.id_fraction * stats.pixels as f64 {
        extra.push(format!("{step_diffs} pixels with different step counts"));
    }
    if !extra.is_empty() {
        let msg = extra.join("; ");
        result = Err(match result {
            Err(e) => format!("{e}; {msg}"),
            Ok(()) => format!(
                "{stem}: {msg}\n  diff images: {}",
                write_diffs(stem, frame, reference, actual)
            ),
        });
    }
    (stats, line, result)
}

fn render_uploaded(
    b: &mut WgpuBackend,
    frame: &FrameUniform,
    kernel: KernelConfig,
) -> Vec<PixelOut> {
    let out = b.render(frame, kernel).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(out.pixels.len(), (frame.width * frame.height) as usize);
    out.pixels
}

/// Every method on `preset` with the scene's specialised kernel, against the reference.
fn matches_reference(test: &str, preset: &str) {
    let mut case = Case::new(preset);
    let Some(mut b) = backend(test) else { return };
    let device = device_name(&b);
    b.upload_world(&case.world).unwrap();
    let mut failures = Vec::new();
    for method in METHODS {
        case.with_method(method);
        let frame = case.frame();
        let kernel = case.scene.kernel_config();
        let reference = render_reference(&case.world, &frame).unwrap();
        let hits = reference.iter().filter(|p| hit(p)).count();
        assert!(
            hits * 10 > reference.len(),
            "{preset}: only {hits} pixels hit terrain; the test would be weak"
        );
        let actual = render_uploaded(&mut b, &frame, kernel);
        let stem = file_stem(&["wgpu", &device, preset, &method.label()]);
        let (_, line, r) = judge(&stem, &frame, &reference, &actual, &KERNEL_VS_REFERENCE);
        println!("{line} [{}; {hits} hits]", kernel.label());
        if let Err(e) = r {
            failures.push(e);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

macro_rules! preset_tests {
    ($($name:ident => $preset:literal),* $(,)?) => {
        const COVERED: &[&str] = &[$($preset),*];
        $(
            #[test]
            fn $name() {
                matches_reference(stringify!($name), $preset);
            }
        )*
    };
}

preset_tests! {
    matches_reference_close_up => "close-up",
    matches_reference_birds_eye => "birds-eye",
    matches_reference_overview => "overview",
    matches_reference_cave => "cave",
    matches_reference_water => "water",
}

#[test]
fn every_preset_has_a_reference_test() {
    assert_eq!(COVERED, PRESETS, "add the new preset to preset_tests!");
}

/// Generic (every feature and method in, chosen at run time) renders what each specialised variant
/// renders.
#[test]
fn generic_matches_specialised() {
    let cases = [Case::new("water"), Case::new("cave")];
    let Some(mut b) = backend("generic_matches_specialised") else {
        return;
    };
    let device = device_name(&b);
    let mut failures = Vec::new();
    for mut case in cases {
        b.upload_world(&case.world).unwrap();
        for method in METHODS {
            case.with_method(method);
            let frame = case.frame();
            let spec = case.scene.kernel_config();
            let generic = KernelConfig::Generic {
                precision: spec.precision(),
            };
            let s = render_uploaded(&mut b, &frame, spec);
            let g = render_uploaded(&mut b, &frame, generic);
            let stem = file_stem(&[
                "wgpu",
                &device,
                "generic-vs-spec",
                &case.scene.name,
                &method.label(),
            ]);
            let (_, line, r) = judge(&stem, &frame, &s, &g, &GENERIC_VS_SPECIALISED);
            println!("{line}");
            if let Err(e) = r {
                failures.push(e);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Feature sets no preset uses (cube mode, accelerations off, shading off) and the packed
/// precisions, each with its specialised kernel and with Generic.
#[test]
fn feature_sets_and_precisions_match_reference() {
    let mut variants: Vec<(String, Features, Precision, Method)> = Vec::new();
    let base = Features::default();
    let mut none = Features::all();
    for f in terrain_core::Feature::ALL {
        f.set(&mut none, false);
    }
    variants.push((
        "cube".into(),
        Features { cube: true, ..base },
        Precision::F32,
        Method::Linear,
    ));
    variants.push((
        "no-accel".into(),
        Features {
            occupancy: false,
            tight_box: false,
            ..base
        },
        Precision::F32,
        Method::Exact,
    ));
    variants.push((
        "none".into(),
        none,
        Precision::F32,
        Method::Neubauer { iterations: 2 },
    ));
    variants.push((
        "flat".into(),
        Features {
            triplanar: false,
            shadows: false,
            ..base
        },
        Precision::F32,
        Method::Neubauer { iterations: 3 },
    ));
    for p in [Precision::F16, Precision::U16, Precision::U8] {
        variants.push((p.label().into(), base, p, Method::Exact));
    }
    // Light (AO, soft shadows, the lamp) is `light_matches_reference` of the cross-backend crate
    // (`tests/tests/reference.rs`), on both GPU backends.
    let mut cases = Vec::new();
    for (label, features, precision, method) in variants {
        let mut scene = terrain_core::scene::Scene::preset("water").unwrap();
        scene.set_world_size(CHUNKS, CHUNK_SIZE);
        scene.world.precision = precision;
        scene.render.features = features;
        scene.render.method = method;
        let world = scene.build_world().unwrap();
        cases.push((label, Case { scene, world }));
    }
    let Some(mut b) = backend("feature_sets_and_precisions_match_reference") else {
        return;
    };
    let device = device_name(&b);
    let mut failures = Vec::new();
    for (label, case) in &cases {
        let frame = case.frame();
        let reference = render_reference(&case.world, &frame).unwrap();
        b.upload_world(&case.world).unwrap();
        let spec = case.scene.kernel_config();
        for kernel in [
            spec,
            KernelConfig::Generic {
                precision: spec.precision(),
            },
        ] {
            let actual = render_uploaded(&mut b, &frame, kernel);
            let stem = file_stem(&["wgpu", &device, "water", label, &kernel.label()]);
            let (_, line, r) = judge(&stem, &frame, &reference, &actual, &KERNEL_VS_REFERENCE);
            println!("{line}");
            if let Err(e) = r {
                failures.push(e);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The chunk coordinate and cell of a pixel's hit.
fn hit_cell(frame: &FrameUniform, p: &PixelOut) -> (ChunkCoord, [i32; 3]) {
    let gw = frame.grid[2] as u32;
    let c = ChunkCoord {
        x: frame.grid[0] + (p.chunk % gw) as i32,
        z: frame.grid[1] + (p.chunk / gw) as i32,
    };
    let n = frame.chunk_size;
    let v = p.voxel;
    (
        c,
        [(v % n) as i32, (v / n % n) as i32, (v / (n * n)) as i32],
    )
}

/// Negative control: clear the occupancy bits of the brick of the cell most pixels hit, in the GPU's
/// copy only. The kernel then steps over that brick and the comparison must fail. (One cleared cell
/// bit is no longer enough: the walk reads the side of a clear cell it enters from a tested one and
/// reports the crossing at its face, within a voxel of the true hit.)
#[test]
fn flipped_occupancy_bit_fails_comparison() {
    let mut case = Case::new("close-up");
    case.with_method(Method::Linear);
    let frame = case.frame();
    let reference = render_reference(&case.world, &frame).unwrap();
    // The most-hit cell.
    let mut counts = std::collections::HashMap::new();
    for p in reference.iter().filter(|p| hit(p)) {
        *counts.entry((p.chunk, p.voxel)).or_insert(0usize) += 1;
    }
    let (&(slot, voxel), &count) = counts
        .iter()
        .max_by_key(|(k, c)| (**c, std::cmp::Reverse(**k)))
        .unwrap();
    let allowed = (KERNEL_VS_REFERENCE.id_fraction * reference.len() as f64) as usize;
    assert!(
        count > allowed,
        "most-hit cell covers {count} pixels, not more than the {allowed} the tolerance allows"
    );
    let probe = PixelOut {
        chunk: slot,
        voxel,
        ..reference[0]
    };
    let (coord, cell) = hit_cell(&frame, &probe);
    let mut gpu_world = case.world.clone();
    let mut chunk = gpu_world.chunk(coord).unwrap().clone();
    let ChunkData::Dense { occupancy, .. } = &mut chunk.data else {
        panic!("hit chunk is not dense")
    };
    let _ = voxel;
    let i = terrain_core::occupancy::bit_index(
        occupancy.n,
        cell[0] as u32,
        cell[1] as u32,
        cell[2] as u32,
    ) as usize;
    assert!(
        occupancy.bit(cell[0] as u32, cell[1] as u32, cell[2] as u32),
        "hit cell's bit is clear"
    );
    // The brick's two words (layout: occupancy.rs).
    let w = (i >> 6) * 2;
    occupancy.words[w] = 0;
    occupancy.words[w + 1] = 0;
    gpu_world.insert_chunk(chunk);

    let Some(mut b) = backend("flipped_occupancy_bit_fails_comparison") else {
        return;
    };
    let kernel = case.scene.kernel_config();
    // The control's control: the unmodified world passes.
    b.upload_world(&case.world).unwrap();
    let good = render_uploaded(&mut b, &frame, kernel);
    let (_, _, r) = judge(
        "flip-control",
        &frame,
        &reference,
        &good,
        &KERNEL_VS_REFERENCE,
    );
    r.unwrap();
    b.upload_world(&gpu_world).unwrap();
    let bad = render_uploaded(&mut b, &frame, kernel);
    let (stats, line, r) = judge(
        "negative-occupancy-flip",
        &frame,
        &reference,
        &bad,
        &KERNEL_VS_REFERENCE,
    );
    println!("{line} [cell {cell:?} of chunk {coord:?}, {count} pixels]");
    assert!(
        r.is_err(),
        "one flipped occupancy bit went unnoticed: {stats:?}"
    );
    assert!(
        stats.hit_mismatch + stats.voxel_mismatch >= count,
        "{stats:?}"
    );
}

/// Negative control: the GPU's camera half a voxel to the side.
#[test]
fn nudged_camera_fails_comparison() {
    let case = Case::new("birds-eye");
    let frame = case.frame();
    let reference = render_reference(&case.world, &frame).unwrap();
    let mut nudged = frame;
    nudged.cam_pos[0] += 0.5;
    let Some(mut b) = backend("nudged_camera_fails_comparison") else {
        return;
    };
    b.upload_world(&case.world).unwrap();
    let actual = render_uploaded(&mut b, &nudged, case.scene.kernel_config());
    let (stats, line, r) = judge(
        "negative-camera-nudge",
        &frame,
        &reference,
        &actual,
        &KERNEL_VS_REFERENCE,
    );
    println!("{line}");
    assert!(
        r.is_err(),
        "a half-voxel camera shift went unnoticed: {stats:?}"
    );
}

/// Carve a hole where the frame looks, send only the touched chunks, and compare: the edited world
/// matches, the stale reference does not (negative control of the edit path).
#[test]
fn edited_chunks_update_in_place() {
    let case = Case::new("close-up");
    let frame = case.frame();
    let before = render_reference(&case.world, &frame).unwrap();
    let centre = &before[(frame.height / 2 * frame.width + frame.width / 2) as usize];
    assert!(hit(centre), "the centre pixel should hit terrain");
    let (coord, cell) = hit_cell(&frame, centre);
    let n = frame.chunk_size as i32;
    let w = [coord.x * n + cell[0], cell[1], coord.z * n + cell[2]];
    let mut edited = case.world.clone();
    let touched = edited.modify_box(
        [w[0] - 3, w[1] - 3, w[2] - 3],
        [w[0] + 3, w[1] + 3, w[2] + 3],
        |_, _| 0.0,
    );
    assert!(!touched.is_empty());
    let after = render_reference(&edited, &frame).unwrap();

    let Some(mut b) = backend("edited_chunks_update_in_place") else {
        return;
    };
    let kernel = case.scene.kernel_config();
    b.upload_world(&case.world).unwrap();
    let s0 = b.upload_stats();
    b.update_chunks(&edited, &touched).unwrap();
    let s1 = b.upload_stats();
    assert_eq!(
        (s1.full_uploads, s1.partial_uploads),
        (s0.full_uploads, s0.partial_uploads + 1),
        "expected an in-place update"
    );
    let (_, o) = edited.storage_bytes();
    assert!(
        s1.last_bytes < (edited.storage_bytes().0 + o) as u64 / 2,
        "update wrote {} bytes",
        s1.last_bytes
    );
    let actual = render_uploaded(&mut b, &frame, kernel);
    let (_, line, r) = judge(
        "edit-in-place",
        &frame,
        &after,
        &actual,
        &KERNEL_VS_REFERENCE,
    );
    println!(
        "{line} [{} chunks touched, {} bytes]",
        touched.len(),
        s1.last_bytes
    );
    r.unwrap();
    let (stats, _, stale) = judge(
        "negative-stale-edit",
        &frame,
        &before,
        &actual,
        &KERNEL_VS_REFERENCE,
    );
    assert!(stale.is_err(), "the carved hole went unnoticed: {stats:?}");
}

/// An edit that turns a uniform chunk dense: every chunk has a dense slot in the resident layout
/// (`terrain_core::resident`), so `update_chunks` writes it in place (no full upload) and the result
/// must still match.
#[test]
fn uniform_chunk_turning_dense_updates_in_place() {
    let case = Case::new("overview");
    let mut world: World = case.world.clone();
    // Make one corner chunk uniform air, then build a solid block into it.
    let c = ChunkCoord { x: 0, z: 0 };
    world.insert_chunk(terrain_core::world::Chunk {
        coord: c,
        data: ChunkData::Uniform { value: 0.0 },
    });
    let n = world.chunk_size() as i32;
    let mut edited = world.clone();
    let touched = edited.modify_box([4, 2, 4], [n - 4, n / 2, n - 4], |_, _| 1.0);
    assert!(touched.contains(&c));
    let frame = case.scene.frame(&edited, WIDTH, HEIGHT);
    let Some(mut b) = backend("uniform_chunk_turning_dense_updates_in_place") else {
        return;
    };
    b.upload_world(&world).unwrap();
    let s0 = b.upload_stats();
    b.update_chunks(&edited, &touched).unwrap();
    let s1 = b.upload_stats();
    assert_eq!(
        (s1.full_uploads, s1.partial_uploads),
        (s0.full_uploads, s0.partial_uploads + 1)
    );
    let reference = render_reference(&edited, &frame).unwrap();
    let actual = render_uploaded(&mut b, &frame, case.scene.kernel_config());
    let (_, line, r) = judge(
        "edit-uniform-to-dense",
        &frame,
        &reference,
        &actual,
        &KERNEL_VS_REFERENCE,
    );
    println!("{line}");
    r.unwrap();
}

/// Samples spread over all four page bindings render the same; a world that needs more pages than
/// there are bindings is refused with `PackError::OutOfPages`.
#[test]
fn paged_world_matches_reference() {
    let case = Case::new("overview");
    let frame = case.frame();
    let reference = render_reference(&case.world, &frame).unwrap();
    let chunk_bytes = case
        .world
        .chunks()
        .find_map(|c| match &c.data {
            ChunkData::Dense { samples, .. } => Some(samples.len() as u64 * 4),
            _ => None,
        })
        .unwrap();
    let dense = case
        .world
        .chunks()
        .filter(|c| matches!(c.data, ChunkData::Dense { .. }))
        .count() as u64;
    let Some(mut b) = backend("paged_world_matches_reference") else {
        return;
    };
    // As many pages as the kernel binds: dense / MAX_SAMPLE_PAGES chunks (rounded up) per page.
    let per_page = dense.div_ceil(MAX_SAMPLE_PAGES as u64);
    assert!(
        per_page >= 2,
        "the test world needs at least 2 chunks per page"
    );
    b.set_max_page_bytes(Some(chunk_bytes * per_page));
    let layout = b.layout_for(&case.world);
    let upload = b.upload_world(&case.world);
    let actual = upload
        .as_ref()
        .ok()
        .map(|_| b.render(&frame, case.scene.kernel_config()));
    // Too many pages.
    b.set_max_page_bytes(Some(chunk_bytes * (per_page - 1)));
    let too_small = b.upload_world(&case.world);
    b.set_max_page_bytes(None);
    b.upload_world(&case.world).unwrap();
    drop(b);

    assert_eq!(
        layout.unwrap().page_words.len() as u64,
        dense.div_ceil(per_page)
    );
    upload.unwrap();
    let actual = actual.unwrap().unwrap().pixels;
    let (_, line, r) = judge("paged", &frame, &reference, &actual, &KERNEL_VS_REFERENCE);
    println!("{line}");
    r.unwrap();
    assert!(
        matches!(
            too_small,
            Err(BackendError::Pack(PackError::OutOfPages { .. }))
        ),
        "{too_small:?}"
    );
}

#[test]
fn variant_mismatch_is_rejected() {
    let case = Case::new("close-up");
    let mut frame = case.frame();
    let Some(mut b) = backend("variant_mismatch_is_rejected") else {
        return;
    };
    b.upload_world(&case.world).unwrap();
    frame.flags ^= terrain_core::layout::FLAG_WATER;
    let r = b.render(&frame, case.scene.kernel_config());
    assert!(matches!(r, Err(BackendError::VariantMismatch(_))), "{r:?}");
    // Generic takes any flags of its precision.
    b.render(
        &frame,
        KernelConfig::Generic {
            precision: Precision::F32,
        },
    )
    .unwrap();
}

/// The device has the adapter's own limits, and a kernel time when timestamps are supported.
#[test]
fn device_limits_and_timestamps() {
    let case = Case::new("birds-eye");
    let frame = case.frame();
    let Some(mut b) = backend("device_limits_and_timestamps") else {
        return;
    };
    let limits = b.device().limits();
    assert_eq!(
        limits.max_storage_buffer_binding_size,
        b.limits().max_storage_buffer_binding_size
    );
    assert!(
        limits.max_storage_buffer_binding_size >= 128 << 20,
        "{limits:?}"
    );
    assert_eq!(
        b.max_page_words() as u64,
        limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size)
            / 4
    );
    b.upload_world(&case.world).unwrap();
    let out = b.render(&frame, case.scene.kernel_config()).unwrap();
    let info = b.info();
    println!(
        "{} / {}: max storage binding {} MiB, gpu_ms {:?}",
        info.device,
        info.driver,
        limits.max_storage_buffer_binding_size >> 20,
        out.gpu_ms
    );
    match out.gpu_ms {
        Some(ms) => assert!(b.has_timestamps() && ms > 0.0 && ms.is_finite(), "{ms}"),
        None => assert!(!b.has_timestamps()),
    }
}

/// A filter no adapter matches is a `NoDevice` error that lists what was found.
#[test]
fn unknown_adapter_is_reported() {
    let Some(b) = backend("unknown_adapter_is_reported") else {
        return;
    };
    let found = b.adapter_info().name.clone();
    drop(b);
    let r = WgpuBackend::new(&render_wgpu::WgpuOptions {
        adapter: Some("no-such-adapter-xyzzy".into()),
        verbose: false,
        ..Default::default()
    });
    match r {
        Err(BackendError::NoDevice(msg)) => assert!(msg.contains(&found), "{msg}"),
        other => panic!("expected NoDevice, got {other:?}"),
    }
}
