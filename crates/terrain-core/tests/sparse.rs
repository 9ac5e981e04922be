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

/// The device packing recipe (`sparse::device_generate_sparse`) run on the CPU twins of its
/// kernels (`reference::pack`): a "device" whose scratch world is the strip generated on the host
/// in its resident layout, as the GPU backends generate it.
mod device_pack {
    use terrain_core::backend::{BackendError, WorldUpload};
    use terrain_core::layout::{ChunkRecord, PackParams, PACK_HEADER_WORDS};
    use terrain_core::packed::{PackedWorld, Storage};
    use terrain_core::reference::pack::{pack_bricks, pack_table};
    use terrain_core::resident::{record_for, resident_layout, slot_words, GenSpec};
    use terrain_core::scene::Scene;
    use terrain_core::sparse::{device_generate_sparse, PackDevice};
    use terrain_core::world::{ChunkData, WorldDesc};
    use terrain_core::Precision;

    #[derive(Default)]
    struct RefDevice {
        page_words: usize,
        /// Scratch: samples (one page), occupancy, records.
        scratch: Option<(Vec<u32>, Vec<u32>, Vec<ChunkRecord>)>,
        tables: Vec<u32>,
        pages: Vec<Vec<u32>>,
        installed: Option<PackedWorld>,
        strips: usize,
    }

    impl PackDevice for RefDevice {
        fn pack_page_words(&self) -> usize {
            self.page_words
        }
        fn pack_generate(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
            self.strips += 1;
            let world = spec.generate_host().unwrap();
            let layout = resident_layout(&spec.desc, &spec.coords(), self.page_words)?;
            assert_eq!(layout.page_words.len(), 1, "a strip fits one page");
            let mut page = vec![0u32; layout.page_words[0]];
            let mut occ = vec![0u32; layout.occupancy_words];
            let mut records = Vec::new();
            for (r, c) in layout.records.iter().zip(&layout.coords) {
                let chunk = world.chunk(*c).unwrap();
                let w = slot_words(&spec.desc, chunk);
                let o = r.sample_offset as usize;
                page[o..o + w.len()].copy_from_slice(&w);
                if let ChunkData::Dense { occupancy, .. } = &chunk.data {
                    let o = r.occ_offset as usize;
                    occ[o..o + occupancy.words.len()].copy_from_slice(&occupancy.words);
                }
                records.push(record_for(chunk, r, spec.desc.iso));
            }
            self.scratch = Some((page, occ, records));
            Ok(None)
        }
        fn pack_tables(
            &mut self,
            p: &PackParams,
            page: usize,
            jobs: &[[u32; 4]],
        ) -> Result<Vec<u32>, BackendError> {
            assert_eq!(page, 0);
            let (samples, occ, records) = self.scratch.as_ref().unwrap();
            let sw = terrain_core::reference::pack::scratch_words(p) as usize;
            self.tables = vec![0xDEAD_BEEF; sw * jobs.len()];
            let mut headers = Vec::new();
            for j in jobs {
                pack_table(p, samples, occ, records, *j, &mut self.tables);
                let h = j[3] as usize + p.bricks_per_edge.pow(3) as usize;
                headers.extend_from_slice(&self.tables[h..h + PACK_HEADER_WORDS as usize]);
            }
            Ok(headers)
        }
        fn pack_begin(&mut self) -> Result<(), BackendError> {
            self.pages.clear();
            Ok(())
        }
        fn pack_copy(
            &mut self,
            p: &PackParams,
            src: usize,
            dst: usize,
            jobs: &[[u32; 4]],
        ) -> Result<(), BackendError> {
            assert_eq!(src, 0);
            assert_eq!(p.job_count as usize, jobs.len());
            while self.pages.len() <= dst {
                self.pages.push(vec![0xDEAD_BEEF; self.page_words]);
            }
            let (samples, occ, _) = self.scratch.as_ref().unwrap();
            for j in jobs {
                for t in 0..p.brick_space + 7 {
                    pack_bricks(p, samples, occ, &self.tables, *j, t, &mut self.pages[dst]);
                }
            }
            Ok(())
        }
        fn pack_install(&mut self, _: WorldDesc, packed: PackedWorld) -> Result<(), BackendError> {
            self.scratch = None;
            for (p, &w) in self.pages.iter_mut().zip(&packed.page_words) {
                p.truncate(w);
            }
            if packed.occupancy_words != 0 {
                return Err(BackendError::Invalid(
                    "a sparse layout has no occupancy".into(),
                ));
            }
            self.installed = Some(packed);
            Ok(())
        }
    }

    /// The regions, records, layout and occupancy the recipe leaves on the "device" are the host
    /// packing's word for word, over strips and pages (pages small enough that a world needs
    /// several of each), at every precision; no word stays at the fill value.
    #[test]
    fn device_packing_equals_the_host_layout() {
        for (n, p, pages_of) in [
            (16, Precision::F32, 3usize),
            (20, Precision::U8, 2),
            (16, Precision::F16, 1),
            (12, Precision::U16, 4),
        ] {
            let mut scene = Scene::preset("overview").unwrap();
            scene.set_world_size([3, 2], n);
            scene.world.precision = p;
            let spec = scene.gen_spec();
            let desc = spec.desc;
            let slot = terrain_core::resident::sample_words(&desc);
            // Pages of `pages_of` dense slots: strips of at most that many chunks.
            let page_words = slot * pages_of;
            let mut dev = RefDevice {
                page_words,
                ..Default::default()
            };
            let report = device_generate_sparse(&mut dev, &spec).unwrap();
            let world = spec.generate_host().unwrap();
            let host = WorldUpload::new(&world, Storage::Sparse, page_words).unwrap();
            let got = dev.installed.as_ref().unwrap();
            let what = format!("{n}³ {p:?}, pages of {pages_of} slots");
            assert_eq!(got.records, host.packed.records, "{what}: records");
            assert_eq!(got.grid, host.packed.grid, "{what}");
            assert_eq!(got.grid_origin, host.packed.grid_origin, "{what}");
            assert_eq!(got.page_words, host.packed.page_words, "{what}: pages");
            assert_eq!(got.occupancy_words, host.packed.occupancy_words, "{what}");
            assert_eq!(got.sparse_stats, host.packed.sparse_stats, "{what}: stats");
            assert_eq!(report.sparse, host.pack.sparse, "{what}");
            // The bits travel in the regions (compared with the pages below), in both layouts.
            assert_eq!(got.occupancy_words, 0, "{what}: bits");
            assert_eq!(dev.pages.len(), host.pages.len(), "{what}");
            for (i, (a, b)) in dev.pages.iter().zip(&host.pages).enumerate() {
                assert_eq!(a.len(), b.len(), "{what}: page {i}");
                let bad = a.iter().zip(b).filter(|(x, y)| x != y).count();
                let first = a.iter().zip(b).position(|(x, y)| x != y);
                assert_eq!(
                    bad, 0,
                    "{what}: page {i}: {bad} words differ, first at {first:?}"
                );
                assert!(
                    !a.contains(&0xDEAD_BEEF) || b.contains(&0xDEAD_BEEF),
                    "{what}: gap"
                );
            }
            assert_eq!(report.strips, dev.strips);
            assert_eq!(report.chunks, 6);
            assert!(
                report.sparse.stored < report.sparse.bricks,
                "{what}: sparse"
            );
            assert!(report.words_read_back == 6 * PACK_HEADER_WORDS as usize);
            if pages_of < 6 {
                assert!(dev.strips > 1, "{what}: several strips");
            }
            if pages_of <= 2 {
                assert!(host.pages.len() > 1, "{what}: several pages");
            }
        }
    }
}
