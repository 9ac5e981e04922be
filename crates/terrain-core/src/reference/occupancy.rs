//! Occupancy bits and chunk boxes as the device computes them: the words of the bricks that meet the
//! cell box (`occupancy_words`, [`box_brick`]; on the GPU one workgroup per brick, one invocation
//! per cell), then the box of every slice of `BOX_GROUP * BOX_ITEM_WORDS` words, one
//! workgroup each (`box_words`; a chunk of 128³ has 64 slices, so its box is not one workgroup's
//! serial scan), then one invocation per chunk (`chunk_box`) for its record.
//!
//! Twins: `shaders/wgsl/occupancy.wgsl`, `shaders/cl/occupancy.cl` (same function names). The
//! contract is [`crate::occupancy::Occupancy`]: the same bit per cell (`cell_bit` on the 8 corner
//! samples) and the same tight box (`y_min..y_max` of layers with a set bit; `0..0` for none), and
//! with `classify` the same kind as `world::generate_chunk`'s uniform elision (every sample equal:
//! `CHUNK_SOLID` at or above iso, else `CHUNK_AIR`, with an empty box).
//!
//! Deviations: the GPU `box_words` reduces with workgroup atomics and folds the slices with atomic
//! min/max into the job's scratch (`OCC_FLAG_WORDS` words of `flags`; min/max are
//! order-independent, so the loops here are the same result); the "some sample differs" flag is an
//! atomic OR per chunk on the GPU, a returned bool here.

use super::precision;
use crate::layout::{OccParams, BOX_GROUP, BOX_ITEM_WORDS, CHUNK_AIR, CHUNK_DENSE, CHUNK_SOLID};
use crate::occupancy::{bit_cell, cell_bit, cell_corners};
use crate::world::load_sample;

/// The lowest brick of `p`'s cell box (the cell box clamped into the chunk).
pub fn cell_bricks_lo(p: &OccParams) -> [u32; 3] {
    let n = p.chunk_size;
    [0, 1, 2].map(|a| p.cell_lo[a].min(n - 1) >> 2)
}

/// The bricks per axis of `p`'s cell box (clamped into the chunk; 0 for an empty box).
pub fn cell_bricks_dims(p: &OccParams) -> [u32; 3] {
    let n = p.chunk_size;
    [0, 1, 2].map(|a| {
        let c_lo = p.cell_lo[a].min(n - 1);
        let c_hi = p.cell_hi[a].min(n - 1);
        if c_hi < c_lo {
            0
        } else {
            (c_hi >> 2) - (c_lo >> 2) + 1
        }
    })
}

/// The bricks `occupancy_words` visits: those that meet the cell box (the others hold no bit it
/// recomputes), so an edit's dispatch covers its box, not the chunk. The kernels run one
/// workgroup of `OCC_GROUP = 64` invocations per brick, one per cell (bit), and write the brick's
/// two words.
pub fn box_brick_count(p: &OccParams) -> u32 {
    let d = cell_bricks_dims(p);
    d[0] * d[1] * d[2]
}

/// Brick index (`bx + nb·(by + nb·bz)`, whose words are `2·index`, `2·index + 1`, layout
/// `occupancy.rs`) of the `i`-th brick of [`box_brick_count`], x fastest.
pub fn box_brick(p: &OccParams, i: u32) -> u32 {
    let (lo, d) = (cell_bricks_lo(p), cell_bricks_dims(p));
    let nb = p.chunk_size.div_ceil(4);
    let bx = lo[0] + i % d[0];
    let by = lo[1] + (i / d[0]) % d[1];
    let bz = lo[2] + i / (d[0] * d[1]);
    bx + nb * (by + nb * bz)
}

/// Occupancy word `w` of a chunk whose packed samples are `samples`: the bits `32w..32w+31` of the
/// cells inside `p.cell_lo..=p.cell_hi` are recomputed (cell of a bit: [`bit_cell`]), the others are
/// kept from `old` (bits of cells past the chunk's edge are cleared).
/// Also returns whether a corner of a recomputed cell differs from the chunk's sample 0.
pub fn occupancy_words(p: &OccParams, samples: &[u32], w: u32, old: u32) -> (u32, bool) {
    let n = p.chunk_size;
    let prec = precision(p.prec);
    let s0 = load_sample(prec, samples, 0);
    let mut bits = old;
    let mut differs = false;
    for j in 0..32u32 {
        let Some([x, y, z]) = bit_cell(n, w * 32 + j) else {
            // Bits of cells past the chunk's edge are always 0.
            bits &= !(1 << j);
            continue;
        };
        let inside = x >= p.cell_lo[0]
            && x <= p.cell_hi[0]
            && y >= p.cell_lo[1]
            && y <= p.cell_hi[1]
            && z >= p.cell_lo[2]
            && z <= p.cell_hi[2];
        if !inside {
            continue;
        }
        let c = cell_corners(prec, samples, n, x, y, z);
        for v in c {
            if v != s0 {
                differs = true;
            }
        }
        if cell_bit(&c, p.iso) {
            bits |= 1 << j;
        } else {
            bits &= !(1 << j);
        }
    }
    (bits, differs)
}

/// The layers `(lo, hi)` of the set bits in slice `slice` of a chunk's occupancy words (`lo > hi`:
/// none): the words `slice * BOX_GROUP * BOX_ITEM_WORDS ..` of that length, as one `box_words`
/// workgroup reduces them (the kernels then fold the slices with atomic min/max, order-independent).
pub fn box_words(p: &OccParams, occ: &[u32], slice: u32) -> (u32, u32) {
    let len = BOX_GROUP * BOX_ITEM_WORDS;
    let end = ((slice + 1) * len).min(p.occ_words).min(occ.len() as u32);
    let mut lo = u32::MAX;
    let mut hi = 0u32;
    for w in slice * len..end {
        let (l, h) = word_y_range(p.chunk_size, w, occ[w as usize]);
        lo = lo.min(l);
        hi = hi.max(h);
    }
    (lo, hi)
}

/// The tight box `(y_min, y_max)` of a chunk's occupancy words (`(0, 0)` when no bit is set): the
/// slices of [`box_words`] folded, as `chunk_box` reads them from the job's scratch.
pub fn chunk_box(p: &OccParams, occ: &[u32]) -> (u32, u32) {
    let mut lo = u32::MAX;
    let mut hi = 0u32;
    for slice in 0..crate::resident::box_slices(p.occ_words) {
        let (l, h) = box_words(p, occ, slice);
        lo = lo.min(l);
        hi = hi.max(h);
    }
    if lo > hi {
        (0, 0)
    } else {
        (lo, hi)
    }
}

/// The layers `lo..hi` of the cells of occupancy word `w`'s set bits (`lo > hi`: none). A word is
/// half a 4³ brick and its bit `k` lies in layer `(k >> 2) & 3` of the brick ([`bit_cell`]), so four
/// masks give the range without visiting the bits; bits past the chunk's edge are always clear.
pub fn word_y_range(n: u32, w: u32, bits: u32) -> (u32, u32) {
    let nb = n.div_ceil(4);
    let by = ((w >> 1) / nb) % nb * 4;
    let mut lo = u32::MAX;
    let mut hi = 0;
    for yy in 0..4 {
        if bits & (0x000F_000F << (4 * yy)) != 0 {
            lo = lo.min(by + yy);
            hi = hi.max(by + yy + 1);
        }
    }
    (lo, hi)
}

/// The record fields `chunk_box` writes: `(kind, y_min, y_max)`.
pub fn chunk_kind(
    p: &OccParams,
    differs: bool,
    s0: f32,
    (y_min, y_max): (u32, u32),
) -> (u32, u32, u32) {
    if p.classify != 0 && !differs {
        let kind = if s0 >= p.iso { CHUNK_SOLID } else { CHUNK_AIR };
        return (kind, 0, 0);
    }
    (CHUNK_DENSE, y_min, y_max)
}

/// The whole job on one chunk, as the three kernels compute it: new occupancy words (updated in
/// place) and the record fields `(kind, y_min, y_max)`.
pub fn run_occupancy(p: &OccParams, samples: &[u32], occ: &mut [u32]) -> (u32, u32, u32) {
    let mut differs = false;
    for i in 0..box_brick_count(p) {
        let b = box_brick(p, i);
        for w in [2 * b as usize, 2 * b as usize + 1] {
            let (bits, d) = occupancy_words(p, samples, w as u32, occ[w]);
            occ[w] = bits;
            differs |= d;
        }
    }
    let s0 = load_sample(precision(p.prec), samples, 0);
    chunk_kind(p, differs, s0, chunk_box(p, occ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generator::GeneratorParams;
    use crate::occupancy::Occupancy;
    use crate::world::{generate_chunk, ChunkCoord, ChunkData, WorldDesc};
    use crate::Precision;

    fn whole(n: u32, prec: Precision, iso: f32) -> OccParams {
        OccParams {
            cell_lo: [0; 4],
            cell_hi: [n - 1, n - 1, n - 1, 0],
            chunk_size: n,
            prec: prec.code(),
            iso,
            job_count: 1,
            occ_words: Occupancy::words_for(n) as u32,
            classify: 1,
            ..Default::default()
        }
    }

    #[test]
    fn matches_the_host_occupancy_and_uniform_elision() {
        let params = GeneratorParams::default();
        for (n, prec) in [
            (16, Precision::F32),
            (20, Precision::U8),
            (33, Precision::F16),
        ] {
            let desc = WorldDesc {
                chunk_size: n,
                precision: prec,
                iso: 0.5,
            };
            let mut dense = 0;
            for x in -1..3 {
                let c = generate_chunk(&desc, &params, 7, ChunkCoord { x, z: 1 - x });
                let s = (n as usize + 1).pow(3);
                // The samples the device holds for every chunk (uniform ones too).
                let mut words = vec![0u32; crate::world::words_for(prec, s)];
                let p = whole(n, prec, desc.iso);
                match &c.data {
                    ChunkData::Dense { samples, occupancy } => {
                        dense += 1;
                        let mut occ = vec![0xFFFF_FFFF; p.occ_words as usize];
                        let (kind, lo, hi) = run_occupancy(&p, samples, &mut occ);
                        assert_eq!(occ, occupancy.words, "n={n} {prec:?}");
                        assert_eq!(
                            (kind, lo, hi),
                            (CHUNK_DENSE, occupancy.y_min, occupancy.y_max)
                        );
                    }
                    ChunkData::Uniform { value } => {
                        for i in 0..s {
                            crate::world::store_sample(prec, &mut words, i, *value);
                        }
                        let mut occ = vec![0; p.occ_words as usize];
                        let (kind, lo, hi) = run_occupancy(&p, &words, &mut occ);
                        assert_eq!((kind, lo, hi), (c.kind(desc.iso), 0, 0));
                    }
                }
            }
            assert!(dense > 0, "the test needs dense chunks");
        }
    }

    #[test]
    fn sub_box_keeps_bits_outside() {
        let n = 16;
        let desc = WorldDesc {
            chunk_size: n,
            precision: Precision::F32,
            iso: 0.5,
        };
        let c = generate_chunk(
            &desc,
            &GeneratorParams::default(),
            3,
            ChunkCoord { x: 0, z: 0 },
        );
        let ChunkData::Dense { samples, occupancy } = &c.data else {
            panic!("dense chunk expected")
        };
        let mut p = whole(n, Precision::F32, 0.5);
        p.cell_lo = [2, 3, 4, 0];
        p.cell_hi = [5, 6, 7, 0];
        let mut occ = vec![0u32; p.occ_words as usize];
        run_occupancy(&p, samples, &mut occ);
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let i = crate::occupancy::bit_index(n, x, y, z) as usize;
                    let got = occ[i >> 5] >> (i & 31) & 1 == 1;
                    let inside =
                        (2..=5).contains(&x) && (3..=6).contains(&y) && (4..=7).contains(&z);
                    assert_eq!(got, inside && occupancy.bit(x, y, z), "{x} {y} {z}");
                }
            }
        }
    }

    /// `word_y_range` is the layer range of the set bits' cells as `bit_cell` places them, on every
    /// word of chunks of 4, 5, 32 and 33 cells (whole and edge bricks) for random bit patterns and
    /// each single bit; padding bits past the edge, always clear in a chunk's words, are left out.
    #[test]
    fn word_y_range_equals_the_bits_cells() {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for n in [4u32, 5, 32, 33] {
            let words = 2 * n.div_ceil(4).pow(3);
            for w in 0..words {
                // The bits of this word that are cells of the chunk.
                let valid = (0..32u32).fold(0u32, |m, k| {
                    m | (crate::occupancy::bit_cell(n, w * 32 + k).is_some() as u32) << k
                });
                let mut patterns: Vec<u32> = (0..32).map(|k| 1u32 << k).collect();
                for _ in 0..8 {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    patterns.push(x as u32);
                }
                patterns.push(0);
                for bits in patterns.into_iter().map(|b| b & valid) {
                    let mut want = (u32::MAX, 0u32);
                    for k in 0..32 {
                        if bits >> k & 1 == 1 {
                            let [_, y, _] =
                                crate::occupancy::bit_cell(n, w * 32 + k).expect("valid");
                            want = (want.0.min(y), want.1.max(y + 1));
                        }
                    }
                    assert_eq!(
                        word_y_range(n, w, bits),
                        want,
                        "n {n} word {w} bits {bits:#x}"
                    );
                }
            }
        }
    }
}
