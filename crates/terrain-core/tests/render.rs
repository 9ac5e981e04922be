//! Whole-frame properties of the CPU reference on small worlds: presets show sky and terrain and
//! react to their switches; frustum culling never drops a chunk that holds a visible hit.

use std::collections::HashSet;

use terrain_core::backend::render_reference;
use terrain_core::camera::{visible_chunks, Camera};
use terrain_core::layout::*;
use terrain_core::packed::{PackedWorld, PagePolicy};
use terrain_core::scene::{Scene, PRESETS};
use terrain_core::world::World;

fn small(name: &str) -> (Scene, World) {
    let mut s = Scene::preset(name).unwrap();
    s.set_world_size([4, 4], 32);
    let w = s.build_world().unwrap();
    (s, w)
}

#[test]
fn presets_show_terrain_and_sky_and_react_to_shadows() {
    for name in PRESETS {
        let (s, w) = small(name);
        let f = s.frame(&w, 96, 64);
        let px = render_reference(&w, &f).unwrap();
        let hits = px.iter().filter(|p| p.chunk != NO_HIT).count();
        let colours: HashSet<u32> = px.iter().map(|p| p.color).collect();
        println!(
            "{name}: {:.1}% terrain, {} colours",
            100.0 * hits as f64 / px.len() as f64,
            colours.len()
        );
        assert!(
            hits > px.len() / 5,
            "{name}: too little terrain ({hits} of {})",
            px.len()
        );
        assert!(
            colours.len() > 200,
            "{name}: nearly uniform image ({} colours)",
            colours.len()
        );
        if name != "cave" {
            assert!(hits < px.len(), "{name}: no sky at all");
        }
        let mut g = f;
        g.flags &= !FLAG_SHADOWS;
        let no_shadow = render_reference(&w, &g).unwrap();
        let changed = px
            .iter()
            .zip(&no_shadow)
            .filter(|(a, b)| a.color != b.color)
            .count();
        assert!(changed > 0, "{name}: toggling shadows changed nothing");
        // Hits do not depend on shading switches.
        assert!(px
            .iter()
            .zip(&no_shadow)
            .all(|(a, b)| a.voxel == b.voxel && a.chunk == b.chunk));
        for p in &px {
            assert!(p.dist.is_finite() && p.steps <= f.max_steps);
        }
    }
}

#[test]
fn acceleration_switches_do_not_change_hits() {
    for scene in ["close-up", "overview", "cave"] {
        let (s, w) = small(scene);
        let f = s.frame(&w, 64, 48);
        assert_ne!(f.flags & FLAG_BRICKS, 0, "bricks are on by default");
        let base = render_reference(&w, &f).unwrap();
        for off in [
            FLAG_BRICKS,
            FLAG_OCCUPANCY,
            FLAG_TIGHT_BOX,
            FLAG_OCCUPANCY | FLAG_TIGHT_BOX,
        ] {
            let mut g = f;
            g.flags &= !off;
            let px = render_reference(&w, &g).unwrap();
            for (a, b) in base.iter().zip(&px) {
                assert_eq!((a.chunk, a.voxel), (b.chunk, b.voxel));
                assert_eq!(a.color, b.color);
            }
            let s0: u64 = base.iter().map(|p| p.steps as u64).sum();
            let s1: u64 = px.iter().map(|p| p.steps as u64).sum();
            if off & FLAG_TIGHT_BOX != 0 {
                assert!(s1 > s0, "tight box should save steps ({s0} vs {s1})");
            }
            if off & (FLAG_BRICKS | FLAG_OCCUPANCY) != 0 {
                // Brick skipping pays wherever a ray crosses empty bricks: every preset has them.
                assert!(s1 > s0, "{scene}: bricks should save steps ({s0} vs {s1})");
            }
        }
    }
}

#[test]
fn frustum_culling_never_drops_a_chunk_with_a_visible_hit() {
    let (s, w) = small("overview");
    let packed = PackedWorld::layout(&w, PagePolicy::PerChunk).unwrap();
    let mut culled_some = false;
    let mut k = 0u64;
    for i in 0..24 {
        k = k
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407 + i);
        let r = |sh: u32| ((k >> sh) & 0xFFFF) as f64 / 65535.0;
        let cam = Camera {
            position: [
                -20.0 + r(0) * 168.0,
                5.0 + r(16) * 60.0,
                -20.0 + r(32) * 168.0,
            ],
            yaw_deg: r(48) * 360.0,
            pitch_deg: -60.0 + r(8) * 70.0,
            fov_y_deg: 20.0 + r(24) * 100.0,
        };
        let (wd, ht) = (48, 32);
        let f = s.frame_for_camera(&w, &cam, wd, ht);
        let px = render_reference(&w, &f).unwrap();
        let visible: HashSet<_> = visible_chunks(
            &cam.frustum(wd as f64 / ht as f64),
            w.chunks().map(|c| c.coord),
            32,
            32,
        )
        .into_iter()
        .map(|v| v.coord)
        .collect();
        culled_some |= visible.len() < w.chunk_count();
        for p in px.iter().filter(|p| p.chunk != NO_HIT) {
            let rec = packed.grid[p.chunk as usize] as usize;
            assert!(
                visible.contains(&packed.coords[rec]),
                "camera {cam:?}: hit chunk {:?} culled",
                packed.coords[rec]
            );
        }
    }
    assert!(
        culled_some,
        "culling never culled anything: the test would not notice a no-op"
    );
}

/// Issue 14: `Exact` misses no hit of the f64 oracle in the accuracy views (a crossing that rounds
/// onto a cell face is caught at the face; a tangential graze below f32 resolution is reported as a
/// graze, not counted), and it reports no false hit.
#[test]
fn exact_misses_no_oracle_hit() {
    use terrain_core::accuracy::{hit_errors, oracle_frame, DenseField};
    let (base, w) = small("overview");
    let field = DenseField::from_world(&w).unwrap();
    let mut hits = 0;
    for v in ["close-up", "birds-eye", "overview", "cave"] {
        let mut s = Scene::preset(v).unwrap();
        s.world = base.world.clone();
        s.render.method = terrain_core::Method::Exact;
        s.render.features.water = false;
        s.render.features.shadows = false;
        s.render.features.reflections = false;
        let f = s.frame(&w, 160, 120);
        let e = hit_errors(
            &oracle_frame(&field, &f),
            &render_reference(&w, &f).unwrap(),
        );
        assert_eq!((e.missed, e.false_hits), (0, 0), "{v}: {e:?}");
        assert!(e.mean_error < 1e-4, "{v}: {e:?}");
        hits += e.matched;
    }
    assert!(hits > 10_000, "the views should hit terrain ({hits})");
}

/// The far view (`FLAG_LOD`): on every preset, with levels forced onto most chunks, the terrain
/// keeps its shape (hit or miss differs only along silhouettes: a level cell's surface is within
/// a cell of the voxels'), the walk takes fewer steps, and with the levels pushed beyond the world
/// the image is the voxel walk's, bit for bit. The accelerations do not change a LOD image either.
#[test]
fn far_view_levels_keep_the_terrain_and_save_steps() {
    let mut coarser = 0;
    for name in PRESETS {
        let (s, w) = small(name);
        let f = s.frame(&w, 160, 90);
        let base = render_reference(&w, &f).unwrap();
        // Far beyond the world: every chunk at level 0.
        let mut g = f;
        g.flags |= FLAG_LOD;
        g.lod_distance = 1.0e6;
        let same = render_reference(&w, &g).unwrap();
        assert!(
            base.iter().zip(&same).all(|(a, b)| a == b),
            "{name}: level 0 everywhere is not the voxel walk"
        );
        // Levels 1 and 2 on most of the 4x4 world of 32^3.
        g.lod_distance = 16.0;
        let lod = render_reference(&w, &g).unwrap();
        let flips = base
            .iter()
            .zip(&lod)
            .filter(|(a, b)| (a.chunk == NO_HIT) != (b.chunk == NO_HIT))
            .count();
        let hits = base.iter().filter(|p| p.chunk != NO_HIT).count();
        let s0: u64 = base.iter().map(|p| p.steps as u64).sum();
        let s1: u64 = lod.iter().map(|p| p.steps as u64).sum();
        println!("{name}: {flips} of {hits} hit pixels flip hit/miss; steps {s0} -> {s1}");
        assert!(
            flips * 50 <= hits.max(1),
            "{name}: {flips} of {hits} terrain pixels changed hit/miss under the far view"
        );
        // The cave's rays end near the camera: no level there, the same image.
        assert!(
            s1 <= s0,
            "{name}: the far view took more steps ({s0} vs {s1})"
        );
        if s1 < s0 {
            coarser += 1;
            let changed = base
                .iter()
                .zip(&lod)
                .filter(|(a, b)| a.color != b.color)
                .count();
            assert!(changed > 0, "{name}: fewer steps but the same picture");
        }
        for off in [FLAG_BRICKS, FLAG_OCCUPANCY, FLAG_TIGHT_BOX] {
            let mut h = g;
            h.flags &= !off;
            let px = render_reference(&w, &h).unwrap();
            for (a, b) in lod.iter().zip(&px) {
                assert_eq!(
                    (a.chunk, a.voxel, a.color),
                    (b.chunk, b.voxel, b.color),
                    "{name}"
                );
            }
        }
    }
    assert!(coarser >= 3, "only {coarser} presets walked a level");
}

/// A level cell with a clear bit (`level_bit`) has all its samples strictly on one side of iso,
/// on generated terrain at every level and precision.
#[test]
fn clear_level_cells_lie_on_one_side() {
    use terrain_core::backend::with_reference_view_as;
    use terrain_core::packed::Storage;
    use terrain_core::reference::traverse::{brick_words, level_bit};
    let (s, w) = small("overview");
    let f = s.frame(&w, 8, 8);
    for storage in [Storage::Dense, Storage::Sparse] {
        with_reference_view_as(&w, storage, |view| {
            let n = f.chunk_size;
            let mut checked = 0;
            for (ri, rec) in view.records.iter().enumerate() {
                if rec.kind != CHUNK_DENSE {
                    continue;
                }
                for level in 1..=2u32 {
                    let nl = n >> level;
                    let sl = 1u32 << level;
                    for z in 0..nl {
                        for y in 0..nl {
                            for x in 0..nl {
                                let v = [x << level, y << level, z << level];
                                let b = [v[0] >> 2, v[1] >> 2, v[2] >> 2];
                                let words = brick_words(view, rec, n, b);
                                if level_bit(words, [x, y, z], level) {
                                    continue;
                                }
                                let mut sides = HashSet::new();
                                for k in 0..(sl + 1).pow(3) {
                                    let q = [
                                        v[0] + k % (sl + 1),
                                        v[1] + (k / (sl + 1)) % (sl + 1),
                                        v[2] + k / ((sl + 1) * (sl + 1)),
                                    ];
                                    let val = terrain_core::reference::sample::load_sample(
                                        view,
                                        rec,
                                        n,
                                        f.precision,
                                        b,
                                        q,
                                    );
                                    sides.insert(val >= f.iso);
                                }
                                assert_eq!(
                                    sides.len(),
                                    1,
                                    "chunk {ri} level {level} cell {x},{y},{z}"
                                );
                                checked += 1;
                            }
                        }
                    }
                }
            }
            assert!(checked > 1000, "only {checked} clear level cells");
        })
        .unwrap();
    }
}

/// `level_bit` at level 1 (one mask) is the OR of the 8 voxel cells' bits, for every level-1 cell
/// of a brick and many words.
#[test]
fn level_one_mask_is_the_or_of_its_voxel_bits() {
    use terrain_core::reference::traverse::{brick_bit, level_bit};
    let mut k = 0x1234_5678_9abc_def0u64;
    for _ in 0..2000 {
        k = k
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        // Sparse words: a few bits set, so both answers occur.
        let words = [
            ((k >> 7) as u32) & ((k >> 33) as u32) & ((k >> 3) as u32),
            ((k >> 11) as u32) & ((k >> 29) as u32) & ((k >> 17) as u32),
        ];
        for c in 0..8u32 {
            let c = [c & 1, (c >> 1) & 1, c >> 2];
            let mut any = false;
            for j in 0..8u32 {
                any |= brick_bit(
                    words,
                    [
                        2 * c[0] + (j & 1),
                        2 * c[1] + ((j >> 1) & 1),
                        2 * c[2] + (j >> 2),
                    ],
                );
            }
            assert_eq!(level_bit(words, c, 1), any, "{words:?} {c:?}");
        }
    }
}
