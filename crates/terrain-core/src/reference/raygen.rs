//! Primary rays: one per pixel centre, pixel (0, 0) at the top left.
//!
//! Twins: `shaders/wgsl/raygen.wgsl`, `shaders/cl/raygen.cl`.

use glam::Vec3;

use crate::layout::FrameUniform;

use super::traverse::Ray;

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

pub fn primary_ray(f: &FrameUniform, px: u32, py: u32) -> Ray {
    let u = (2.0 * (px as f32 + 0.5)) / f.width as f32 - 1.0;
    let v = 1.0 - (2.0 * (py as f32 + 0.5)) / f.height as f32;
    let d = v3(f.cam_forward) + v3(f.cam_right) * u + v3(f.cam_up) * v;
    Ray {
        o: v3(f.cam_pos),
        d: normalize3(d),
    }
}
