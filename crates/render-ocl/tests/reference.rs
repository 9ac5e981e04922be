//! The OpenCL kernel against the CPU reference (`render_reference`): every preset × method on a
//! small world, generic against specialised variants, chunk updates, and negative controls proving
//! that the comparison notices a wrong world or a moved camera. (The hand-built axis-parallel and
//! corner rays are one body for both GPU backends in `tests/tests/reference.rs`.)

mod common;

use std::sync::OnceLock;

use terrain_core::backend::{render_reference, Backend};
use terrain_core::compare::{compare, Tolerance};
use terrain_core::config::{KernelConfig, Method};
use terrain_core::layout::{PixelOut, NO_HIT};
use terrain_core::packed::{PackedWorld, PagePolicy};
use terrain_core::scene::{Scene, PRESETS};
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, World};

use common::{check_against, HEIGHT, KERNEL_VS_REFERENCE, WIDTH};

const METHODS: [Method; 3] = [
    Method::Linear,
    Method::Neubauer { iterations: 2 },
    Method::Exact,
];

/// World of the comparison tests: 4 × 4 chunks of 32³ (small enough for PoCL on 2 cores, large
/// enough for several chunk crossings per ray).
fn preset(name: &str) -> Scene {
    let mut s = Scene::preset(name).unwrap_or_else(|| panic!("preset {name}"));
    s.set_world_size([4, 4], 32);
    s
}

/// Each preset's world, generated once per test binary.
fn world_of(name: &str) -> &'static World {
    static WORLDS: OnceLock<Vec<(&'static str, World)>> = OnceLock::new();
    let all = WORLDS.get_or_init(|| {
        PRESETS
            .iter()
            .map(|&p| {
                (
                    p,
                    preset(p)
                        .build_world()
                        .unwrap_or_else(|e| panic!("{p}: {e}")),
                )
            })
            .collect()
    });
    &all.iter()
        .find(|(n, _)| *n == name)
        .unwrap_or_else(|| panic!("no world for {name}"))
        .1
}

fn hits(p: &[PixelOut]) -> usize {
    p.iter().filter(|p| p.chunk != NO_HIT).count()
}

#[test]
fn presets_match_reference_for_every_method() {
    let Some(mut b) = common::backend("presets_match_reference_for_every_method") else {
        return;
    };
    let device = b.info().device;
    let mut failures = Vec::new();
    eprintln!("preset      method       hits  id-mismatch  max-rel-dist  mean-rel-dist  max-col  mean-col  outliers  gpu-ms");
    for name in PRESETS {
        let world = world_of(name);
        b.upload_world(world).unwrap();
        for method in METHODS {
            let mut scene = preset(name);
            scene.render.method = method;
            let frame = scene.frame(world, WIDTH, HEIGHT);
            let reference = render_reference(world, &frame).unwrap();
            let out = b
                .render(&frame, scene.kernel_config())
                .unwrap_or_else(|e| panic!("{name}/{}: {e}", method.label()));
            // A comparison of two empty images would prove nothing.
            assert!(
                hits(&reference) > (WIDTH * HEIGHT / 10) as usize,
                "{name}: the preset should show terrain"
            );
            let stem = format!("{name}-{}", method.label());
            match check_against(&stem, &device, WIDTH, HEIGHT, &reference, &out.pixels, &KERNEL_VS_REFERENCE) {
                Ok(s) => eprintln!(
                    "{name:<11} {:<12} {:>5} {:>12} {:>13.3e} {:>14.3e} {:>8} {:>9.4} {:>9} {:>7.2}",
                    method.label(),
                    hits(&reference),
                    s.hit_mismatch + s.voxel_mismatch,
                    s.max_rel_dist,
                    s.mean_rel_dist,
                    s.max_color,
                    s.mean_color,
                    s.color_outliers,
                    out.gpu_ms.unwrap_or(f64::NAN)
                ),
                Err(e) => failures.push(e),
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn generic_equals_specialised() {
    let Some(mut b) = common::backend("generic_equals_specialised") else {
        return;
    };
    for name in PRESETS {
        let world = world_of(name);
        b.upload_world(world).unwrap();
        for method in METHODS {
            let mut scene = preset(name);
            scene.render.method = method;
            let frame = scene.frame(world, WIDTH, HEIGHT);
            let spec = b.render(&frame, scene.kernel_config()).unwrap();
            let generic = b
                .render(
                    &frame,
                    KernelConfig::Generic {
                        precision: scene.world.precision,
                    },
                )
                .unwrap();
            // Same operations in the same order: the variants must agree bit for bit, not merely
            // within a tolerance (compile-time flags only remove code, they change no arithmetic).
            let spec_bytes: &[u8] = bytemuck::cast_slice(&spec.pixels);
            let gen_bytes: &[u8] = bytemuck::cast_slice(&generic.pixels);
            if spec_bytes != gen_bytes {
                let first = spec
                    .pixels
                    .iter()
                    .zip(&generic.pixels)
                    .position(|(a, b)| a != b)
                    .unwrap_or(0);
                panic!(
                    "{name}/{}: generic differs from {} at pixel {first}: {:?} vs {:?}\n{:?}",
                    method.label(),
                    scene.kernel_config().label(),
                    generic.pixels[first],
                    spec.pixels[first],
                    compare(&spec.pixels, &generic.pixels)
                );
            }
        }
    }
}

/// The world voxel of a hit pixel: chunk origin + cell.
fn hit_voxel(world: &World, p: &PixelOut) -> [i32; 3] {
    let packed = PackedWorld::layout(world, PagePolicy::PerChunk).unwrap();
    let rec = &packed.records[packed.grid[p.chunk as usize] as usize];
    let n = world.chunk_size();
    let (x, y, z) = (p.voxel % n, (p.voxel / n) % n, p.voxel / (n * n));
    [rec.origin_x + x as i32, y as i32, rec.origin_z + z as i32]
}

/// Test the tester: a device world that differs from the reference's at the voxels the centre of
/// the image shows must fail the comparison, with the same tolerance that passes otherwise.
#[test]
fn negative_control_modified_world_is_detected() {
    let Some(mut b) = common::backend("negative_control_modified_world_is_detected") else {
        return;
    };
    let scene = preset("close-up");
    let world = world_of("close-up");
    let frame = scene.frame(world, WIDTH, HEIGHT);
    let reference = render_reference(world, &frame).unwrap();
    let centre = &reference[(HEIGHT / 2 * WIDTH + WIDTH / 2) as usize];
    assert_ne!(
        centre.chunk, NO_HIT,
        "the centre pixel of close-up should hit terrain"
    );
    let v = hit_voxel(world, centre);
    let mut changed = world.clone();
    // Remove material in a 7³ box around the hit voxel.
    let touched = changed.modify_box(
        [v[0] - 3, v[1] - 3, v[2] - 3],
        [v[0] + 3, v[1] + 3, v[2] + 3],
        |_, _| 0.0,
    );
    assert!(!touched.is_empty());
    b.upload_world(&changed).unwrap();
    let out = b.render(&frame, scene.kernel_config()).unwrap();
    let wrong = compare(&reference, &out.pixels);
    assert!(
        wrong.check(&KERNEL_VS_REFERENCE).is_err(),
        "a device world with a hole at voxel {v:?} passed the comparison: {wrong:?}"
    );
    // The device is right about its own (changed) world: the failure is the world, not the kernel.
    let changed_ref = render_reference(&changed, &frame).unwrap();
    check_against(
        "modified-world",
        &b.info().device,
        WIDTH,
        HEIGHT,
        &changed_ref,
        &out.pixels,
        &KERNEL_VS_REFERENCE,
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn negative_control_nudged_camera_is_detected() {
    let Some(mut b) = common::backend("negative_control_nudged_camera_is_detected") else {
        return;
    };
    let scene = preset("close-up");
    let world = world_of("close-up");
    b.upload_world(world).unwrap();
    let frame = scene.frame(world, WIDTH, HEIGHT);
    let reference = render_reference(world, &frame).unwrap();
    for axis in 0..3 {
        let mut nudged = frame;
        nudged.cam_pos[axis] += 0.5;
        let out = b.render(&nudged, scene.kernel_config()).unwrap();
        let s = compare(&reference, &out.pixels);
        assert!(
            s.check(&KERNEL_VS_REFERENCE).is_err(),
            "moving the camera by 0.5 voxel along axis {axis} passed the comparison: {s:?}"
        );
    }
}

#[test]
fn chunk_updates_match_reference() {
    let Some(mut b) = common::backend("chunk_updates_match_reference") else {
        return;
    };
    let device = b.info().device;
    let scene = preset("close-up");
    let mut world = world_of("close-up").clone();
    b.upload_world(&world).unwrap();
    let frame = scene.frame(&world, WIDTH, HEIGHT);
    let before = b.upload_stats();

    // An edit that keeps the layout: dig where the centre pixel looks (crosses a chunk face, so
    // several chunks and their shared samples change).
    let centre =
        render_reference(&world, &frame).unwrap()[(HEIGHT / 2 * WIDTH + WIDTH / 2) as usize];
    assert_ne!(centre.chunk, NO_HIT);
    let v = hit_voxel(&world, &centre);
    let touched = world.modify_box(
        [v[0] - 4, v[1] - 4, v[2] - 4],
        [v[0] + 4, v[1] + 4, v[2] + 4],
        |_, _| 0.0,
    );
    b.update_chunks(&world, &touched).unwrap();
    let after = b.upload_stats();
    assert_eq!(
        after.full_uploads, before.full_uploads,
        "an in-place edit must not re-upload the world"
    );
    assert_eq!(after.partial_uploads, before.partial_uploads + 1);
    let full_words: usize = world.storage_bytes().0 / 4;
    let held = b
        .gpu_memory_bytes()
        .expect("the OpenCL backend counts its buffers");
    assert!(
        held >= world.storage_bytes().0 as u64,
        "{held} bytes held for {:?}",
        world.storage_bytes()
    );
    assert!(
        after.last_bytes < full_words as u64 * 4,
        "partial update wrote {} bytes of {}",
        after.last_bytes,
        full_words * 4
    );
    let out = b.render(&frame, scene.kernel_config()).unwrap();
    let reference = render_reference(&world, &frame).unwrap();
    check_against(
        "update-in-place",
        &device,
        WIDTH,
        HEIGHT,
        &reference,
        &out.pixels,
        &KERNEL_VS_REFERENCE,
    )
    .unwrap_or_else(|e| panic!("{e}"));

    // A uniform (air) chunk that an edit makes dense again: every chunk owns a dense slot in the
    // resident layout, so this is written in place as well.
    let c = ChunkCoord { x: 0, z: 0 };
    world.insert_chunk(Chunk {
        coord: c,
        data: ChunkData::Uniform { value: 0.0 },
    });
    b.upload_world(&world).unwrap();
    let n = world.chunk_size() as i32;
    let touched = world.modify_box([4, 2, 4], [n / 2, n / 2, n / 2], |_, _| 1.0);
    assert!(touched.contains(&c));
    let before = b.upload_stats();
    b.update_chunks(&world, &touched).unwrap();
    let after = b.upload_stats();
    assert_eq!(
        (after.full_uploads, after.partial_uploads),
        (before.full_uploads, before.partial_uploads + 1),
        "a uniform chunk made dense stays in its slot"
    );
    let out = b.render(&frame, scene.kernel_config()).unwrap();
    let reference = render_reference(&world, &frame).unwrap();
    check_against(
        "update-uniform-to-dense",
        &device,
        WIDTH,
        HEIGHT,
        &reference,
        &out.pixels,
        &KERNEL_VS_REFERENCE,
    )
    .unwrap_or_else(|e| panic!("{e}"));

    // An edit that changes the chunk set changes the layout: a full upload. (A copy of a border
    // chunk one column past the world's edge.)
    let (lo, hi) = world.chunk_bounds().unwrap();
    let mut extra = world
        .chunk(ChunkCoord {
            x: hi.x - 1,
            z: lo.z,
        })
        .unwrap()
        .clone();
    extra.coord = ChunkCoord { x: hi.x, z: lo.z };
    world.insert_chunk(extra.clone());
    let full_before = b.upload_stats().full_uploads;
    b.update_chunks(&world, &[extra.coord]).unwrap();
    assert_eq!(
        b.upload_stats().full_uploads,
        full_before + 1,
        "a layout change needs a full upload"
    );
    let frame = scene.frame(&world, WIDTH, HEIGHT);
    let out = b.render(&frame, scene.kernel_config()).unwrap();
    let reference = render_reference(&world, &frame).unwrap();
    check_against(
        "update-relayout",
        &device,
        WIDTH,
        HEIGHT,
        &reference,
        &out.pixels,
        &KERNEL_VS_REFERENCE,
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn frames_for_another_world_or_variant_are_rejected() {
    let Some(mut b) = common::backend("frames_for_another_world_or_variant_are_rejected") else {
        return;
    };
    let scene = preset("close-up");
    let world = world_of("close-up");
    b.upload_world(world).unwrap();
    let frame = scene.frame(world, WIDTH, HEIGHT);
    let mut wrong = frame;
    wrong.grid[2] += 1;
    assert!(b
        .render(
            &wrong,
            KernelConfig::Generic {
                precision: scene.world.precision
            }
        )
        .is_err());
    let mut other = scene.clone();
    other.render.method = Method::Exact;
    // A Linear frame through an Exact-specialised kernel.
    assert!(matches!(
        b.render(&frame, other.kernel_config()),
        Err(terrain_core::backend::BackendError::VariantMismatch(_))
    ));
    // Tolerances used here really are finite limits (guards against an accidental `f64::MAX`).
    let t: Tolerance = KERNEL_VS_REFERENCE;
    assert!(t.id_fraction < 0.01 && t.max_rel_dist < 1e-3 && t.color_outlier_fraction < 0.01);
}
