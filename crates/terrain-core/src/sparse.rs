//! Sparse chunk storage: a brick table and only the bricks that hold surface.
//!
//! A chunk of `n³` cells is cut into `nb³` bricks of `SPARSE_BRICK³ = 4³` cells (`nb = ceil(n / 4)`),
//! the occupancy bricks of `occupancy.rs`. A brick whose 64 occupancy bits are all clear holds no
//! surface: every cell has all 8 corners strictly on one side of iso, and since neighbouring cells
//! share corners the whole brick lies on one side. Such a brick is a **flag**: its table entry points
//! at one of two shared constant bricks of the chunk (air or solid, filled with one stored sample of
//! that side), so the kernels read every brick the same way and never branch on the flag. A brick
//! with surface stores its `5³ = SPARSE_BRICK_SAMPLES` samples: its cells and their far corners (the
//! samples on the faces it shares with its neighbours are stored in both), so the 8 corners of any
//! cell are in the brick of that cell.
//!
//! Region layout (words, relative to the record's `sample_offset`, in the record's page):
//! - `[0, nb³)`: the table, entry `bx + nb·(by + nb·bz)` = word offset (from the region's start) of
//!   the brick's samples;
//! - the air constant brick, if any brick is air; the solid constant brick, if any is solid;
//! - the stored bricks in table order;
//!
//! every brick (constant or stored) a block of `OCC_BRICK_WORDS` occupancy words — the brick's 64
//! bits as `occupancy.rs` lays them out, zero for the constant bricks — followed by its
//! `words_for(precision, 125)` sample words (the table entry points at the samples, the bits sit
//! just before them), sample `lx + 5·(ly + 5·lz)` at vertex `4·b + l` (clamped to `n` in the last
//! brick of a chunk whose size is not a multiple of 4; those samples belong to no cell and are
//! never read). A sparse chunk keeps no words in the occupancy buffer: its bits are only those of
//! its stored bricks (2 words each instead of 2 per brick).
//!
//! What the renderer sees is the dense chunk's: cells with surface read their own stored samples,
//! cells of a flagged brick read values of the right side (so a walk without occupancy finds no
//! surface there, as in the dense chunk), and normals never read a flagged brick: the central
//! differences of `reference::shade::density_gradient` stay inside the hit's brick where the
//! neighbouring brick along that axis is empty, in dense and sparse storage alike. So both render
//! the same image (tests `sparse_and_dense_render_the_same_pictures` and the GPU twins).

use crate::config::Precision;
use crate::error::BackendError;
use crate::layout::{
    ChunkRecord, PackParams, CHUNK_DENSE, NO_CHUNK, PACK_HEADER_WORDS, PACK_H_KIND, PACK_H_STORED,
    PACK_H_WORDS, PACK_H_Y_MAX, PACK_H_Y_MIN, STORAGE_SPARSE,
};
use crate::layout::{OCC_BRICK_WORDS, SPARSE_BRICK, SPARSE_BRICK_SAMPLES};
use crate::occupancy::{bricks_per_edge, Occupancy};
use crate::packed::{PackError, PackedWorld, MAX_SAMPLE_PAGES};
use crate::resident::GenSpec;
use crate::world::{words_for, WorldDesc};

/// Edge of a stored brick in samples.
const EDGE: u32 = SPARSE_BRICK + 1;

/// The stored bits of sample `i` (as `world::load_sample` reads them, without decoding).
pub(crate) fn raw(p: Precision, words: &[u32], i: usize) -> u32 {
    match p {
        Precision::F32 => words[i],
        Precision::F16 | Precision::U16 => (words[i >> 1] >> ((i & 1) * 16)) & 0xFFFF,
        Precision::U8 => (words[i >> 2] >> ((i & 3) * 8)) & 0xFF,
    }
}

fn put_raw(p: Precision, words: &mut [u32], i: usize, bits: u32) {
    match p {
        Precision::F32 => words[i] = bits,
        Precision::F16 | Precision::U16 => words[i >> 1] |= bits << ((i & 1) * 16),
        Precision::U8 => words[i >> 2] |= bits << ((i & 3) * 8),
    }
}

/// Sample words of one stored brick.
pub fn brick_words(p: Precision) -> usize {
    words_for(p, SPARSE_BRICK_SAMPLES as usize)
}

/// Words of one brick's block in a region: its occupancy words, then its samples.
pub fn block_words(p: Precision) -> usize {
    OCC_BRICK_WORDS as usize + brick_words(p)
}

/// Whether brick `b` (index `bx + nb·(by + nb·bz)`) holds no surface.
pub fn brick_is_empty(occ: &Occupancy, b: usize) -> bool {
    let w = OCC_BRICK_WORDS as usize;
    occ.words[b * w..(b + 1) * w].iter().all(|&x| x == 0)
}

/// What a sparse chunk holds, for reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SparseStats {
    pub bricks: usize,
    /// Bricks with surface (stored).
    pub stored: usize,
    /// Words of the region (table, constant bricks, stored bricks).
    pub words: usize,
}

impl std::ops::AddAssign for SparseStats {
    fn add_assign(&mut self, o: SparseStats) {
        self.bricks += o.bricks;
        self.stored += o.stored;
        self.words += o.words;
    }
}

/// Packs a dense chunk's samples (`(n+1)³`, index order) into a sparse region (layout above).
pub fn pack(desc: &WorldDesc, samples: &[u32], occ: &Occupancy) -> (Vec<u32>, SparseStats) {
    let n = desc.chunk_size;
    let p = desc.precision;
    let s = (n + 1) as usize;
    let nb = bricks_per_edge(n);
    let bricks = (nb * nb * nb) as usize;
    let bw = brick_words(p);
    let occ_w = OCC_BRICK_WORDS as usize;
    let vertex = |b: [u32; 3], l: [u32; 3]| -> usize {
        let v = |a: usize| (b[a] * SPARSE_BRICK + l[a]).min(n) as usize;
        v(0) + s * (v(1) + s * v(2))
    };
    let coords = |b: usize| {
        let b = b as u32;
        [b % nb, b / nb % nb, b / (nb * nb)]
    };
    // Side of each empty brick (`None`: the brick has surface), from its first sample.
    let side: Vec<Option<bool>> = (0..bricks)
        .map(|b| {
            brick_is_empty(occ, b).then(|| {
                let v = crate::world::load_sample(p, samples, vertex(coords(b), [0; 3]));
                v >= desc.iso
            })
        })
        .collect();
    let stored = side.iter().filter(|s| s.is_none()).count();
    let mut out = vec![0u32; bricks];
    // The constant bricks: every sample the first sample of the first empty brick of that side.
    let mut constant = [None::<u32>; 2];
    for solid in [false, true] {
        if let Some(b) = side.iter().position(|s| *s == Some(solid)) {
            let bits = raw(p, samples, vertex(coords(b), [0; 3]));
            let at = out.len() + occ_w;
            out.resize(at + bw, 0);
            for i in 0..SPARSE_BRICK_SAMPLES as usize {
                put_raw(p, &mut out[at..], i, bits);
            }
            constant[solid as usize] = Some(at as u32);
        }
    }
    out.reserve(stored * (occ_w + bw));
    for b in 0..bricks {
        let entry = match side[b] {
            Some(solid) => constant[solid as usize].expect("made above"),
            None => {
                let at = out.len() + occ_w;
                out.resize(at + bw, 0);
                out[at - occ_w..at].copy_from_slice(&occ.words[b * occ_w..(b + 1) * occ_w]);
                let bc = coords(b);
                for lz in 0..EDGE {
                    for ly in 0..EDGE {
                        for lx in 0..EDGE {
                            let i = (lx + EDGE * (ly + EDGE * lz)) as usize;
                            let bits = raw(p, samples, vertex(bc, [lx, ly, lz]));
                            put_raw(p, &mut out[at..], i, bits);
                        }
                    }
                }
                at as u32
            }
        };
        out[b] = entry;
    }
    let words = out.len();
    (
        out,
        SparseStats {
            bricks,
            stored,
            words,
        },
    )
}

/// The device half of making a world sparsely on the device (GPU backends; host recipe
/// [`device_generate_sparse`], kernels `reference::pack` and its twins). The backend holds a
/// *scratch* world (a dense strip, made as `Backend::generate_world` makes a world), the scratch
/// tables of its last `pack_tables`, and a *destination* (sample pages; the regions carry their
/// bricks' occupancy bits, so a sparse world has no occupancy words) that `pack_install` makes
/// the world.
pub trait PackDevice {
    /// Words of one destination page (and the most a scratch strip's page holds).
    fn pack_page_words(&self) -> usize;
    /// Makes the dense strip `spec` on the device as the scratch world (replacing it); the
    /// device time, if measured.
    fn pack_generate(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError>;
    /// Runs `pack_table` over the scratch world's sample page `page` for `jobs` (scratch offsets
    /// `job index · scratch_words`) and reads back every job's header (`PACK_HEADER_WORDS` words,
    /// job order). The scratch stays for the following `pack_copy` calls.
    fn pack_tables(
        &mut self,
        params: &PackParams,
        page: usize,
        jobs: &[[u32; 4]],
    ) -> Result<Vec<u32>, BackendError>;
    /// Starts an empty destination (pages are made as `pack_copy` first names them,
    /// `pack_page_words` words each).
    fn pack_begin(&mut self) -> Result<(), BackendError>;
    /// Runs `pack_bricks` from scratch page `src` (and the scratch world's occupancy words, which
    /// the regions carry) into destination page `dst` for `jobs` (queued, not waited for).
    fn pack_copy(
        &mut self,
        params: &PackParams,
        src: usize,
        dst: usize,
        jobs: &[[u32; 4]],
    ) -> Result<(), BackendError>;
    /// Replaces the world (and the scratch) with the destination in `packed`'s layout (pages cut
    /// to `packed.page_words`; `packed` has no occupancy words, an error otherwise).
    fn pack_install(&mut self, desc: WorldDesc, packed: PackedWorld) -> Result<(), BackendError>;
    /// A hint before the `pack_copy` calls of a strip: destination page `page` is expected to end
    /// at about `words` words ([`page_estimates`]), never fewer than the words placed in it so far
    /// (this strip's included). A backend that grows its destination pages (wgpu) grows a page
    /// straight to it instead of step by step; the default ignores it.
    fn pack_expect(&mut self, page: usize, words: usize) {
        let _ = (page, words);
    }
}

/// The expected final words of the destination pages, never fewer than their placed words
/// `pages`: a page that the placement has moved past is final as placed; the last one is
/// extrapolated from the words per chunk placed so far (`placed` of `total` chunks) for the chunks
/// still to come, plus 1 % of those, and capped at `max_page_words` (the chunks beyond it open the
/// next page).
pub fn page_estimates(
    pages: &[usize],
    placed: usize,
    total: usize,
    max_page_words: usize,
) -> Vec<usize> {
    let used: usize = pages.iter().sum();
    let rest = if placed == 0 {
        0
    } else {
        let per_chunk = used as f64 / placed as f64;
        (per_chunk * total.saturating_sub(placed) as f64 * 1.01).ceil() as usize
    };
    let last = pages.len().saturating_sub(1);
    pages
        .iter()
        .enumerate()
        .map(|(p, &w)| {
            if p == last {
                (w + rest).min(max_page_words)
            } else {
                w
            }
        })
        .collect()
}

/// What [`device_generate_sparse`] made.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DevicePack {
    pub sparse: SparseStats,
    /// Dense chunks (stored) and all chunks of the world.
    pub dense_chunks: usize,
    pub chunks: usize,
    /// Strips generated (each a dense scratch world of at most one page).
    pub strips: usize,
    /// Device time of the strips' generation, where every strip's was measured.
    pub generate_gpu_ms: Option<f64>,
    /// Words read back: the chunks' headers.
    pub words_read_back: usize,
    /// Host wall-clock seconds of each phase, summed over the strips (where the time of a world
    /// made in more than the kernels' time goes).
    pub phases: PackPhases,
}

/// Wall-clock seconds of [`device_generate_sparse`]'s phases, summed over the strips. Each
/// device call's time includes whatever waiting it does (generation and tables wait for their
/// results; copies are submitted, not waited for, so their device time shows in a later phase).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PackPhases {
    /// `pack_generate`: the strip's dense scratch world generated.
    pub generate_s: f64,
    /// `pack_tables`: brick tables built, headers read back.
    pub tables_s: f64,
    /// Host placement of the strip's chunks into pages.
    pub place_s: f64,
    /// `pack_copy` submissions.
    pub copy_s: f64,
    /// `pack_install`: the world's buffers made and the scratch dropped.
    pub install_s: f64,
}

/// The strips `spec`'s world is made in, in record order (x, then z): rectangles whose chunks fit
/// one sample page of `per_page` slots (whole columns where a column fits, else parts of one).
pub fn strips(spec: &GenSpec, per_page: usize) -> Vec<GenSpec> {
    let [wx, wz] = spec.extent;
    let per = per_page.max(1) as u32;
    let mut out = Vec::new();
    let mut x = 0;
    while x < wx {
        if wz <= per {
            let w = (per / wz).min(wx - x);
            let mut s = spec.clone();
            s.origin.x += x as i32;
            s.extent = [w, wz];
            out.push(s);
            x += w;
        } else {
            let mut z = 0;
            while z < wz {
                let d = per.min(wz - z);
                let mut s = spec.clone();
                s.origin.x += x as i32;
                s.origin.z += z as i32;
                s.extent = [1, d];
                out.push(s);
                z += d;
            }
            x += 1;
        }
    }
    out
}

/// Makes `spec`'s world on the device stored sparsely, strip by strip: each strip is generated
/// densely into the scratch, `pack_table` builds every chunk's brick table on the device and only
/// the headers come back (8 words a chunk), the host places the regions in pages (the rule of
/// `PackedWorld::layout_storage` with `PagePolicy::Pooled`), and `pack_bricks` writes them into the
/// destination pages with each brick's occupancy words. Nothing else is read back; the result equals
/// `upload_world_as(&spec.generate_host()?, Storage::Sparse)` word for word (layout, records,
/// occupancy and pages).
pub fn device_generate_sparse(
    dev: &mut dyn PackDevice,
    spec: &GenSpec,
) -> Result<DevicePack, BackendError> {
    spec.validate()
        .map_err(|e| BackendError::Invalid(e.to_string()))?;
    let desc = spec.desc;
    let max_page_words = dev.pack_page_words();
    let (_, per_page) = crate::resident::slot_capacity(&desc, max_page_words)?;
    let coords = spec.coords();
    let n = desc.chunk_size as i32;
    let mut report = DevicePack {
        chunks: coords.len(),
        generate_gpu_ms: Some(0.0),
        ..Default::default()
    };
    let (gw, gd) = (spec.extent[0], spec.extent[1]);
    let mut grid = vec![NO_CHUNK; (gw * gd) as usize];
    let mut records: Vec<ChunkRecord> = Vec::with_capacity(coords.len());
    let mut pages: Vec<usize> = Vec::new();
    // The regions hold their bricks' occupancy bits: the world has no occupancy words.
    dev.pack_begin()?;
    for strip in strips(spec, per_page) {
        report.strips += 1;
        let t = std::time::Instant::now();
        let generated = dev.pack_generate(&strip)?;
        report.phases.generate_s += t.elapsed().as_secs_f64();
        match generated {
            Some(ms) => {
                if let Some(t) = report.generate_gpu_ms.as_mut() {
                    *t += ms;
                }
            }
            None => report.generate_gpu_ms = None,
        }
        let scratch = crate::resident::resident_layout(&desc, &strip.coords(), max_page_words)?;
        debug_assert_eq!(scratch.page_words.len(), 1, "a strip is one page");
        let params = crate::reference::pack::pack_params(&desc, scratch.records.len() as u32);
        let sw = crate::reference::pack::scratch_words(&params);
        let jobs: Vec<[u32; 4]> = scratch
            .records
            .iter()
            .enumerate()
            .map(|(i, r)| [i as u32, r.sample_offset, r.occ_offset, i as u32 * sw])
            .collect();
        let t = std::time::Instant::now();
        let headers = dev.pack_tables(&params, 0, &jobs)?;
        report.phases.tables_s += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        report.words_read_back += headers.len();
        // Placement, then one `pack_copy` per destination page the strip reaches.
        let mut copies: Vec<(usize, [u32; 4])> = Vec::new();
        for (i, (c, sr)) in scratch.coords.iter().zip(&scratch.records).enumerate() {
            let h = &headers[i * PACK_HEADER_WORDS as usize..(i + 1) * PACK_HEADER_WORDS as usize];
            let mut r = ChunkRecord {
                origin_x: c.x * n,
                origin_z: c.z * n,
                kind: h[PACK_H_KIND as usize],
                ..Default::default()
            };
            if r.kind == CHUNK_DENSE {
                let words = h[PACK_H_WORDS as usize] as usize;
                r.y_min = h[PACK_H_Y_MIN as usize];
                r.y_max = h[PACK_H_Y_MAX as usize];
                // The bits travel inside the region (layout above): no occupancy words.
                r.storage = STORAGE_SPARSE;
                if words > max_page_words {
                    return Err(PackError::ChunkTooLarge {
                        chunk_words: words,
                        max_page_words,
                    }
                    .into());
                }
                if pages.last().is_none_or(|&p| p + words > max_page_words) {
                    if pages.len() == MAX_SAMPLE_PAGES {
                        return Err(PackError::OutOfPages {
                            needed_bytes: (pages.iter().sum::<usize>() + words) * 4,
                            page_bytes: max_page_words * 4,
                        }
                        .into());
                    }
                    pages.push(0);
                }
                let page = pages.len() - 1;
                r.sample_page = page as u32;
                r.sample_offset = pages[page] as u32;
                pages[page] += words;
                copies.push((
                    page,
                    [sr.sample_offset, jobs[i][3], r.sample_offset, sr.occ_offset],
                ));
                report.dense_chunks += 1;
                report.sparse += SparseStats {
                    bricks: params.bricks_per_edge.pow(3) as usize,
                    stored: h[PACK_H_STORED as usize] as usize,
                    words,
                };
            }
            let gi = ((c.z - spec.origin.z) as u32 * gw + (c.x - spec.origin.x) as u32) as usize;
            grid[gi] = records.len() as u32;
            records.push(r);
        }
        report.phases.place_s += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let estimates = page_estimates(&pages, records.len(), coords.len(), max_page_words);
        let first_page = copies.first().map_or(pages.len(), |c| c.0);
        for (p, &words) in estimates.iter().enumerate().skip(first_page) {
            dev.pack_expect(p, words);
        }
        let mut k = 0;
        while k < copies.len() {
            let page = copies[k].0;
            let end = k + copies[k..].iter().take_while(|c| c.0 == page).count();
            let jobs: Vec<[u32; 4]> = copies[k..end].iter().map(|c| c.1).collect();
            let params = crate::reference::pack::pack_params(&desc, jobs.len() as u32);
            dev.pack_copy(&params, 0, page, &jobs)?;
            k = end;
        }
        report.phases.copy_s += t.elapsed().as_secs_f64();
    }
    let packed = PackedWorld {
        grid_origin: spec.origin,
        grid_dims: [gw, gd],
        grid,
        records,
        coords,
        occupancy_words: 0,
        page_words: pages,
        sparse: Vec::new(),
        sparse_stats: report.sparse,
    };
    let t = std::time::Instant::now();
    dev.pack_install(desc, packed)?;
    report.phases.install_s = t.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generator::GeneratorParams;
    use crate::world::{generate_chunk, load_sample, ChunkCoord, ChunkData};

    #[test]
    fn page_estimates_extrapolate_the_last_page_alone() {
        // 100 of 400 chunks placed, 1000 words: 10 a chunk, 3000 more expected (+1 %).
        let e = page_estimates(&[1000], 100, 400, 1 << 20);
        assert_eq!(e, vec![1000 + 3030]);
        // Capped at the page; an earlier, full page is final as placed.
        assert_eq!(page_estimates(&[900, 100], 100, 400, 2000), vec![900, 2000]);
        // Everything placed: the pages as they are.
        assert_eq!(page_estimates(&[500, 500], 100, 100, 2000), vec![500, 500]);
        assert_eq!(page_estimates(&[], 0, 10, 2000), Vec::<usize>::new());
    }

    /// The sample at vertex `v` of a sparse region as the kernels read it for a cell whose brick is
    /// `b` (`v - 4·b` in `0..=4`).
    fn sample_in_brick(p: Precision, n: u32, region: &[u32], b: [u32; 3], v: [u32; 3]) -> f32 {
        let nb = bricks_per_edge(n);
        let entry = region[(b[0] + nb * (b[1] + nb * b[2])) as usize] as usize;
        let l = [0, 1, 2].map(|a| v[a] - b[a] * SPARSE_BRICK);
        let i = (l[0] + EDGE * (l[1] + EDGE * l[2])) as usize;
        crate::world::load_sample(p, &region[entry..], i)
    }

    /// Every cell with surface reads its 8 corners exactly as stored densely; every cell of an
    /// empty brick reads 8 values of its side.
    #[test]
    fn sparse_cells_read_the_dense_corners() {
        for (n, p) in [
            (32, Precision::F32),
            (16, Precision::F16),
            (20, Precision::U8),
            (18, Precision::U16),
        ] {
            let desc = WorldDesc {
                chunk_size: n,
                precision: p,
                iso: 0.5,
            };
            let params = GeneratorParams::for_height(n);
            let mut checked = 0;
            for c in [ChunkCoord { x: 0, z: 0 }, ChunkCoord { x: 3, z: -2 }] {
                let chunk = generate_chunk(&desc, &params, 7, c);
                let ChunkData::Dense { samples, occupancy } = &chunk.data else {
                    continue;
                };
                let (region, stats) = pack(&desc, samples, occupancy);
                assert_eq!(stats.words, region.len());
                assert!(
                    stats.stored < stats.bricks,
                    "{n} {p:?}: some brick is empty"
                );
                assert!(stats.stored > 0);
                let s = n + 1;
                for z in 0..n {
                    for y in 0..n {
                        for x in 0..n {
                            let b = [x / 4, y / 4, z / 4];
                            let bi = (b[0]
                                + bricks_per_edge(n) * (b[1] + bricks_per_edge(n) * b[2]))
                                as usize;
                            let empty = brick_is_empty(occupancy, bi);
                            for k in 0..8u32 {
                                let v = [x + (k & 1), y + ((k >> 1) & 1), z + (k >> 2)];
                                let dense = load_sample(
                                    p,
                                    samples,
                                    (v[0] + s * (v[1] + s * v[2])) as usize,
                                );
                                let sparse = sample_in_brick(p, n, &region, b, v);
                                if empty {
                                    assert_eq!(sparse >= 0.5, dense >= 0.5, "{n} {p:?} {v:?}");
                                } else {
                                    assert_eq!(sparse.to_bits(), dense.to_bits(), "{n} {p:?}");
                                    checked += 1;
                                }
                            }
                        }
                    }
                }
            }
            assert!(checked > 0);
        }
    }
}
