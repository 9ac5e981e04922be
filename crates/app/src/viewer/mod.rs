//! `isoterra view`: a winit window with an egui panel, showing the terrain rendered by the chosen
//! backend. Backends switch live (each keeps its own copy of the world, re-synced on activation),
//! the camera flies, a left click applies the brush at the picked hit, and `--script` replays a
//! session. The viewer holds no rendering logic: frames come from a `Backend`, picks from the
//! frame's own per-pixel hit distance along the reference's primary ray.

mod fly;
mod present;
pub mod script;

use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use anyhow::{Context, Result};
use glam::DVec3;
use terrain_core::backend::Backend;
use terrain_core::camera::{visible_chunks, Camera};
use terrain_core::layout::{FrameUniform, PixelOut, NO_HIT};
use terrain_core::reference::raygen::primary_ray;
use terrain_core::scene::Scene;
use terrain_core::world::{ChunkCoord, World};
use terrain_core::{Feature, KernelConfig, Method};
use winit::application::ApplicationHandler;
use winit::event::{DeviceEvent, ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::PhysicalKey;
use winit::window::{Window, WindowId};

use crate::edit_glue::{apply_brush, BrushKind, BrushSettings};
use fly::Fly;
use present::Presenter;
use script::{Action, Step};

#[derive(Debug, Clone)]
pub struct ViewOptions {
    pub backend: String,
    pub device: Option<String>,
    pub scene: Scene,
    pub world: Option<World>,
    pub script: Vec<Step>,
    pub size: (u32, u32),
}

pub fn run(opts: ViewOptions) -> Result<()> {
    let event_loop = EventLoop::new().context("opening the window system (is there a display?)")?;
    let mut app = App {
        opts: Some(opts),
        state: None,
        result: Ok(()),
    };
    event_loop.run_app(&mut app).context("event loop")?;
    app.result
}

struct App {
    opts: Option<ViewOptions>,
    state: Option<State>,
    result: Result<()>,
}

/// A world being generated in the background.
struct GenJob {
    progress: Arc<AtomicUsize>,
    total: usize,
    handle: JoinHandle<Result<World>>,
}

#[derive(Default)]
struct Stats {
    frame_ms: VecDeque<f32>,
    gpu_ms: Option<f64>,
    render_ms: f64,
    chunks_drawn: usize,
    chunks_total: usize,
    last: Option<Instant>,
}

struct State {
    p: Presenter,
    egui_ctx: egui::Context,
    egui_state: egui_winit::State,
    egui_renderer: egui_wgpu::Renderer,
    scene: Scene,
    world: Option<World>,
    /// Bumped on every change of the world; backends remember the version they hold.
    world_version: u64,
    gen: Option<GenJob>,
    backends: HashMap<String, (Box<dyn Backend>, u64)>,
    active: String,
    device: Option<String>,
    camera: Camera,
    fly: Fly,
    render_scale: f32,
    cpu_scale: f32,
    specialised: bool,
    last: Option<(FrameUniform, Vec<PixelOut>)>,
    stats: Stats,
    brush: BrushSettings,
    script: Vec<Step>,
    script_pos: usize,
    start: Instant,
    frames_since_action: u32,
    screenshot: Option<PathBuf>,
    cursor: (f64, f64),
    status: String,
    quit: bool,
}

fn start_generation(scene: &Scene) -> GenJob {
    let progress = Arc::new(AtomicUsize::new(0));
    let total = (scene.world.chunks[0] * scene.world.chunks[1]) as usize;
    let p = progress.clone();
    let s = scene.clone();
    let handle = std::thread::spawn(move || {
        let w = &s.world;
        let origin = ChunkCoord {
            x: w.origin[0],
            z: w.origin[1],
        };
        let mut world = World::generate_with_progress(
            s.world_desc(),
            &s.generator(),
            w.seed,
            origin,
            w.chunks[0],
            w.chunks[1],
            &p,
        )?;
        if s.camera.framing == terrain_core::scene::Framing::Cave
            && terrain_core::scene::find_cave(&world).is_none()
        {
            terrain_core::scene::carve_tunnel(&mut world);
        }
        Ok(world)
    });
    GenJob {
        progress,
        total,
        handle,
    }
}

impl State {
    fn new(el: &ActiveEventLoop, opts: ViewOptions) -> Result<State> {
        let attrs = Window::default_attributes()
            .with_title("isoterra")
            .with_inner_size(winit::dpi::PhysicalSize::new(opts.size.0, opts.size.1));
        let window = Arc::new(el.create_window(attrs).context("creating the window")?);
        let p = Presenter::new(window.clone())?;
        let egui_ctx = egui::Context::default();
        let egui_state = egui_winit::State::new(
            egui_ctx.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(p.device.limits().max_texture_dimension_2d as usize),
        );
        let egui_renderer =
            egui_wgpu::Renderer::new(&p.device, p.config.format, Default::default());
        let scene = opts.scene.clone();
        let (world, gen) = match opts.world {
            Some(w) => (Some(w), None),
            None => (None, Some(start_generation(&scene))),
        };
        let extent =
            (scene.world.chunks[0].max(scene.world.chunks[1]) * scene.world.chunk_size) as f64;
        let mut s = State {
            p,
            egui_ctx,
            egui_state,
            egui_renderer,
            scene,
            world,
            world_version: 1,
            gen,
            backends: HashMap::new(),
            active: opts.backend.clone(),
            device: opts.device.clone(),
            camera: Camera {
                position: [0.0, 100.0, 0.0],
                yaw_deg: 45.0,
                pitch_deg: -20.0,
                fov_y_deg: 60.0,
            },
            fly: Fly::new(extent),
            render_scale: 1.0,
            cpu_scale: 0.35,
            specialised: true,
            last: None,
            stats: Stats::default(),
            brush: BrushSettings::default(),
            script: opts.script,
            script_pos: 0,
            start: Instant::now(),
            frames_since_action: 0,
            screenshot: None,
            cursor: (0.0, 0.0),
            status: String::new(),
            quit: false,
        };
        if let Some(w) = &s.world {
            s.camera = s.scene.camera_for(w);
        }
        s.activate(&opts.backend.clone())?;
        Ok(s)
    }

    /// Makes `name` the active backend, creating it once and re-syncing its world if stale.
    fn activate(&mut self, name: &str) -> Result<()> {
        if !self.backends.contains_key(name) {
            let be = crate::backends::make(name, self.device.as_deref())?;
            let info = be.info();
            eprintln!(
                "viewer: backend {}: {} ({})",
                info.backend, info.device, info.driver
            );
            self.backends.insert(name.to_string(), (be, 0));
        }
        self.active = name.to_string();
        self.sync_active()
    }

    fn sync_active(&mut self) -> Result<()> {
        let Some(world) = &self.world else {
            return Ok(());
        };
        let (be, version) = self
            .backends
            .get_mut(&self.active)
            .expect("active backend exists");
        if *version != self.world_version {
            be.upload_world(world)?;
            *version = self.world_version;
        }
        Ok(())
    }

    fn poll_generation(&mut self) {
        let done = self.gen.as_ref().is_some_and(|g| g.handle.is_finished());
        if !done {
            return;
        }
        let job = self.gen.take().expect("checked");
        match job.handle.join() {
            Ok(Ok(world)) => {
                self.camera = self.scene.camera_for(&world);
                self.world = Some(world);
                self.world_version += 1;
                if let Err(e) = self.sync_active() {
                    self.status = format!("upload failed: {e}");
                }
            }
            Ok(Err(e)) => self.status = format!("generation failed: {e}"),
            Err(_) => self.status = "generation thread panicked".into(),
        }
    }

    fn render_size(&self) -> (u32, u32) {
        let s = self.p.window.inner_size();
        let k = self.render_scale
            * if self.active == "cpu" {
                self.cpu_scale
            } else {
                1.0
            };
        (
            ((s.width as f32 * k) as u32).max(1),
            ((s.height as f32 * k) as u32).max(1),
        )
    }

    fn kernel(&self) -> KernelConfig {
        if self.specialised {
            self.scene.kernel_config()
        } else {
            KernelConfig::Generic {
                precision: self.scene.world.precision,
            }
        }
    }

    fn render_frame(&mut self) {
        let Some(world) = &self.world else { return };
        let (w, h) = self.render_size();
        let frame = self.scene.frame_for_camera(world, &self.camera, w, h);
        let kernel = self.kernel();
        let vis = visible_chunks(
            &self.camera.frustum(w as f64 / h as f64),
            world.chunks().map(|c| c.coord),
            world.chunk_size(),
            world.chunk_size(),
        );
        self.stats.chunks_drawn = vis.len();
        self.stats.chunks_total = world.chunk_count();
        let (be, _) = self
            .backends
            .get_mut(&self.active)
            .expect("active backend exists");
        let t = Instant::now();
        match be.render(&frame, kernel) {
            Ok(r) => {
                self.stats.render_ms = t.elapsed().as_secs_f64() * 1e3;
                self.stats.gpu_ms = r.gpu_ms;
                let colors: Vec<u32> = r.pixels.iter().map(|p| p.color).collect();
                self.p.upload(&colors, w, h);
                if let Some(path) = self.screenshot.take() {
                    let bytes = terrain_core::compare::rgba_bytes(&r.pixels);
                    match image::save_buffer(&path, &bytes, w, h, image::ExtendedColorType::Rgba8) {
                        Ok(()) => eprintln!(
                            "viewer: screenshot {} ({w}x{h}, {})",
                            path.display(),
                            self.active
                        ),
                        Err(e) => self.status = format!("screenshot {}: {e}", path.display()),
                    }
                }
                self.last = Some((frame, r.pixels));
            }
            Err(e) => self.status = format!("{} render failed: {e}", self.active),
        }
        self.frames_since_action += 1;
    }

    /// Applies the brush at window pixel (x, y): the pick is the last frame's hit at that pixel.
    fn click(&mut self, x: f64, y: f64) {
        let Some((frame, pixels)) = &self.last else {
            return;
        };
        let s = self.p.window.inner_size();
        let px = ((x / s.width.max(1) as f64) * frame.width as f64) as u32;
        let py = ((y / s.height.max(1) as f64) * frame.height as f64) as u32;
        if px >= frame.width || py >= frame.height {
            return;
        }
        let hit = pixels[(py * frame.width + px) as usize];
        if hit.chunk == NO_HIT {
            self.status = "click: no terrain under the cursor".into();
            return;
        }
        let ray = primary_ray(frame, px, py);
        let o = DVec3::new(
            frame.frame_origin[0] as f64,
            frame.frame_origin[1] as f64,
            frame.frame_origin[2] as f64,
        );
        let p = o
            + DVec3::new(ray.o.x as f64, ray.o.y as f64, ray.o.z as f64)
            + DVec3::new(ray.d.x as f64, ray.d.y as f64, ray.d.z as f64) * hit.dist as f64;
        let Some(world) = self.world.as_mut() else {
            return;
        };
        let t = Instant::now();
        let touched = apply_brush(world, p.into(), &self.brush);
        let edit_ms = t.elapsed().as_secs_f64() * 1e3;
        self.world_version += 1;
        let (be, version) = self
            .backends
            .get_mut(&self.active)
            .expect("active backend exists");
        match be.update_chunks(world, &touched) {
            Ok(()) => *version = self.world_version,
            Err(e) => self.status = format!("update failed: {e}"),
        }
        self.status = format!(
            "brush at ({:.1}, {:.1}, {:.1}): {} chunks, {edit_ms:.1} ms",
            p.x,
            p.y,
            p.z,
            touched.len()
        );
    }

    fn run_script(&mut self, el: &ActiveEventLoop) {
        while self.script_pos < self.script.len() {
            let step = self.script[self.script_pos].clone();
            if self.start.elapsed().as_secs_f64() < step.at
                || self.frames_since_action == 0
                || self.world.is_none()
            {
                return;
            }
            self.script_pos += 1;
            self.frames_since_action = 0;
            eprintln!("viewer: script line {}: {:?}", step.line, step.action);
            match step.action {
                Action::Preset(name) => match Scene::preset(&name) {
                    Some(mut s) => {
                        s.world = self.scene.world.clone();
                        if let Some(w) = &self.world {
                            self.camera = s.camera_for(w);
                        }
                    }
                    None => self.status = format!("script: unknown preset {name}"),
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
                Action::Backend(b) => {
                    if let Err(e) = self.activate(&b) {
                        self.status = format!("backend {b}: {e}");
                        eprintln!("viewer: {}", self.status);
                    }
                }
                Action::Brush(kind, radius, strength) => {
                    self.brush.kind = BrushKind::parse(&kind).unwrap_or(BrushKind::Remove);
                    self.brush.radius = radius as f32;
                    self.brush.strength = strength as f32;
                }
                Action::Click(x, y) => self.click(x, y),
                Action::Screenshot(p) => self.screenshot = Some(p),
                Action::Save(p) => match crate::edit_glue::save_world(
                    self.world.as_ref().expect("checked"),
                    &self.scene,
                    &p,
                ) {
                    Ok(msg) => eprintln!("viewer: {msg}"),
                    Err(e) => self.status = format!("save {}: {e}", p.display()),
                },
                Action::Memory => {
                    let rss = std::fs::read_to_string("/proc/self/status")
                        .ok()
                        .and_then(|t| {
                            t.lines()
                                .find_map(|l| l.strip_prefix("VmRSS:"))
                                .and_then(|v| {
                                    v.trim().trim_end_matches("kB").trim().parse::<u64>().ok()
                                })
                        });
                    match rss {
                        Some(k) => eprintln!("viewer: rss {k} KiB"),
                        None => eprintln!("viewer: rss unknown"),
                    }
                }
                Action::Quit => {
                    self.quit = true;
                    el.exit();
                    return;
                }
            }
        }
    }

    fn panel(&mut self, ui: &mut egui::Ui) {
        let mut switch_to = None;
        let mut regenerate = false;
        let mut reupload = false;
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    ui.heading("isoterra");
                    let st = &self.stats;
                    let mean = if st.frame_ms.is_empty() {
                        0.0
                    } else {
                        st.frame_ms.iter().sum::<f32>() / st.frame_ms.len() as f32
                    };
                    let (w, h) = self.render_size();
                    ui.label(format!(
                        "{:.1} FPS ({mean:.1} ms), render {:.1} ms{}",
                        1000.0 / mean.max(1e-3),
                        st.render_ms,
                        st.gpu_ms
                            .map(|g| format!(", GPU {g:.2} ms"))
                            .unwrap_or_default()
                    ));
                    let rays_s =
                        (w * h) as f64 / (st.gpu_ms.unwrap_or(st.render_ms).max(1e-3) / 1e3);
                    ui.label(format!(
                        "{w}×{h}, {:.1} Mrays/s, chunks drawn {} / culled {}",
                        rays_s / 1e6,
                        st.chunks_drawn,
                        st.chunks_total - st.chunks_drawn.min(st.chunks_total)
                    ));
                    if let Some((be, _)) = self.backends.get(&self.active) {
                        let mem = be
                            .gpu_memory_bytes()
                            .map(|b| format!("{:.1} MiB", b as f64 / 1048576.0))
                            .unwrap_or("n/a".into());
                        ui.label(format!("{} — memory {mem}", be.info().device));
                    }
                    frame_graph(ui, &st.frame_ms);
                    ui.separator();
                    ui.horizontal(|ui| {
                        ui.label("Backend");
                        for b in ["wgpu", "ocl", "cpu"] {
                            if ui.selectable_label(self.active == b, b).clicked()
                                && self.active != b
                            {
                                switch_to = Some(b.to_string());
                            }
                        }
                    });
                    ui.checkbox(&mut self.specialised, "specialised kernels");
                    ui.add(
                        egui::Slider::new(&mut self.render_scale, 0.1..=1.0).text("render scale"),
                    );
                    ui.add(egui::Slider::new(&mut self.cpu_scale, 0.1..=1.0).text("CPU scale"));
                    ui.separator();
                    ui.label("Camera");
                    ui.horizontal_wrapped(|ui| {
                        for name in terrain_core::scene::PRESETS {
                            if ui.button(name).clicked() {
                                if let (Some(mut s), Some(w)) = (Scene::preset(name), &self.world) {
                                    s.world = self.scene.world.clone();
                                    self.camera = s.camera_for(w);
                                }
                            }
                        }
                    });
                    ui.add(egui::Slider::new(&mut self.camera.fov_y_deg, 5.0..=150.0).text("fov"));
                    ui.label(format!(
                        "speed {:.0} vox/s (wheel, Shift ×4)",
                        self.fly.speed
                    ));
                    ui.separator();
                    ui.label("Intersection");
                    let r = &mut self.scene.render;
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
                            egui::Slider::new(&mut iters, 1..=Method::MAX_NEUBAUER_ITERATIONS)
                                .text("iterations"),
                        );
                    }
                    r.method = match m {
                        0 => Method::Linear,
                        1 => Method::Neubauer { iterations: iters },
                        _ => Method::Exact,
                    };
                    let mut iso = self
                        .world
                        .as_ref()
                        .map_or(self.scene.world.iso, |w| w.desc.iso);
                    let resp = ui.add(egui::Slider::new(&mut iso, 0.05..=0.95).text("iso"));
                    if resp.drag_stopped() || (resp.changed() && !resp.dragged()) {
                        self.scene.world.iso = iso;
                        if let Some(w) = self.world.as_mut() {
                            if w.set_iso(iso).is_ok() {
                                reupload = true;
                            }
                        }
                    }
                    ui.separator();
                    ui.label("Features");
                    let r = &mut self.scene.render;
                    for f in Feature::ALL {
                        let mut on = f.get(&r.features);
                        if ui.checkbox(&mut on, format!("{f:?}")).changed() {
                            f.set(&mut r.features, on);
                        }
                    }
                    ui.add(
                        egui::Slider::new(&mut r.sun_azimuth_deg, 0.0..=360.0).text("sun azimuth"),
                    );
                    ui.add(
                        egui::Slider::new(&mut r.sun_elevation_deg, 1.0..=89.0)
                            .text("sun elevation"),
                    );
                    let mut wl = r
                        .water_level
                        .unwrap_or(r.water_level_frac * self.scene.world.chunk_size as f32);
                    if ui
                        .add(
                            egui::Slider::new(&mut wl, 0.0..=self.scene.world.chunk_size as f32)
                                .text("water level"),
                        )
                        .changed()
                    {
                        r.water_level = Some(wl);
                    }
                    ui.separator();
                    ui.label("World");
                    ui.horizontal(|ui| {
                        ui.label("seed");
                        ui.add(egui::DragValue::new(&mut self.scene.world.seed));
                    });
                    ui.horizontal(|ui| {
                        ui.label("chunks");
                        ui.add(egui::DragValue::new(&mut self.scene.world.chunks[0]).range(1..=64));
                        ui.add(egui::DragValue::new(&mut self.scene.world.chunks[1]).range(1..=64));
                    });
                    if let Some(g) = self.scene.world.generator.as_mut() {
                        ui.add(
                            egui::Slider::new(
                                &mut g.ground_level,
                                0.0..=self.scene.world.chunk_size as f32,
                            )
                            .text("ground level"),
                        );
                        ui.add(egui::Slider::new(&mut g.cave_depth, 0.0..=3.0).text("cave depth"));
                    } else if ui.button("edit generator parameters").clicked() {
                        self.scene.world.generator = Some(self.scene.generator());
                    }
                    match &self.gen {
                        Some(g) => {
                            let done = g.progress.load(Ordering::Relaxed);
                            ui.add(
                                egui::ProgressBar::new(done as f32 / g.total.max(1) as f32)
                                    .text(format!("generating {done}/{}", g.total)),
                            );
                        }
                        None => {
                            if ui.button("regenerate").clicked() {
                                regenerate = true;
                            }
                        }
                    }
                    ui.separator();
                    ui.label("Brush (left click)");
                    ui.horizontal(|ui| {
                        for k in BrushKind::ALL {
                            ui.radio_value(&mut self.brush.kind, k, k.label());
                        }
                    });
                    ui.add(egui::Slider::new(&mut self.brush.radius, 1.0..=64.0).text("radius"));
                    ui.add(egui::Slider::new(&mut self.brush.strength, 0.0..=1.0).text("strength"));
                    ui.separator();
                    ui.horizontal(|ui| {
                        if ui.button("screenshot").clicked() {
                            self.screenshot = Some(PathBuf::from(format!(
                                "isoterra-{}.png",
                                self.start.elapsed().as_millis()
                            )));
                        }
                        if ui.button("save world").clicked() {
                            if let Some(w) = &self.world {
                                self.status = match crate::edit_glue::save_world(
                                    w,
                                    &self.scene,
                                    std::path::Path::new("world.isoterra"),
                                ) {
                                    Ok(m) => m,
                                    Err(e) => format!("save failed: {e}"),
                                };
                            }
                        }
                        if ui.button("load world").clicked() {
                            match crate::edit_glue::load_world(
                                std::path::Path::new("world.isoterra"),
                                &mut self.scene,
                            ) {
                                Ok(w) => {
                                    self.world = Some(w);
                                    self.world_version += 1;
                                    reupload = true;
                                    self.status = "loaded world.isoterra".into();
                                }
                                Err(e) => self.status = format!("load failed: {e}"),
                            }
                        }
                        for (label, redo) in [("undo", false), ("redo", true)] {
                            if ui.button(label).clicked() {
                                if let Some(w) = self.world.as_mut() {
                                    let done = if redo {
                                        crate::edit_glue::redo(w)
                                    } else {
                                        crate::edit_glue::undo(w)
                                    };
                                    self.status = match done {
                                        Some(t) => {
                                            reupload = true;
                                            format!("{label}: {} chunks", t.len())
                                        }
                                        None => format!("nothing to {label}"),
                                    };
                                }
                            }
                        }
                    });
                    if !self.status.is_empty() {
                        ui.separator();
                        ui.label(&self.status);
                    }
                });
            });
        if let Some(b) = switch_to {
            if let Err(e) = self.activate(&b) {
                self.status = format!("backend {b}: {e}");
            }
        }
        if reupload {
            self.world_version += 1;
            if let Err(e) = self.sync_active() {
                self.status = format!("upload failed: {e}");
            }
        }
        if regenerate && self.gen.is_none() {
            self.gen = Some(start_generation(&self.scene));
        }
    }

    fn redraw(&mut self, el: &ActiveEventLoop) {
        let now = Instant::now();
        let dt = self
            .stats
            .last
            .map_or(0.0, |l| (now - l).as_secs_f64())
            .min(0.25);
        self.stats.last = Some(now);
        if dt > 0.0 {
            self.stats.frame_ms.push_back((dt * 1e3) as f32);
            if self.stats.frame_ms.len() > 240 {
                self.stats.frame_ms.pop_front();
            }
        }
        self.poll_generation();
        self.fly.update(&mut self.camera, dt);
        self.run_script(el);
        if self.quit || self.p.is_minimised() {
            return;
        }
        self.render_frame();
        let input = self.egui_state.take_egui_input(&self.p.window);
        let ctx = self.egui_ctx.clone();
        let out = ctx.run_ui(input, |ui| self.panel(ui));
        self.egui_state
            .handle_platform_output(&self.p.window, out.platform_output);
        let jobs = self.egui_ctx.tessellate(out.shapes, out.pixels_per_point);
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [self.p.config.width, self.p.config.height],
            pixels_per_point: out.pixels_per_point,
        };
        let renderer = &mut self.egui_renderer;
        let delta = out.textures_delta;
        self.p.draw(|device, queue, enc, view| {
            for (id, deltas) in &delta.set {
                for d in deltas {
                    renderer.update_texture(device, queue, *id, d);
                }
            }
            let extra = renderer.update_buffers(device, queue, enc, &jobs, &screen);
            queue.submit(extra);
            {
                let pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("egui"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Load,
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    depth_stencil_attachment: None,
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                renderer.render(&mut pass.forget_lifetime(), &jobs, &screen);
            }
            for id in &delta.free {
                renderer.free_texture(id);
            }
        });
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

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.state.is_some() {
            return;
        }
        let Some(opts) = self.opts.take() else { return };
        match State::new(el, opts) {
            Ok(s) => {
                s.p.window.request_redraw();
                self.state = Some(s);
            }
            Err(e) => {
                self.result = Err(e);
                el.exit();
            }
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(s) = self.state.as_mut() else { return };
        let consumed = s.egui_state.on_window_event(&s.p.window, &event).consumed;
        match event {
            WindowEvent::CloseRequested => el.exit(),
            WindowEvent::Resized(size) => s.p.resize(size.width, size.height),
            WindowEvent::ScaleFactorChanged { .. } => {
                let size = s.p.window.inner_size();
                s.p.resize(size.width, size.height);
            }
            WindowEvent::RedrawRequested => {
                s.redraw(el);
                if s.quit {
                    el.exit();
                }
            }
            WindowEvent::KeyboardInput { event, .. }
                if !consumed || event.state == ElementState::Released =>
            {
                if let PhysicalKey::Code(code) = event.physical_key {
                    match event.state {
                        ElementState::Pressed => {
                            s.fly.keys.insert(code);
                        }
                        ElementState::Released => {
                            s.fly.keys.remove(&code);
                        }
                    }
                }
            }
            WindowEvent::CursorMoved { position, .. } => s.cursor = (position.x, position.y),
            WindowEvent::MouseInput { state, button, .. } => match (button, state) {
                (MouseButton::Right, st) => {
                    s.fly.looking = st == ElementState::Pressed && !consumed
                }
                (MouseButton::Left, ElementState::Pressed) if !consumed => {
                    let (x, y) = s.cursor;
                    s.click(x, y);
                }
                _ => {}
            },
            WindowEvent::MouseWheel { delta, .. } if !consumed => {
                let n = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y as f64,
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                s.fly.wheel(n);
            }
            _ => {}
        }
    }

    fn device_event(
        &mut self,
        _el: &ActiveEventLoop,
        _id: winit::event::DeviceId,
        event: DeviceEvent,
    ) {
        let Some(s) = self.state.as_mut() else { return };
        if let DeviceEvent::MouseMotion { delta } = event {
            if s.fly.looking {
                Fly::look(&mut s.camera, delta.0, delta.1);
            }
        }
    }

    fn about_to_wait(&mut self, _el: &ActiveEventLoop) {
        if let Some(s) = &self.state {
            s.p.window.request_redraw();
        }
    }
}
