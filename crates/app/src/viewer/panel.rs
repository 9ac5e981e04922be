//! The side panel and the key-help overlay. The panel reads the viewer's state and returns the
//! [`Action`]s its widgets asked for; `State::apply` executes them after the panel is drawn, the
//! same way as a key or a script line. A widget edits a copy of the value it shows, and a change
//! becomes one action. The panel keeps no state of its own; [`Chrome`], defined here, holds the
//! viewer's switches for the panel and the key help (and whether the help was drawn last frame).

use std::collections::VecDeque;
use std::path::PathBuf;

use terrain_core::layout::MAX_AO_RAYS;
use terrain_core::scene::{RenderSpec, PRESETS};
use terrain_core::{Feature, Method};

use super::action::{Action, WORLD_FILE};
use super::{balls, State};
use crate::backends::BackendKind;
use crate::edit_glue::BrushKind;

impl State {
    /// Draws the panel (or, hidden, the button that shows it) and returns what its widgets asked
    /// for, in the order they were used.
    pub(super) fn panel(&self, ui: &mut egui::Ui) -> Vec<Action> {
        let mut out = Vec::new();
        let mut open = self.chrome.panel_open;
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(300.0)
            .min_size(180.0)
            // A small window keeps most of its view: the panel takes at most 60 % of it (it
            // scrolls, so nothing below becomes unreachable).
            .max_size((ui.available_width() * 0.6).max(200.0))
            .show_collapsible(ui, &mut open, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    self.header(ui, &mut out);
                    self.frame_stats(ui, &mut out);
                    self.demos(ui, &mut out);
                    ui.separator();
                    self.backend_section(ui, &mut out);
                    ui.separator();
                    self.camera_section(ui, &mut out);
                    ui.separator();
                    self.render_sections(ui, &mut out);
                    ui.separator();
                    self.world_section(ui, &mut out);
                    ui.separator();
                    self.brush_section(ui, &mut out);
                    ui.separator();
                    self.file_buttons(ui, &mut out);
                });
            });
        // Dragging the panel's edge shut (the hide button's action comes later and wins).
        if open != self.chrome.panel_open {
            out.insert(0, Action::ShowPanel(open));
        }
        if !self.chrome.panel_open {
            self.show_panel_button(ui, &mut out);
        }
        out
    }

    /// The heading with the help and hide buttons, and the last message (a failed open, a save, a
    /// brush hit) at the top, where a scrolled panel still shows it.
    fn header(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        ui.horizontal(|ui| {
            ui.heading("isoterra");
            if ui.small_button("keys (F1)").clicked() {
                out.push(Action::Help);
            }
            if ui
                .small_button("hide (Tab)")
                .on_hover_text("Hide this panel; Tab or the button at the top left shows it again")
                .clicked()
            {
                out.push(Action::ShowPanel(false));
            }
        });
        if !self.status.is_empty() {
            let failed = self.status.contains("failed") || self.status.contains("error");
            let colour = if failed {
                egui::Color32::from_rgb(255, 140, 120)
            } else {
                egui::Color32::from_rgb(170, 220, 170)
            };
            ui.label(egui::RichText::new(&self.status).color(colour));
        }
    }

    /// Frame rate, render time, rays, chunks, device memory, transfers, steps per ray, the graph.
    fn frame_stats(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        let st = &self.stats;
        let mean = if st.frame_ms.is_empty() {
            0.0
        } else {
            st.frame_ms.iter().sum::<f32>() / st.frame_ms.len() as f32
        };
        let (w, h) = self.render_size();
        let fps = if st.frame_ms.is_empty() {
            "– FPS".to_string()
        } else {
            format!("{:.1} FPS ({mean:.1} ms)", 1000.0 / mean.max(1e-3))
        };
        ui.label(format!(
            "{fps}, render {:.1} ms{}",
            st.render_ms,
            st.gpu_ms
                .map(|g| format!(", GPU {g:.2} ms"))
                .unwrap_or_default()
        ));
        let rays_s = (w * h) as f64 / (st.gpu_ms.unwrap_or(st.render_ms).max(1e-3) / 1e3);
        ui.label(format!(
            "{w}×{h}, {:.1} Mrays/s, chunks drawn {} / culled {}",
            rays_s / 1e6,
            st.chunks_drawn,
            st.chunks_total - st.chunks_drawn.min(st.chunks_total)
        ));
        let be = self.backends.active();
        let mem = be
            .gpu_memory_bytes()
            .map(|b| format!("{:.1} MiB", b as f64 / 1048576.0))
            .unwrap_or("n/a".into());
        ui.label(format!("{} — memory {mem}", be.info().device));
        if let Some(vs) = &self.stream {
            let l = &vs.last;
            ui.label(format!(
                "streamed: window radius {}, {} / {} slots, {} chunks still to make, {} made",
                l.radius, l.resident, l.pool, l.missing, vs.made
            ));
        }
        ui.label(format!(
            "read back {} B/frame, uploaded {} B/frame",
            st.read_back, st.uploaded
        ));
        ui.horizontal(|ui| {
            if ui
                .button("Steps/ray")
                .on_hover_text(
                    "Render one full frame of this view and count the traversal \
                     steps (cell visits + brick skips) of every ray",
                )
                .clicked()
            {
                out.push(Action::Steps);
            }
            match &st.steps {
                Some(x) => ui.label(format!(
                    "primary {:.1} (max {}), shadow {:.1}, reflected {:.1}",
                    x.mean, x.max, x.shadow_mean, x.reflect_mean
                )),
                None => ui.label("not measured"),
            };
        });
        frame_graph(ui, &st.frame_ms);
    }

    /// Walk mode and the ball demo.
    fn demos(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        let mut walking = self.walker.is_some();
        if ui
            .checkbox(&mut walking, "Walk mode (G): WASD, Space to jump")
            .changed()
        {
            out.push(Action::Walk);
        }
        let mut rolling = self.balls.is_some();
        if ui
            .checkbox(
                &mut rolling,
                format!("Balls (B): {} by batched sphere casts", balls::COUNT),
            )
            .changed()
        {
            out.push(Action::Balls);
        }
        if let Some(b) = &self.balls {
            let ms = |v: Option<f64>| {
                v.map(|x| format!("{x:.3} ms"))
                    .unwrap_or_else(|| "–".into())
            };
            ui.label(format!(
                "step {} (kernel), occlusion {}, {} in contact",
                ms(b.step_ms),
                ms(b.occlusion_ms),
                b.contacts
            ));
        }
    }

    /// The backend, the kernel kind and the render scales.
    fn backend_section(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        ui.horizontal(|ui| {
            ui.label("Backend");
            for b in BackendKind::ALL {
                if ui
                    .selectable_label(self.backends.active == b, b.name())
                    .clicked()
                    && self.backends.active != b
                {
                    out.push(Action::Backend(b));
                }
            }
        });
        let mut specialised = self.specialised;
        if ui
            .checkbox(&mut specialised, "specialised kernels")
            .changed()
        {
            out.push(Action::Specialised(specialised));
        }
        let mut scale = self.render_scale;
        if ui
            .add(egui::Slider::new(&mut scale, 0.1..=1.0).text("render scale"))
            .changed()
        {
            out.push(Action::RenderScale(scale));
        }
        let mut cpu = self.cpu_scale;
        if ui
            .add(egui::Slider::new(&mut cpu, 0.1..=1.0).text("CPU scale"))
            .changed()
        {
            out.push(Action::CpuScale(cpu));
        }
    }

    /// Camera presets, field of view, fly speed.
    fn camera_section(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        ui.label("Camera");
        ui.horizontal_wrapped(|ui| {
            for name in PRESETS {
                if ui.button(name).clicked() {
                    out.push(Action::Preset(name.into()));
                }
            }
        });
        let mut fov = self.camera.fov_y_deg;
        if ui
            .add(egui::Slider::new(&mut fov, 5.0..=150.0).text("fov"))
            .changed()
        {
            out.push(Action::Fov(fov));
        }
        ui.label(format!(
            "speed {:.0} vox/s (wheel, Shift ×4)",
            self.fly.speed
        ));
    }

    /// The intersection method, the iso level, the features and the lighting: the render settings
    /// are edited as one copy and become one [`Action::Render`].
    fn render_sections(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        let mut r = self.scene.render.clone();
        ui.label("Intersection");
        intersection(ui, &mut r);
        let mut iso = self.doc.desc().iso;
        let resp = ui.add(egui::Slider::new(&mut iso, 0.05..=0.95).text("iso"));
        if resp.drag_stopped() || (resp.changed() && !resp.dragged()) {
            out.push(Action::Iso(iso));
        }
        ui.separator();
        ui.label("Features");
        for f in Feature::ALL {
            let mut on = f.get(&r.features);
            if ui.checkbox(&mut on, format!("{f:?}")).changed() {
                f.set(&mut r.features, on);
            }
        }
        if r.features.lod {
            ui.add(
                egui::Slider::new(&mut r.lod_pixels, 0.25..=8.0)
                    .logarithmic(true)
                    .text("far view: pixels a voxel"),
            )
            .on_hover_text(
                "Far chunks are walked in cells of 2 voxels where a voxel is at most 1/this of a \
                 pixel, of 4 voxels at twice that distance",
            );
        }
        let mut progressive = self.refinement.progressive;
        if ui
            .checkbox(&mut progressive, "Progressive AO / soft shadows")
            .on_hover_text(
                "While the camera and the world rest, frames draw new AO and sun samples and \
                 the picture converges",
            )
            .changed()
        {
            out.push(Action::Progressive(progressive));
        }
        let mut antialias = self.refinement.antialias;
        if ui
            .checkbox(&mut antialias, "Antialias while resting")
            .changed()
        {
            out.push(Action::Antialias(antialias));
        }
        lighting(ui, &mut r, self.scene.world.chunk_size as f32);
        if r != self.scene.render {
            out.push(Action::Render(Box::new(r)));
        }
    }

    /// The recipe of the next regenerate: seed, chunks, generator parameters.
    fn world_section(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        let world = &self.scene.world;
        ui.label("World");
        ui.horizontal(|ui| {
            ui.label("seed");
            let mut seed = world.seed;
            if ui.add(egui::DragValue::new(&mut seed)).changed() {
                out.push(Action::Seed(seed));
            }
        });
        ui.horizontal(|ui| {
            ui.label("chunks");
            let mut c = world.chunks;
            let a = ui.add(egui::DragValue::new(&mut c[0]).range(1..=64));
            let b = ui.add(egui::DragValue::new(&mut c[1]).range(1..=64));
            if a.changed() || b.changed() {
                out.push(Action::Chunks(c));
            }
        });
        if let Some(mut g) = world.generator.clone() {
            let a = ui.add(
                egui::Slider::new(&mut g.ground_level, 0.0..=world.chunk_size as f32)
                    .text("ground level"),
            );
            let b = ui.add(egui::Slider::new(&mut g.cave_depth, 0.0..=3.0).text("cave depth"));
            if a.changed() || b.changed() {
                out.push(Action::Generator(Some(g)));
            }
        } else if ui.button("edit generator parameters").clicked() {
            out.push(Action::Generator(Some(self.scene.generator())));
        }
        if ui.button("regenerate").clicked() {
            out.push(Action::Regenerate);
        }
    }

    /// The brush of the left button: kind, radius, strength.
    fn brush_section(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        let mut b = self.brush;
        ui.label("Brush (left click)");
        ui.horizontal(|ui| {
            for k in BrushKind::ALL {
                ui.radio_value(&mut b.kind, k, k.label());
            }
        });
        ui.add(egui::Slider::new(&mut b.radius, 1.0..=64.0).text("radius"));
        ui.add(egui::Slider::new(&mut b.strength, 0.0..=1.0).text("strength"));
        if b != self.brush {
            out.push(Action::Brush(b.kind, b.radius, b.strength));
        }
    }

    /// Screenshot, save, load, undo, redo.
    fn file_buttons(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        ui.horizontal(|ui| {
            if ui.button("screenshot").clicked() {
                out.push(Action::Screenshot(PathBuf::from(format!(
                    "isoterra-{}.png",
                    self.clock.start.elapsed().as_millis()
                ))));
            }
            if ui
                .button("save world")
                .on_hover_text(format!(
                    "Ctrl+S: writes {WORLD_FILE} in the working directory"
                ))
                .clicked()
            {
                out.push(Action::Save(WORLD_FILE.into()));
            }
            if ui
                .button("load world")
                .on_hover_text(format!("Opens {WORLD_FILE} from the working directory"))
                .clicked()
            {
                out.push(Action::Open(WORLD_FILE.into()));
            }
            if ui.button("undo").clicked() {
                out.push(Action::Undo);
            }
            if ui.button("redo").clicked() {
                out.push(Action::Redo);
            }
        });
    }

    /// With the panel hidden: the way back (a button in the corner; Tab works too) and the status.
    fn show_panel_button(&self, ui: &mut egui::Ui, out: &mut Vec<Action>) {
        egui::Area::new(egui::Id::unique("show-panel"))
            .anchor(egui::Align2::LEFT_TOP, egui::vec2(6.0, 6.0))
            .show(ui.ctx(), |ui| {
                if ui
                    .button("show panel (Tab)")
                    .on_hover_text("Show the side panel")
                    .clicked()
                {
                    out.push(Action::ShowPanel(true));
                }
                if !self.status.is_empty() {
                    let text = egui::RichText::new(&self.status)
                        .background_color(egui::Color32::from_black_alpha(160));
                    ui.add(egui::Label::new(text).wrap_mode(egui::TextWrapMode::Extend));
                }
            });
    }
}

/// The window's chrome around the view: whether the side panel and the key-help overlay are
/// shown.
pub(super) struct Chrome {
    /// The side panel is shown (Tab, its hide button, dragging its edge).
    pub panel_open: bool,
    /// The key-help overlay is shown (F1 or ?), and whether it was drawn last frame (logged once
    /// per opening: `viewer: key help shown`).
    pub help: bool,
    pub help_drawn: bool,
}

impl Chrome {
    /// The key-help overlay while it is on (logged once per opening: `viewer: key help shown`);
    /// its close button is an [`Action::CloseHelp`].
    pub(super) fn help_overlay(&mut self, ctx: &egui::Context) -> Option<Action> {
        let mut open = self.help;
        if open {
            key_help(ctx, &mut open);
            if !self.help_drawn {
                log::info!("viewer: key help shown ({} keys)", KEYS.len());
            }
        }
        self.help_drawn = open;
        (self.help && !open).then_some(Action::CloseHelp)
    }
}

/// Linear, Neubauer (with its iterations) or exact.
fn intersection(ui: &mut egui::Ui, r: &mut RenderSpec) {
    let mut m = match r.method {
        Method::Linear => 0,
        Method::Neubauer { .. } => 1,
        Method::Exact => 2,
    };
    let mut iters = r.method.iterations().max(1);
    ui.horizontal(|ui| {
        ui.radio_value(&mut m, 0, "linear");
        ui.radio_value(&mut m, 1, "Neubauer");
        ui.radio_value(&mut m, 2, "exact");
    });
    if m == 1 {
        ui.add(
            egui::Slider::new(&mut iters, 1..=Method::MAX_NEUBAUER_ITERATIONS).text("iterations"),
        );
    }
    r.method = match m {
        0 => Method::Linear,
        1 => Method::Neubauer { iterations: iters },
        _ => Method::Exact,
    };
}

/// AO, sun, lamp and water sliders (those of features that are on).
fn lighting(ui: &mut egui::Ui, r: &mut RenderSpec, chunk_size: f32) {
    if r.features.ao {
        ui.add(egui::Slider::new(&mut r.ao_rays, 1..=MAX_AO_RAYS).text("AO rays"));
        let mut len = r.ao_length.unwrap_or(chunk_size / 8.0);
        if ui
            .add(egui::Slider::new(&mut len, 1.0..=chunk_size).text("AO length"))
            .changed()
        {
            r.ao_length = Some(len);
        }
    }
    if r.features.soft_shadows || r.features.shadows {
        ui.add(egui::Slider::new(&mut r.sun_radius_deg, 0.0..=5.0).text("sun radius°"));
    }
    if r.features.lamp {
        ui.add(egui::Slider::new(&mut r.lamp, 0.0..=4.0).text("lamp"));
    }
    ui.add(egui::Slider::new(&mut r.sun_azimuth_deg, 0.0..=360.0).text("sun azimuth"));
    ui.add(egui::Slider::new(&mut r.sun_elevation_deg, 1.0..=89.0).text("sun elevation"));
    let mut wl = r.water_level.unwrap_or(r.water_level_frac * chunk_size);
    if ui
        .add(egui::Slider::new(&mut wl, 0.0..=chunk_size).text("water level"))
        .changed()
    {
        r.water_level = Some(wl);
    }
}

/// The keys of the viewer, as `action::for_key`, `fly` and walk mode read them.
pub(super) const KEYS: [(&str, &str); 14] = [
    (
        "W A S D",
        "fly forward, left, back, right (in walk mode: walk)",
    ),
    ("Q / E", "fly down / up"),
    ("right mouse drag", "look around"),
    ("mouse wheel", "fly speed (x1.25 a notch)"),
    ("Shift (held)", "4x speed"),
    (
        "left click",
        "apply the brush where the terrain is hit (digs by default)",
    ),
    ("G", "walk mode on/off: gravity and collision"),
    (
        "B",
        "balls on/off: a few hundred balls rolling down the terrain",
    ),
    ("Space", "jump (walk mode)"),
    ("Tab", "hide / show the panel"),
    ("Ctrl+S", "save the world to world.isoterra"),
    ("F1 or ?", "this help (Esc closes it)"),
    (
        "drop a file",
        ".isoterra world, .png heightmap or .npy volume: opens it",
    ),
    (
        "panel",
        "backend, camera presets, features, brush, undo/redo, screenshot",
    ),
];

/// The key-help overlay (F1 or ?), centred over the view.
fn key_help(ctx: &egui::Context, open: &mut bool) {
    let grid = |ui: &mut egui::Ui| {
        egui::Grid::new("keys")
            .num_columns(2)
            .spacing([16.0, 4.0])
            .striped(true)
            .show(ui, |ui| {
                for (k, what) in KEYS {
                    ui.label(egui::RichText::new(k).strong().monospace());
                    ui.label(what);
                    ui.end_row();
                }
            });
    };
    // The table is about 540 x 330 points: a smaller window gets it in a scrolling box that fits.
    let room = ctx.content_rect().size() - egui::vec2(24.0, 48.0);
    let small = room.x < 560.0 || room.y < 360.0;
    let w = egui::Window::new("Keys")
        .open(open)
        .collapsible(false)
        .resizable(false)
        .anchor(egui::Align2::CENTER_CENTER, egui::vec2(0.0, 0.0));
    if small {
        w.max_size(room.max(egui::vec2(120.0, 80.0)))
            .show(ctx, |ui| egui::ScrollArea::both().show(ui, grid));
    } else {
        w.show(ctx, grid);
    }
}

/// The last frame times as a small line graph.
fn frame_graph(ui: &mut egui::Ui, ms: &VecDeque<f32>) {
    let (rect, _) = ui.allocate_exact_size(
        egui::vec2(ui.available_width().min(280.0), 48.0),
        egui::Sense::hover(),
    );
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, egui::Color32::from_gray(24));
    let top = ms.iter().cloned().fold(16.7f32, f32::max);
    let n = ms.len().max(2);
    let pts: Vec<egui::Pos2> = ms
        .iter()
        .enumerate()
        .map(|(i, v)| {
            egui::pos2(
                rect.left() + rect.width() * i as f32 / (n - 1) as f32,
                rect.bottom() - rect.height() * (v / top),
            )
        })
        .collect();
    painter.add(egui::Shape::line(
        pts,
        egui::Stroke::new(1.0, egui::Color32::LIGHT_GREEN),
    ));
    painter.text(
        rect.left_top(),
        egui::Align2::LEFT_TOP,
        format!("{top:.0} ms"),
        egui::FontId::monospace(10.0),
        egui::Color32::GRAY,
    );
}
