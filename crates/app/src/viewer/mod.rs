//! `isoterra view`: a winit window with an egui panel, showing the terrain rendered by the chosen
//! backend. Backends switch live, the camera flies, a left click applies the brush at the picked
//! hit, and `--script` replays a session.
//!
//! Design: the world lives on the device ([`document`]): each backend makes its own copy from the
//! document (generated on its device, edited chunks written in) when it becomes active, and the host
//! holds only the chunks an edit or a save needed. The window is presented by the wgpu backend's own
//! device, so a wgpu frame is rendered by a `DISPLAY` kernel into a device buffer that the blit reads
//! in the same command encoder: per frame nothing is read back but 16 bytes of timestamps, and a
//! click reads back one pixel's distance. OpenCL frames arrive as RGBA8 through the backend's
//! double-buffered read-back (the colours of frame n − 1 while frame n renders), CPU frames as
//! colours. The viewer holds no rendering logic.
//!
//! What the viewer does on request is an [`action::Action`]: the panel ([`panel`]) returns them,
//! keys map to them, script lines parse into them, and one `State::apply` executes them all.

pub mod action;
mod balls;
pub mod document;
mod fly;
mod panel;
pub mod present;
pub mod script;
pub mod settings;
mod streamed;

use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use glam::DVec3;
use terrain_core::backend::Backend;
use terrain_core::camera::{visible_chunks, Camera};
use terrain_core::compare::StepStats;
use terrain_core::edit::Stroke;
use terrain_core::layout::FrameUniform;
use terrain_core::reference::raygen::primary_ray;
use terrain_core::scene::Scene;
use terrain_core::KernelConfig;
use winit::application::ApplicationHandler;
use winit::event::{DeviceEvent, ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::PhysicalKey;
use winit::window::{Window, WindowId};

use crate::backends::BackendKind;
use crate::edit_glue::BrushSettings;
use action::Action;
use document::Document;
use fly::Fly;
use present::Presenter;
use script::Step;

#[derive(Debug, Clone)]
pub struct ViewOptions {
    pub backend: BackendKind,
    pub device: Option<String>,
    pub scene: Scene,
    pub world_file: Option<PathBuf>,
    pub script: Vec<Step>,
    pub size: (u32, u32),
}

pub fn run(opts: ViewOptions) -> Result<()> {
    let launch = Instant::now();
    let event_loop = EventLoop::new().context("opening the window system (is there a display?)")?;
    let mut app = App {
        opts: Some(opts),
        state: None,
        result: Ok(()),
        launch,
    };
    event_loop.run_app(&mut app).context("event loop")?;
    app.result
}

struct App {
    opts: Option<ViewOptions>,
    state: Option<State>,
    result: Result<()>,
    launch: Instant,
}

/// What the panel's statistics show: frame times (the graph), render and kernel times, chunks
/// drawn and culled, transfers, steps per ray.
#[derive(Default)]
struct Stats {
    frame_ms: VecDeque<f32>,
    gpu_ms: Option<f64>,
    render_ms: f64,
    chunks_drawn: usize,
    chunks_total: usize,
    last: Option<Instant>,
    /// Bytes the active backend read back for the last displayed frame (colours, timestamps).
    read_back: u64,
    /// Host bytes uploaded for the last displayed frame (OpenCL and CPU colours).
    uploaded: u64,
    /// Steps per ray of the view, when last measured (`measure_steps`).
    steps: Option<StepStats>,
}

impl Stats {
    /// A frame starts at `now`: returns the time since the last one in seconds (0 for the first,
    /// at most 0.25), kept for the frame graph (the last 240).
    fn tick(&mut self, now: Instant) -> f64 {
        let dt = self.last.map_or(0.0, |l| (now - l).as_secs_f64()).min(0.25);
        self.last = Some(now);
        if dt > 0.0 {
            self.frame_ms.push_back((dt * 1e3) as f32);
            if self.frame_ms.len() > 240 {
                self.frame_ms.pop_front();
            }
        }
        dt
    }
}

/// What `Scene::water_level` depends on in the viewer.
type WaterKey = (u64, Option<u32>, u32, bool);

/// A generation in progress on the presenter's device.
struct Generating {
    /// The document version it makes.
    version: u64,
    start: Instant,
    /// Chunks per frame (adapted to the frame time).
    per_frame: usize,
}

/// egui: the panel and the overlays, drawn over the frame in the presenter's pass.
struct Gui {
    ctx: egui::Context,
    /// egui's winit integration: window events in, platform output (cursor, clipboard) out.
    winit: egui_winit::State,
    renderer: egui_wgpu::Renderer,
    /// egui texture changes not yet applied (a frame whose surface was lost applies them later).
    pending_textures: egui::TexturesDelta,
}

impl Gui {
    fn new(p: &Presenter) -> Gui {
        let ctx = egui::Context::default();
        let winit = egui_winit::State::new(
            ctx.clone(),
            egui::ViewportId::ROOT,
            &p.window,
            Some(p.window.scale_factor() as f32),
            None,
            Some(p.device.limits().max_texture_dimension_2d as usize),
        );
        let renderer = egui_wgpu::Renderer::new(&p.device, p.config.format, Default::default());
        Gui {
            ctx,
            winit,
            renderer,
            pending_textures: egui::TexturesDelta::default(),
        }
    }

    /// Presents the frame with egui's output `out` drawn over it: `encoder` holds the frame's
    /// display kernel (a wgpu frame), the presenter records the blit, then egui's pass.
    fn present(&mut self, p: &mut Presenter, encoder: wgpu::CommandEncoder, out: egui::FullOutput) {
        self.winit
            .handle_platform_output(&p.window, out.platform_output);
        let jobs = self.ctx.tessellate(out.shapes, out.pixels_per_point);
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [p.config.width, p.config.height],
            pixels_per_point: out.pixels_per_point,
        };
        let renderer = &mut self.renderer;
        self.pending_textures.append(out.textures_delta);
        let delta = &self.pending_textures;
        let drawn = p.draw(encoder, |device, queue, enc, view| {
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
        if drawn {
            self.pending_textures.clear();
        }
    }
}

/// The frames between the backend and the screen.
struct Frames {
    /// Frame uniforms by frame index, until the frame they describe has been shown (the OpenCL
    /// backend shows frame n − 1 while frame n renders).
    in_flight: VecDeque<(u64, FrameUniform)>,
    /// The uniform of the frame on screen (what a click picks in).
    shown: Option<FrameUniform>,
    /// The encoder holding this frame's wgpu display kernel, for the presenter to finish.
    encoder: Option<wgpu::CommandEncoder>,
}

impl Frames {
    /// A frame rendered from `uniform` was handed to a backend whose frames reach the screen
    /// `lag` frames later, and `f` says which frame it displays now: that one's uniform becomes
    /// the one on screen.
    fn submitted(
        &mut self,
        f: &terrain_core::backend::DisplayFrame,
        lag: u64,
        uniform: FrameUniform,
    ) {
        self.in_flight.push_back((f.frame_index + lag, uniform));
        while self.in_flight.len() > 4 {
            self.in_flight.pop_front();
        }
        if let Some(&(_, u)) = self.in_flight.iter().find(|(i, _)| *i == f.frame_index) {
            self.shown = Some(u);
        }
    }
}

/// Progressive refinement (panel): while nothing changes, frames advance their sample sequences
/// and the blit shows their running mean.
struct Refinement {
    /// Refine the stochastic effects (AO, soft shadows).
    progressive: bool,
    /// Accumulate jittered frames for antialiasing also where no effect is stochastic.
    antialias: bool,
    /// What the last frame was rendered from (a hash of its uniform, the world version, backend
    /// and kernel) and its index in the sequence.
    accum: Option<(u64, u32)>,
}

impl Refinement {
    /// Index of this frame in the sequence, `None` while not refining (both off, or only
    /// `progressive` on and the frame has no `stochastic` effect). `key()`, asked only while
    /// refining, hashes what the frame is rendered from: the index is 0 when that changed, else
    /// one more than the last frame's, up to a cap (so that the mean keeps following slow
    /// changes).
    fn index(&mut self, stochastic: bool, key: impl FnOnce() -> u64) -> Option<u32> {
        const MAX_INDEX: u32 = 1 << 12;
        if !(self.progressive && stochastic || self.antialias) {
            self.accum = None;
            return None;
        }
        let key = key();
        let n = match self.accum {
            Some((k, n)) if k == key => (n + 1).min(MAX_INDEX),
            _ => 0,
        };
        self.accum = Some((key, n));
        Some(n)
    }
}

/// `--script`: the steps replayed and how far the replay is.
struct Script {
    steps: Vec<Step>,
    /// The next step.
    pos: usize,
    /// Frames rendered since the last step ran (the next one waits for a frame).
    frames_since_action: u32,
}

impl Script {
    /// The next step if it is due, and then it counts as run: its time (`secs` is the time since
    /// the start) has come, a frame has been rendered since the previous step (so a slow backend
    /// cannot skip the frames a screenshot depends on), and no key the script holds is still
    /// held (`holding`).
    fn next_due(&mut self, secs: f64, holding: bool) -> Option<Step> {
        let step = self.steps.get(self.pos)?;
        if secs < step.at || self.frames_since_action == 0 || holding {
            return None;
        }
        self.pos += 1;
        self.frames_since_action = 0;
        Some(step.clone())
    }
}

/// When the viewer started.
struct Clock {
    /// `viewer::run` was called (the first-frame time counts from here).
    launch: Instant,
    /// The window and the world were made: the script's times count from here.
    start: Instant,
    /// A frame has been on screen (its time since `launch` is logged once).
    first_frame: bool,
}

impl Clock {
    /// A frame is on screen: logs the time from the launch to the first one.
    fn frame_shown(&mut self, backend: BackendKind) {
        if !self.first_frame {
            self.first_frame = true;
            log::info!(
                "viewer: first frame after {:.0} ms ({backend})",
                self.launch.elapsed().as_secs_f64() * 1e3,
            );
        }
    }
}

/// The viewer's backends, each with its own copy of the world, and the one that renders.
struct Backends {
    /// The presenter's backend (always open: its device presents the window), and the document
    /// version its world copy has (0: none).
    wgpu: render_wgpu::WgpuBackend,
    wgpu_version: u64,
    /// The OpenCL and CPU backends, opened on first use, with their world versions.
    others: HashMap<BackendKind, (Box<dyn Backend>, u64)>,
    /// The backend that renders, picks and edits.
    active: BackendKind,
    /// `--device`: for the backend the viewer started with and for OpenCL (never the CPU).
    device: Option<String>,
}

impl Backends {
    /// Opens backend `kind` unless it is open (the wgpu backend always is).
    fn open(&mut self, kind: BackendKind) -> Result<()> {
        if kind == BackendKind::Wgpu || self.others.contains_key(&kind) {
            return Ok(());
        }
        let device = (self.active == kind || kind == BackendKind::Ocl)
            .then_some(self.device.as_deref())
            .flatten()
            .filter(|_| kind != BackendKind::Cpu);
        let be = crate::backends::open(kind, device)?;
        let info = be.info();
        log::info!(
            "viewer: backend {}: {} ({})",
            info.backend,
            info.device,
            info.driver
        );
        self.others.insert(kind, (be, 0));
        Ok(())
    }

    /// Backend `kind` as a trait object (the presenter's wgpu backend or one of the others).
    fn get_mut(&mut self, kind: BackendKind) -> &mut dyn Backend {
        if kind == BackendKind::Wgpu {
            &mut self.wgpu
        } else {
            self.others
                .get_mut(&kind)
                .map(|(b, _)| b.as_mut())
                .expect("the backend is open")
        }
    }

    /// The active backend.
    fn active_mut(&mut self) -> &mut dyn Backend {
        self.get_mut(self.active)
    }

    fn active(&self) -> &dyn Backend {
        if self.active == BackendKind::Wgpu {
            &self.wgpu
        } else {
            self.others[&self.active].0.as_ref()
        }
    }

    /// After an edit through the active backend: it holds document version `version`.
    fn mark_active_current(&mut self, version: u64) {
        if self.active == BackendKind::Wgpu {
            self.wgpu_version = version;
        } else if let Some((_, ver)) = self.others.get_mut(&self.active) {
            *ver = version;
        }
    }

    /// A document version no backend holds yet.
    fn unused_version(&self) -> u64 {
        let newest = self
            .others
            .values()
            .map(|(_, v)| *v)
            .chain([self.wgpu_version])
            .max()
            .unwrap_or(0);
        newest + 1
    }
}

/// The viewer: the window, the world and its backends, the view, and what the user and the script
/// asked for. Each part that keeps several fields together is a group of its own: [`Gui`],
/// [`Backends`], [`Frames`], [`Refinement`], [`Stats`], [`Script`], [`Clock`] and
/// [`panel::Chrome`].
struct State {
    /// The window, its surface and the blit, on the wgpu backend's device.
    p: Presenter,
    gui: Gui,
    scene: Scene,
    /// The world (see `document`): its recipe, the edits, and the chunks the host holds.
    doc: Document,
    backends: Backends,
    camera: Camera,
    /// Flying: the held keys, mouse look, the speed.
    fly: Fly,
    /// Walk mode (`G`, the panel, the script's `walk`): the camera is the walker's eyes.
    walker: Option<terrain_core::collide::Walker>,
    /// A streamed world (`--stream`, `[world.stream]`): the window and pool on the active backend.
    stream: Option<streamed::ViewStream>,
    /// The ball demo (`B`, the panel): balls rolling down the terrain by batched sphere casts.
    balls: Option<balls::BallDemo>,
    /// The render size as a fraction of the window's (panel), and the CPU backend's extra factor.
    render_scale: f32,
    cpu_scale: f32,
    /// Kernels specialised to the scene's features, or the generic kernel (panel).
    specialised: bool,
    frames: Frames,
    refinement: Refinement,
    /// A world growing on the wgpu device (see `step_generation`).
    generating: Option<Generating>,
    /// The water level of the frames and what it was computed from (document version, scene's
    /// water level, level fraction, lake framing).
    water: Option<(WaterKey, f32)>,
    stats: Stats,
    /// The brush of the left button and of the script's `stroke`.
    brush: BrushSettings,
    script: Script,
    clock: Clock,
    /// Where to save the next rendered frame (the panel's button, the script's `screenshot`).
    screenshot: Option<PathBuf>,
    /// The pointer's position in the window (where a left click digs).
    cursor: (f64, f64),
    /// The last message (a failure, a save, a brush hit): the panel's top line.
    status: String,
    /// An [`Action::Quit`] ran (the script's `quit`): the event loop ends.
    quit: bool,
    chrome: panel::Chrome,
    /// Where the settings are remembered (`settings::path`).
    settings_path: Option<PathBuf>,
}

impl State {
    fn new(el: &ActiveEventLoop, opts: ViewOptions, launch: Instant) -> Result<State> {
        let attrs = Window::default_attributes()
            .with_title("isoterra")
            .with_inner_size(winit::dpi::PhysicalSize::new(opts.size.0, opts.size.1));
        let window = Arc::new(el.create_window(attrs).context("creating the window")?);
        // `--device` names the wgpu adapter only when the wgpu backend is the one asked for.
        let adapter = (opts.backend == BackendKind::Wgpu)
            .then_some(opts.device.as_deref())
            .flatten();
        let (p, wgpu) = Presenter::new(window, adapter)?;
        let gui = Gui::new(&p);
        let mut scene = opts.scene.clone();
        // A streamed world keeps its edits in the `--world` file (a stream file), and the document
        // stays an unused one-chunk world.
        let stream = match scene.world.stream {
            Some(_) => {
                let source = crate::stream_cmd::source(&scene);
                let store: Box<dyn terrain_core::stream::ChunkStore> = match &opts.world_file {
                    Some(p) => Box::new(terrain_io::stream_file::StreamFile::open(p, &source)?),
                    None => crate::stream_cmd::memory_store(),
                };
                Some(streamed::ViewStream::new(
                    store,
                    opts.world_file.clone(),
                    opts.backend,
                ))
            }
            None => None,
        };
        let doc = match (&opts.world_file, &stream) {
            (_, Some(_)) => {
                let mut one = scene.clone();
                one.world.chunks = [1, 1];
                Document::generated(&one)?
            }
            (Some(path), None) => Document::load(path, &mut scene)
                .with_context(|| format!("loading {}", path.display()))?,
            (None, None) => Document::generated(&scene)?,
        };
        let extent =
            (scene.world.chunks[0].max(scene.world.chunks[1]) * scene.world.chunk_size) as f64;
        let mut camera = match &stream {
            Some(_) => crate::stream_cmd::start_camera(&scene),
            None => scene.camera_for(&doc),
        };
        let settings_path = settings::path();
        let remembered = settings::load(settings_path.as_deref());
        let mut fly = Fly::new(extent);
        if let Some(v) = remembered.fly_speed.filter(|v| v.is_finite()) {
            fly.speed = v.clamp(0.5, 1.0e5);
        }
        if let Some(f) = remembered.fov_y_deg.filter(|f| f.is_finite()) {
            camera.fov_y_deg = f.clamp(5.0, 150.0);
        }
        let (render_scale, cpu_scale) = remembered.scales();
        let mut s = State {
            p,
            gui,
            scene,
            doc,
            backends: Backends {
                wgpu,
                wgpu_version: 0,
                others: HashMap::new(),
                active: opts.backend,
                device: opts.device.clone(),
            },
            camera,
            fly,
            walker: None,
            stream,
            balls: None,
            render_scale,
            cpu_scale,
            specialised: remembered.specialised,
            frames: Frames {
                in_flight: VecDeque::new(),
                shown: None,
                encoder: None,
            },
            refinement: Refinement {
                progressive: true,
                antialias: false,
                accum: None,
            },
            generating: None,
            water: None,
            stats: Stats::default(),
            brush: remembered.brush(),
            script: Script {
                steps: opts.script,
                pos: 0,
                frames_since_action: 0,
            },
            clock: Clock {
                launch,
                start: Instant::now(),
                first_frame: false,
            },
            screenshot: None,
            cursor: (0.0, 0.0),
            status: String::new(),
            quit: false,
            chrome: panel::Chrome {
                panel_open: remembered.panel_open,
                help: false,
                help_drawn: false,
            },
            settings_path,
        };
        s.activate(opts.backend)?;
        if s.stream.is_none() {
            s.carve_cave_if_missing();
        }
        Ok(s)
    }

    /// The cave preset on a world without a cave: dig a tunnel into the hillside at the centre
    /// (one remove stroke, an edit like any other).
    fn carve_cave_if_missing(&mut self) {
        self.finish_generation();
        if self.scene.camera.framing != terrain_core::scene::Framing::Cave
            || terrain_core::scene::find_cave(&self.doc).is_some()
        {
            return;
        }
        let d = self.doc.desc();
        let n = d.chunk_size as f64;
        let Some((lo, hi)) = terrain_core::world::Field::chunk_bounds(&self.doc) else {
            return;
        };
        let c = [
            (lo.x + hi.x) as f64 * 0.5 * n,
            n * 0.3,
            (lo.z + hi.z) as f64 * 0.5 * n,
        ];
        let mut stroke = Stroke::line(
            terrain_core::edit::BrushKind::Remove,
            [c[0] - n * 0.5, c[1], c[2]],
            [c[0] + n * 0.5, c[1], c[2]],
            (n * 0.08).max(2.0) as f32,
        );
        stroke.strength = 1.0;
        let be = self.backends.active_mut();
        match self.doc.stroke(be, &stroke) {
            Ok(_) => {
                self.backends.mark_active_current(self.doc.version);
                self.camera = self.scene.camera_for(&self.doc);
            }
            Err(e) => self.status = format!("carving the cave tunnel: {e}"),
        }
    }

    /// Makes `kind` the active backend, opening it once and bringing its world up to date.
    fn activate(&mut self, kind: BackendKind) -> Result<()> {
        self.backends.open(kind)?;
        self.finish_generation();
        if self.backends.active != kind && self.stream.is_none() {
            // The edited chunks and the undo values leave the old backend's device first.
            let old = self.backends.active_mut();
            self.doc.detach(old)?;
        }
        self.backends.active = kind;
        self.frames.in_flight.clear();
        self.sync_active()
    }

    /// Brings the active backend's world copy up to the document's version.
    fn sync_active(&mut self) -> Result<()> {
        if self.stream.is_some() {
            return self.stream_sync();
        }
        let version = self.doc.version;
        let t = Instant::now();
        let ms = if self.backends.active == BackendKind::Wgpu {
            if self.backends.wgpu_version == version {
                return Ok(());
            }
            // The presenter's backend grows the world nearest the camera first, a few chunks a
            // frame, so the window shows terrain before the whole world exists.
            let near = [self.camera.position[0], self.camera.position[2]];
            self.backends.wgpu_version = 0;
            if self.doc.begin_sync(&mut self.backends.wgpu, near)? {
                self.generating = Some(Generating {
                    version,
                    start: t,
                    per_frame: 8,
                });
                return Ok(());
            }
            self.backends.wgpu_version = version;
            None
        } else {
            let (be, v) = self
                .backends
                .others
                .get_mut(&self.backends.active)
                .expect("opened");
            if *v == version {
                return Ok(());
            }
            // The CPU backend needs every chunk on the host: copy them from the wgpu device
            // when it holds the current world, else let the CPU generator make them.
            if self.backends.active == BackendKind::Cpu && self.backends.wgpu_version == version {
                let all = self.doc.coords();
                self.doc.ensure_host(&mut self.backends.wgpu, &all)?;
                be.upload_world(&self.doc.host)?;
                *v = version;
                None
            } else {
                let ms = self.doc.sync(be.as_mut())?;
                *v = version;
                ms
            }
        };
        log::info!(
            "viewer: {} world ready ({} chunks) in {:.0} ms{}",
            self.backends.active,
            self.doc.chunk_count(),
            t.elapsed().as_secs_f64() * 1e3,
            ms.map(|m| format!(" (device {m:.2} ms)"))
                .unwrap_or_default()
        );
        Ok(())
    }

    /// Makes the next chunks of a world being generated on the wgpu device (adapting the batch to
    /// keep frames short); at the end the edited chunks go in and the world is current.
    fn step_generation(&mut self, max_chunks: Option<usize>) -> Result<()> {
        let Some(g) = self.generating.as_mut() else {
            return Ok(());
        };
        let last_ms = self.stats.frame_ms.back().copied().unwrap_or(0.0);
        if max_chunks.is_none() {
            g.per_frame = if last_ms < 40.0 {
                (g.per_frame * 2).min(256)
            } else {
                (g.per_frame / 2).max(1)
            };
        }
        let (done, total) = self
            .backends
            .wgpu
            .step_generation(max_chunks.unwrap_or(g.per_frame))?;
        if done < total {
            self.status = format!("generating: {done} / {total} chunks");
            return Ok(());
        }
        let g = self.generating.take().expect("checked");
        self.doc.finish_sync(&mut self.backends.wgpu)?;
        self.backends.wgpu_version = g.version;
        if self.status.starts_with("generating") {
            self.status.clear();
        }
        log::info!(
            "viewer: wgpu world queued on the device ({total} chunks, nearest the camera first) over {:.0} ms",
            g.start.elapsed().as_secs_f64() * 1e3
        );
        Ok(())
    }

    /// Completes a generation in progress at once (before an edit, a save or a backend switch).
    fn finish_generation(&mut self) {
        while self.generating.is_some() {
            if let Err(e) = self.step_generation(Some(usize::MAX)) {
                self.status = format!("generation failed: {e}");
                self.generating = None;
            }
        }
    }

    fn render_size(&self) -> (u32, u32) {
        let s = self.p.window.inner_size();
        let k = self.render_scale
            * if self.backends.active == BackendKind::Cpu {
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

    /// The ball demo on or off (on: balls at rest near the top of the world, in the current view's
    /// frame).
    fn toggle_balls(&mut self) {
        if self.stream.is_some() {
            self.status = "balls: not on a streamed world".into();
            return;
        }
        if let Some(b) = self.balls.take() {
            log::info!("viewer: balls off after {}", b.summary());
            return;
        }
        let (frame, _, _) = self.view_frame();
        let kernel = KernelConfig::Generic {
            precision: self.scene.world.precision,
        };
        self.balls = Some(balls::BallDemo::new(&frame, kernel));
        log::info!(
            "viewer: balls on ({} on {})",
            balls::COUNT,
            self.backends.active
        );
    }

    /// Steps the ball demo on the active backend (after its frame, so the world there is current).
    fn step_balls(&mut self, dt: f32) {
        let Some(demo) = self.balls.as_mut() else {
            return;
        };
        let Some(view) = self.frames.shown else {
            return;
        };
        let be = self.backends.active_mut();
        if let Err(e) = demo.update(be, &view, dt) {
            self.status = format!("balls stopped: {e}");
            self.balls = None;
        }
    }

    /// Renders this frame's display: for wgpu the kernel is recorded into `self.frames.encoder` (the
    /// presenter adds the blit), for OpenCL/CPU the colours are uploaded to the blit.
    /// Walk mode on or off. On: a walker stands where the camera is and falls to the ground.
    fn toggle_walk(&mut self) {
        if self.stream.is_some() && self.walker.is_none() {
            self.status = "walk mode: not on a streamed world".into();
            log::info!("viewer: {}", self.status);
            return;
        }
        match self.walker.take() {
            Some(w) => log::info!(
                "viewer: walk mode off, walker at ({:.1}, {:.1}, {:.1}), on ground {}",
                w.position.x,
                w.position.y,
                w.position.z,
                w.on_ground
            ),
            None => {
                let p = glam::DVec3::from_array(self.camera.position);
                let w = terrain_core::collide::Walker::new(p - glam::DVec3::Y * 1.6);
                log::info!(
                    "viewer: walk mode on at ({:.1}, {:.1}, {:.1})",
                    p.x,
                    p.y,
                    p.z
                );
                self.walker = Some(w);
            }
        }
    }

    /// One frame of walk mode: host copies of the chunks around the walker (fetched when missing
    /// or stale after an edit, so a hole dug under the walker is felt on the next step), the
    /// controller's fixed-timestep update from WASD / Space, and the camera at its eyes.
    fn walk_step(&mut self, dt: f64) {
        let Some(mut w) = self.walker.take() else {
            return;
        };
        let n = self.doc.desc().chunk_size as f64;
        let (cx, cz) = (
            (w.position.x / n).floor() as i32,
            (w.position.z / n).floor() as i32,
        );
        let near: Vec<terrain_core::world::ChunkCoord> = self
            .doc
            .coords()
            .into_iter()
            .filter(|c| (c.x - cx).abs() <= 1 && (c.z - cz).abs() <= 1)
            .collect();
        let be = self.backends.active_mut();
        if let Err(e) = self.doc.ensure_host(be, &near) {
            self.status = format!("walk mode: {e}");
            self.walker = Some(w);
            return;
        }
        let (f, r, _) = self.camera.basis();
        let fwd = glam::DVec2::new(f.x, f.z).normalize_or_zero();
        let right = glam::DVec2::new(r.x, r.z).normalize_or_zero();
        let k = |c| self.fly.keys.contains(&c);
        let mut wish = glam::DVec2::ZERO;
        if k(winit::keyboard::KeyCode::KeyW) {
            wish += fwd;
        }
        if k(winit::keyboard::KeyCode::KeyS) {
            wish -= fwd;
        }
        if k(winit::keyboard::KeyCode::KeyD) {
            wish += right;
        }
        if k(winit::keyboard::KeyCode::KeyA) {
            wish -= right;
        }
        let input = terrain_core::collide::WalkInput {
            wish_dir_xz: wish.normalize_or_zero(),
            jump: k(winit::keyboard::KeyCode::Space),
        };
        w.step(&self.doc.host, input, dt);
        let eye = w.position + glam::DVec3::Y * (w.height * 0.9);
        self.camera.position = eye.to_array();
        self.walker = Some(w);
    }

    /// Steps per ray of the current view: one full frame (`PixelOut` per pixel) rendered and read
    /// back on request, at the display size (the only whole frame besides a screenshot that leaves
    /// the device; the display path reads back 16 bytes).
    fn measure_steps(&mut self) {
        let (frame, _, _) = self.view_frame();
        let kernel = self.kernel();
        let be = self.backends.active_mut();
        match be.render(&frame, kernel) {
            Ok(r) => {
                let st = StepStats::of(&r.pixels);
                log::info!(
                    "viewer: steps/ray primary {:.1} (max {}), shadow {:.1} ({:.2} rays/px), reflected {:.1} ({:.2} rays/px)",
                    st.mean, st.max, st.shadow_mean, st.shadow_rays, st.reflect_mean, st.reflect_rays
                );
                self.stats.steps = Some(st);
            }
            Err(e) => self.status = format!("{} step count failed: {e}", self.backends.active),
        }
    }

    /// The frame uniform of the current view at the render size.
    fn view_frame(&mut self) -> (FrameUniform, u32, u32) {
        let (w, h) = self.render_size();
        // The water level samples the world (the lake preset: thousands of columns, from the
        // generator where the host holds no copy); computed again only when its inputs change.
        let r = &self.scene.render;
        let key = (
            self.doc.version,
            r.water_level.map(f32::to_bits),
            r.water_level_frac.to_bits(),
            self.scene.camera.framing == terrain_core::scene::Framing::Lake,
        );
        let water = match self.water {
            Some((k, v)) if k == key => v,
            _ => {
                let v = self.scene.water_level(&self.doc);
                self.water = Some((key, v));
                v
            }
        };
        let frame = match self.stream_field() {
            Some((st, water)) => {
                crate::stream_cmd::frame(&self.scene, st, &self.camera, (w, h), water)
            }
            None => self
                .scene
                .frame_with_water(&self.doc, &self.camera, w, h, water),
        };
        (frame, w, h)
    }

    /// Index of this frame in the progressive sequence: 0 after any change of the camera, the
    /// settings, the world or the backend, then counting up while they rest (the blit's mean
    /// weighs frame `n` by `1 / (n + 1)`, capped so that it keeps following slow changes).
    fn progressive_index(&mut self, frame: &FrameUniform, kernel: KernelConfig) -> Option<u32> {
        use std::hash::{Hash, Hasher};
        let f = &self.scene.render.features;
        let stochastic = f.phong && (f.ao || (f.shadows && f.soft_shadows));
        let key = || {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            bytemuck::bytes_of(frame).hash(&mut h);
            self.doc.version.hash(&mut h);
            self.stream.as_ref().map(|s| s.made).hash(&mut h);
            self.backends.active.hash(&mut h);
            kernel.label().hash(&mut h);
            self.generating.is_some().hash(&mut h);
            h.finish()
        };
        self.refinement.index(stochastic, key)
    }

    fn render_frame(&mut self) {
        let (rw, rh) = self.render_size();
        self.stream_update(rw as f64 / rh.max(1) as f64);
        let (mut frame, w, h) = self.view_frame();
        let kernel = self.kernel();
        let n = self.progressive_index(&frame, kernel);
        frame.frame_index = n.unwrap_or(0);
        self.p.blit.set_accumulation(n);
        let coords = match self.stream_field() {
            Some((st, _)) => st.slot_coords().into_iter().flatten().collect(),
            None => self.doc.coords(),
        };
        let vis = visible_chunks(
            &self.camera.frustum(w as f64 / h as f64),
            coords.iter().copied(),
            self.doc.desc().chunk_size,
            self.doc.desc().chunk_size,
        );
        self.stats.chunks_drawn = vis.len();
        self.stats.chunks_total = coords.len();
        let t = Instant::now();
        let result = if self.backends.active == BackendKind::Wgpu {
            let mut enc = self
                .p
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("viewer frame"),
                });
            let r = self
                .backends
                .wgpu
                .encode_display_frame(&mut enc, &frame, kernel);
            if let Some((buf, bw, bh)) = self.backends.wgpu.display_output() {
                self.p.blit.show_device_buffer(&self.p.device, buf, bw, bh);
            }
            self.frames.encoder = Some(enc);
            r
        } else {
            let r = self.backends.active_mut().render_display(&frame, kernel);
            if let Ok(f) = &r {
                if let Some(c) = &f.colors {
                    self.p.blit.upload(&self.p.device, &self.p.queue, c, w, h);
                }
            }
            r
        };
        match result {
            Ok(f) => {
                self.stats.render_ms = t.elapsed().as_secs_f64() * 1e3;
                self.stats.gpu_ms = f.gpu_ms;
                self.stats.read_back = f.bytes_read_back;
                self.stats.uploaded = self.p.blit.last_upload_bytes;
                let lag = self.backends.active().display_lag();
                self.frames.submitted(&f, lag, frame);
            }
            Err(e) => self.status = format!("{} render failed: {e}", self.backends.active),
        }
        self.script.frames_since_action += 1;
    }

    /// Saves the frame on screen (read back on request: the one time a whole frame leaves the
    /// device).
    fn take_screenshot(&mut self, path: PathBuf) {
        let be = self.backends.active_mut();
        match be.read_display() {
            Ok((w, h, colors)) => {
                let bytes: Vec<u8> = bytemuck::cast_slice(&colors).to_vec();
                match image::save_buffer(&path, &bytes, w, h, image::ExtendedColorType::Rgba8) {
                    Ok(()) => log::info!(
                        "viewer: screenshot {} ({w}x{h}, {})",
                        path.display(),
                        self.backends.active
                    ),
                    Err(e) => self.status = format!("screenshot {}: {e}", path.display()),
                }
            }
            Err(e) => self.status = format!("screenshot: {e}"),
        }
        if !self.status.is_empty() && self.status.starts_with("screenshot") {
            log::info!("viewer: {}", self.status);
        }
    }

    /// Applies the brush at window pixel (x, y): the pick reads the displayed frame's hit
    /// distance at that pixel (4 bytes from the device).
    fn click(&mut self, x: f64, y: f64) {
        self.finish_generation();
        let Some(frame) = self.frames.shown else {
            return;
        };
        let s = self.p.window.inner_size();
        let px = ((x / s.width.max(1) as f64) * frame.width as f64) as u32;
        let py = ((y / s.height.max(1) as f64) * frame.height as f64) as u32;
        if px >= frame.width || py >= frame.height {
            return;
        }
        let t = Instant::now();
        let be = self.backends.active_mut();
        let dist = match be.pick(px, py) {
            Ok(p) => p.dist,
            Err(e) => {
                self.status = format!("pick failed: {e}");
                return;
            }
        };
        let Some(dist) = dist else {
            self.status = "click: no terrain under the cursor".into();
            return;
        };
        let ray = primary_ray(&frame, px, py);
        let o = DVec3::new(
            frame.frame_origin[0] as f64,
            frame.frame_origin[1] as f64,
            frame.frame_origin[2] as f64,
        );
        let p = o
            + DVec3::new(ray.o.x as f64, ray.o.y as f64, ray.o.z as f64)
            + DVec3::new(ray.d.x as f64, ray.d.y as f64, ray.d.z as f64) * dist as f64;
        self.brush_stroke_since(t, p, None);
    }

    /// Applies the brush (kind, radius, strength, falloff of the panel) at `from`, swept to `to`
    /// when given: the edit of a click, and of the script's `stroke`.
    fn brush_stroke(&mut self, from: DVec3, to: Option<[f64; 3]>) {
        self.finish_generation();
        self.brush_stroke_since(Instant::now(), from, to);
    }

    /// [`State::brush_stroke`], its time reported from `t` (a click counts its pick).
    fn brush_stroke_since(&mut self, t: Instant, p: DVec3, to: Option<[f64; 3]>) {
        let mut stroke = Stroke::sphere(self.brush.kind.core(), p.into(), self.brush.radius);
        stroke.to = to;
        stroke.strength = self.brush.strength.clamp(0.0, 1.0);
        stroke.falloff = self.brush.falloff.clamp(0.0, 1.0);
        if self.stream.is_some() {
            self.status = match self.stream_stroke(&stroke) {
                Ok(touched) => format!(
                    "brush at ({:.1}, {:.1}, {:.1}) on the streamed world: {} chunks, {:.2} ms",
                    p.x,
                    p.y,
                    p.z,
                    touched.len(),
                    t.elapsed().as_secs_f64() * 1e3
                ),
                Err(e) => format!("brush failed: {e}"),
            };
            log::info!("viewer: {}", self.status);
            return;
        }
        let be = self.backends.active_mut();
        match self.doc.stroke(be, &stroke) {
            Ok((touched, path)) => {
                self.backends.mark_active_current(self.doc.version);
                let to = to
                    .map(|q| format!(" to ({:.1}, {:.1}, {:.1})", q[0], q[1], q[2]))
                    .unwrap_or_default();
                self.status = format!(
                    "brush at ({:.1}, {:.1}, {:.1}){to}: {} chunks, {:.2} ms ({})",
                    p.x,
                    p.y,
                    p.z,
                    touched.len(),
                    t.elapsed().as_secs_f64() * 1e3,
                    match path {
                        document::EditPath::Device => "on the device",
                        document::EditPath::Host => "on host copies",
                    }
                );
                log::info!("viewer: {}", self.status);
            }
            Err(e) => {
                self.status = format!("brush failed: {e}");
                log::warn!("viewer: {}", self.status);
            }
        }
    }

    /// Undoes (or redoes) the newest stroke through the active backend.
    fn undo_redo(&mut self, redo: bool) {
        self.finish_generation();
        let label = if redo { "redo" } else { "undo" };
        if self.stream.is_some() {
            self.status = format!("{label}: a streamed world keeps no history");
            return;
        }
        let be = self.backends.active_mut();
        self.status = match self.doc.undo_redo(be, redo) {
            Ok(Some(t)) => {
                self.backends.mark_active_current(self.doc.version);
                format!("{label}: {} chunks", t.len())
            }
            Ok(None) => format!("nothing to {label}"),
            Err(e) => format!("{label} failed: {e}"),
        };
    }

    /// Replaces the document (regenerate, load) and brings the active backend up to date.
    fn replace_document(&mut self, doc: Document) {
        self.generating = None;
        // A new world ends the stream (its edits stored); a streamed scene starts a new one.
        self.stream_finish();
        self.stream = self.scene.world.stream.map(|_| {
            streamed::ViewStream::new(
                crate::stream_cmd::memory_store(),
                None,
                self.backends.active,
            )
        });
        self.doc = doc;
        if let Some(note) = &self.doc.lock_note {
            self.status = note.clone();
        }
        self.doc.version = self.backends.unused_version();
        self.camera = self.scene.camera_for(&self.doc);
        if let Err(e) = self.sync_active() {
            self.status = format!("upload failed: {e}");
        }
        self.carve_cave_if_missing();
    }

    /// The settings to remember (see `settings`).
    fn settings(&self) -> settings::ViewerSettings {
        settings::ViewerSettings {
            panel_open: self.chrome.panel_open,
            render_scale: self.render_scale,
            cpu_scale: self.cpu_scale,
            specialised: self.specialised,
            brush_kind: self.brush.kind.label().into(),
            brush_radius: self.brush.radius,
            brush_strength: self.brush.strength,
            brush_falloff: self.brush.falloff,
            fly_speed: Some(self.fly.speed),
            fov_y_deg: Some(self.camera.fov_y_deg),
        }
    }

    /// Writes the settings file (when the window closes); a failure is a warning, never an error.
    fn save_settings(&self) {
        let Some(path) = &self.settings_path else {
            return;
        };
        match settings::save(path, &self.settings()) {
            Ok(()) => log::info!("viewer: settings saved to {}", path.display()),
            Err(e) => log::warn!("viewer settings {}: not saved: {e}", path.display()),
        }
    }

    /// Saves the world to `path` (the panel's button and Ctrl+S: `action::WORLD_FILE` in the
    /// working directory; the script's `save`).
    fn save_world(&mut self, path: &std::path::Path) {
        self.finish_generation();
        if self.stream.is_some() {
            self.status = match self.stream_save(path) {
                Ok(m) => m,
                Err(e) => format!("save failed: {e:#}"),
            };
            log::info!("viewer: {}", self.status);
            return;
        }
        self.status = match self.doc.save_status(self.backends.active_mut(), path) {
            Ok(m) => m,
            Err(e) => format!("save failed: {e:#}"),
        };
        log::info!("viewer: {}", self.status);
    }

    /// Opens a file dropped on the window (or the script's `open`): a `.isoterra` world, a `.png`
    /// heightmap or a `.npy` volume (iso 0.5), through the same loaders as `--world` and `isoterra
    /// import` with their default options. A file that does not open leaves the world as it was
    /// and says why in the panel.
    fn open_file(&mut self, path: &std::path::Path) {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        let mut scene = self.scene.clone();
        let opened: Result<Document> = match ext.as_str() {
            "isoterra" => Document::load(path, &mut scene),
            "png" => terrain_io::import::heightmap(path, &Default::default())
                .map_err(anyhow::Error::from)
                .map(|w| imported(w, format!("heightmap {}", path.display()), &mut scene)),
            "npy" => terrain_io::import::npy(path, &Default::default())
                .map_err(anyhow::Error::from)
                .map(|w| {
                    imported(
                        w,
                        format!("volume {} (iso 0.5)", path.display()),
                        &mut scene,
                    )
                }),
            _ => Err(anyhow::anyhow!(
                "{}: not a world file, heightmap or volume (drop a .isoterra, .png or .npy)",
                path.display()
            )),
        };
        match opened.and_then(|d| {
            scene.validate()?;
            Ok(d)
        }) {
            Ok(d) => {
                self.scene = scene;
                self.finish_generation();
                self.status.clear();
                self.replace_document(d);
                if ext == "isoterra" {
                    self.doc.relock(path);
                }
                if self.status.is_empty() {
                    self.status = format!(
                        "opened {} ({}x{} chunks of {}^3)",
                        path.display(),
                        self.scene.world.chunks[0],
                        self.scene.world.chunks[1],
                        self.scene.world.chunk_size
                    );
                }
                log::info!("viewer: {}", self.status);
            }
            Err(e) => {
                self.status = format!("open failed: {e:#}");
                log::warn!("viewer: {}", self.status);
            }
        }
    }

    fn run_script(&mut self, el: &ActiveEventLoop) {
        while let Some(step) = self
            .script
            .next_due(self.clock.start.elapsed().as_secs_f64(), self.fly.holding())
        {
            log::info!("viewer: script line {}: {:?}", step.line, step.action);
            self.apply(step.action);
            if self.quit {
                el.exit();
                return;
            }
        }
    }

    fn redraw(&mut self, el: &ActiveEventLoop) {
        let dt = self.stats.tick(Instant::now());
        if self.walker.is_some() {
            self.walk_step(dt);
        } else {
            self.fly.update(&mut self.camera, dt);
        }
        self.fly.advance_held(dt);
        self.run_script(el);
        if self.quit || self.p.is_minimised() {
            return;
        }
        if let Err(e) = self.step_generation(None) {
            self.status = format!("generation failed: {e}");
            self.generating = None;
        }
        self.render_frame();
        self.step_balls(dt as f32);
        let input = self.gui.winit.take_egui_input(&self.p.window);
        let ctx = self.gui.ctx.clone();
        let out = ctx.run_ui(input, |ui| {
            for a in self.panel(ui) {
                self.apply(a);
            }
            if let Some(a) = self.chrome.help_overlay(ui.ctx()) {
                self.apply(a);
            }
            // Over the rendered frame only (the panel covers the rest of the window).
            if let (Some(b), Some(view)) = (&self.balls, &self.frames.shown) {
                let clip = ui.available_rect_before_wrap();
                b.draw(ui.ctx(), view, ui.ctx().content_rect().size(), clip);
            }
        });
        let encoder = self.frames.encoder.take().unwrap_or_else(|| {
            self.p
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("viewer frame"),
                })
        });
        let timed = self.backends.active == BackendKind::Wgpu && self.stats.read_back > 0;
        self.gui.present(&mut self.p, encoder, out);
        if self.backends.active == BackendKind::Wgpu {
            self.backends.wgpu.after_display_submit(timed);
        }
        if self.frames.shown.is_some() {
            self.clock.frame_shown(self.backends.active);
        }
        if let Some(path) = self.screenshot.take() {
            self.take_screenshot(path);
        }
    }
}

/// An imported world (a dropped heightmap or volume) as a document, the scene describing it.
fn imported(world: terrain_core::world::World, from: String, scene: &mut Scene) -> Document {
    let wd = terrain_io::worldfile::WorldDoc::imported(world, from.clone());
    wd.apply_to_scene(scene);
    Document::whole(wd.into_world(), from)
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.state.is_some() {
            return;
        }
        let Some(opts) = self.opts.take() else { return };
        match State::new(el, opts, self.launch) {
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
        let consumed = s.gui.winit.on_window_event(&s.p.window, &event).consumed;
        match event {
            WindowEvent::CloseRequested => el.exit(),
            WindowEvent::DroppedFile(path) => {
                log::info!("viewer: dropped {}", path.display());
                s.apply(Action::Open(path));
            }
            WindowEvent::HoveredFile(path) => {
                s.status = format!("drop to open {}", path.display());
            }
            WindowEvent::HoveredFileCancelled if s.status.starts_with("drop to open") => {
                s.status.clear();
            }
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
                let question = event.state == ElementState::Pressed
                    && !consumed
                    && !event.repeat
                    && event.logical_key == winit::keyboard::Key::Character("?".into());
                if question {
                    s.apply(Action::Help);
                }
                if let PhysicalKey::Code(code) = event.physical_key {
                    use winit::keyboard::KeyCode as K;
                    match event.state {
                        ElementState::Pressed => {
                            let first = !s.fly.keys.contains(&code) && !consumed;
                            let ctrl = s.fly.keys.contains(&K::ControlLeft)
                                || s.fly.keys.contains(&K::ControlRight);
                            if let Some(a) = action::for_key(code, ctrl).filter(|_| first) {
                                s.apply(a);
                            }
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
                    s.apply(Action::Click(x, y));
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

    fn exiting(&mut self, _el: &ActiveEventLoop) {
        if let Some(s) = &mut self.state {
            s.stream_finish();
            s.save_settings();
        }
    }

    fn about_to_wait(&mut self, _el: &ActiveEventLoop) {
        if let Some(s) = &self.state {
            s.p.window.request_redraw();
        }
    }
}
