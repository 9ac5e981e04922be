//! Sparse packing on the device (`pack.wgsl`, `terrain_core::sparse::device_generate_sparse`):
//! - `generate_world_as(spec, Storage::Sparse)` leaves exactly the buffers (records, grid,
//!   occupancy, every sample page, word for word), the layout and the GPU memory that
//!   `upload_world_as(&spec.generate_host()?, Storage::Sparse)` leaves, and renders the same bytes,
//!   which are also the dense world's (`generate_world`), for chunk sizes 16, 20, 32 and every
//!   precision;
//! - the same with pages capped so that the world is made in several strips and lands in several
//!   destination pages;
//! - the `DevicePack` report's sparse statistics are the host layout's, and the sparse world holds
//!   fewer words than the dense one;
//! - fetching chunks of (or editing) a device-packed world is refused as unsupported.

mod common;

use terrain_core::backend::{Backend, BackendError};
use terrain_core::layout::PixelOut;
use terrain_core::packed::{PackedWorld, PagePolicy, Storage};
use terrain_core::resident::GenSpec;
use terrain_core::scene::Scene;
use terrain_core::world::World;
use terrain_core::Precision;

const WIDTH: u32 = 64;
const HEIGHT: u32 = 40;

fn scene(chunk_size: u32, precision: Precision) -> Scene {
    let mut scene = Scene::preset("overview").expect("overview preset");
    scene.set_world_size([3, 2], chunk_size);
    scene.world.precision = precision;
    scene
}

fn render(b: &mut render_wgpu::WgpuBackend, scene: &Scene, world: &World) -> Vec<u8> {
    let frame = scene.frame(world, WIDTH, HEIGHT);
    let out = b
        .render(&frame, scene.kernel_config())
        .unwrap_or_else(|e| panic!("{e}"));
    bytemuck::cast_slice::<PixelOut, u8>(&out.pixels).to_vec()
}

/// Device-packed vs host-packed vs dense, for `scene` on `b` as it is configured (page cap).
/// Returns the device pack's strips and the packed world's page count.
fn check(b: &mut render_wgpu::WgpuBackend, scene: &Scene, label: &str) -> (usize, usize) {
    let spec: GenSpec = scene.gen_spec();
    let host = spec
        .generate_host()
        .unwrap_or_else(|e| panic!("{label}: {e}"));

    // Dense, generated on the device.
    b.generate_world(&spec)
        .unwrap_or_else(|e| panic!("{label}: {e}"));
    let dense = render(b, scene, &host);
    let dense_words: usize = b.packed().unwrap().page_words.iter().sum();

    // Sparse, uploaded from the host.
    b.upload_world_as(&host, Storage::Sparse)
        .unwrap_or_else(|e| panic!("{label}: {e}"));
    let host_pic = render(b, scene, &host);
    let host_mem = b.gpu_memory_bytes();
    let host_layout = b.packed().unwrap().clone();
    let host_words = b.read_world_words().unwrap();

    // Sparse, packed on the device.
    let back = b.bytes_read_back();
    let report = terrain_core::sparse::device_generate_sparse(b.pack_device().unwrap(), &spec)
        .unwrap_or_else(|e| panic!("{label}: {e}"));
    let header_bytes = b.bytes_read_back() - back;
    let dev_pic = render(b, scene, &host);
    let dev_mem = b.gpu_memory_bytes();
    let dev_layout = b.packed().unwrap().clone();
    let dev_words = b.read_world_words().unwrap();

    // The layouts and every buffer word.
    assert_eq!(dev_layout.grid, host_layout.grid, "{label}: grid");
    assert_eq!(dev_layout.records, host_layout.records, "{label}: records");
    assert_eq!(dev_layout.coords, host_layout.coords, "{label}: coords");
    assert_eq!(dev_layout.page_words, host_layout.page_words, "{label}");
    assert_eq!(
        dev_layout.occupancy_words, host_layout.occupancy_words,
        "{label}"
    );
    assert_eq!(
        dev_words.records, host_words.records,
        "{label}: device records"
    );
    assert_eq!(dev_words.grid, host_words.grid, "{label}: device grid");
    assert_eq!(
        dev_words.occupancy, host_words.occupancy,
        "{label}: occupancy"
    );
    assert_eq!(dev_words.pages.len(), host_words.pages.len(), "{label}");
    for (p, (d, h)) in dev_words.pages.iter().zip(&host_words.pages).enumerate() {
        if let Some(i) = d.iter().zip(h).position(|(a, b)| a != b) {
            panic!(
                "{label}: page {p} differs first at word {i} (of {})",
                h.len()
            );
        }
        assert_eq!(d.len(), h.len(), "{label}: page {p} size");
    }
    assert_eq!(
        dev_mem, host_mem,
        "{label}: GPU memory of the installed world"
    );

    // The report, and what came back: the headers and the strips' timestamps only.
    let max_page_words = b.max_page_words();
    let expect = PackedWorld::layout_storage(
        &host,
        PagePolicy::Pooled { max_page_words },
        Storage::Sparse,
    )
    .unwrap();
    assert_eq!(report.sparse, expect.sparse_stats, "{label}: sparse stats");
    assert_eq!(report.sparse, dev_layout.sparse_stats, "{label}");
    assert_eq!(report.chunks, 6, "{label}");
    assert!(report.dense_chunks > 0, "{label}: some chunk is dense");
    assert_eq!(
        report.words_read_back,
        report.chunks * terrain_core::layout::PACK_HEADER_WORDS as usize,
        "{label}"
    );
    let timestamps = if b.has_timestamps() { 16 } else { 0 };
    assert_eq!(
        header_bytes as usize,
        report.words_read_back * 4 + report.strips * timestamps,
        "{label}: bytes read back"
    );
    assert!(
        report.sparse.words < dense_words,
        "{label}: sparse {} words, dense {dense_words}",
        report.sparse.words
    );
    assert!(report.sparse.stored < report.sparse.bricks, "{label}");

    // The pictures.
    assert!(
        dense.iter().any(|&x| x != 0xFF),
        "{label}: the dense picture was written"
    );
    assert!(host_pic == dense, "{label}: host-packed sparse vs dense");
    assert!(dev_pic == host_pic, "{label}: device-packed vs host-packed");
    (report.strips, dev_layout.page_words.len())
}

#[test]
fn device_packed_worlds_equal_host_packed_worlds() {
    let Some(mut b) = common::backend("device_packed_worlds_equal_host_packed_worlds") else {
        return;
    };
    b.set_max_page_bytes(None);
    for (n, p) in [
        (16, Precision::F32),
        (20, Precision::F16),
        (32, Precision::U8),
        (16, Precision::U16),
        (20, Precision::U8),
        (32, Precision::F16),
    ] {
        let label = format!("{n} {p:?}");
        let (strips, pages) = check(&mut b, &scene(n, p), &label);
        assert_eq!((strips, pages), (1, 1), "{label}: one strip, one page");
    }
}

#[test]
fn device_packing_over_several_strips_and_pages() {
    let Some(mut b) = common::backend("device_packing_over_several_strips_and_pages") else {
        return;
    };
    for p in [Precision::F32, Precision::F16, Precision::U8] {
        let scene = scene(16, p);
        let desc = scene.gen_spec().desc;
        // One dense slot a page: a strip per chunk, and the sparse regions overflow one page.
        let (slot, _) = terrain_core::resident::slot_capacity(&desc, usize::MAX).unwrap();
        b.set_max_page_bytes(Some(slot as u64 * 4 * 3 / 2));
        let label = format!("16 {p:?} capped");
        let (strips, pages) = check(&mut b, &scene, &label);
        assert!(strips >= 2, "{label}: {strips} strips");
        assert!(pages >= 2, "{label}: {pages} pages");
    }
    b.set_max_page_bytes(None);
}

#[test]
fn device_packed_world_refuses_fetch_and_edit() {
    let Some(mut b) = common::backend("device_packed_world_refuses_fetch_and_edit") else {
        return;
    };
    b.set_max_page_bytes(None);
    let scene = scene(16, Precision::F32);
    let spec = scene.gen_spec();
    b.generate_world_as(&spec, Storage::Sparse).unwrap();
    let c = spec.coords()[0];
    match b.fetch_chunks(&[c]) {
        Err(BackendError::Unsupported { .. }) => {}
        other => panic!("fetch of a device-packed world: {other:?}"),
    }
    let host = spec.generate_host().unwrap();
    let chunk = host.chunk(c).unwrap();
    match b.write_chunks(&[chunk]) {
        Err(BackendError::Unsupported { .. }) => {}
        other => panic!("write into a device-packed world: {other:?}"),
    }
    // The dense world after it is editable again.
    b.generate_world(&spec).unwrap();
    assert_eq!(b.fetch_chunks(&[c]).unwrap().len(), 1);
}
