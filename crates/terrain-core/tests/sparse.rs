//! Sparse chunk storage (issue 13) on the CPU reference: a brick table and only the bricks with
//! surface (`terrain_core::sparse`) render exactly the dense world's image, for every preset, every
//! precision and with the occupancy walk on or off; and they hold fewer words.

use terrain_core::backend::{render_reference_as, Backend, CpuBackend};
use terrain_core::config::{Method, Precision};
use terrain_core::layout::PixelOut;
use terrain_core::packed::{PackedWorld, PagePolicy, Storage};
use terrain_core::scene::{Scene, PRESETS};
use terrain_core::world::World;

fn small(name: &str, precision: Precision) -> (Scene, World) {
    let mut s = Scene::preset(name).unwrap();
    s.set_world_size([4, 4], 32);
    s.world.precision = precision;
    let w = s.build_world().unwrap();
    (s, w)
}

fn same(a: &[PixelOut], b: &[PixelOut], what: &str) {
    assert_eq!(a.len(), b.len());
    let bad = a.iter().zip(b).filter(|(x, y)| x != y).count();
    if let Some((x, y)) = a.iter().zip(b).find(|(x, y)| x != y) {
        eprintln!("{what}: {x:?}\n vs {y:?}");
    }
    assert_eq!(bad, 0, "{what}: {bad} of {} pixels differ", a.len());
}

#[test]
fn sparse_and_dense_render_the_same_pictures() {
    for name in PRESETS {
        for precision in [Precision::F32, Precision::U8] {
            let (mut s, w) = small(name, precision);
            let f = s.frame(&w, 96, 72);
            let dense = render_reference_as(&w, Storage::Dense, &f).unwrap();
            let sparse = render_reference_as(&w, Storage::Sparse, &f).unwrap();
            same(&dense, &sparse, &format!("{name} {precision:?}"));
            assert!(
                dense.iter().any(|p| p.chunk != u32::MAX),
                "{name}: terrain in view"
            );
            // Every cell walked (no occupancy bits): flagged bricks read values of their side.
            s.render.features.occupancy = false;
            s.render.features.bricks = false;
            s.render.method = Method::Exact;
            let f = s.frame(&w, 64, 48);
            let dense = render_reference_as(&w, Storage::Dense, &f).unwrap();
            let sparse = render_reference_as(&w, Storage::Sparse, &f).unwrap();
            same(
                &dense,
                &sparse,
                &format!("{name} {precision:?} without occupancy"),
            );
        }
    }
}

#[test]
fn sparse_storage_holds_fewer_words_and_counts_them() {
    let (_, w) = small("overview", Precision::F32);
    let dense = PackedWorld::layout(&w, PagePolicy::PerChunk).unwrap();
    let sparse = PackedWorld::layout_storage(&w, PagePolicy::PerChunk, Storage::Sparse).unwrap();
    let dw: usize = dense.page_words.iter().sum();
    let sw: usize = sparse.page_words.iter().sum();
    let st = sparse.sparse_stats;
    assert_eq!(st.words, sw);
    assert!(st.stored > 0 && st.stored < st.bricks, "{st:?}");
    assert!(sw < dw, "sparse {sw} words, dense {dw}");
    // Pooled pages hold the same regions as per-chunk ones.
    let pooled = PackedWorld::layout_storage(
        &w,
        PagePolicy::Pooled {
            max_page_words: 1 << 20,
        },
        Storage::Sparse,
    )
    .unwrap();
    assert_eq!(pooled.page_words.iter().sum::<usize>(), sw);
    for (i, r) in pooled.records.iter().enumerate() {
        if let Some(region) = &pooled.sparse[i] {
            let page = pooled.page(&w, r.sample_page as usize);
            let o = r.sample_offset as usize;
            assert_eq!(&page[o..o + region.len()], region.as_slice());
        }
    }
}

/// An edited sparse world on the CPU backend renders as the edited dense world does (the layout is
/// rebuilt from the edited chunks).
#[test]
fn edits_on_a_sparse_world_render_as_on_a_dense_one() {
    use terrain_core::edit::{apply_stroke, BrushKind, Stroke};
    let (s, mut w) = small("close-up", Precision::F32);
    let mut be = CpuBackend::new();
    be.upload_world_as(&w, Storage::Sparse).unwrap();
    let f = s.frame(&w, 80, 60);
    let mut touched = Vec::new();
    for (kind, c) in [
        (BrushKind::Remove, [64.0, 20.0, 64.0]),
        (BrushKind::Add, [40.0, 24.0, 70.0]),
    ] {
        touched.extend(
            apply_stroke(&mut w, &Stroke::sphere(kind, c, 6.0))
                .unwrap()
                .touched,
        );
    }
    assert!(!touched.is_empty());
    be.update_chunks(&w, &touched).unwrap();
    let kernel = s.kernel_config();
    let sparse = be.render(&f, kernel).unwrap().pixels;
    let dense = render_reference_as(&w, Storage::Dense, &f).unwrap();
    same(&dense, &sparse, "after an edit");
}
