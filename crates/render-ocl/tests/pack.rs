//! Sparse worlds packed on the device (`pack.cl`, `crate::pack`, recipe
//! `terrain_core::sparse::device_generate_sparse`): the device holds word for word what the host
//! packing uploads, both render the same bytes as each other and as the dense world, only the
//! chunks' headers come back, and the statistics are the host layout's. One world (3×2 chunks of the
//! overview preset) per chunk size and precision, with one page or with pages capped so that the
//! world needs several strips and several destination pages.

mod common;

use render_ocl::{OclBackend, WorldWords};
use terrain_core::backend::{Backend, BackendError};
use terrain_core::config::KernelConfig;
use terrain_core::layout::{FrameUniform, PixelOut, NO_HIT, PACK_HEADER_WORDS};
use terrain_core::packed::{PackedWorld, PagePolicy, Storage};
use terrain_core::resident::{sample_words, GenSpec};
use terrain_core::scene::Scene;
use terrain_core::sparse::{device_generate_sparse, DevicePack};
use terrain_core::world::{ChunkData, World};
use terrain_core::Precision;

const W: u32 = common::WIDTH;
const H: u32 = common::HEIGHT;

/// The overview preset on a 3×2 world of `n`-chunks at `p`: its spec, frame and kernel.
fn case(n: u32, p: Precision) -> (GenSpec, FrameUniform, KernelConfig) {
    let mut scene = Scene::preset("overview").expect("overview preset");
    scene.set_world_size([3, 2], n);
    scene.world.precision = p;
    let spec = scene.gen_spec();
    spec.validate().expect("a valid spec");
    let frame = scene.frame(&spec, W, H);
    (spec, frame, scene.kernel_config())
}

fn bytes(px: &[PixelOut]) -> &[u8] {
    bytemuck::cast_slice(px)
}

fn render(b: &mut OclBackend, frame: &FrameUniform, k: KernelConfig) -> Vec<PixelOut> {
    b.render(frame, k).expect("render").pixels
}

fn dense_chunks(world: &World) -> usize {
    world
        .chunks()
        .filter(|c| matches!(c.data, ChunkData::Dense { .. }))
        .count()
}

/// What one device-packed world is checked against: the host-packed upload of the same world
/// (same page cap) and the dense device world. `pack` makes the device-packed world (and returns
/// its report, if it has one).
fn check_case(
    b: &mut OclBackend,
    label: &str,
    n: u32,
    p: Precision,
    cap: Option<usize>,
    pack: impl Fn(&mut OclBackend, &GenSpec) -> Option<DevicePack>,
) -> (DevicePack, WorldWords) {
    let (spec, frame, k) = case(n, p);
    b.set_max_page_words(cap);
    let world = spec.generate_host().expect("host world");
    let chunks = world.chunk_count();

    // Device packing: only the headers come back.
    let before = b.bytes_read_back();
    let report = pack(b, &spec);
    let read = b.bytes_read_back() - before;
    assert_eq!(
        read,
        (chunks * PACK_HEADER_WORDS as usize * 4) as u64,
        "{label}: bytes read back while packing"
    );
    assert!(b.world_variant().sparse, "{label}: the world is sparse");
    assert!(b.last_pack().is_none(), "{label}: packed on the device");
    let pages = b.packed().expect("a world").page_words.clone();
    let device_px = render(b, &frame, k);
    let device_mem = b.gpu_memory_bytes();
    let device_words = b.read_world().expect("read world");

    // The host packing of the same world.
    b.upload_world_as(&world, Storage::Sparse).expect("upload");
    assert!(b.last_pack().is_some());
    assert_eq!(b.packed().unwrap().page_words, pages, "{label}: pages");
    assert_eq!(b.gpu_memory_bytes(), device_mem, "{label}: device memory");
    let host_px = render(b, &frame, k);
    let host_words = b.read_world().expect("read world");
    assert_eq!(device_words.records, host_words.records, "{label}: records");
    assert_eq!(device_words.grid, host_words.grid, "{label}: grid");
    assert_eq!(
        device_words.occupancy, host_words.occupancy,
        "{label}: occupancy"
    );
    assert_eq!(device_words.pages.len(), host_words.pages.len());
    for (i, (d, h)) in device_words.pages.iter().zip(&host_words.pages).enumerate() {
        let first = d.iter().zip(h).position(|(a, b)| a != b);
        assert!(
            d.len() == h.len() && first.is_none(),
            "{label}: page {i}: {} vs {} words, first difference at {first:?}",
            d.len(),
            h.len()
        );
    }
    assert!(
        bytes(&device_px) == bytes(&host_px),
        "{label}: device- and host-packed pictures differ"
    );

    // The dense world on the device: the same picture from more words.
    b.generate_world(&spec).expect("dense world");
    assert!(!b.world_variant().sparse);
    let dense_px = render(b, &frame, k);
    let dense_words: usize = b.packed().unwrap().page_words.iter().sum();
    let sparse_words: usize = pages.iter().sum();
    assert!(
        sparse_words < dense_words,
        "{label}: sparse {sparse_words} words, dense {dense_words}"
    );
    assert!(
        bytes(&device_px) == bytes(&dense_px),
        "{label}: sparse and dense pictures differ"
    );
    // Something was drawn (a blank frame would match trivially).
    let hits = device_px.iter().filter(|p| p.chunk != NO_HIT).count();
    assert!(hits > device_px.len() / 10, "{label}: {hits} hits");

    // The statistics are the host layout's.
    let max_page_words = b.max_page_words();
    let layout = PackedWorld::layout_storage(
        &world,
        PagePolicy::Pooled { max_page_words },
        Storage::Sparse,
    )
    .expect("layout");
    let report = report.unwrap_or_default();
    if report.chunks > 0 {
        assert_eq!(report.sparse, layout.sparse_stats, "{label}: stats");
        assert!(report.sparse.stored < report.sparse.bricks, "{label}");
        assert_eq!(report.chunks, chunks);
        assert_eq!(report.dense_chunks, dense_chunks(&world));
        assert_eq!(report.words_read_back, chunks * PACK_HEADER_WORDS as usize);
    }
    common::loud(&format!(
        "{label}: {} pages {pages:?} ({sparse_words} words, dense {dense_words}), report {report:?}",
        pages.len()
    ));
    (report, device_words)
}

/// `generate_world_as(spec, Storage::Sparse)` packs on the device and gives the host packing's
/// words and pictures, and the dense world's picture, for every precision and chunk sizes whose
/// last brick is whole (16, 32) or cut (20).
#[test]
fn device_packed_worlds_equal_host_packed_worlds() {
    let Some(mut b) = common::backend("device_packed_worlds_equal_host_packed_worlds") else {
        return;
    };
    for (n, p) in [
        (16, Precision::F32),
        (20, Precision::F16),
        (32, Precision::U8),
        (20, Precision::U16),
    ] {
        check_case(&mut b, &format!("{n} {p:?}"), n, p, None, |b, spec| {
            b.generate_world_as(spec, Storage::Sparse)
                .expect("generate_world_as");
            None
        });
        // The report of the same packing: the host layout's statistics.
        let (spec, _, _) = case(n, p);
        let d = b
            .pack_device()
            .expect("the OpenCL backend packs on the device");
        let report = device_generate_sparse(d, &spec).expect("device_generate_sparse");
        let world = spec.generate_host().expect("host world");
        let policy = PagePolicy::Pooled {
            max_page_words: b.max_page_words(),
        };
        let layout = PackedWorld::layout_storage(&world, policy, Storage::Sparse).unwrap();
        assert_eq!(report.sparse, layout.sparse_stats, "{n} {p:?}: stats");
        assert_eq!(report.strips, 1, "{n} {p:?}: one page holds the world");
        assert_eq!(report.dense_chunks, dense_chunks(&world));
    }
    b.set_max_page_words(None);
}

/// Pages capped at two dense slots: the 3×2 world is made in several strips and packed into
/// several destination pages (multi-page sparse variant), with the host layout's statistics.
#[test]
fn capped_pages_need_several_strips_and_pages() {
    let Some(mut b) = common::backend("capped_pages_need_several_strips_and_pages") else {
        return;
    };
    for (n, p) in [
        (16, Precision::F32),
        (16, Precision::U8),
        (20, Precision::F16),
    ] {
        let (spec, _, _) = case(n, p);
        let cap = 2 * sample_words(&spec.desc);
        let label = format!("{n} {p:?} capped at {cap} words");
        let (report, words) = check_case(&mut b, &label, n, p, Some(cap), |b, spec| {
            let d = b
                .pack_device()
                .expect("the OpenCL backend packs on the device");
            Some(device_generate_sparse(d, spec).expect("device_generate_sparse"))
        });
        assert!(report.strips >= 2, "{label}: {report:?}");
        assert!(
            words.pages.len() >= 2,
            "{label}: {} pages",
            words.pages.len()
        );
    }
    b.set_max_page_words(None);
}

/// A device-packed world refuses what would read its pages as dense slots.
#[test]
fn device_packed_worlds_refuse_dense_access() {
    let Some(mut b) = common::backend("device_packed_worlds_refuse_dense_access") else {
        return;
    };
    b.set_max_page_words(None);
    let (spec, _, _) = case(16, Precision::F32);
    b.generate_world_as(&spec, Storage::Sparse).unwrap();
    let c = b.packed().unwrap().coords[0];
    match b.fetch_chunks(&[c]) {
        Err(BackendError::Unsupported { .. }) => {}
        other => panic!("fetch on a sparse world: {other:?}"),
    }
    let world = spec.generate_host().unwrap();
    let chunk = world.chunk(c).unwrap();
    match b.write_chunks(&[chunk]) {
        Err(BackendError::Unsupported { .. }) => {}
        other => panic!("write on a sparse world: {other:?}"),
    }
}
