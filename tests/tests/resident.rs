//! The world on the device (issue 11), one body per test, expanded for the CPU reference, wgpu and
//! OpenCL:
//! - `generate_world` equals `World::generate` bit for bit: every chunk fetched back has the host's
//!   samples, occupancy words, tight box and kind (uniform chunks included), on several seeds, chunk
//!   sizes and precisions; a flipped bit in a fetched chunk fails the same comparison (negative
//!   control); a frame rendered from the generated world equals one rendered from the uploaded host
//!   world;
//! - `write_chunks` replaces chunks in place (a host edit round-trips through the device and renders
//!   like the reference), and rejects chunks outside the world while keeping the world intact;
//! - display frames: the colours equal the reference's, `pick` the reference's distance (misses
//!   included), and a frame reads back at most 4 KiB on wgpu (colours stay on the device) and 4 bytes
//!   a pixel on OpenCL.

use isoterra_tests::{ocl, on_every_backend, wgpu, GpuBackend};
use terrain_core::backend::{render_reference, Backend, CpuBackend};
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::{PixelOut, MISS_DISTANCE};
use terrain_core::resident::GenSpec;
use terrain_core::scene::Scene;
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;

fn spec(
    n: u32,
    precision: Precision,
    seed: u64,
    extent: [u32; 2],
    params: GeneratorParams,
) -> GenSpec {
    GenSpec {
        desc: WorldDesc {
            chunk_size: n,
            precision,
            iso: 0.5,
        },
        params,
        seed,
        origin: ChunkCoord { x: -1, z: 2 },
        extent,
    }
}

/// Specs with dense chunks of several sizes and precisions, and ones made of uniform chunks only
/// (all air above a sunken ground, all solid under a raised one).
fn specs() -> Vec<GenSpec> {
    let mut sunk = GeneratorParams::for_height(8);
    sunk.ground_level = -400.0;
    let mut raised = GeneratorParams::for_height(8);
    raised.ground_level = 400.0;
    raised.cave_width = 0.0;
    let mut mixed = GeneratorParams::for_height(8);
    mixed.ground_level = 12.0;
    vec![
        spec(
            16,
            Precision::F32,
            1,
            [3, 2],
            GeneratorParams::for_height(16),
        ),
        spec(8, Precision::U8, 5, [2, 3], GeneratorParams::for_height(8)),
        spec(
            33,
            Precision::F16,
            9,
            [2, 1],
            GeneratorParams::for_height(33),
        ),
        spec(
            20,
            Precision::U16,
            3,
            [1, 2],
            GeneratorParams::for_height(20),
        ),
        spec(8, Precision::F32, 2, [2, 2], sunk),
        spec(8, Precision::U8, 2, [2, 1], raised),
        spec(8, Precision::F16, 3, [4, 4], mixed),
    ]
}

fn host_world(s: &GenSpec) -> World {
    s.generate_host().unwrap()
}

fn generated_world_equals_host_generation(b: &mut dyn Backend) {
    use terrain_core::layout::{CHUNK_AIR, CHUNK_DENSE, CHUNK_SOLID};
    let (mut uniform, mut dense, mut mixed) = (0, 0, 0);
    let mut kinds = [0usize; 3];
    for s in specs() {
        let host = host_world(&s);
        b.generate_world(&s)
            .unwrap_or_else(|e| panic!("{s:?}: {e}"));
        let coords: Vec<ChunkCoord> = host.chunks().map(|c| c.coord).collect();
        assert_eq!(
            coords,
            s.coords(),
            "record order is the world's chunk order"
        );
        let got = b.fetch_chunks(&coords).unwrap();
        assert_eq!(got.len(), coords.len(), "{s:?}");
        let (mut u, mut d) = (0, 0);
        for (h, g) in host.chunks().zip(&got) {
            if let Some(diff) = h.difference(g) {
                panic!(
                    "n={} {:?} seed {} extent {:?}: {diff}",
                    s.desc.chunk_size, s.desc.precision, s.seed, s.extent
                );
            }
            match h.data {
                ChunkData::Dense { .. } => d += 1,
                ChunkData::Uniform { .. } => u += 1,
            }
            kinds[g.kind(s.desc.iso) as usize] += 1;
        }
        (uniform, dense) = (uniform + u, dense + d);
        mixed += (u > 0 && d > 0) as usize;
        // Negative control: one flipped occupancy bit of a dense chunk (else a changed uniform
        // value) must be seen by the same comparison.
        let mut flipped = got
            .iter()
            .find(|c| matches!(c.data, ChunkData::Dense { .. }))
            .unwrap_or(&got[0])
            .clone();
        match &mut flipped.data {
            ChunkData::Dense { occupancy, .. } => occupancy.words[0] ^= 1,
            ChunkData::Uniform { value } => *value = 1.0 - *value,
        }
        assert!(host
            .chunk(flipped.coord)
            .unwrap()
            .difference(&flipped)
            .is_some());
    }
    assert!(
        uniform > 0 && dense > 0,
        "{uniform} uniform, {dense} dense chunks"
    );
    assert!(mixed > 0, "no world mixed uniform and dense chunks");
    assert!(
        kinds[CHUNK_DENSE as usize] > 0
            && kinds[CHUNK_AIR as usize] > 0
            && kinds[CHUNK_SOLID as usize] > 0,
        "every kind must occur: {kinds:?} (dense, air, solid)"
    );
    // Not resident: left out; a bad spec is refused and the world kept.
    let last = specs().pop().unwrap();
    assert!(b
        .fetch_chunks(&[ChunkCoord { x: 500, z: 500 }])
        .unwrap()
        .is_empty());
    let mut bad = last.clone();
    bad.extent = [0, 2];
    assert!(b.generate_world(&bad).is_err());
    let mut bad = last.clone();
    bad.params.octaves[0].shift = 40;
    assert!(b.generate_world(&bad).is_err());
    let host = host_world(&last);
    let again = b.fetch_chunks(&last.coords()).unwrap();
    assert!(
        host.chunks().zip(&again).all(|(h, g)| h == g),
        "a refused spec changed the world"
    );
}

/// A scene framing `s`'s world (presets frame any world size).
fn frame_for(
    s: &GenSpec,
    world: &World,
    w: u32,
    h: u32,
) -> (Scene, terrain_core::layout::FrameUniform) {
    let scene = s.overview_scene();
    let frame = scene.frame(world, w, h);
    (scene, frame)
}

fn generated_world_renders_like_the_uploaded_one(b: &mut dyn Backend) {
    for s in &specs()[..2] {
        let host = host_world(s);
        let (scene, frame) = frame_for(s, &host, 64, 48);
        b.upload_world(&host).unwrap();
        let uploaded = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        b.generate_world(s).unwrap();
        let generated = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        assert!(
            uploaded.iter().any(|p| p.dist >= 0.0),
            "no terrain in the frame"
        );
        let same = uploaded
            .iter()
            .zip(&generated)
            .filter(|(a, b)| bytemuck::bytes_of(*a) == bytemuck::bytes_of(*b))
            .count();
        assert_eq!(
            same,
            uploaded.len(),
            "{} of {} pixels differ",
            uploaded.len() - same,
            uploaded.len()
        );
    }
}

/// Generates `s` on `b` and fetches a host copy of every chunk: (the coordinates, the copy).
fn generated_copy(b: &mut (impl Backend + ?Sized), s: &GenSpec) -> (Vec<ChunkCoord>, World) {
    b.generate_world(s).unwrap();
    let all = s.coords();
    let mut host = World::new(s.desc).unwrap();
    for c in b.fetch_chunks(&all).unwrap() {
        host.insert_chunk(c);
    }
    (all, host)
}

/// Digs a pit of radius 5 across the corner of four chunks of `s`'s world (n = 16, origin
/// (-1, 2)) in `host`; returns the chunks it touched.
fn dig_pit(host: &mut World, s: &GenSpec) -> Vec<ChunkCoord> {
    let n = s.desc.chunk_size as i32;
    let c = [0, n / 2, 3 * n];
    host.modify_box(
        [c[0] - 5, c[1] - 5, c[2] - 5],
        [c[0] + 5, c[1] + 5, c[2] + 5],
        |p, old| {
            let d = ((p[0] - c[0]).pow(2) + (p[1] - c[1]).pow(2) + (p[2] - c[2]).pow(2)) as f32;
            if d < 25.0 {
                0.0
            } else {
                old
            }
        },
    )
}

fn write_chunks_round_trip(b: &mut dyn Backend) {
    let s = &specs()[0];
    let (all, mut host) = generated_copy(b, s);
    let touched = dig_pit(&mut host, s);
    assert_eq!(touched.len(), 4, "{touched:?}");
    let chunks: Vec<&Chunk> = touched.iter().map(|c| host.chunk(*c).unwrap()).collect();
    b.write_chunks(&chunks).unwrap();
    for (t, g) in touched.iter().zip(b.fetch_chunks(&touched).unwrap()) {
        if let Some(d) = host.chunk(*t).unwrap().difference(&g) {
            panic!("after write: {d}");
        }
    }
    let (scene, frame) = frame_for(s, &host, 64, 48);
    let reference = render_reference(&host, &frame).unwrap();
    let got = b.render(&frame, scene.kernel_config()).unwrap().pixels;
    let ids = |p: &[PixelOut]| p.iter().map(|x| (x.chunk, x.voxel)).collect::<Vec<_>>();
    assert_eq!(ids(&got), ids(&reference), "hit voxels after the edit");
    // A chunk outside the world is refused, and the world is kept.
    let mut stray = host.chunk(all[0]).unwrap().clone();
    stray.coord = ChunkCoord { x: 100, z: 100 };
    assert!(b.write_chunks(&[&stray]).is_err());
    let mut bad = s.clone();
    bad.extent = [0, 3];
    assert!(b.generate_world(&bad).is_err());
    let again = b.render(&frame, scene.kernel_config()).unwrap().pixels;
    assert_eq!(
        ids(&again),
        ids(&reference),
        "a refused call must not change the world"
    );
}

fn display_matches_reference(b: &mut dyn Backend) -> u64 {
    let s = &specs()[0];
    let host = host_world(s);
    b.generate_world(s).unwrap();
    let (scene, frame) = frame_for(s, &host, 72, 40);
    let reference = render_reference(&host, &frame).unwrap();
    // A different frame first, so that pixels the display kernel left unwritten would still hold it.
    let mut other = frame;
    other.cam_pos[1] += 7.0;
    b.render_display(&other, scene.kernel_config()).unwrap();
    let mut read = 0;
    let mut last = None;
    // Twice: the OpenCL backend hands over the previous frame's colours.
    for _ in 0..2 {
        let f = b.render_display(&frame, scene.kernel_config()).unwrap();
        read = read.max(f.bytes_read_back);
        last = Some(f);
    }
    let (w, h, colors) = b.read_display().unwrap();
    assert_eq!((w, h), (frame.width, frame.height));
    let want: Vec<u32> = reference.iter().map(|p| p.color).collect();
    let differ = colors.iter().zip(&want).filter(|(a, b)| a != b).count();
    // lavapipe and PoCL are bit-identical with the reference; a real card may round `exp`/`cos`
    // differently in a few pixels (`wgpu_vs_ocl.rs`'s colour outlier bound).
    assert!(
        differ as f64 <= 0.005 * want.len() as f64,
        "{differ} of {} colours differ from the reference",
        want.len()
    );
    let other_ref: Vec<u32> = render_reference(&host, &other)
        .unwrap()
        .iter()
        .map(|p| p.color)
        .collect();
    let differ_other = colors
        .iter()
        .zip(&other_ref)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        differ_other > want.len() / 20,
        "negative control: the other frame is not distinguishable"
    );
    let mut misses = 0;
    for (x, y) in [(0, 0), (36, 20), (71, 39), (10, 30), (60, 5)] {
        let r = reference[(y * w + x) as usize];
        let p = b.pick(x, y).unwrap();
        match p.dist {
            None => {
                assert_eq!(r.dist, MISS_DISTANCE, "pick ({x}, {y}) missed");
                misses += 1;
            }
            Some(d) => assert!(
                (d - r.dist).abs() <= 1e-4 * r.dist.max(1.0),
                "pick ({x}, {y}): {d} vs {}",
                r.dist
            ),
        }
    }
    assert!(misses < 5, "the picks should hit terrain somewhere");
    let _ = last;
    read
}

/// Chunk equality up to representation: a uniform chunk equals a dense one whose samples all hold
/// its value and whose occupancy is what those samples give (the device classifies a chunk whose
/// samples became all equal as uniform; the host keeps it dense).
fn same_content(desc: &WorldDesc, a: &Chunk, b: &Chunk) -> Option<String> {
    let (sa, sb) = (
        terrain_core::resident::slot_words(desc, a),
        terrain_core::resident::slot_words(desc, b),
    );
    if let Some(i) = sa.iter().zip(sb.iter()).position(|(x, y)| x != y) {
        return Some(format!(
            "chunk ({}, {}): sample word {i}: {:#x} vs {:#x}",
            a.coord.x, a.coord.z, sa[i], sb[i]
        ));
    }
    let occ = |c: &Chunk, s: &[u32]| match &c.data {
        ChunkData::Dense { occupancy, .. } => occupancy.clone(),
        ChunkData::Uniform { .. } => terrain_core::occupancy::Occupancy::compute(
            desc.precision,
            s,
            desc.chunk_size,
            desc.iso,
        ),
    };
    let (oa, ob) = (occ(a, &sa), occ(b, &sb));
    let uniform = |c: &Chunk| matches!(c.data, ChunkData::Uniform { .. });
    if (uniform(a) || uniform(b)) && oa.words.iter().chain(&ob.words).any(|&w| w != 0) {
        return Some(format!(
            "chunk ({}, {}): a uniform chunk with a surface",
            a.coord.x, a.coord.z
        ));
    }
    if !(uniform(a) || uniform(b))
        && (oa.words != ob.words || (oa.y_min, oa.y_max) != (ob.y_min, ob.y_max))
    {
        return Some(format!(
            "chunk ({}, {}): occupancy or box differs",
            a.coord.x, a.coord.z
        ));
    }
    None
}

/// A small deterministic generator for stroke positions.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Random strokes across chunk borders: the device edit (gather, brush, scatter, occupancy,
/// boxes on the device) equals the host edit with its host recompute, chunk by chunk; undo on the
/// device restores the host's undo; the device world survives a world file round trip.
fn device_strokes_equal_host_strokes(b: &mut dyn Backend) {
    use terrain_core::edit::{BrushKind, History, Stroke};
    let mut rng = Lcg(7);
    for prec in [Precision::F32, Precision::U8, Precision::F16] {
        let s = spec(16, prec, 21, [3, 2], GeneratorParams::for_height(16));
        let n = s.desc.chunk_size as f64;
        let mut host = host_world(&s);
        b.generate_world(&s).unwrap();
        let mut history = History::default();
        let mut tickets = Vec::new();
        for k in 0..12 {
            // Near a chunk border (x or z a multiple of n), across the surface height.
            let cx = s.origin.x as f64 * n
                + n * (1.0 + (rng.next() * 2.0).floor())
                + (rng.next() - 0.5) * 6.0;
            let cz = s.origin.z as f64 * n + n * (rng.next() * 2.0);
            let cy = n * (0.2 + 0.6 * rng.next());
            let kind = [
                BrushKind::Remove,
                BrushKind::Add,
                BrushKind::Smooth,
                BrushKind::Flatten,
            ][k % 4];
            let mut st = Stroke::sphere(kind, [cx, cy, cz], (2.0 + rng.next() * 5.0) as f32);
            st.strength = (0.3 + 0.7 * rng.next()) as f32;
            if k == 5 {
                st.to = Some([cx + 9.0, cy - 2.0, cz + 7.0]);
            }
            let Some(edit) = b.device_stroke(&st).unwrap() else {
                continue;
            };
            history.apply(&mut host, &st).unwrap();
            tickets.push(edit.undo);
        }
        assert!(
            tickets.len() >= 8,
            "only {} strokes reached the world",
            tickets.len()
        );
        let coords = s.coords();
        let got = b.fetch_chunks(&coords).unwrap();
        let changed = got
            .iter()
            .filter(|g| same_content(&s.desc, &s.chunk(g.coord), g).is_some())
            .count();
        assert!(changed >= 3, "the strokes changed only {changed} chunks");
        for g in &got {
            if let Some(d) = same_content(&s.desc, host.chunk(g.coord).unwrap(), g) {
                panic!("{prec:?} after the strokes: {d}");
            }
        }
        // Undo the last three strokes on the device and on the host.
        for u in tickets.iter().rev().take(3) {
            let values = b.take_undo(u.ticket).unwrap();
            b.device_restore(u.lo, u.dims, &values).unwrap();
            history.undo(&mut host).unwrap();
        }
        for g in b.fetch_chunks(&coords).unwrap() {
            if let Some(d) = same_content(&s.desc, host.chunk(g.coord).unwrap(), &g) {
                panic!("{prec:?} after undo: {d}");
            }
        }
        // Negative control: the comparison sees a one-sample difference.
        let mut edited = host.clone();
        edited.modify_box(
            [s.origin.x * 16 + 3, 5, s.origin.z * 16 + 3],
            [s.origin.x * 16 + 3, 5, s.origin.z * 16 + 3],
            |_, v| if v > 0.5 { 0.0 } else { 1.0 },
        );
        let c0 = edited.chunks().next().unwrap();
        assert!(same_content(&s.desc, host.chunk(c0.coord).unwrap(), c0).is_some());
        // The device world through a world file and back.
        let mut from_device = World::new(s.desc).unwrap();
        for c in b.fetch_chunks(&coords).unwrap() {
            from_device.insert_chunk(c);
        }
        let dir = std::env::temp_dir().join(format!("isoterra-resident-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{prec:?}.isoterra"));
        let all: Vec<&Chunk> = from_device.chunks().collect();
        let source = terrain_io::worldfile::WorldSource::Imported {
            from: "test".into(),
        };
        terrain_io::worldfile::save_chunks(&path, &s.desc, &source, s.origin, s.extent, &all)
            .unwrap();
        let back = terrain_io::worldfile::WorldDoc::load(&path).unwrap();
        for c in from_device.chunks() {
            assert_eq!(
                back.world().chunk(c.coord),
                Some(c),
                "{prec:?}: world file round trip"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn device_strokes_cpu_backend_edits_on_the_host() {
    let mut b = CpuBackend::new();
    let s = &specs()[0];
    b.generate_world(s).unwrap();
    let st = terrain_core::edit::Stroke::sphere(
        terrain_core::edit::BrushKind::Remove,
        [0.0, 8.0, 40.0],
        3.0,
    );
    assert!(matches!(
        b.device_stroke(&st),
        Err(terrain_core::backend::BackendError::Unsupported { .. })
    ));
}

/// The checks every GPU backend's device edits share (`terrain_core::resident::DeviceWorld`):
/// a sparsely stored world, undo values of the wrong size or not finite, and a restore
/// whose box misses the world are refused or answered without touching the world; an empty query
/// batch needs no dispatch.
fn device_edits_refuse_what_they_cannot_address(b: &mut dyn Backend) {
    use terrain_core::backend::BackendError;
    use terrain_core::edit::{BrushKind, Stroke};
    let st = Stroke::sphere(BrushKind::Remove, [0.0, 8.0, 40.0], 3.0);
    let s = spec(
        16,
        Precision::F32,
        21,
        [3, 2],
        GeneratorParams::for_height(16),
    );
    let host = host_world(&s);
    b.upload_world_as(&host, terrain_core::packed::Storage::Sparse)
        .unwrap();
    assert!(matches!(
        b.device_stroke(&st),
        Err(BackendError::Unsupported { .. })
    ));
    assert!(matches!(
        b.device_restore([0, 0, 40], [2, 2, 2], &[0.5; 64]),
        Err(BackendError::Unsupported { .. })
    ));
    b.generate_world(&s).unwrap();
    let before = b.fetch_chunks(&s.coords()).unwrap();
    let lo = [s.origin.x * 16 + 3, 5, s.origin.z * 16 + 3];
    assert!(matches!(
        b.device_restore(lo, [2, 2, 2], &[0.5; 63]),
        Err(BackendError::Invalid(_))
    ));
    assert!(matches!(
        b.device_restore(lo, [2, 2, 2], &[f32::NAN; 64]),
        Err(BackendError::Invalid(_))
    ));
    let far = [s.origin.x * 16 - 500, 5, s.origin.z * 16];
    assert_eq!(
        b.device_restore(far, [2, 2, 2], &[0.5; 64]).unwrap(),
        vec![]
    );
    assert_eq!(
        b.fetch_chunks(&s.coords()).unwrap(),
        before,
        "a refused edit wrote"
    );
    let (frame, kernel) = terrain_core::query::query_setup(&host);
    let batch = b.query(&frame, kernel, &[]).unwrap();
    assert!(batch.results.is_empty() && batch.gpu_ms.is_none());
}

/// Generation into several sample pages (two chunks a page: three or more pages, one batch of
/// dispatches each) equals `World::generate`, and renders as the uploaded world in the same layout.
fn generation_over_several_pages(b: &mut dyn GpuBackend) {
    for s in &specs()[..2] {
        b.set_max_page_words(Some(2 * terrain_core::resident::sample_words(&s.desc)));
        let host = host_world(s);
        b.generate_world(s).unwrap();
        let pages = b.page_count();
        assert!(pages >= 3, "{pages} pages");
        for (h, g) in host.chunks().zip(b.fetch_chunks(&s.coords()).unwrap()) {
            if let Some(d) = h.difference(&g) {
                panic!("{} pages: {d}", pages);
            }
        }
        let (scene, frame) = frame_for(s, &host, 48, 32);
        let generated = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        b.upload_world(&host).unwrap();
        assert_eq!(b.page_count(), pages);
        let uploaded = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        assert!(
            uploaded.iter().any(|p| p.dist >= 0.0),
            "no terrain in the frame"
        );
        assert_eq!(
            bytemuck::cast_slice::<_, u8>(&uploaded),
            bytemuck::cast_slice::<_, u8>(&generated),
            "several pages: generated vs uploaded"
        );
    }
    b.set_max_page_words(None);
}

/// `write_chunks` writes in place (no re-upload) also where a chunk turns uniform, renders like
/// the reference, refuses a chunk outside the world, a NaN sample and a short chunk — in a batch
/// with a good chunk that must not be written either — without changing anything, and
/// `update_chunks` of the same chunk set (a uniform chunk made dense again) writes in place too.
fn write_chunks_in_place_and_refusals(b: &mut dyn GpuBackend) {
    use terrain_core::backend::BackendError;
    let s = &specs()[0];
    let (all, mut host) = generated_copy(b, s);
    let touched = dig_pit(&mut host, s);
    let air = Chunk {
        coord: all[5],
        data: ChunkData::Uniform { value: 0.0 },
    };
    host.insert_chunk(air.clone());
    let mut written = touched.clone();
    written.push(air.coord);
    let chunks: Vec<&Chunk> = written.iter().map(|c| host.chunk(*c).unwrap()).collect();
    let full = b.upload_stats().full_uploads;
    b.write_chunks(&chunks).unwrap();
    assert_eq!(b.upload_stats().full_uploads, full, "written in place");
    for (t, g) in written.iter().zip(b.fetch_chunks(&written).unwrap()) {
        if let Some(d) = host.chunk(*t).unwrap().difference(&g) {
            panic!("after write: {d}");
        }
    }
    let (scene, frame) = frame_for(s, &host, 64, 48);
    let reference = render_reference(&host, &frame).unwrap();
    let got = b.render(&frame, scene.kernel_config()).unwrap().pixels;
    let stats = terrain_core::compare::compare(&reference, &got);
    stats
        .check(&b.kernel_vs_reference())
        .unwrap_or_else(|e| panic!("{e}: {stats:?}"));
    let good = host.chunk(all[0]).unwrap().clone();
    let mut stray = good.clone();
    stray.coord = ChunkCoord { x: 100, z: 100 };
    let (mut nan, mut short) = (good.clone(), good.clone());
    if let ChunkData::Dense { samples, .. } = &mut nan.data {
        samples[3] = f32::NAN.to_bits();
    }
    if let ChunkData::Dense { samples, .. } = &mut short.data {
        samples.pop();
    }
    let mut changed = good.clone();
    changed.data = ChunkData::Uniform { value: 1.0 };
    for bad in [&stray, &nan, &short] {
        assert!(matches!(
            b.write_chunks(&[&changed, bad]),
            Err(BackendError::Invalid(_))
        ));
    }
    for (h, g) in host.chunks().zip(&b.fetch_chunks(&all).unwrap()) {
        if let Some(d) = h.difference(g) {
            panic!("a refused write changed the world: {d}");
        }
    }
    let back = host_world(s);
    host.insert_chunk(back.chunk(air.coord).unwrap().clone());
    let parts = b.upload_stats().partial_uploads;
    b.update_chunks(&host, &[air.coord]).unwrap();
    let st = b.upload_stats();
    assert_eq!((st.full_uploads, st.partial_uploads), (full, parts + 1));
    let g = b.fetch_chunks(&[air.coord]).unwrap();
    assert!(host.chunk(air.coord).unwrap().difference(&g[0]).is_none());
}

/// The GPU backends only: device edits (the CPU backend edits host copies, test above), pages
/// and in-place writes (the CPU backend holds the host world itself).
/// Device generation uploads only the layout: `UploadStats::last_bytes` counts its records and grid
/// (the contract of `UploadStats`), the same on every GPU backend.
fn generation_counts_records_and_grid(b: &mut dyn GpuBackend) {
    let s = &specs()[0];
    b.generate_world(s).unwrap();
    let n = (s.extent[0] * s.extent[1]) as u64;
    let expected = n * (std::mem::size_of::<terrain_core::layout::ChunkRecord>() as u64 + 4);
    let stats = b.upload_stats();
    assert_eq!(stats.last_bytes, expected, "{stats:?}");
}

mod gpu_only {
    use super::*;
    isoterra_tests::on_gpu_backends!(
        generation_counts_records_and_grid,
        device_strokes_equal_host_strokes,
        device_edits_refuse_what_they_cannot_address,
        generation_over_several_pages,
        write_chunks_in_place_and_refusals,
    );
}

on_every_backend!(
    generated_world_equals_host_generation,
    generated_world_renders_like_the_uploaded_one,
    write_chunks_round_trip,
);

#[test]
fn display_cpu() {
    display_matches_reference(&mut CpuBackend::new());
}

#[test]
fn display_wgpu_reads_back_no_frame() {
    let Some(mut b) = wgpu("display_wgpu_reads_back_no_frame") else {
        return;
    };
    let read = display_matches_reference(&mut *b);
    assert!(read <= 4096, "a wgpu display frame read back {read} bytes");
}

#[test]
fn display_ocl_reads_back_colours_only() {
    let Some(mut b) = ocl("display_ocl_reads_back_colours_only") else {
        return;
    };
    let read = display_matches_reference(&mut *b);
    assert!(
        read <= 72 * 40 * 4 + 4096,
        "an OpenCL display frame read back {read} bytes"
    );
}
