//! Light beyond the thesis on the CPU reference (issue 15): the world's border as a closed cut,
//! ambient occlusion, soft shadows, the lamp and the progressive sample sequences. Each property is
//! one the GPU twins inherit (they are compared against this reference image for image).

use glam::Vec3;
use terrain_core::backend::{render_reference, with_reference_view};
use terrain_core::layout::*;
use terrain_core::reference::raygen::primary_ray;
use terrain_core::reference::sample::density_at;
use terrain_core::reference::traverse::{ray_box_entry, world_box};
use terrain_core::scene::Scene;
use terrain_core::world::World;

fn small(name: &str) -> (Scene, World) {
    let mut s = Scene::preset(name).unwrap();
    s.set_world_size([4, 4], 32);
    let w = s.build_world().unwrap();
    (s, w)
}

fn channels(c: u32) -> [u8; 3] {
    let b = c.to_le_bytes();
    [b[0], b[1], b[2]]
}

/// Every primary ray that enters the world box from outside where the field is solid hits the box
/// face there (what lies outside is air), and the overview shows such cut faces; rays that enter
/// into air are not stopped at the box.
#[test]
fn the_world_border_is_a_closed_cut() {
    let (s, w) = small("overview");
    let f = s.frame(&w, 160, 120);
    let px = render_reference(&w, &f).unwrap();
    let (cut, air) = with_reference_view(&w, |view| {
        let (lo, hi) = world_box(&f);
        let n = f.chunk_size as f32;
        let (mut cut, mut air) = (0, 0);
        for (i, p) in px.iter().enumerate() {
            let ray = primary_ray(&f, i as u32 % f.width, i as u32 / f.width);
            let (t0, t1, _) = ray_box_entry(ray.o, ray.d, lo, hi);
            if t0 > t1 || t0 < 0.0 {
                continue;
            }
            // The field at the entry point, from the chunk it lies in.
            let e = (ray.o + ray.d * t0).clamp(lo, hi);
            let cx = (((e.x - lo.x) / n).floor() as i32).clamp(0, f.grid[2] - 1);
            let cz = (((e.z - lo.z) / n).floor() as i32).clamp(0, f.grid[3] - 1);
            let rec = &view.records[view.grid[(cz * f.grid[2] + cx) as usize] as usize];
            let base = Vec3::new(rec.origin_x as f32, 0.0, rec.origin_z as f32)
                - Vec3::new(
                    f.frame_origin[0] as f32,
                    f.frame_origin[1] as f32,
                    f.frame_origin[2] as f32,
                );
            let local = (e - base).clamp(Vec3::ZERO, Vec3::splat(n));
            let g = density_at(view, rec, f.chunk_size, f.precision, local) - f.iso;
            if g.abs() < 1e-3 {
                continue; // on the surface itself: either answer is right
            }
            if g > 0.0 {
                cut += 1;
                assert_ne!(
                    p.chunk, NO_HIT,
                    "pixel {i}: enters the world inside solid, sees through"
                );
                assert!(
                    (p.dist - t0).abs() <= 1e-3 * t0.max(1.0),
                    "pixel {i}: enters solid at t = {t0}, hit at {}",
                    p.dist
                );
            } else {
                air += 1;
                assert!(
                    p.chunk == NO_HIT || p.dist > t0,
                    "pixel {i}: stopped at the box in air"
                );
            }
        }
        (cut, air)
    })
    .unwrap();
    println!("{cut} pixels see the cut, {air} enter through air");
    assert!(
        cut > 100,
        "the overview should show the world's cut sides ({cut} pixels)"
    );
    assert!(air > 100);
}

fn light_frame(name: &str) -> (Scene, World, FrameUniform) {
    let (mut s, w) = small(name);
    s.render.features.ao = true;
    s.render.features.soft_shadows = true;
    s.render.features.lamp = false;
    let f = s.frame(&w, 96, 64);
    (s, w, f)
}

/// AO only ever removes ambient light: with AO on, every channel of every pixel is at most what it
/// is with AO off (hits unchanged), many are darker, and AO rays too short to reach anything or a
/// strength of 0 change nothing at all.
#[test]
fn ambient_occlusion_only_darkens_and_vanishes_when_it_cannot_see() {
    for name in ["cave", "close-up"] {
        let (_, w, f) = light_frame(name);
        let on = render_reference(&w, &f).unwrap();
        let mut g = f;
        g.flags &= !FLAG_AO;
        let off = render_reference(&w, &g).unwrap();
        let mut darker = 0;
        for (a, b) in on.iter().zip(&off) {
            assert_eq!((a.chunk, a.voxel), (b.chunk, b.voxel));
            let (ca, cb) = (channels(a.color), channels(b.color));
            assert!(
                (0..3).all(|k| ca[k] <= cb[k]),
                "{name}: AO brightened {ca:?} > {cb:?}"
            );
            darker += (ca != cb) as usize;
        }
        println!("{name}: {darker} of {} pixels darkened by AO", on.len());
        // A cave is all crevice; open hills at an AO length of 4 voxels (an eighth of 32) are
        // occluded only in their folds.
        let least = if name == "cave" {
            on.len() / 2
        } else {
            on.len() / 100
        };
        assert!(darker > least, "{name}: AO darkened only {darker} pixels");
        assert!(on.iter().any(|p| p.secondary_rays & 0xFFFF > 1));
        for h in [
            FrameUniform {
                ao_length: 1e-3,
                ..f
            },
            FrameUniform {
                ao_strength: 0.0,
                ..f
            },
        ] {
            let px = render_reference(&w, &h).unwrap();
            let differ = px
                .iter()
                .zip(&off)
                .filter(|(a, b)| a.color != b.color)
                .count();
            // Strength 0 is exact. A 0.001-voxel ray still meets the surface where the hit
            // point's 0.05-voxel offset along the central-difference normal does not clear it (a
            // crease or a thin sheet): at most 1 in 1000 pixels.
            let allowed = if h.ao_strength == 0.0 {
                0
            } else {
                px.len() / 1000
            };
            assert!(
                differ <= allowed,
                "{name}: AO of length {} and strength {} changed {differ} pixels",
                h.ao_length,
                h.ao_strength
            );
        }
    }
}

/// The lamp only adds light, and lights what faces the camera.
#[test]
fn the_lamp_only_brightens() {
    let (_, w, mut f) = light_frame("cave");
    f.flags &= !FLAG_AO;
    let off = render_reference(&w, &f).unwrap();
    f.flags |= FLAG_LAMP;
    let on = render_reference(&w, &f).unwrap();
    let mut brighter = 0;
    for (a, b) in on.iter().zip(&off) {
        let (ca, cb) = (channels(a.color), channels(b.color));
        assert!((0..3).all(|k| ca[k] >= cb[k]));
        brighter += (ca != cb) as usize;
    }
    assert!(
        brighter > on.len() / 4,
        "the lamp lit only {brighter} pixels"
    );
}

/// Sample sequences are a function of pixel, frame index and ray index only: a frame rendered
/// twice is bit-identical; another frame index draws other AO and sun samples (and moves the
/// primary ray inside its pixel), frame 0 aims at pixel centres.
#[test]
fn sample_sequences_are_deterministic_and_advance_with_the_frame() {
    let (_, w, f) = light_frame("close-up");
    let a = render_reference(&w, &f).unwrap();
    let b = render_reference(&w, &f).unwrap();
    assert!(a == b, "the same frame rendered twice differs");
    let g = FrameUniform {
        frame_index: 1,
        ..f
    };
    let c = render_reference(&w, &g).unwrap();
    let changed = a.iter().zip(&c).filter(|(x, y)| x.color != y.color).count();
    assert!(
        changed > a.len() / 4,
        "frame 1 changed only {changed} pixels"
    );
    let r0 = primary_ray(&f, 10, 10);
    let r1 = primary_ray(&g, 10, 10);
    assert_ne!(r0.d, r1.d);
    assert_eq!(r0.o, r1.o);
}

/// The progressive mean converges: the mean of K one-ray AO frames (frame indices 1..=K, each with
/// its own AO samples and sub-pixel positions) approaches the mean of many-ray frames, and the
/// error falls as frames are added (the viewer's accumulation, done on the host).
#[test]
fn progressive_frames_converge_towards_many_rays() {
    let (mut s, w) = small("cave");
    s.render.features.ao = true;
    s.render.features.lamp = true;
    let (wd, ht) = (48, 32);
    let mean = |rays: u32, frames: u32| {
        let mut s = s.clone();
        s.render.ao_rays = rays;
        let f = s.frame(&w, wd, ht);
        let mut acc = vec![[0f64; 3]; (wd * ht) as usize];
        for k in 1..=frames {
            let px = render_reference(
                &w,
                &FrameUniform {
                    frame_index: k,
                    ..f
                },
            )
            .unwrap();
            for (a, p) in acc.iter_mut().zip(&px) {
                let c = channels(p.color);
                for i in 0..3 {
                    a[i] += c[i] as f64 / frames as f64;
                }
            }
        }
        acc
    };
    let target = mean(MAX_AO_RAYS, 32);
    let error = |est: &[[f64; 3]]| {
        let e: f64 = est
            .iter()
            .zip(&target)
            .map(|(a, t)| (0..3).map(|i| (a[i] - t[i]).abs()).sum::<f64>())
            .sum();
        e / (3 * target.len()) as f64
    };
    let e1 = error(&mean(1, 1));
    let e16 = error(&mean(1, 16));
    println!(
        "mean |Δ| against 32 × {MAX_AO_RAYS} rays: 1 frame {e1:.3}, 16 frames {e16:.3} levels"
    );
    assert!(
        e1 > 0.5,
        "one AO ray should be visibly noisy ({e1:.3} levels)"
    );
    assert!(
        e16 < 0.5 * e1,
        "16 frames ({e16:.3}) should halve the error of one ({e1:.3})"
    );
}
