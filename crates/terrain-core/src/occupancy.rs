//! Occupancy bits (thesis extension 1) and the tight height box (extension 2).
//!
//! Layout (the kernels use the same, [`bit_index`]): one bit per cell of an `n³` chunk, stored brick
//! by brick. The chunk is cut into `nb³` bricks of `4³` cells (`nb = ceil(n / 4)`, brick
//! `b = bx + nb·(by + nb·bz)`); cell `(x, y, z)` is bit `i = 64·b + (x & 3) + 4·(y & 3) + 16·(z & 3)`,
//! bit `i & 31` of word `i >> 5`, so one brick is the two words `2b, 2b + 1` and a brick holds surface
//! iff one of them is non-zero (the coarse level of the traversal needs no second copy, and an edit that
//! updates the cell bits updates it too). Cells of edge bricks past `n` are always 0. A bit is set iff
//! `min(8 corners) ≤ iso ≤ max(8 corners)`: trilinear values stay within the corner range, so a clear
//! bit proves the cell holds no surface and the kernels skip its 8 reads.
//!
//! The tight box is the y range `y_min..y_max` of layers with a set bit. Per-layer counts make it
//! exact after edits that remove material too (the thesis only widened it).

use crate::codec::load_sample;
use crate::config::Precision;
use crate::layout::{OCC_BRICK, OCC_BRICK_WORDS};

#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    pub n: u32,
    pub words: Vec<u32>,
    /// Set bits per y layer.
    pub layer_counts: Vec<u32>,
    pub y_min: u32,
    pub y_max: u32,
}

/// Whether the cell with these corner densities may hold the surface.
#[inline]
pub fn cell_bit(c: &[f32; 8], iso: f32) -> bool {
    let mut lo = c[0];
    let mut hi = c[0];
    for &v in &c[1..] {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    lo <= iso && iso <= hi
}

/// The 8 corner samples of cell `(x, y, z)`, corner `k` at offset `(k & 1, (k >> 1) & 1, k >> 2)`.
#[inline]
pub fn cell_corners(p: Precision, samples: &[u32], n: u32, x: u32, y: u32, z: u32) -> [f32; 8] {
    let s = n as usize + 1;
    let base = x as usize + s * (y as usize + s * z as usize);
    let mut c = [0.0; 8];
    for (k, v) in c.iter_mut().enumerate() {
        let i = base + (k & 1) + s * ((k >> 1) & 1) + s * s * (k >> 2);
        *v = load_sample(p, samples, i);
    }
    c
}

/// Bricks per chunk edge.
#[inline]
pub fn bricks_per_edge(n: u32) -> u32 {
    n.div_ceil(OCC_BRICK)
}

/// Bit index of cell `(x, y, z)` in a chunk of edge `n` (see the module docs).
#[inline]
pub fn bit_index(n: u32, x: u32, y: u32, z: u32) -> u32 {
    let nb = bricks_per_edge(n);
    let b = (x >> 2) + nb * ((y >> 2) + nb * (z >> 2));
    64 * b + (x & 3) + 4 * (y & 3) + 16 * (z & 3)
}

/// The cell of bit `i`, `None` for the always-clear bits of edge bricks past `n`.
#[inline]
pub fn bit_cell(n: u32, i: u32) -> Option<[u32; 3]> {
    let nb = bricks_per_edge(n);
    let b = i >> 6;
    let j = i & 63;
    let c = [
        (b % nb) * 4 + (j & 3),
        ((b / nb) % nb) * 4 + ((j >> 2) & 3),
        (b / (nb * nb)) * 4 + (j >> 4),
    ];
    (c[0] < n && c[1] < n && c[2] < n && b < nb * nb * nb).then_some(c)
}

impl Occupancy {
    pub fn words_for(n: u32) -> usize {
        (bricks_per_edge(n) as usize).pow(3) * OCC_BRICK_WORDS as usize
    }

    pub fn compute(p: Precision, samples: &[u32], n: u32, iso: f32) -> Occupancy {
        let mut o = Occupancy {
            n,
            words: vec![0; Self::words_for(n)],
            layer_counts: vec![0; n as usize],
            y_min: 0,
            y_max: 0,
        };
        o.recompute_box(p, samples, iso, [0, 0, 0], [n - 1, n - 1, n - 1]);
        o
    }

    /// The occupancy of a chunk from its bit words alone (as read back from a device): layer counts
    /// and tight box recounted from the bits.
    pub fn from_words(n: u32, words: Vec<u32>) -> Occupancy {
        let mut o = Occupancy {
            n,
            words,
            layer_counts: vec![0; n as usize],
            y_min: 0,
            y_max: 0,
        };
        for (w, &word) in o.words.iter().enumerate() {
            let mut bits = word;
            while bits != 0 {
                let i = w as u32 * 32 + bits.trailing_zeros();
                bits &= bits - 1;
                if let Some(c) = bit_cell(n, i) {
                    o.layer_counts[c[1] as usize] += 1;
                }
            }
        }
        o.update_tight_box();
        o
    }

    #[inline]
    pub fn bit(&self, x: u32, y: u32, z: u32) -> bool {
        let i = bit_index(self.n, x, y, z) as usize;
        self.words[i >> 5] >> (i & 31) & 1 == 1
    }

    pub fn is_empty(&self) -> bool {
        self.y_min == self.y_max
    }

    /// Recomputes the bits of cells `lo..=hi` (inclusive) and the tight box.
    pub fn recompute_box(
        &mut self,
        p: Precision,
        samples: &[u32],
        iso: f32,
        lo: [u32; 3],
        hi: [u32; 3],
    ) {
        let n = self.n;
        for z in lo[2]..=hi[2].min(n - 1) {
            for y in lo[1]..=hi[1].min(n - 1) {
                for x in lo[0]..=hi[0].min(n - 1) {
                    let new = cell_bit(&cell_corners(p, samples, n, x, y, z), iso);
                    let i = bit_index(n, x, y, z) as usize;
                    let old = self.words[i >> 5] >> (i & 31) & 1 == 1;
                    if new != old {
                        self.words[i >> 5] ^= 1 << (i & 31);
                        if new {
                            self.layer_counts[y as usize] += 1;
                        } else {
                            self.layer_counts[y as usize] -= 1;
                        }
                    }
                }
            }
        }
        self.update_tight_box();
    }

    fn update_tight_box(&mut self) {
        let first = self.layer_counts.iter().position(|&c| c > 0);
        let last = self.layer_counts.iter().rposition(|&c| c > 0);
        (self.y_min, self.y_max) = match (first, last) {
            (Some(a), Some(b)) => (a as u32, b as u32 + 1),
            _ => (0, 0),
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bit_layout_is_a_bijection_and_bricks_are_two_words() {
        for n in [2u32, 5, 16, 33] {
            let words = Occupancy::words_for(n);
            let mut seen = vec![false; words * 32];
            for z in 0..n {
                for y in 0..n {
                    for x in 0..n {
                        let i = bit_index(n, x, y, z);
                        assert!(!seen[i as usize], "n={n}: bit {i} twice");
                        seen[i as usize] = true;
                        assert_eq!(bit_cell(n, i), Some([x, y, z]));
                        // The brick's bits are exactly its two words.
                        let b =
                            (x / 4) + bricks_per_edge(n) * ((y / 4) + bricks_per_edge(n) * (z / 4));
                        assert_eq!(i >> 5 >> 1, b);
                    }
                }
            }
            let unused = seen.iter().filter(|s| !**s).count();
            assert_eq!(unused, words * 32 - (n as usize).pow(3));
            for (i, s) in seen.iter().enumerate() {
                assert_eq!(bit_cell(n, i as u32).is_some(), *s, "n={n} bit {i}");
            }
        }
    }
}
