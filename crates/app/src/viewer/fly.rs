//! Fly camera: WASD to move, Q/E down/up, mouse look while the right button is held; the wheel
//! scales the speed and Shift multiplies it by 4. A script holds keys as a hand would
//! ([`Fly::hold`]): they are in `keys` until their time is up, for flying and walking alike.

use std::collections::HashSet;

use glam::DVec3;
use terrain_core::camera::Camera;
use winit::keyboard::KeyCode;

#[derive(Debug)]
pub struct Fly {
    pub keys: HashSet<KeyCode>,
    pub looking: bool,
    /// Voxels per second.
    pub speed: f64,
    /// Keys held by the script, and for how many more seconds.
    held: Vec<(KeyCode, f64)>,
}

impl Fly {
    pub fn new(world_extent: f64) -> Fly {
        Fly {
            keys: HashSet::new(),
            looking: false,
            speed: (world_extent / 8.0).max(8.0),
            held: Vec::new(),
        }
    }

    /// Holds `key` down for `secs` seconds of frame time (a later hold of the same key replaces
    /// the earlier one). Counted in the frames' time steps, as the camera and the walker move, so
    /// a held key moves them as far on a slow machine as on a fast one.
    pub fn hold(&mut self, key: KeyCode, secs: f64) {
        self.held.retain(|(k, _)| *k != key);
        self.held.push((key, secs));
        self.keys.insert(key);
    }

    /// After a frame that moved by `dt` seconds: releases the held keys whose time is up.
    pub fn advance_held(&mut self, dt: f64) {
        let keys = &mut self.keys;
        self.held.retain_mut(|(k, left)| {
            *left -= dt;
            if *left > 0.0 {
                return true;
            }
            keys.remove(k);
            false
        });
    }

    /// A key is held by [`Fly::hold`].
    pub fn holding(&self) -> bool {
        !self.held.is_empty()
    }

    pub fn wheel(&mut self, notches: f64) {
        self.speed = (self.speed * 1.25f64.powf(notches)).clamp(0.5, 1.0e5);
    }

    pub fn look(cam: &mut Camera, dx: f64, dy: f64) {
        cam.yaw_deg -= dx * 0.15;
        cam.pitch_deg = (cam.pitch_deg - dy * 0.15).clamp(-89.0, 89.0);
    }

    /// Advances the camera by `dt` seconds of the held keys.
    pub fn update(&self, cam: &mut Camera, dt: f64) {
        let (f, r, _) = cam.basis();
        let mut v = DVec3::ZERO;
        let k = |c| self.keys.contains(&c);
        if k(KeyCode::KeyW) {
            v += f;
        }
        if k(KeyCode::KeyS) {
            v -= f;
        }
        if k(KeyCode::KeyD) {
            v += r;
        }
        if k(KeyCode::KeyA) {
            v -= r;
        }
        if k(KeyCode::KeyE) {
            v += DVec3::Y;
        }
        if k(KeyCode::KeyQ) {
            v -= DVec3::Y;
        }
        if v == DVec3::ZERO {
            return;
        }
        let boost = if k(KeyCode::ShiftLeft) || k(KeyCode::ShiftRight) {
            4.0
        } else {
            1.0
        };
        let step = v.normalize() * self.speed * boost * dt;
        cam.position = (DVec3::from(cam.position) + step).into();
    }
}
