//! The world on the device and display frames, the OpenCL-specific parts (what both GPU backends
//! share — generation equal to `World::generate` bit for bit in one page and in several, rendering
//! like the uploaded world, `write_chunks` in place and its refusals — is one body for both in
//! `tests/tests/resident.rs`):
//! - the occupancy kernels alone equal `reference::occupancy::run_occupancy` on sub-boxes, without
//!   and with classification, keeping the bits outside the box;
//! - display frames: the display words of a poisoned buffer equal the `PixelOut` kernel's colours and
//!   distances exactly and the reference's within `KERNEL_VS_REFERENCE`; `render_display` hands over
//!   frame n − 1 (the first frame at once), reads back 4 bytes a pixel, and `pick` returns the
//!   distance of the frame handed over (misses included), not of the frame in flight.
//!
//! Without a device the tests print SKIPPED and pass, unless `ISOTERRA_REQUIRE_GPU=1`.

mod common;

use render_ocl::compute::OclCompute;
use terrain_core::backend::{render_reference, Backend, BackendError};
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::{OccParams, CHUNK_DENSE, CHUNK_SOLID, MISS_DISTANCE};
use terrain_core::occupancy::Occupancy;
use terrain_core::reference::occupancy::run_occupancy;
use terrain_core::reference::render::display_words;
use terrain_core::resident::{sample_words, GenSpec};
use terrain_core::world::{generate_chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;

use common::{frame_for, world_spec, MappedBackend, KERNEL_VS_REFERENCE};

/// The binary's backend with the device's page size (a test that panicked while capping pages
/// must not leave the cap to the next one).
fn backend(test: &str) -> Option<MappedBackend> {
    let mut b = common::backend(test)?;
    b.set_max_page_words(None);
    Some(b)
}

fn host_world(s: &GenSpec) -> World {
    s.generate_host().unwrap()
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
    let s = &world_spec();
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
    let s = &world_spec();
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
