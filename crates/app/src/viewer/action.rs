//! What the viewer does on request, as one type. The panel returns actions (`panel`), keys map
//! to actions ([`for_key`]), `--script` lines parse into them (`script`), and [`State::apply`]
//! executes every one of them, so a button, its key and its script line run the same code.
//!
//! Continuous input stays outside: held movement keys, mouse look and the wheel are read by `fly`
//! and walk mode every frame. A script holds a movement key through [`Action::Hold`].

use std::path::PathBuf;

use glam::DVec3;
use terrain_core::generator::GeneratorParams;
use terrain_core::scene::{RenderSpec, Scene};
use winit::keyboard::KeyCode;

use super::document::Document;
use super::State;
use crate::backends::BackendKind;
use crate::edit_glue::BrushKind;

/// Where the panel's save and load buttons and Ctrl+S keep the world.
pub const WORLD_FILE: &str = "world.isoterra";

#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Jump to a preset's camera (the panel's camera buttons, script `preset`).
    Preset(String),
    /// Absolute camera: position (world voxels), yaw and pitch (degrees).
    Camera([f64; 3], f64, f64),
    /// Relative move in voxels along the camera's forward, right and up axes.
    Move(f64, f64, f64),
    /// Turn by yaw and pitch degrees.
    Look(f64, f64),
    /// Vertical field of view in degrees (the panel's slider).
    Fov(f64),
    /// Live backend switch.
    Backend(BackendKind),
    /// The brush's kind, radius and strength (the panel's brush section, script `brush`).
    Brush(BrushKind, f32, f32),
    /// Apply the brush where the terrain under this window pixel is hit (the left button).
    Click(f64, f64),
    /// Sweep the brush along a line between two world positions (voxels): a tunnel, a wall.
    Stroke([f64; 3], [f64; 3]),
    Undo,
    Redo,
    /// Save the next rendered frame.
    Screenshot(PathBuf),
    /// Save the world (the panel's button and Ctrl+S: [`WORLD_FILE`]).
    Save(PathBuf),
    /// Open a file as if it had been dropped on the window (the panel's load button:
    /// [`WORLD_FILE`]): `viewer: opened ...` or the panel's error line, also printed as
    /// `viewer: open failed: ...`.
    Open(PathBuf),
    /// Make the world again from the scene's recipe.
    Regenerate,
    /// The recipe's seed, chunk counts and generator parameters (used by the next regenerate).
    Seed(u64),
    Chunks([u32; 2]),
    Generator(Option<GeneratorParams>),
    /// The iso level of the surface (applies to the world on every backend).
    Iso(f32),
    /// The render settings: intersection method, features, sun, water (the panel edits a copy).
    Render(Box<RenderSpec>),
    /// Specialised kernels (the scene's features compiled in) or the generic kernel.
    Specialised(bool),
    RenderScale(f32),
    /// The CPU backend's extra render scale.
    CpuScale(f32),
    /// Progressive AO / soft shadows while the view rests.
    Progressive(bool),
    /// Accumulate jittered frames for antialiasing while the view rests.
    Antialias(bool),
    /// Print the process's resident memory (for leak checks).
    Memory,
    /// Print what the active backend read back for the last frame: `viewer: read-back N bytes ...`.
    ReadBack,
    /// Count the steps per ray of the view (one full frame read back): `viewer: steps/ray ...`.
    Steps,
    /// Walk mode on/off (the `G` key): `viewer: walk mode on at ...` / `off, walker at ...`.
    Walk,
    /// Print where the walker is: `viewer: walker at X Y Z (on ground|in the air)`.
    Walker,
    /// Hold a movement key (as if pressed) for this many seconds of frame time: flies, or walks in
    /// walk mode (`fly::Fly::hold`).
    Hold(KeyCode, f64),
    /// The ball demo on/off (the `B` key): `viewer: balls on (...)` / `viewer: balls off`.
    Balls,
    /// The key-help overlay on/off (`F1` / `?`).
    Help,
    /// The key-help overlay closed (`Esc`, its close button).
    CloseHelp,
    /// The side panel shown/hidden (`Tab`).
    Panel,
    /// The side panel shown or hidden (its buttons, dragging its edge).
    ShowPanel(bool),
    /// Ask for a new window size (as a user dragging its border).
    Resize(u32, u32),
    Quit,
}

/// The movement keys a script can hold, by the names `hold` takes.
pub const HOLD_KEYS: [(&str, KeyCode); 8] = [
    ("w", KeyCode::KeyW),
    ("a", KeyCode::KeyA),
    ("s", KeyCode::KeyS),
    ("d", KeyCode::KeyD),
    ("q", KeyCode::KeyQ),
    ("e", KeyCode::KeyE),
    ("space", KeyCode::Space),
    ("shift", KeyCode::ShiftLeft),
];

/// The action of a key pressed once (not a held movement key), with Ctrl held or not.
pub fn for_key(code: KeyCode, ctrl: bool) -> Option<Action> {
    Some(match code {
        KeyCode::KeyG => Action::Walk,
        KeyCode::KeyB => Action::Balls,
        KeyCode::F1 => Action::Help,
        KeyCode::Escape => Action::CloseHelp,
        KeyCode::Tab => Action::Panel,
        KeyCode::KeyS if ctrl => Action::Save(WORLD_FILE.into()),
        _ => return None,
    })
}

impl State {
    /// Executes one action, whoever asked for it (panel, key, mouse, script). Failures go to the
    /// status line; none stops the viewer.
    pub(super) fn apply(&mut self, action: Action) {
        match action {
            Action::Preset(name) => match Scene::preset(&name) {
                Some(mut s) => {
                    s.world = self.scene.world.clone();
                    self.camera = s.camera_for(&self.doc);
                }
                None => self.status = format!("unknown preset {name}"),
            },
            Action::Camera(p, yaw, pitch) => {
                self.camera.position = p;
                self.camera.yaw_deg = yaw;
                self.camera.pitch_deg = pitch;
            }
            Action::Move(f, r, u) => {
                let (fw, rt, up) = self.camera.basis();
                self.camera.position =
                    (DVec3::from(self.camera.position) + fw * f + rt * r + up * u).into();
            }
            Action::Look(dy, dp) => {
                self.camera.yaw_deg += dy;
                self.camera.pitch_deg = (self.camera.pitch_deg + dp).clamp(-89.0, 89.0);
            }
            Action::Fov(f) => self.camera.fov_y_deg = f.clamp(5.0, 150.0),
            Action::Backend(b) => {
                if let Err(e) = self.activate(b) {
                    self.status = format!("backend {b}: {e}");
                    log::info!("viewer: {}", self.status);
                }
            }
            Action::Brush(kind, radius, strength) => {
                self.brush.kind = kind;
                self.brush.radius = radius;
                self.brush.strength = strength;
            }
            Action::Click(x, y) => self.click(x, y),
            // A line of no length is a sphere (the kernel sweeps a segment of some length).
            Action::Stroke(from, to) => {
                self.brush_stroke(DVec3::from(from), (from != to).then_some(to))
            }
            Action::Undo => self.undo_redo(false),
            Action::Redo => self.undo_redo(true),
            Action::Screenshot(p) => self.screenshot = Some(p),
            Action::Save(p) => self.save_world(&p),
            Action::Open(p) => self.open_file(&p),
            Action::Regenerate => match Document::generated(&self.scene) {
                Ok(d) => self.replace_document(d),
                Err(e) => self.status = format!("regenerate: {e}"),
            },
            Action::Seed(seed) => self.scene.world.seed = seed,
            Action::Chunks(c) => self.scene.world.chunks = c,
            Action::Generator(g) => self.scene.world.generator = g,
            Action::Iso(iso) => {
                self.scene.world.iso = iso;
                match self.doc.set_iso(iso) {
                    Ok(()) => {
                        if let Err(e) = self.sync_active() {
                            self.status = format!("upload failed: {e}");
                        }
                    }
                    Err(e) => self.status = format!("iso: {e}"),
                }
            }
            Action::Render(r) => self.scene.render = *r,
            Action::Specialised(on) => self.specialised = on,
            Action::RenderScale(k) => self.render_scale = k.clamp(0.1, 1.0),
            Action::CpuScale(k) => self.cpu_scale = k.clamp(0.1, 1.0),
            Action::Progressive(on) => self.refinement.progressive = on,
            Action::Antialias(on) => self.refinement.antialias = on,
            Action::Memory => log_memory(),
            Action::ReadBack => log::info!(
                "viewer: read-back {} bytes last frame, {} bytes total ({}); uploaded {} bytes",
                self.stats.read_back,
                self.backends.active().bytes_read_back(),
                self.backends.active,
                self.stats.uploaded
            ),
            Action::Steps => self.measure_steps(),
            Action::Walk => self.toggle_walk(),
            Action::Walker => match &self.walker {
                Some(w) => log::info!(
                    "viewer: walker at {:.2} {:.2} {:.2} ({})",
                    w.position.x,
                    w.position.y,
                    w.position.z,
                    if w.on_ground {
                        "on ground"
                    } else {
                        "in the air"
                    }
                ),
                None => log::info!("viewer: walker none (walk mode is off)"),
            },
            Action::Hold(key, secs) => self.fly.hold(key, secs),
            Action::Balls => self.toggle_balls(),
            Action::Help => self.chrome.help = !self.chrome.help,
            Action::CloseHelp => self.chrome.help = false,
            Action::Panel => self.chrome.panel_open = !self.chrome.panel_open,
            Action::ShowPanel(open) => self.chrome.panel_open = open,
            Action::Resize(w, h) => {
                if let Some(size) = self
                    .p
                    .window
                    .request_inner_size(winit::dpi::PhysicalSize::new(w, h))
                {
                    self.p.resize(size.width, size.height);
                }
            }
            Action::Quit => self.quit = true,
        }
    }
}

/// `viewer: rss N KiB` from `/proc/self/status` (`viewer: rss unknown` elsewhere).
fn log_memory() {
    let rss = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|t| {
            t.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        });
    match rss {
        Some(k) => log::info!("viewer: rss {k} KiB"),
        None => log::info!("viewer: rss unknown"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_script_lines_are_the_same_actions() {
        let script = super::super::script::parse(
            "0 walk\n0 balls\n0 help\n0 panel\n0 save world.isoterra\n",
        )
        .unwrap();
        let keys = [
            for_key(KeyCode::KeyG, false),
            for_key(KeyCode::KeyB, false),
            for_key(KeyCode::F1, false),
            for_key(KeyCode::Tab, false),
            for_key(KeyCode::KeyS, true),
        ];
        for (step, key) in script.iter().zip(keys) {
            assert_eq!(Some(&step.action), key.as_ref(), "line {}", step.line);
        }
        assert_eq!(for_key(KeyCode::Escape, false), Some(Action::CloseHelp));
        // Movement keys are held, not actions; S without Ctrl walks back.
        for k in [KeyCode::KeyW, KeyCode::KeyS, KeyCode::Space] {
            assert_eq!(for_key(k, false), None, "{k:?}");
        }
    }
}
