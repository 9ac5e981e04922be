//! Fetching densities: decode a stored sample, the 8 corners of a cell, an occupancy bit, and the
//! trilinear density at a chunk-local point (thesis Alg. 3).
//!
//! Twins: `shaders/wgsl/sample.wgsl`, `shaders/cl/sample.cl`. Deviation: the kernels read page
//! `rec.sample_page` from one of `MAX_SAMPLE_PAGES` bindings; the reference indexes a slice of pages.
//! Every sample read goes through `load_corners` or `load_sample`, which read dense chunks by index
//! and sparse ones (`rec.storage == STORAGE_SPARSE`, layout: `sparse.rs`) through the brick table.

use glam::Vec3;

use crate::layout::*;

use super::SceneView;

/// Decodes sample `i` of the words at `base` in page `page`.
#[inline]
pub fn decode_at(view: &SceneView, page: u32, base: u32, precision: u32, i: u32) -> f32 {
    let page = view.pages[page as usize];
    let base = base as usize;
    match precision {
        PRECISION_F16 => {
            let w = page[base + (i >> 1) as usize];
            let h = (w >> ((i & 1) * 16)) & 0xFFFF;
            half::f16::from_bits(h as u16).to_f32()
        }
        PRECISION_U16 => {
            let w = page[base + (i >> 1) as usize];
            ((w >> ((i & 1) * 16)) & 0xFFFF) as f32 * (1.0 / 65535.0)
        }
        PRECISION_U8 => {
            let w = page[base + (i >> 2) as usize];
            ((w >> ((i & 3) * 8)) & 0xFF) as f32 * (1.0 / 255.0)
        }
        _ => f32::from_bits(page[base + i as usize]),
    }
}

/// Word offset (in the record's page) of the samples of brick `b` of a sparse chunk: its table
/// entry added to the region's start (layout: `sparse.rs`).
#[inline]
pub fn brick_base(view: &SceneView, rec: &ChunkRecord, n: u32, b: [u32; 3]) -> u32 {
    let nb = (n + 3) >> 2;
    let page = view.pages[rec.sample_page as usize];
    rec.sample_offset + page[(rec.sample_offset + b[0] + nb * (b[1] + nb * b[2])) as usize]
}

/// The sample at vertex `v` of chunk `rec` as the cell of brick `b` reads it: dense chunks by
/// index, sparse ones from the brick (`v - 4·b` in `0..=4`).
#[inline]
pub fn load_sample(
    view: &SceneView,
    rec: &ChunkRecord,
    n: u32,
    precision: u32,
    b: [u32; 3],
    v: [u32; 3],
) -> f32 {
    if rec.storage == STORAGE_SPARSE {
        let base = brick_base(view, rec, n, b);
        let e = SPARSE_BRICK + 1;
        let l = [v[0] - 4 * b[0], v[1] - 4 * b[1], v[2] - 4 * b[2]];
        return decode_at(
            view,
            rec.sample_page,
            base,
            precision,
            l[0] + e * (l[1] + e * l[2]),
        );
    }
    let s = n + 1;
    let i = v[0] + s * (v[1] + s * v[2]);
    decode_at(view, rec.sample_page, rec.sample_offset, precision, i)
}

/// The 8 corners of cell `c`; corner `k` sits at offset `(k & 1, (k >> 1) & 1, k >> 2)`. A sparse
/// chunk reads them from the cell's brick, whose table entry is read once.
#[inline]
pub fn load_corners(
    view: &SceneView,
    rec: &ChunkRecord,
    n: u32,
    precision: u32,
    c: [u32; 3],
) -> [f32; 8] {
    load_corners_strided(view, rec, n, precision, c, 1)
}

/// The samples `v + s·k`, `k ∈ {0, 1}³` (corner order of [`load_corners`], which is `s = 1`), all in
/// the brick of `v` (`v - 4b + s ≤ 4`: a cell, or a level cell of `traverse::load_level_corners`);
/// a sparse chunk reads that brick's table entry once.
#[inline]
pub fn load_corners_strided(
    view: &SceneView,
    rec: &ChunkRecord,
    n: u32,
    precision: u32,
    v: [u32; 3],
    s: u32,
) -> [f32; 8] {
    let mut out = [0.0; 8];
    if rec.storage == STORAGE_SPARSE {
        let b = [v[0] >> 2, v[1] >> 2, v[2] >> 2];
        let base = brick_base(view, rec, n, b);
        let e = SPARSE_BRICK + 1;
        let l0 = (v[0] & 3) + e * ((v[1] & 3) + e * (v[2] & 3));
        for k in 0..8u32 {
            let i = l0 + s * (k & 1) + e * s * ((k >> 1) & 1) + e * e * s * (k >> 2);
            out[k as usize] = decode_at(view, rec.sample_page, base, precision, i);
        }
        return out;
    }
    let sn = n + 1;
    let base = v[0] + sn * (v[1] + sn * v[2]);
    for k in 0..8u32 {
        let i = base + s * (k & 1) + sn * s * ((k >> 1) & 1) + sn * sn * s * (k >> 2);
        out[k as usize] = decode_at(view, rec.sample_page, rec.sample_offset, precision, i);
    }
    out
}

/// Whether occupancy brick `b` (4³ cells) of chunk `rec` holds no set bit: no surface, and in
/// sparse storage a flag instead of samples.
#[inline]
pub fn brick_empty(view: &SceneView, rec: &ChunkRecord, n: u32, b: [u32; 3]) -> bool {
    if rec.storage == STORAGE_SPARSE {
        // A sparse brick's two words sit just before its samples (layout: `sparse.rs`).
        let w = brick_base(view, rec, n, b) - OCC_BRICK_WORDS;
        let page = view.pages[rec.sample_page as usize];
        return (page[w as usize] | page[w as usize + 1]) == 0;
    }
    let nb = (n + 3) >> 2;
    let w = rec.occ_offset + OCC_BRICK_WORDS * (b[0] + nb * (b[1] + nb * b[2]));
    (view.occupancy[w as usize] | view.occupancy[w as usize + 1]) == 0
}

/// Occupancy bit of cell `c` (layout: `occupancy.rs`).
#[inline]
pub fn occupancy_bit(view: &SceneView, rec: &ChunkRecord, n: u32, c: [u32; 3]) -> bool {
    let i = crate::occupancy::bit_index(n, c[0], c[1], c[2]);
    if rec.storage == STORAGE_SPARSE {
        let b = [c[0] >> 2, c[1] >> 2, c[2] >> 2];
        let w = brick_base(view, rec, n, b) - OCC_BRICK_WORDS + ((i & 63) >> 5);
        let w = view.pages[rec.sample_page as usize][w as usize];
        return (w >> (i & 31)) & 1 == 1;
    }
    let w = view.occupancy[(rec.occ_offset + (i >> 5)) as usize];
    (w >> (i & 31)) & 1 == 1
}

/// Trilinear interpolation of corners `c` at cell-local `f` ∈ [0,1]³: lerp in x, then y, then z.
#[inline]
pub fn trilinear(c: &[f32; 8], f: Vec3) -> f32 {
    let x00 = c[0] + (c[1] - c[0]) * f.x;
    let x10 = c[2] + (c[3] - c[2]) * f.x;
    let x01 = c[4] + (c[5] - c[4]) * f.x;
    let x11 = c[6] + (c[7] - c[6]) * f.x;
    let y0 = x00 + (x10 - x00) * f.y;
    let y1 = x01 + (x11 - x01) * f.y;
    y0 + (y1 - y0) * f.z
}

/// Density at chunk-local point `p`, clamped into the chunk (`[0, n]³`): the field is continuous
/// across chunk faces (shared samples), so clamping only matters within `normal_eps` of a face.
pub fn density_at(view: &SceneView, rec: &ChunkRecord, n: u32, precision: u32, p: Vec3) -> f32 {
    let nf = n as f32;
    let q = p.clamp(Vec3::ZERO, Vec3::splat(nf));
    let cx = (q.x.floor() as u32).min(n - 1);
    let cy = (q.y.floor() as u32).min(n - 1);
    let cz = (q.z.floor() as u32).min(n - 1);
    let f = q - Vec3::new(cx as f32, cy as f32, cz as f32);
    trilinear(&load_corners(view, rec, n, precision, [cx, cy, cz]), f)
}

/// Density at chunk-local point `p` from a cell of brick `b` (the cell containing `p`, clamped
/// into the brick's cells): a point on a face between two bricks is read from the one named.
pub fn density_in_brick(
    view: &SceneView,
    rec: &ChunkRecord,
    n: u32,
    precision: u32,
    p: Vec3,
    b: [u32; 3],
) -> f32 {
    let cell = |a: usize| {
        let lo = 4 * b[a];
        (p[a].floor().max(0.0) as u32).clamp(lo, (lo + 3).min(n - 1))
    };
    let c = [cell(0), cell(1), cell(2)];
    let f = p - Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32);
    trilinear(&load_corners(view, rec, n, precision, c), f)
}
