//! Primary rays: one per pixel centre, pixel (0, 0) at the top left. Frames after the first of a
//! progressive sequence (`frame_index > 0`) move the ray to a point of the pixel drawn from the
//! pixel's sample sequence, so that the accumulated image is antialiased; frame 0 (every test and
//! tool frame) is the centre.
//!
//! Twins: `shaders/wgsl/raygen.wgsl`, `shaders/cl/raygen.cl`.

use glam::Vec3;

use crate::layout::{FrameUniform, MAX_AO_RAYS};

use super::traverse::Ray;
use crate::reference::generate::{hash3, hash_u32};

#[inline]
pub fn v3(a: [f32; 4]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

/// `v / |v|` spelled out the same way in every language (no `normalize` builtins, whose precision
/// differs between backends).
#[inline]
pub fn normalize3(v: Vec3) -> Vec3 {
    v * (1.0 / v.dot(v).sqrt())
}

/// The seed of pixel `(px, py)`'s sample sequence in frame `f.frame_index`.
pub fn pixel_seed(f: &FrameUniform, px: u32, py: u32) -> u32 {
    hash3(px as i32, py as i32, f.frame_index as i32, 0x5EED)
}

/// Sample `k` of a pixel's sequence: two uniforms in [0, 1) of 24 bits each (exact in every twin).
/// AO rays use `k < MAX_AO_RAYS`; the sun sample of the primary hit `MAX_AO_RAYS`, that of a
/// reflected hit `MAX_AO_RAYS + 1`; the sub-pixel offset of a progressive frame `MAX_AO_RAYS + 2`.
pub fn sample2(seed: u32, k: u32) -> (f32, f32) {
    let a = hash_u32(seed ^ k.wrapping_mul(0x9E37_79B9));
    let b = hash_u32(a ^ 0x68E3_1DA4);
    (
        (a >> 8) as f32 * (1.0 / 16_777_216.0),
        (b >> 8) as f32 * (1.0 / 16_777_216.0),
    )
}

pub fn primary_ray(f: &FrameUniform, px: u32, py: u32) -> Ray {
    let (jx, jy) = if f.frame_index > 0 {
        sample2(pixel_seed(f, px, py), MAX_AO_RAYS + 2)
    } else {
        (0.5, 0.5)
    };
    let u = (2.0 * (px as f32 + jx)) / f.width as f32 - 1.0;
    let v = 1.0 - (2.0 * (py as f32 + jy)) / f.height as f32;
    let d = v3(f.cam_forward) + v3(f.cam_right) * u + v3(f.cam_up) * v;
    Ray {
        o: v3(f.cam_pos),
        d: normalize3(d),
    }
}
