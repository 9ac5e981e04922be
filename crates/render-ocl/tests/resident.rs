//! The world on the device and display frames, OpenCL side:
//! - `generate_world` equals `World::generate` bit for bit: every chunk fetched back has the host's
//!   samples, occupancy words, tight box and kind (uniform chunks included) on several seeds, chunk
//!   sizes (8, 16, 20, 33) and precisions, in one sample page and spread over several; a flipped
//!   occupancy bit in a fetched chunk fails the same comparison (negative control);
//! - the occupancy kernels alone equal `reference::occupancy::run_occupancy` on sub-boxes, without
//!   and with classification, keeping the bits outside the box;
//! - a frame rendered after `generate_world` equals, byte for byte, one rendered after
//!   `upload_world(&World::generate(..))`;
//! - display frames: the display words of a poisoned buffer equal the `PixelOut` kernel's colours and
//!   distances exactly and the reference's within `KERNEL_VS_REFERENCE`; `render_display` hands over
//!   frame n − 1 (the first frame at once), reads back 4 bytes a pixel, and `pick` returns the
//!   distance of the frame handed over (misses included), not of the frame in flight;
//! - `write_chunks` replaces chunks in place (fetch returns them, the render matches the reference)
//!   and refuses chunks outside the world, non-finite or mis-sized chunks without changing anything.
//!
//! Without a device the tests print SKIPPED and pass, unless `ISOTERRA_REQUIRE_GPU=1`.

mod common;

use render_ocl::compute::OclCompute;
use terrain_core::backend::{render_reference, Backend, BackendError};
use terrain_core::compare::compare;
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::{
    FrameUniform, OccParams, PixelOut, CHUNK_AIR, CHUNK_DENSE, CHUNK_SOLID, MISS_DISTANCE,
};
use terrain_core::occupancy::Occupancy;
use terrain_core::reference::occupancy::run_occupancy;
use terrain_core::reference::render::display_words;
use terrain_core::resident::{sample_words, GenSpec};
use terrain_core::scene::Scene;
use terrain_core::world::{generate_chunk, Chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;

use common::{MappedBackend, KERNEL_VS_REFERENCE};

/// The binary's backend with the device's page size (a test that panicked while capping pages
/// must not leave the cap to the next one).
fn backend(test: &str) -> Option<MappedBackend> {
    let mut b = common::backend(test)?;
    b.set_max_page_words(None);
    Some(b)
}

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

/// Dense chunks of several sizes and precisions; worlds of uniform chunks only (all air above a
/// sunken ground, all solid under a raised one); and small chunks under high terrain, where solid
/// uniform chunks and dense cave chunks mix in one world.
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
    World::generate(
        s.desc,
        &s.params,
        s.seed,
        s.origin,
        s.extent[0],
        s.extent[1],
    )
    .unwrap()
}

/// Generates `s` on the device, fetches every chunk and compares it with `World::generate`'s.
/// Returns the fetched chunks and (uniform, dense) counts.
fn check_generated(b: &mut MappedBackend, s: &GenSpec) -> (Vec<Chunk>, usize, usize) {
    let host = host_world(s);
    let ms = b.generate_world(s).unwrap_or_else(|e| panic!("{s:?}: {e}"));
    assert!(
        ms.is_some(),
        "PoCL's queue profiles: generate_world must time its kernels"
    );
    let coords: Vec<ChunkCoord> = host.chunks().map(|c| c.coord).collect();
    assert_eq!(
        coords,
        s.coords(),
        "record order is the world's chunk order"
    );
    let read_before = b.bytes_read_back();
    let got = b.fetch_chunks(&coords).unwrap();
    assert!(
        b.bytes_read_back() > read_before,
        "fetches count as read back"
    );
    assert_eq!(got.len(), coords.len());
    let (mut uniform, mut dense) = (0, 0);
    for (h, g) in host.chunks().zip(&got) {
        if let Some(d) = h.difference(g) {
            panic!(
                "n={} {:?} seed {} extent {:?}: {d}",
                s.desc.chunk_size, s.desc.precision, s.seed, s.extent
            );
        }
        assert_eq!(h, g);
        match h.data {
            ChunkData::Dense { .. } => dense += 1,
            ChunkData::Uniform { .. } => uniform += 1,
        }
    }
    eprintln!(
        "generate_world n={} {:?} seed {} {:?}: {dense} dense, {uniform} uniform chunks, {:.3} ms",
        s.desc.chunk_size,
        s.desc.precision,
        s.seed,
        s.extent,
        ms.unwrap_or(f64::NAN)
    );
    (got, uniform, dense)
}

#[test]
fn generated_world_equals_world_generate_bit_for_bit() {
    let Some(mut b) = backend("generated_world_equals_world_generate_bit_for_bit") else {
        return;
    };
    let (mut uniform, mut dense, mut mixed) = (0, 0, 0);
    let mut kinds = [0usize; 3];
    for s in specs() {
        let (got, u, d) = check_generated(&mut b, &s);
        uniform += u;
        dense += d;
        if u > 0 && d > 0 {
            mixed += 1;
        }
        for c in &got {
            kinds[c.kind(s.desc.iso) as usize] += 1;
        }
        // Negative control: one flipped occupancy bit of a fetched dense chunk (else a changed
        // uniform value) must be seen by the same comparison.
        let host = host_world(&s);
        let mut flipped = got
            .iter()
            .find(|c| matches!(c.data, ChunkData::Dense { .. }))
            .unwrap_or(&got[0])
            .clone();
        match &mut flipped.data {
            ChunkData::Dense { occupancy, .. } => occupancy.words[0] ^= 1,
            ChunkData::Uniform { value } => *value = 1.0 - *value,
        }
        let want = host.chunk(flipped.coord).unwrap();
        assert!(
            want.difference(&flipped).is_some(),
            "negative control: a flipped bit went unnoticed"
        );
    }
    assert!(uniform > 0 && dense > 0, "{uniform} uniform, {dense} dense");
    assert!(mixed > 0, "no world mixed uniform and dense chunks");
    assert!(
        kinds[CHUNK_DENSE as usize] > 0
            && kinds[CHUNK_AIR as usize] > 0
            && kinds[CHUNK_SOLID as usize] > 0,
        "every kind must occur: {kinds:?} (dense, air, solid)"
    );
    // Not resident: left out; a bad spec is refused and the world kept.
    let last = specs().pop().unwrap();
    let stray = ChunkCoord { x: 500, z: 500 };
    assert!(b.fetch_chunks(&[stray]).unwrap().is_empty());
    let mut bad = last.clone();
    bad.extent = [0, 2];
    assert!(matches!(
        b.generate_world(&bad),
        Err(BackendError::Invalid(_))
    ));
    let mut bad = last.clone();
    bad.params.octaves[0].shift = 40;
    assert!(b.generate_world(&bad).is_err());
    let again = b.fetch_chunks(&last.coords()).unwrap();
    let host = host_world(&last);
    assert!(
        host.chunks().zip(&again).all(|(h, g)| h == g),
        "a refused spec changed the world"
    );
}

#[test]
fn generation_over_several_pages_equals_world_generate() {
    let Some(mut b) = backend("generation_over_several_pages_equals_world_generate") else {
        return;
    };
    for s in [&specs()[0], &specs()[1]] {
        // Two chunks a page: three or more pages, one batch of dispatches each.
        b.set_max_page_words(Some(2 * sample_words(&s.desc)));
        check_generated(&mut b, s);
        let pages = b.packed().unwrap().page_words.len();
        assert!(pages >= 3, "{pages} pages");
        // ...and renders as the uploaded world in the same layout does.
        let host = host_world(s);
        let (scene, frame) = frame_for(s, 48, 32);
        b.upload_world(&host).unwrap();
        assert_eq!(b.packed().unwrap().page_words.len(), pages);
        let uploaded = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        b.generate_world(s).unwrap();
        let generated = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        assert_same_pixels(&uploaded, &generated, "several pages");
    }
    b.set_max_page_words(None);
}

/// A scene framing `s`'s world.
fn frame_for(s: &GenSpec, w: u32, h: u32) -> (Scene, FrameUniform) {
    let mut scene = Scene::preset("overview").unwrap();
    scene.set_world_size(s.extent, s.desc.chunk_size);
    scene.world.precision = s.desc.precision;
    scene.world.origin = [s.origin.x, s.origin.z];
    let frame = scene.frame(s, w, h);
    (scene, frame)
}

fn assert_same_pixels(a: &[PixelOut], b: &[PixelOut], what: &str) {
    assert_eq!(a.len(), b.len());
    let differ = a
        .iter()
        .zip(b)
        .filter(|(x, y)| bytemuck::bytes_of(*x) != bytemuck::bytes_of(*y))
        .count();
    assert_eq!(differ, 0, "{what}: {differ} of {} pixels differ", a.len());
}

#[test]
fn generated_world_renders_like_the_uploaded_one() {
    let Some(mut b) = backend("generated_world_renders_like_the_uploaded_one") else {
        return;
    };
    for s in &specs()[..2] {
        let host = host_world(s);
        let (scene, frame) = frame_for(s, 64, 48);
        b.upload_world(&host).unwrap();
        let uploaded = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        b.generate_world(s).unwrap();
        let generated = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        let hits = uploaded.iter().filter(|p| p.dist >= 0.0).count();
        assert!(hits > uploaded.len() / 10, "only {hits} pixels hit terrain");
        assert_same_pixels(&uploaded, &generated, "generated vs uploaded");
        // Both equal the reference (the usual tolerance; bit-exact on PoCL).
        let reference = render_reference(&host, &frame).unwrap();
        let stats = compare(&reference, &generated);
        stats
            .check(&KERNEL_VS_REFERENCE)
            .unwrap_or_else(|e| panic!("{e}: {stats:?}"));
    }
}

#[test]
fn occupancy_kernels_match_the_reference_on_sub_boxes() {
    let Some(b) = backend("occupancy_kernels_match_the_reference_on_sub_boxes") else {
        return;
    };
    let gpu = OclCompute::new(&b).unwrap();
    let params = GeneratorParams::for_height(16);
    let mut checked = 0;
    for (n, prec) in [
        (16, Precision::F32),
        (20, Precision::U8),
        (33, Precision::F16),
        (9, Precision::U16),
    ] {
        let desc = WorldDesc {
            chunk_size: n,
            precision: prec,
            iso: 0.5,
        };
        let c = generate_chunk(&desc, &params, 4, ChunkCoord { x: 1, z: -1 });
        let ChunkData::Dense { samples, .. } = &c.data else {
            continue;
        };
        let words = Occupancy::words_for(n);
        let boxes = [
            ([0, 0, 0], [n - 1, n - 1, n - 1]),
            ([2, 3, 1], [5, n - 2, 7]),
            ([n - 1, 0, 0], [n - 1, n - 1, n - 1]),
        ];
        for (lo, hi) in boxes {
            for classify in [0, 1] {
                // Stale words: all ones (also in the padding bits past the last cell).
                for old in [0xFFFF_FFFFu32, 0x5A5A_5A5A] {
                    let p = OccParams {
                        cell_lo: [lo[0], lo[1], lo[2], 0],
                        cell_hi: [hi[0], hi[1], hi[2], 0],
                        chunk_size: n,
                        prec: prec.code(),
                        iso: desc.iso,
                        job_count: 1,
                        occ_words: words as u32,
                        classify,
                        ..Default::default()
                    };
                    let mut want = vec![old; words];
                    let (kind, y_min, y_max) = run_occupancy(&p, samples, &mut want);
                    let got = gpu.occupancy(&p, samples, &vec![old; words]).unwrap();
                    assert_eq!(got.words, want, "n={n} {prec:?} box {lo:?}..{hi:?}");
                    assert_eq!(
                        (got.kind, got.y_min, got.y_max),
                        (kind, y_min, y_max),
                        "n={n} {prec:?} box {lo:?}..{hi:?} classify {classify}"
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(checked >= 24, "{checked} cases");
    // A uniform chunk is classified (classify 1) or kept dense with an empty box (classify 0).
    let desc = WorldDesc {
        chunk_size: 8,
        precision: Precision::U8,
        iso: 0.5,
    };
    let solid = vec![0xFFFF_FFFFu32; sample_words(&desc)];
    for (classify, kind) in [(1, CHUNK_SOLID), (0, CHUNK_DENSE)] {
        let p = OccParams {
            cell_lo: [0; 4],
            cell_hi: [7, 7, 7, 0],
            chunk_size: 8,
            prec: Precision::U8.code(),
            iso: 0.5,
            job_count: 1,
            occ_words: 16,
            classify,
            ..Default::default()
        };
        let got = gpu.occupancy(&p, &solid, &[7; 16]).unwrap();
        assert_eq!((got.kind, got.y_min, got.y_max), (kind, 0, 0));
        assert_eq!(got.words, vec![0; 16]);
    }
    // Mis-sized input is refused.
    let p = OccParams {
        chunk_size: 8,
        prec: Precision::U8.code(),
        ..Default::default()
    };
    assert!(gpu.occupancy(&p, &solid[1..], &[0; 16]).is_err());
}

/// Pixels of `words` (display words) as `(colour, distance bits)`.
fn split(words: &[u32], pixels: usize) -> (&[u32], &[u32]) {
    assert_eq!(words.len(), 2 * pixels);
    words.split_at(pixels)
}

#[test]
fn display_words_match_the_pixel_kernel_and_the_reference() {
    let Some(mut b) = backend("display_words_match_the_pixel_kernel_and_the_reference") else {
        return;
    };
    let s = &specs()[0];
    let host = host_world(s);
    b.generate_world(s).unwrap();
    let (scene, frame) = frame_for(s, 72, 40);
    let pixels = 72 * 40;
    let words = b
        .render_display_words(&frame, scene.kernel_config())
        .unwrap();
    let (colors, dists) = split(&words, pixels);
    assert!(
        !words.contains(&0xFFFF_FFFF),
        "a display word kept its poison"
    );
    // Exactly what the PixelOut kernel computes for the same frame...
    let own = b.render(&frame, scene.kernel_config()).unwrap().pixels;
    assert_eq!(
        words,
        display_words(&own),
        "display kernel vs PixelOut kernel"
    );
    // ...and the reference's display words, within the kernel's tolerance (exact on PoCL).
    let reference = render_reference(&host, &frame).unwrap();
    let want = display_words(&reference);
    let (want_c, want_d) = split(&want, pixels);
    let color_differ = colors.iter().zip(want_c).filter(|(a, b)| a != b).count();
    let dist_differ = dists.iter().zip(want_d).filter(|(a, b)| a != b).count();
    eprintln!(
        "display words vs reference on {}: {color_differ} colours, {dist_differ} distances differ of {pixels}",
        b.info().device
    );
    assert!(
        color_differ as f64 <= KERNEL_VS_REFERENCE.color_outlier_fraction * pixels as f64,
        "{color_differ} of {pixels} colours differ"
    );
    for (i, (g, w)) in dists.iter().zip(want_d).enumerate() {
        let (g, w) = (f32::from_bits(*g), f32::from_bits(*w));
        if w == MISS_DISTANCE || g == MISS_DISTANCE {
            assert_eq!(g, w, "pixel {i}: hit vs miss");
        } else {
            assert!(
                (((g - w) / w).abs() as f64) <= KERNEL_VS_REFERENCE.max_rel_dist,
                "pixel {i}: distance {g} vs {w}"
            );
        }
    }
    assert!(
        want_d.iter().any(|d| f32::from_bits(*d) == MISS_DISTANCE),
        "the frame has sky"
    );
}

#[test]
fn display_hands_over_the_previous_frame_and_picks_it() {
    let Some(mut b) = backend("display_hands_over_the_previous_frame_and_picks_it") else {
        return;
    };
    let s = &specs()[0];
    b.generate_world(s).unwrap();
    let (scene, frame) = frame_for(s, 72, 40);
    let mut other = frame;
    other.cam_pos[1] += 7.0;
    let k = scene.kernel_config();
    let (w, h) = (frame.width, frame.height);
    let pixels = (w * h) as usize;
    let a = b.render_display_words(&frame, k).unwrap();
    let o = b.render_display_words(&other, k).unwrap();
    let (a_c, a_d) = split(&a, pixels);
    let (o_c, o_d) = split(&o, pixels);
    let differ = a_c.iter().zip(o_c).filter(|(x, y)| x != y).count();
    assert!(
        differ > pixels / 20,
        "negative control: the two frames look alike"
    );
    // A pixel where the frames' distances differ, a hit of `frame`, and a miss of `frame`.
    let moved = (0..pixels).find(|&i| a_d[i] != o_d[i] && f32::from_bits(a_d[i]) != MISS_DISTANCE);
    let miss = (0..pixels).find(|&i| f32::from_bits(a_d[i]) == MISS_DISTANCE);
    let (moved, miss) = (moved.expect("a moved pixel"), miss.expect("a sky pixel"));
    let at = |i: usize| (i as u32 % w, i as u32 / w);

    let read0 = b.bytes_read_back();
    let before = b.render_display(&other, k).unwrap();
    let first = b.render_display(&frame, k).unwrap();
    let second = b.render_display(&frame, k).unwrap();
    for f in [&before, &first, &second] {
        assert_eq!(f.bytes_read_back, pixels as u64 * 4, "colours only");
        assert!(f.gpu_ms.is_some(), "the kernel is profiled");
    }
    let base = before.frame_index;
    // The first call shows its own frame; the next hands it over again while frame 2 is in flight;
    // then frame n − 1.
    assert_eq!(
        (first.frame_index, second.frame_index),
        (base, base + 1),
        "frame indices"
    );
    assert_eq!(
        before.colors.as_deref(),
        Some(o_c),
        "first call: its own frame"
    );
    assert_eq!(
        first.colors.as_deref(),
        Some(o_c),
        "second call: the first frame again"
    );
    assert_eq!(
        second.colors.as_deref(),
        Some(a_c),
        "third call: the second frame"
    );
    assert_eq!(
        b.displayed_colors(),
        Some((w, h, a_c)),
        "the handed-over colours stay on the host"
    );
    assert_eq!(b.display_lag(), 1);
    let read = b.bytes_read_back();
    assert_eq!(b.read_display().unwrap(), (w, h, a_c.to_vec()));
    assert_eq!(
        b.bytes_read_back(),
        read,
        "read_display reads nothing from the device"
    );
    // Picks read the shown frame (`frame`), a miss included.
    let p = b.pick(at(moved).0, at(moved).1).unwrap();
    assert_eq!(p.dist.map(f32::to_bits), Some(a_d[moved]));
    assert_eq!(p.bytes_read_back, 4);
    assert_eq!(b.pick(at(miss).0, at(miss).1).unwrap().dist, None);
    // Frame 4 (`other`) goes in flight; frame 3 (`frame`) is shown, and picked.
    let f3 = b.render_display(&other, k).unwrap();
    assert_eq!(f3.frame_index, base + 2);
    assert_eq!(f3.colors.as_deref(), Some(a_c));
    let p = b.pick(at(moved).0, at(moved).1).unwrap();
    assert_eq!(
        p.dist.map(f32::to_bits),
        Some(a_d[moved]),
        "pick must follow the shown frame"
    );
    // Frame 4 shown now: its distance.
    let f4 = b.render_display(&frame, k).unwrap();
    assert_eq!(f4.frame_index, base + 3);
    assert_eq!(f4.colors.as_deref(), Some(o_c));
    let p = b.pick(at(moved).0, at(moved).1).unwrap();
    assert_eq!(
        p.dist.map(f32::to_bits),
        Some(o_d[moved]).filter(|d| f32::from_bits(*d) != MISS_DISTANCE)
    );
    // Five frames of colours and four picks: nothing else was read.
    assert_eq!(b.bytes_read_back() - read0, 5 * pixels as u64 * 4 + 4 * 4);
    assert!(matches!(b.pick(w, 0), Err(BackendError::Invalid(_))));
    // A new size starts afresh: the first frame of that size (the sixth) is shown at once.
    let (_, small) = frame_for(s, 24, 16);
    let f = b.render_display(&small, k).unwrap();
    assert_eq!(f.frame_index, base + 5);
    let want = b.render_display_words(&small, k).unwrap();
    assert_eq!(f.colors.as_deref(), Some(&want[..24 * 16]));
    assert!(b.pick(30, 0).is_err());
    // A frame for another world is refused.
    let mut wrong = frame;
    wrong.grid[2] += 1;
    assert!(b.render_display(&wrong, k).is_err());
}

#[test]
fn write_chunks_round_trip_and_refusals() {
    let Some(mut b) = backend("write_chunks_round_trip_and_refusals") else {
        return;
    };
    let s = &specs()[0];
    b.generate_world(s).unwrap();
    let all = s.coords();
    let mut host = World::new(s.desc).unwrap();
    for c in b.fetch_chunks(&all).unwrap() {
        host.insert_chunk(c);
    }
    // Dig a pit across the corner of four chunks (n = 16, origin (-1, 2)).
    let n = s.desc.chunk_size as i32;
    let c = [0, n / 2, 3 * n];
    let touched = host.modify_box(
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
    );
    assert_eq!(touched.len(), 4, "{touched:?}");
    // One chunk also turns uniform (all air) and one uniform chunk's slot gets dense data back:
    // both stay in their slots.
    let air = Chunk {
        coord: all[5],
        data: ChunkData::Uniform { value: 0.0 },
    };
    host.insert_chunk(air.clone());
    let mut written: Vec<ChunkCoord> = touched.clone();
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
    let (scene, frame) = frame_for(s, 64, 48);
    let reference = render_reference(&host, &frame).unwrap();
    let got = b.render(&frame, scene.kernel_config()).unwrap().pixels;
    let ids = |p: &[PixelOut]| p.iter().map(|x| (x.chunk, x.voxel)).collect::<Vec<_>>();
    assert_eq!(ids(&got), ids(&reference), "hit voxels after the edit");
    let stats = compare(&reference, &got);
    stats
        .check(&KERNEL_VS_REFERENCE)
        .unwrap_or_else(|e| panic!("{e}: {stats:?}"));
    // Negative control: the render before the edit is not what we got.
    let stale = render_reference(&host_world(s), &frame).unwrap();
    assert_ne!(ids(&stale), ids(&got), "the edit is invisible");

    // Refusals change nothing: outside the world, NaN, wrong size (also in a batch with a good
    // chunk that must not be written either).
    let good = host.chunk(all[0]).unwrap().clone();
    let mut stray = good.clone();
    stray.coord = ChunkCoord { x: 100, z: 100 };
    let mut nan = good.clone();
    let mut short = good.clone();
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
    let again = b.fetch_chunks(&all).unwrap();
    for (h, g) in host.chunks().zip(&again) {
        if let Some(d) = h.difference(g) {
            panic!("a refused write changed the world: {d}");
        }
    }
    let after = b.render(&frame, scene.kernel_config()).unwrap().pixels;
    assert_same_pixels(&got, &after, "after refused writes");

    // update_chunks with the same chunk set writes in place too (a uniform chunk made dense).
    let back = host_world(s);
    let coord = air.coord;
    host.insert_chunk(back.chunk(coord).unwrap().clone());
    let parts = b.upload_stats().partial_updates;
    b.update_chunks(&host, &[coord]).unwrap();
    let st = b.upload_stats();
    assert_eq!((st.full_uploads, st.partial_updates), (full, parts + 1));
    let g = b.fetch_chunks(&[coord]).unwrap();
    assert!(host.chunk(coord).unwrap().difference(&g[0]).is_none());
}
