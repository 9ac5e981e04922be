//! The resident-edit kernels (`fill_absent`, `gather_box`, `scatter_box` in edit.cl) and the
//! OpenCL backend's device strokes:
//! - on one host-made sample page holding the slots of 2 × 2 chunks (at an odd word offset, so a
//!   wrong slot base shows), the device gather equals `reference::edit::gather_box` over every job
//!   (and `edit::gather` on the host world), and the device scatter equals
//!   `reference::edit::scatter_box` on every word of every job's range with every other word of the
//!   page untouched, bit for bit, for all four precisions and two chunk sizes (odd sample counts, so
//!   the last word of a slot is partial), on boxes across the chunks' shared corner, inside one
//!   chunk, poking out of the world (so `BRUSH_ABSENT` is gathered, and skipped by the scatter), and
//!   with a values box larger than the written one (the undo's restore); a one-bit change of a
//!   sample or a value fails the same comparison (negative control); bad input is refused;
//! - `device_stroke` on a world spread over several sample pages equals the host stroke chunk by
//!   chunk, `take_undo` returns the host's gathered box, `device_restore` undoes like the host's
//!   history, `edit_gpu_ms` reports the kernels' time, and a taken ticket, mis-sized values and a
//!   box no buffer holds are refused.
//!
//! Without a device the tests print SKIPPED and pass, unless `ISOTERRA_REQUIRE_GPU=1`.

mod common;

use render_ocl::compute::OclCompute;
use terrain_core::backend::{Backend, BackendError};
use terrain_core::edit::{gather, BrushKind, History, Stroke};
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::EditParams;
use terrain_core::reference::brush::BRUSH_ABSENT;
use terrain_core::reference::edit::{fill_absent, gather_box, scatter_box, scatter_range};
use terrain_core::resident::{sample_words, slot_words, GenSpec};
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;

/// Words before the first slot of the test page.
const PAGE_LEAD: usize = 7;

fn desc(n: u32, precision: Precision) -> WorldDesc {
    WorldDesc {
        chunk_size: n,
        precision,
        iso: 0.5,
    }
}

/// A 2 × 2-chunk world from chunk (-1, 1), its chunks' slots in one page after `PAGE_LEAD` marker
/// words, and the edit jobs of the slots.
fn page_world(n: u32, p: Precision) -> (World, Vec<u32>, Vec<[i32; 4]>) {
    let d = desc(n, p);
    let world = World::generate(
        d,
        &GeneratorParams::for_height(n),
        3,
        ChunkCoord { x: -1, z: 1 },
        2,
        2,
    )
    .unwrap();
    let slot = sample_words(&d);
    let mut page = vec![0xA5A5_5A5Au32; PAGE_LEAD];
    let mut jobs = Vec::new();
    for (k, c) in world.chunks().enumerate() {
        jobs.push([
            k as i32,
            (PAGE_LEAD + k * slot) as i32,
            c.coord.x * n as i32,
            c.coord.z * n as i32,
        ]);
        page.extend_from_slice(&slot_words(&d, c));
    }
    page.extend_from_slice(&[0x5A5A_A5A5; 3]);
    (world, page, jobs)
}

fn params(
    p: Precision,
    n: u32,
    lo: [i32; 3],
    dims: [u32; 3],
    src_lo: [i32; 3],
    src_dims: [u32; 3],
) -> EditParams {
    EditParams {
        region_lo: [lo[0], lo[1], lo[2], 0],
        region_dims: [dims[0], dims[1], dims[2], 0],
        src_lo: [src_lo[0], src_lo[1], src_lo[2], 0],
        src_dims: [src_dims[0], src_dims[1], src_dims[2], 0],
        chunk_size: n,
        prec: p.code(),
        job_count: 0,
        job_words: 0,
    }
}

/// `reference::edit`'s gather of the region over every job (the last job holding a sample wins).
fn reference_gather(p: &EditParams, jobs: &[[i32; 4]], page: &[u32], slot: usize) -> Vec<f32> {
    let total = p.region_dims[0] * p.region_dims[1] * p.region_dims[2];
    let mut out = vec![fill_absent(); total as usize];
    for j in jobs {
        let s = &page[j[1] as usize..j[1] as usize + slot];
        for g in 0..total {
            if let Some(v) = gather_box(p, *j, s, g) {
                out[g as usize] = v;
            }
        }
    }
    out
}

/// `reference::edit`'s scatter of `values` into every job's range of `page`.
fn reference_scatter(p: &EditParams, jobs: &[[i32; 4]], page: &[u32], values: &[f32]) -> Vec<u32> {
    let mut out = page.to_vec();
    for j in jobs {
        if let Some((a, b)) = scatter_range(p, *j) {
            for w in a..=b {
                let i = j[1] as usize + w as usize;
                out[i] = scatter_box(p, *j, values, w, out[i]).unwrap();
            }
        }
    }
    out
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// First differing index of two word arrays, for messages.
fn first_diff(a: &[u32], b: &[u32]) -> Option<(usize, u32, u32)> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .map(|i| (i, a[i], b[i]))
}

#[test]
fn edit_kernels_equal_the_reference() {
    let Some(b) = common::backend("edit_kernels_equal_the_reference") else {
        return;
    };
    let gpu = OclCompute::new(&b).unwrap();
    for n in [8u32, 6] {
        let ni = n as i32;
        for prec in Precision::ALL {
            let (world, page, jobs) = page_world(n, prec);
            let slot = sample_words(&desc(n, prec));
            // World samples: x in [-n, n], z in [n, 3n], y in [0, n].
            let (cx, cz) = (0, 2 * ni);
            let boxes: [([i32; 3], [u32; 3], &str); 4] = [
                (
                    [cx - 3, 1, cz - 2],
                    [6, n - 1, 5],
                    "across the shared corner",
                ),
                ([-ni + 1, 2, ni + 1], [3, 2, 4], "inside one chunk"),
                (
                    [-ni - 2, ni - 2, cz - 1],
                    [5, 5, n + 4],
                    "poking out of the world (x < -n, y > n, z > 3n)",
                ),
                (
                    [cx - 1, -2, 3 * ni - 2],
                    [3, n + 5, 4],
                    "through the world's floor and top",
                ),
            ];
            let mut absent_seen = 0;
            for (lo, dims, what) in boxes {
                let tag = format!("n={n} {prec:?} {what}");
                let p = params(prec, n, lo, dims, lo, dims);
                let got = gpu.gather(&p, &jobs, &page).unwrap();
                let want = reference_gather(&p, &jobs, &page, slot);
                assert_eq!(bits(&got.values), bits(&want), "{tag}: gather");
                let hi = [
                    lo[0] + dims[0] as i32 - 1,
                    lo[1] + dims[1] as i32 - 1,
                    lo[2] + dims[2] as i32 - 1,
                ];
                assert_eq!(
                    bits(&want),
                    bits(&gather(&world, lo, hi)),
                    "{tag}: the reference gather is the host world's"
                );
                let absent = want
                    .iter()
                    .filter(|v| v.to_bits() == BRUSH_ABSENT.to_bits())
                    .count();
                assert!(absent < want.len(), "{tag}: nothing gathered");
                absent_seen += absent;

                // Scatter new values, some of them absent (kept).
                let total = want.len();
                let values: Vec<f32> = (0..total)
                    .map(|i| {
                        if i % 13 == 5 {
                            BRUSH_ABSENT
                        } else {
                            (i % 97) as f32 / 96.0
                        }
                    })
                    .collect();
                let got = gpu.scatter(&p, &jobs, &page, &values).unwrap();
                let want_page = reference_scatter(&p, &jobs, &page, &values);
                assert_eq!(
                    first_diff(&got.words, &want_page),
                    None,
                    "{tag}: scatter (index, device, reference)"
                );
                assert_ne!(want_page, page, "{tag}: the scatter changed nothing");

                // Negative control: one value (inside a chunk, not absent) changed by half must be
                // seen by the same comparison.
                let k = (0..total)
                    .find(|&i| want[i].to_bits() != BRUSH_ABSENT.to_bits() && i % 13 != 5)
                    .unwrap();
                let mut other = values.clone();
                other[k] = if other[k] < 0.5 { 0.9 } else { 0.1 };
                let wrong = gpu.scatter(&p, &jobs, &page, &other).unwrap();
                assert!(
                    first_diff(&wrong.words, &want_page).is_some(),
                    "{tag}: negative control (scatter)"
                );

                // The undo's restore: the values box is the region grown by one.
                let g_lo = [lo[0] - 1, lo[1] - 1, lo[2] - 1];
                let g_dims = [dims[0] + 2, dims[1] + 2, dims[2] + 2];
                let r = params(prec, n, lo, dims, g_lo, g_dims);
                let grown = params(prec, n, g_lo, g_dims, g_lo, g_dims);
                let old = reference_gather(&grown, &jobs, &page, slot);
                let restored = gpu.scatter(&r, &jobs, &want_page, &old).unwrap();
                assert_eq!(
                    first_diff(
                        &restored.words,
                        &reference_scatter(&r, &jobs, &want_page, &old)
                    ),
                    None,
                    "{tag}: restore"
                );
                // Decoding then encoding a stored sample is the identity, so restoring the values
                // gathered before the scatter puts the page back exactly.
                assert_eq!(first_diff(&restored.words, &page), None, "{tag}: undo");
            }
            assert!(
                absent_seen > 0,
                "n={n} {prec:?}: no box gathered BRUSH_ABSENT"
            );

            // Negative control for the gather: one flipped bit of a sample inside the first box.
            let p = params(
                prec,
                n,
                [cx - 3, 1, cz - 2],
                [6, n - 1, 5],
                [cx - 3, 1, cz - 2],
                [6, n - 1, 5],
            );
            let want = reference_gather(&p, &jobs, &page, slot);
            let mut flipped = page.clone();
            // Sample (n - 1, 2, n - 1) of the first chunk is world (-1, 2, 2n - 1): in the box.
            let s = n as usize + 1;
            let i = (n as usize - 1) + s * (2 + s * (n as usize - 1));
            let per = prec.per_word();
            let lane = 32 / per;
            // The second-highest bit of the sample's lane (an exponent bit of f32 and f16).
            let bit = (i % per) * lane + lane - 2;
            flipped[jobs[0][1] as usize + i / per] ^= 1 << bit;
            let got = gpu.gather(&p, &jobs, &flipped).unwrap();
            assert_ne!(
                bits(&got.values),
                bits(&want),
                "n={n} {prec:?}: negative control (gather)"
            );
        }
    }
}

#[test]
fn edit_kernels_refuse_bad_input() {
    let Some(b) = common::backend("edit_kernels_refuse_bad_input") else {
        return;
    };
    let gpu = OclCompute::new(&b).unwrap();
    let (_, page, jobs) = page_world(8, Precision::U16);
    let p = params(
        Precision::U16,
        8,
        [0, 0, 8],
        [3, 3, 3],
        [0, 0, 8],
        [3, 3, 3],
    );
    // A slot that runs past the page.
    let mut bad_jobs = jobs.clone();
    bad_jobs[3][1] += 5;
    assert!(gpu.gather(&p, &bad_jobs, &page).is_err());
    assert!(gpu.scatter(&p, &bad_jobs, &page, &[0.5; 27]).is_err());
    // Mis-sized values, a bad chunk size, a bad precision code.
    assert!(gpu.scatter(&p, &jobs, &page, &[0.5; 26]).is_err());
    let mut q = p;
    q.chunk_size = 1;
    assert!(gpu.gather(&q, &jobs, &page).is_err());
    let mut q = p;
    q.prec = 9;
    assert!(gpu.gather(&q, &jobs, &page).is_err());
    // A box no buffer of the device holds.
    let mut q = p;
    q.region_dims = [1 << 16, 1 << 16, 1 << 16, 0];
    assert!(gpu.gather(&q, &jobs, &page).is_err());
}

/// Chunk equality up to representation: a uniform chunk equals a dense one whose samples all hold
/// its value and that has no surface (the device classifies a chunk whose samples became all equal
/// as uniform; the host keeps it dense).
fn same_content(d: &WorldDesc, a: &Chunk, b: &Chunk) -> Result<(), String> {
    let (sa, sb) = (slot_words(d, a), slot_words(d, b));
    if let Some((i, x, y)) = first_diff(&sa, &sb) {
        return Err(format!(
            "chunk ({}, {}): sample word {i}: {x:#x} vs {y:#x}",
            a.coord.x, a.coord.z
        ));
    }
    let differs = match (&a.data, &b.data) {
        (ChunkData::Dense { occupancy: x, .. }, ChunkData::Dense { occupancy: y, .. }) => {
            (x != y).then_some("occupancy or box differs")
        }
        (ChunkData::Dense { occupancy, .. }, ChunkData::Uniform { .. })
        | (ChunkData::Uniform { .. }, ChunkData::Dense { occupancy, .. }) => occupancy
            .words
            .iter()
            .any(|&w| w != 0)
            .then_some("a uniform chunk with a surface"),
        _ => None,
    };
    if let Some(what) = differs {
        return Err(format!("chunk ({}, {}): {what}", a.coord.x, a.coord.z));
    }
    Ok(())
}

fn check_world(b: &mut dyn Backend, host: &World, what: &str) {
    let coords: Vec<ChunkCoord> = host.chunks().map(|c| c.coord).collect();
    let got = b.fetch_chunks(&coords).unwrap();
    assert_eq!(got.len(), coords.len());
    for g in &got {
        if let Err(e) = same_content(&host.desc, host.chunk(g.coord).unwrap(), g) {
            panic!("{what}: {e}");
        }
    }
}

#[test]
fn device_strokes_over_several_pages_equal_host_strokes() {
    let Some(mut b) = common::backend("device_strokes_over_several_pages_equal_host_strokes")
    else {
        return;
    };
    for prec in [Precision::U16, Precision::F32] {
        let s = GenSpec {
            desc: desc(16, prec),
            params: GeneratorParams::for_height(16),
            seed: 4,
            origin: ChunkCoord { x: 2, z: -1 },
            extent: [3, 2],
        };
        // Two slots a page: the 6 chunks over 3 pages, so strokes gather and scatter per page.
        b.set_max_page_words(Some(2 * sample_words(&s.desc)));
        b.generate_world(&s).unwrap();
        b.set_max_page_words(None);
        let pages: Vec<u32> = b
            .packed()
            .unwrap()
            .records
            .iter()
            .map(|r| r.sample_page)
            .collect();
        assert_eq!(pages.iter().max(), Some(&2), "{pages:?}");
        let mut host = World::generate(s.desc, &s.params, s.seed, s.origin, 3, 2).unwrap();
        let mut history = History::default();
        let mut line = Stroke::line(BrushKind::Remove, [40.0, 8.0, -8.0], [58.0, 6.0, 6.0], 4.0);
        line.falloff = 0.3;
        let mut smooth = Stroke::sphere(BrushKind::Smooth, [48.0, 9.0, 0.0], 5.0);
        smooth.strength = 0.7;
        let mut flatten = Stroke::sphere(BrushKind::Flatten, [64.0, 3.0, -16.0], 4.0);
        flatten.height = Some(6.5);
        let strokes = [
            line,
            Stroke::sphere(BrushKind::Add, [49.0, 12.0, 15.0], 6.0),
            smooth,
            // At the world's x = 32 edge, z = -16 corner and floor: an absent halo.
            flatten,
            Stroke::sphere(BrushKind::Add, [33.0, 1.0, -15.0], 3.0),
        ];
        let mut undo = Vec::new();
        for st in &strokes {
            let edit = b
                .device_stroke(st)
                .unwrap()
                .expect("the stroke hits the world");
            history.apply(&mut host, st).unwrap();
            assert!(!edit.touched.is_empty());
            undo.push(edit.undo);
        }
        check_world(&mut *b, &host, &format!("{prec:?} after the strokes"));
        // The kernels' time, once the read-back has arrived (take_undo of a later ticket waits
        // for everything before it on the in-order queue).
        let last = undo.last().unwrap().clone();
        let first = &undo[0];
        let last_values = b.take_undo(last.ticket).unwrap();
        let ms = b.edit_gpu_ms(first.ticket);
        assert!(
            ms.is_some_and(|m| m >= 0.0),
            "{prec:?}: no kernel time ({ms:?})"
        );
        assert_eq!(
            b.edit_gpu_ms(last.ticket),
            None,
            "a taken ticket has no time"
        );
        assert!(b.take_undo(last.ticket).is_err(), "a ticket is taken once");
        assert!(b.edit_gpu_ms(12345).is_none());
        // Undo the last stroke from the host's gathered box (equal to what take_undo returned), the
        // three before it from take_undo.
        history.undo(&mut host).unwrap();
        let (lo, dims) = (last.lo, last.dims);
        let g_hi = [
            lo[0] + dims[0] as i32,
            lo[1] + dims[1] as i32,
            lo[2] + dims[2] as i32,
        ];
        let values = gather(&host, [lo[0] - 1, lo[1] - 1, lo[2] - 1], g_hi);
        assert_eq!(bits(&last_values), bits(&values), "{prec:?}: undo values");
        assert!(b.device_restore(lo, dims, &values[1..]).is_err());
        let touched = b.device_restore(lo, dims, &values).unwrap();
        assert!(!touched.is_empty());
        check_world(&mut *b, &host, &format!("{prec:?} after undoing the last"));
        for u in undo.iter().rev().skip(1).take(3) {
            let values = b.take_undo(u.ticket).unwrap();
            let hi = [
                u.lo[0] + u.dims[0] as i32,
                u.lo[1] + u.dims[1] as i32,
                u.lo[2] + u.dims[2] as i32,
            ];
            // The values are the box grown by one as it was before the stroke.
            let mut w = host.clone();
            history.undo(&mut w).unwrap();
            assert_eq!(
                bits(&values),
                bits(&gather(&w, [u.lo[0] - 1, u.lo[1] - 1, u.lo[2] - 1], hi)),
                "{prec:?}: undo values"
            );
            b.device_restore(u.lo, u.dims, &values).unwrap();
            host = w;
        }
        check_world(&mut *b, &host, &format!("{prec:?} after undo"));
        // Negative control: a one-sample difference is seen.
        let mut edited = host.clone();
        edited.modify_box(
            [40, 5, 0],
            [40, 5, 0],
            |_, v| if v > 0.5 { 0.0 } else { 1.0 },
        );
        let c = ChunkCoord { x: 2, z: 0 };
        assert!(same_content(&s.desc, host.chunk(c).unwrap(), edited.chunk(c).unwrap()).is_err());
        // A box no buffer of this device holds is refused before anything runs.
        let e = b
            .device_restore([0, 0, 0], [1 << 20, 1 << 20, 1 << 20], &[])
            .unwrap_err();
        assert!(
            matches!(&e, BackendError::Invalid(m) if m.contains("larger than")),
            "{e}"
        );
        check_world(&mut *b, &host, &format!("{prec:?} after refused calls"));
    }
}
