//! Fetching densities: decode a stored sample, the 8 corners of a cell, an occupancy bit, and the
//! trilinear density at a chunk-local point (thesis Alg. 3).
//!
//! Twins: `shaders/wgsl/sample.wgsl`, `shaders/cl/sample.cl`. Deviation: the kernels read page
//! `rec.sample_page` from one of `MAX_SAMPLE_PAGES` bindings; the reference indexes a slice of pages.

use glam::Vec3;

use crate::layout::*;

use super::SceneView;

/// Decodes sample `i` of the chunk `rec` (index `x + s·(y + s·z)`).
#[inline]
pub fn decode_sample(view: &SceneView, rec: &ChunkRecord, precision: u32, i: u32) -> f32 {
    let page = view.pages[rec.sample_page as usize];
    let base = rec.sample_offset as usize;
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

/// The 8 corners of cell `c`; corner `k` sits at offset `(k & 1, (k >> 1) & 1, k >> 2)`.
#[inline]
pub fn load_corners(
    view: &SceneView,
    rec: &ChunkRecord,
    n: u32,
    precision: u32,
    c: [u32; 3],
) -> [f32; 8] {
    let s = n + 1;
    let base = c[0] + s * (c[1] + s * c[2]);
    let mut out = [0.0; 8];
    for k in 0..8u32 {
        let i = base + (k & 1) + s * ((k >> 1) & 1) + s * s * (k >> 2);
        out[k as usize] = decode_sample(view, rec, precision, i);
    }
    out
}

/// Occupancy bit of cell `c` (layout: `occupancy.rs`).
#[inline]
pub fn occupancy_bit(view: &SceneView, rec: &ChunkRecord, n: u32, c: [u32; 3]) -> bool {
    let i = crate::occupancy::bit_index(n, c[0], c[1], c[2]);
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
