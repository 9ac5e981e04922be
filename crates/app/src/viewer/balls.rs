//! The viewer's ball demo (issue 16, key B or the panel): a few hundred balls rolling down the
//! terrain, simulated by `terrain_core::query::BallSim` (one batched sphere cast per ball and fixed
//! step, on the active backend) and drawn as an egui overlay whose occlusion is decided by a batched
//! any-hit ray query from the camera to every ball.
//!
//! Design: the simulation runs in the frame of the view it started from (`frame`: its origin is
//! the balls' origin, its grid and traversal settings the queries'), with the generic kernel of the
//! world's precision, so the view's own feature toggles never change it. Steps are fixed
//! (`STEP` seconds, at most `MAX_STEPS` per drawn frame); a ball that falls out of the world comes
//! back at the top.

use terrain_core::backend::{Backend, BackendError};
use terrain_core::layout::{FrameUniform, QueryIn, QUERY_HIT};
use terrain_core::query::{BallSim, QueryRng};
use terrain_core::KernelConfig;

/// Seconds per simulation step (120 Hz).
pub const STEP: f32 = 1.0 / 120.0;
/// Most steps per drawn frame (a slow frame slows the balls down instead of piling up steps).
pub const MAX_STEPS: u32 = 4;
/// Balls of the demo.
pub const COUNT: usize = 300;

pub struct BallDemo {
    pub sim: BallSim,
    frame: FrameUniform,
    kernel: KernelConfig,
    /// Per ball: seen from the camera by the last occlusion query.
    visible: Vec<bool>,
    accum: f32,
    rng: QueryRng,
    /// Kernel ms of the last simulation step and occlusion query, and the last step's contacts.
    pub step_ms: Option<f64>,
    pub occlusion_ms: Option<f64>,
    pub contacts: usize,
    /// Steps simulated so far.
    pub steps: u64,
}

impl BallDemo {
    /// `COUNT` balls at rest near the top of the world of `view`.
    pub fn new(view: &FrameUniform, kernel: KernelConfig) -> BallDemo {
        let (_, hi) = terrain_core::reference::traverse::world_box(view);
        let sim = BallSim::scatter(view, COUNT, 1.0, hi.y - 2.0, 0x16);
        BallDemo {
            visible: vec![true; sim.balls.len()],
            sim,
            frame: *view,
            kernel,
            accum: 0.0,
            rng: QueryRng(0xBA11),
            step_ms: None,
            occlusion_ms: None,
            contacts: 0,
            steps: 0,
        }
    }

    /// The offset from the simulation's frame to `view`'s (both relative to integer origins).
    fn offset(&self, view: &FrameUniform) -> [f32; 3] {
        [0, 1, 2].map(|i| (self.frame.frame_origin[i] - view.frame_origin[i]) as f32)
    }

    /// Advances the simulation by `dt` seconds of fixed steps and queries which balls the camera
    /// of `view` sees.
    pub fn update(
        &mut self,
        be: &mut dyn Backend,
        view: &FrameUniform,
        dt: f32,
    ) -> Result<(), BackendError> {
        self.accum = (self.accum + dt).min(STEP * MAX_STEPS as f32);
        let (lo, hi) = terrain_core::reference::traverse::world_box(&self.frame);
        while self.accum >= STEP {
            self.accum -= STEP;
            let step = self.sim.step(be, &self.frame, self.kernel, STEP)?;
            self.step_ms = step.gpu_ms;
            self.contacts = step.results.iter().filter(|o| o.hit == QUERY_HIT).count();
            self.steps += 1;
            for b in &mut self.sim.balls {
                let p = b.pos;
                if p[0] < lo.x || p[0] > hi.x || p[2] < lo.z || p[2] > hi.z || p[1] < lo.y - 4.0 {
                    b.pos = [
                        self.rng.range(lo.x + 2.0, hi.x - 2.0),
                        hi.y - 2.0,
                        self.rng.range(lo.z + 2.0, hi.z - 2.0),
                    ];
                    b.vel = [0.0; 3];
                }
            }
        }
        // Occlusion: an any-hit ray from the camera to each ball's near side.
        let off = self.offset(view);
        let cam = [
            view.cam_pos[0] - off[0],
            view.cam_pos[1] - off[1],
            view.cam_pos[2] - off[2],
        ];
        let rays: Vec<QueryIn> = self
            .sim
            .balls
            .iter()
            .map(|b| {
                let d = glam::Vec3::from(b.pos) - glam::Vec3::from(cam);
                let len = d.length();
                let dir = if len > 1e-3 { d / len } else { glam::Vec3::Y };
                QueryIn::ray(cam, dir.into(), (len - b.radius).max(0.0), true)
            })
            .collect();
        let r = be.query(&self.frame, self.kernel, &rays)?;
        self.occlusion_ms = r.gpu_ms;
        self.visible = r.results.iter().map(|o| o.hit != QUERY_HIT).collect();
        Ok(())
    }

    /// A line for the log: steps, contacts, mean height (world voxels) and balls seen.
    pub fn summary(&self) -> String {
        let n = self.sim.balls.len().max(1) as f32;
        let y: f32 = self.sim.balls.iter().map(|b| b.pos[1]).sum::<f32>() / n
            + self.frame.frame_origin[1] as f32;
        let seen = self.visible.iter().filter(|v| **v).count();
        format!(
            "{} steps, {} of {} in contact, mean height {y:.1}, {seen} seen from the camera",
            self.steps,
            self.contacts,
            self.sim.balls.len()
        )
    }

    /// Draws the visible balls over the frame (`view`'s camera; `size`: the window in points),
    /// inside `clip`.
    pub fn draw(
        &self,
        ctx: &egui::Context,
        view: &FrameUniform,
        size: egui::Vec2,
        clip: egui::Rect,
    ) {
        use glam::Vec3;
        let painter = ctx
            .layer_painter(egui::LayerId::new(
                egui::Order::Background,
                egui::Id::unique("isoterra balls"),
            ))
            .with_clip_rect(clip);
        let off = Vec3::from(self.offset(view));
        let v3 = |a: [f32; 4]| Vec3::new(a[0], a[1], a[2]);
        let (cam, fwd, right, up) = (
            v3(view.cam_pos),
            v3(view.cam_forward),
            v3(view.cam_right),
            v3(view.cam_up),
        );
        let (r2, u2) = (right.length_squared(), up.length_squared());
        for (b, &seen) in self.sim.balls.iter().zip(&self.visible) {
            if !seen {
                continue;
            }
            let p = Vec3::from(b.pos) + off - cam;
            let z = p.dot(fwd);
            if z <= 0.1 {
                continue;
            }
            let u = p.dot(right) / (r2 * z);
            let v = p.dot(up) / (u2 * z);
            if u.abs() > 1.2 || v.abs() > 1.2 {
                continue;
            }
            let centre = egui::pos2((u + 1.0) * 0.5 * size.x, (1.0 - v) * 0.5 * size.y);
            let radius = (b.radius / (z * u2.sqrt()) * 0.5 * size.y).max(1.5);
            let speed = Vec3::from(b.vel).length();
            let t = (speed / 60.0).min(1.0);
            let colour = egui::Color32::from_rgb(
                (230.0 * t + 40.0) as u8,
                (80.0 + 60.0 * (1.0 - t)) as u8,
                (220.0 * (1.0 - t) + 30.0) as u8,
            );
            painter.circle(
                centre,
                radius,
                colour,
                egui::Stroke::new(1.0, egui::Color32::from_black_alpha(160)),
            );
        }
    }
}
