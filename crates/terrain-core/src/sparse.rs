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
//! - the stored bricks in table order, `words_for(precision, 125)` words each, sample
//!   `lx + 5·(ly + 5·lz)` at vertex `4·b + l` (clamped to `n` in the last brick of a chunk whose
//!   size is not a multiple of 4; those samples belong to no cell and are never read).
//!
//! What the renderer sees is the dense chunk's: cells with surface read their own stored samples,
//! cells of a flagged brick read values of the right side (so a walk without occupancy finds no
//! surface there, as in the dense chunk), and normals never read a flagged brick: the central
//! differences of `reference::shade::density_gradient` stay inside the hit's brick where the
//! neighbouring brick along that axis is empty, in dense and sparse storage alike. So both render
//! the same image (tests `sparse_and_dense_render_the_same_pictures` and the GPU twins).

use crate::config::Precision;
use crate::layout::{OCC_BRICK_WORDS, SPARSE_BRICK, SPARSE_BRICK_SAMPLES};
use crate::occupancy::{bricks_per_edge, Occupancy};
use crate::world::{words_for, WorldDesc};

/// Edge of a stored brick in samples.
const EDGE: u32 = SPARSE_BRICK + 1;

/// The stored bits of sample `i` (as `world::load_sample` reads them, without decoding).
fn raw(p: Precision, words: &[u32], i: usize) -> u32 {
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

/// Words of one stored brick.
pub fn brick_words(p: Precision) -> usize {
    words_for(p, SPARSE_BRICK_SAMPLES as usize)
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
            let at = out.len();
            out.resize(at + bw, 0);
            for i in 0..SPARSE_BRICK_SAMPLES as usize {
                put_raw(p, &mut out[at..], i, bits);
            }
            constant[solid as usize] = Some(at as u32);
        }
    }
    out.reserve(stored * bw);
    for b in 0..bricks {
        let entry = match side[b] {
            Some(solid) => constant[solid as usize].expect("made above"),
            None => {
                let at = out.len();
                out.resize(at + bw, 0);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generator::GeneratorParams;
    use crate::world::{generate_chunk, load_sample, ChunkCoord, ChunkData};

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
