//! The camera (glam), frame origin rebasing, frustum culling of chunk boxes and front-to-back order.
//!
//! Position is f64 world voxels; the frame origin is its floor, and everything the kernels see is
//! relative to it (f32 stays precise at any distance from the world origin). Yaw 0 looks along +z,
//! positive pitch looks up; right = forward × world-up.
//!
//! Culling is host-side: the traversal's chunk DDA never enters a chunk outside the frustum, so the
//! visible list decides what must be resident, the order in which to stream it, and statistics.

use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

use crate::world::ChunkCoord;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub position: [f64; 3],
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub fov_y_deg: f64,
}

impl Camera {
    /// Unit forward, right and up vectors.
    pub fn basis(&self) -> (DVec3, DVec3, DVec3) {
        let (y, p) = (
            self.yaw_deg.to_radians(),
            self.pitch_deg.clamp(-89.9, 89.9).to_radians(),
        );
        let f = DVec3::new(y.sin() * p.cos(), p.sin(), y.cos() * p.cos());
        let r = f.cross(DVec3::Y).normalize();
        let u = r.cross(f);
        (f, r, u)
    }

    /// Yaw/pitch looking from the position to `target`.
    pub fn look_at(&mut self, target: [f64; 3]) {
        let d = DVec3::from(target) - DVec3::from(self.position);
        if d.length_squared() > 0.0 {
            self.yaw_deg = d.x.atan2(d.z).to_degrees();
            self.pitch_deg = (d.y / d.length()).asin().to_degrees();
        }
    }

    pub fn frame_origin(&self) -> [i32; 3] {
        [
            self.position[0].floor() as i32,
            self.position[1].floor() as i32,
            self.position[2].floor() as i32,
        ]
    }

    /// Position relative to the frame origin.
    pub fn relative_position(&self) -> Vec3 {
        let o = self.frame_origin();
        Vec3::new(
            (self.position[0] - o[0] as f64) as f32,
            (self.position[1] - o[1] as f64) as f32,
            (self.position[2] - o[2] as f64) as f32,
        )
    }

    /// The frustum for an image of this aspect ratio (width / height).
    pub fn frustum(&self, aspect: f64) -> Frustum {
        let (f, r, u) = self.basis();
        let ty = (self.fov_y_deg.to_radians() * 0.5).tan();
        let tx = ty * aspect;
        // Side planes through the eye and one frustum edge; each normal is turned to face the view
        // direction (inward), which avoids any reasoning about handedness.
        let inward = |n: DVec3| {
            let n = n.normalize();
            if n.dot(f) < 0.0 {
                -n
            } else {
                n
            }
        };
        let planes = [
            inward((f + r * tx).cross(u)),
            inward((f - r * tx).cross(u)),
            inward((f + u * ty).cross(r)),
            inward((f - u * ty).cross(r)),
            f,
        ];
        Frustum {
            eye: DVec3::from(self.position),
            planes,
        }
    }
}

/// Four side planes and the near plane, all through the eye, with inward normals.
#[derive(Clone, Copy, Debug)]
pub struct Frustum {
    pub eye: DVec3,
    pub planes: [DVec3; 5],
}

impl Frustum {
    /// Conservative box test: `false` only if the box lies entirely outside one plane.
    pub fn intersects_box(&self, lo: DVec3, hi: DVec3) -> bool {
        self.planes.iter().all(|n| {
            // The box corner farthest along n.
            let p = DVec3::new(
                if n.x >= 0.0 { hi.x } else { lo.x },
                if n.y >= 0.0 { hi.y } else { lo.y },
                if n.z >= 0.0 { hi.z } else { lo.z },
            );
            n.dot(p - self.eye) >= 0.0
        })
    }
}

/// A chunk that survived culling, with the distance of its centre to the eye.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibleChunk {
    pub coord: ChunkCoord,
    pub distance: f64,
}

/// Chunks whose box (`n` wide, `height` high) meets the frustum, sorted front to back by the
/// distance of their centres (ties by coordinate, so the order is deterministic).
pub fn visible_chunks(
    frustum: &Frustum,
    chunks: impl IntoIterator<Item = ChunkCoord>,
    n: u32,
    height: u32,
) -> Vec<VisibleChunk> {
    let nf = n as f64;
    let mut v: Vec<VisibleChunk> = chunks
        .into_iter()
        .filter_map(|c| {
            let lo = DVec3::new(c.x as f64 * nf, 0.0, c.z as f64 * nf);
            let hi = lo + DVec3::new(nf, height as f64, nf);
            frustum.intersects_box(lo, hi).then(|| VisibleChunk {
                coord: c,
                distance: ((lo + hi) * 0.5 - frustum.eye).length(),
            })
        })
        .collect();
    v.sort_by(|a, b| {
        a.distance
            .total_cmp(&b.distance)
            .then(a.coord.cmp(&b.coord))
    });
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_is_orthonormal_and_right_handed() {
        let c = Camera {
            position: [0.0; 3],
            yaw_deg: 30.0,
            pitch_deg: -20.0,
            fov_y_deg: 60.0,
        };
        let (f, r, u) = c.basis();
        assert!((f.length() - 1.0).abs() < 1e-12 && (r.length() - 1.0).abs() < 1e-12);
        assert!(f.dot(r).abs() < 1e-12 && f.dot(u).abs() < 1e-12);
        assert!(u.y > 0.0);
        let c0 = Camera {
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            ..c
        };
        let (f0, r0, _) = c0.basis();
        assert!((f0 - DVec3::Z).length() < 1e-12);
        assert!((r0 - DVec3::NEG_X).length() < 1e-12);
    }

    #[test]
    fn culling_keeps_front_drops_behind() {
        let c = Camera {
            position: [0.5, 10.0, 0.5],
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            fov_y_deg: 60.0,
        };
        let fr = c.frustum(1.0);
        let v = visible_chunks(
            &fr,
            [
                ChunkCoord { x: 0, z: 2 },
                ChunkCoord { x: 0, z: -3 },
                ChunkCoord { x: 0, z: 1 },
            ],
            16,
            16,
        );
        let coords: Vec<_> = v.iter().map(|c| c.coord).collect();
        assert_eq!(
            coords,
            vec![ChunkCoord { x: 0, z: 1 }, ChunkCoord { x: 0, z: 2 }]
        );
        // The chunk the camera stands in is always visible.
        assert_eq!(
            visible_chunks(&fr, [ChunkCoord { x: 0, z: 0 }], 16, 16).len(),
            1
        );
    }
}
