//! The traversal kernel's entry: one invocation per pixel (`render_pixel`), and the CPU loop that
//! calls it for every pixel (rayon over rows) — the GPU dispatch, in Rust.
//!
//! Twins: `shaders/wgsl/render.wgsl` (`@compute fn render`), `shaders/cl/render.cl`
//! (`__kernel void render`).

use rayon::prelude::*;

use crate::layout::*;

use super::raygen::{pixel_seed, primary_ray};
use super::shade::{first_hits, pack_rgba8, shade_primary, RayCounts};
use super::SceneView;

pub fn render_pixel(f: &FrameUniform, view: &SceneView, px: u32, py: u32) -> PixelOut {
    let seed = pixel_seed(f, px, py);
    let ray = primary_ray(f, px, py);
    let mut counts = RayCounts::default();
    let fh = first_hits(f, view, &ray, &mut counts);
    let (hit, steps) = (fh.hit, fh.steps);
    let color = shade_primary(f, view, &ray, &fh, seed, &mut counts);
    let secondary = PixelOut {
        shadow_steps: counts.shadow_steps,
        reflect_steps: counts.reflect_steps,
        secondary_rays: counts.shadow_rays | counts.reflect_rays << 16,
        ..Default::default()
    };
    match hit {
        Some(h) => PixelOut {
            color: pack_rgba8(color),
            dist: h.t,
            chunk: h.slot,
            voxel: h.cell[0] + f.chunk_size * (h.cell[1] + f.chunk_size * h.cell[2]),
            steps,
            ..secondary
        },
        None => PixelOut {
            color: pack_rgba8(color),
            dist: MISS_DISTANCE,
            chunk: NO_HIT,
            voxel: NO_HIT,
            steps,
            ..secondary
        },
    }
}

/// Renders every pixel of the frame, row-major.
pub fn render_frame(f: &FrameUniform, view: &SceneView) -> Vec<PixelOut> {
    let w = f.width as usize;
    let mut out = vec![PixelOut::default(); w * f.height as usize];
    out.par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            for (x, px) in row.iter_mut().enumerate() {
                *px = render_pixel(f, view, x as u32, y as u32);
            }
        });
    out
}

/// What a `DISPLAY` kernel stores for a frame: `width * height` RGBA8 colours, then the hit
/// distances as f32 bits (`MISS_DISTANCE` for a miss), from the same `render_pixel`.
pub fn display_words(pixels: &[PixelOut]) -> Vec<u32> {
    let mut out: Vec<u32> = pixels.iter().map(|p| p.color).collect();
    out.extend(pixels.iter().map(|p| p.dist.to_bits()));
    out
}
