//! wgpu against OpenCL directly (issue 4): the same world and frames on both GPU backends.
//!
//! Every preset × method, and hand-built frames whose rays are exactly axis-parallel or pass through
//! voxel corners (direction components exactly 0, ±0.0, equal components). Hit voxel ids must be
//! equal, distances and pixels within the tolerances below; a nudged camera must fail the same
//! comparison (negative control).

use isoterra_tests::{axis_cases, ocl, wgpu, AXIS_SIZE};
use terrain_core::backend::Backend;
use terrain_core::compare::{compare, write_diff_images, Tolerance};
use terrain_core::layout::PixelOut;
use terrain_core::scene::{Scene, PRESETS};
use terrain_core::world::World;
use terrain_core::Method;

const W: u32 = 96;
const H: u32 = 64;
/// Odd, so that the centre pixel's ray is exactly the forward vector.
const AXIS: u32 = AXIS_SIZE;

const METHODS: [Method; 4] = [
    Method::Linear,
    Method::Neubauer { iterations: 1 },
    Method::Neubauer { iterations: 3 },
    Method::Exact,
];

/// wgpu against OpenCL. Both kernels are the same arithmetic with contraction off (OpenCL
/// `FP_CONTRACT OFF` with correctly rounded `/` and `sqrt`; naga emits no fused operations), so
/// primary ids and distances differ only where a driver rounds a division differently — Vulkan
/// allows 2.5 ULP — which can move a grazing ray across a cell face in a few pixels: 0.2 % ids, and
/// 1e-4 relative distance (~1000 ULP; a root in the wrong cell is off by ≥ 1e-2). Colours go through
/// `exp`/`cos`/`pow`, whose ULP bounds differ between the APIs (OpenCL 1.2: 3–4 ULP, Vulkan: 3 ULP or
/// 2^-11 absolute for `cos`): under half a level on average, and a grazing shadow or reflected ray
/// may flip in 0.5 % of the pixels. On lavapipe/PoCL the measured difference is exactly zero.
const WGPU_VS_OCL: Tolerance = Tolerance {
    id_fraction: 0.002,
    max_rel_dist: 1e-4,
    mean_color: 0.5,
    color_outlier_fraction: 0.005,
};

fn world_for(scene: &Scene) -> World {
    scene.build_world().expect("preset world")
}

fn small(name: &str) -> Scene {
    let mut s = Scene::preset(name).expect("preset");
    s.set_world_size([4, 4], 32);
    s
}

fn diff_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"))
        .join("test-diffs")
}

fn check(stem: &str, w: u32, h: u32, a: &[PixelOut], b: &[PixelOut]) -> Result<(), String> {
    let s = compare(a, b);
    let mut err = s.check(&WGPU_VS_OCL).err();
    if err.is_none() && s.unwritten != 0 {
        err = Some(format!("{} unwritten pixels", s.unwritten));
    }
    match err {
        None => Ok(()),
        Some(e) => {
            let paths = write_diff_images(&diff_dir(), &format!("wgpu-vs-ocl-{stem}"), w, h, a, b)
                .map(|p| format!("{p:?}"))
                .unwrap_or_else(|io| format!("<not written: {io}>"));
            Err(format!("{stem}: {e}\n  stats {s:?}\n  images {paths}"))
        }
    }
}

#[test]
fn every_preset_and_method_agrees() {
    let test = "every_preset_and_method_agrees";
    let (Some(mut gw), Some(mut go)) = (wgpu(test), ocl(test)) else {
        return;
    };
    let mut failures = Vec::new();
    for name in PRESETS {
        let scene = small(name);
        let world = world_for(&scene);
        gw.upload_world(&world).unwrap();
        go.upload_world(&world).unwrap();
        for method in METHODS {
            let mut s = scene.clone();
            s.render.method = method;
            let frame = s.frame(&world, W, H);
            let a = gw.render(&frame, s.kernel_config()).unwrap().pixels;
            let b = go.render(&frame, s.kernel_config()).unwrap().pixels;
            let hits = a.iter().filter(|p| p.dist >= 0.0).count();
            assert!(hits > 0, "{name}: no terrain in the frame");
            if let Err(e) = check(&format!("{name}-{}", method.label()), W, H, &a, &b) {
                failures.push(e);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// AO, soft shadows and the lamp on the overview, frames 0 and 3 of a progressive sequence: both
/// backends trace the same secondary rays (the sample sequences are integer hashes).
#[test]
fn light_agrees() {
    let test = "light_agrees";
    let (Some(mut gw), Some(mut go)) = (wgpu(test), ocl(test)) else {
        return;
    };
    let mut scene = small("overview");
    scene.render.features.ao = true;
    scene.render.features.soft_shadows = true;
    scene.render.features.lamp = true;
    let world = world_for(&scene);
    gw.upload_world(&world).unwrap();
    go.upload_world(&world).unwrap();
    let mut failures = Vec::new();
    for index in [0, 3] {
        let mut frame = scene.frame(&world, W, H);
        frame.frame_index = index;
        let a = gw.render(&frame, scene.kernel_config()).unwrap().pixels;
        let b = go.render(&frame, scene.kernel_config()).unwrap().pixels;
        assert!(a.iter().any(|p| p.dist >= 0.0), "no terrain in the frame");
        if let Err(e) = check(&format!("overview-light-f{index}"), W, H, &a, &b) {
            failures.push(e);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn nudged_camera_is_detected() {
    let test = "nudged_camera_is_detected";
    let (Some(mut gw), Some(mut go)) = (wgpu(test), ocl(test)) else {
        return;
    };
    let scene = small("close-up");
    let world = world_for(&scene);
    gw.upload_world(&world).unwrap();
    go.upload_world(&world).unwrap();
    let frame = scene.frame(&world, W, H);
    let mut nudged = frame;
    nudged.cam_pos[0] += 0.75;
    let a = gw.render(&frame, scene.kernel_config()).unwrap().pixels;
    let b = go.render(&nudged, scene.kernel_config()).unwrap().pixels;
    assert!(
        compare(&a, &b).check(&WGPU_VS_OCL).is_err(),
        "a camera nudged by 0.75 voxel must fail the wgpu-vs-ocl comparison"
    );
}

#[test]
fn axis_parallel_and_corner_rays_agree() {
    let test = "axis_parallel_and_corner_rays_agree";
    let (Some(mut gw), Some(mut go)) = (wgpu(test), ocl(test)) else {
        return;
    };
    let scene = small("close-up");
    let world = world_for(&scene);
    gw.upload_world(&world).unwrap();
    go.upload_world(&world).unwrap();
    let base = scene.frame(&world, AXIS, AXIS);
    let cases = axis_cases(&base, &world);
    let mut failures = Vec::new();
    for (name, frame) in cases {
        for method in METHODS {
            let mut s = scene.clone();
            s.render.method = method;
            let mut f = frame;
            f.method = method.code();
            f.neubauer_iters = method.iterations();
            let a = gw.render(&f, s.kernel_config()).unwrap().pixels;
            let b = go.render(&f, s.kernel_config()).unwrap().pixels;
            let stem = format!("axis-{name}-{}", method.label());
            assert!(
                a.iter().filter(|p| p.dist >= 0.0).count() > (AXIS * AXIS / 10) as usize,
                "{stem}: the hand-built camera should see terrain"
            );
            if let Err(e) = check(&stem, AXIS, AXIS, &a, &b) {
                failures.push(e);
            }
            // The exact axis/corner ray (centre pixel) agrees exactly, step count included.
            let c = (AXIS / 2 * AXIS + AXIS / 2) as usize;
            if (a[c].chunk, a[c].voxel, a[c].dist.to_bits(), a[c].steps)
                != (b[c].chunk, b[c].voxel, b[c].dist.to_bits(), b[c].steps)
            {
                failures.push(format!("{stem}: centre ray wgpu {:?} ocl {:?}", a[c], b[c]));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
