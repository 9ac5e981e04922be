//! What a user of the viewer feels, measured on the viewer's own code path (issue 11): presented
//! frame time, launch to first complete frame, stroke to visible, and bytes read back per frame.
//!
//! How: the world is the viewer's [`Document`], made on the backend's device (`Document::sync`);
//! frames are the viewer's display frames, shown by the viewer's [`Blit`] into an offscreen texture
//! of the window's usual format (`Bgra8Unorm`). A wgpu frame is the display kernel and the blit in one
//! submission; an OpenCL frame is `render_display` (double-buffered RGBA8 read-back) plus the upload
//! and the blit. Each frame is submitted and waited for, so the time is an upper bound of what a
//! swapchain with two frames in flight shows; the `frame-interval` rows measure that too (frame i
//! submitted before frame i − 1 is waited for). Kernel time is the device's clock.
//! "Launch to first frame" runs `isoterra first-frame` as a child process: process start, device,
//! kernel compilation, generation of the world and one complete display frame.

use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use terrain_core::backend::Backend;
use terrain_core::edit::{BrushKind, Stroke};
use terrain_core::reference::raygen::primary_ray;
use terrain_core::scene::Scene;

use crate::backends::BackendKind;
use crate::bench::BenchReport;
use crate::viewer::document::Document;
use crate::viewer::present::Blit;

/// The offscreen target's format: what the viewer's surface uses on Vulkan/X11.
pub const TARGET_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Bgra8Unorm;

#[derive(Serialize, Deserialize, Clone, Debug, Default)]
pub struct InteractiveRow {
    pub backend: String,
    /// `presented-frame`, `frame-interval`, `first-frame`, `stroke`.
    pub what: String,
    pub width: u32,
    pub height: u32,
    pub samples: usize,
    pub kernel_ms_median: Option<f64>,
    pub ms_median: f64,
    pub ms_p99: f64,
    pub ms_max: f64,
    /// Bytes read back from the device per frame (median).
    pub read_back_per_frame: u64,
    /// Host bytes uploaded to the presenting device per frame.
    pub uploaded_per_frame: u64,
    pub detail: String,
    /// `stroke` rows: what the stroke adds to the frames that show it (median over strokes of
    /// stroke-to-visible minus the same frames presented without a stroke just before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub added_ms_median: Option<f64>,
}

pub(crate) use terrain_core::stats::percentile;

/// The offscreen stand-in for the window: a texture of the window's format and the viewer's blit.
pub struct Offscreen {
    pub blit: Blit,
    /// Read back by the tests (the view keeps the texture alive for the bench).
    #[cfg_attr(not(test), allow(dead_code))]
    tex: wgpu::Texture,
    view: wgpu::TextureView,
    size: (u32, u32),
    /// Timestamps around the blit's render pass, where the device has timestamp queries.
    timer: Option<BlitTimer>,
}

/// Two timestamps around the blit's render pass, resolved and copied into a small buffer that
/// [`BlitTimer::read_ms`] maps after the frame was waited for.
pub struct BlitTimer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    period_ns: f32,
}

impl BlitTimer {
    fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Option<BlitTimer> {
        if !device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        let buf = |label, usage| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 16,
                usage,
                mapped_at_creation: false,
            })
        };
        Some(BlitTimer {
            set: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("blit timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: buf(
                "blit timestamps resolved",
                wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            ),
            readback: buf(
                "blit timestamps read back",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            period_ns: queue.get_timestamp_period(),
        })
    }

    fn resolve(&self, enc: &mut wgpu::CommandEncoder) {
        enc.resolve_query_set(&self.set, 0..2, &self.resolve, 0);
        enc.copy_buffer_to_buffer(&self.resolve, 0, &self.readback, 0, 16);
    }

    /// The last waited-for frame's blit in ms of device time.
    pub fn read_ms(&self, device: &wgpu::Device) -> Option<f64> {
        self.readback.map_async(wgpu::MapMode::Read, .., |_| {});
        device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .ok()?;
        let ticks: Option<[u64; 2]> = self.readback.get_mapped_range(..).ok().map(|data| {
            let t: &[u64] = bytemuck::cast_slice(&data);
            [t[0], t[1]]
        });
        self.readback.unmap();
        let ticks = ticks?;
        (ticks[1] > ticks[0]).then(|| (ticks[1] - ticks[0]) as f64 * self.period_ns as f64 / 1e6)
    }
}

impl Offscreen {
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, w: u32, h: u32) -> Offscreen {
        // As the viewer does where its surface allows storage: the blit as a compute pass.
        let storage = crate::viewer::present::storage_blit_format(device, TARGET_FORMAT);
        let tex = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("offscreen target"),
            size: wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: TARGET_FORMAT,
            // COPY_SRC: the tests read it back.
            usage: wgpu::TextureUsages::COPY_SRC
                | if storage {
                    wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::STORAGE_BINDING
                } else {
                    wgpu::TextureUsages::RENDER_ATTACHMENT
                },
            view_formats: &[],
        });
        Offscreen {
            blit: if storage {
                Blit::with_storage_target(device, TARGET_FORMAT)
            } else {
                Blit::new(device, TARGET_FORMAT)
            },
            view: tex.create_view(&Default::default()),
            tex,
            size: (w, h),
            timer: BlitTimer::new(device, queue),
        }
    }
}

/// One presented frame of the active backend; returns (kernel ms, bytes read back, bytes uploaded).
/// `count` frames, each [`present_frame`]d in turn.
fn present_frames(
    wgpu: &mut render_wgpu::WgpuBackend,
    other: &mut Option<Box<dyn Backend>>,
    off: &mut Offscreen,
    frame: &terrain_core::FrameUniform,
    kernel: terrain_core::KernelConfig,
    count: u64,
) -> Result<()> {
    for _ in 0..count {
        present_frame(
            wgpu,
            other.as_mut().map(|b| b.as_mut() as &mut dyn Backend),
            off,
            frame,
            kernel,
        )?;
    }
    Ok(())
}

pub fn present_frame(
    wgpu: &mut render_wgpu::WgpuBackend,
    other: Option<&mut dyn Backend>,
    off: &mut Offscreen,
    frame: &terrain_core::FrameUniform,
    kernel: terrain_core::KernelConfig,
) -> Result<(Option<f64>, u64, u64)> {
    let (gpu, read, up, idx) = submit_frame(wgpu, other, off, frame, kernel)?;
    wait_frame(wgpu, idx)?;
    Ok((gpu, read, up))
}

/// Waits until the presenting device has finished submission `idx`.
pub fn wait_frame(wgpu: &render_wgpu::WgpuBackend, idx: wgpu::SubmissionIndex) -> Result<()> {
    wgpu.device()
        .poll(wgpu::PollType::Wait {
            submission_index: Some(idx),
            timeout: None,
        })
        .map_err(|e| anyhow::anyhow!("waiting for the frame: {e}"))?;
    Ok(())
}

/// [`present_frame`] without the wait: the frame is submitted, its submission returned.
pub fn submit_frame(
    wgpu: &mut render_wgpu::WgpuBackend,
    other: Option<&mut dyn Backend>,
    off: &mut Offscreen,
    frame: &terrain_core::FrameUniform,
    kernel: terrain_core::KernelConfig,
) -> Result<(Option<f64>, u64, u64, wgpu::SubmissionIndex)> {
    let device = wgpu.device().clone();
    let queue = wgpu.queue().clone();
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("presented frame"),
    });
    let (gpu, read, up) = match other {
        None => {
            let f = wgpu.encode_display_frame(&mut enc, frame, kernel)?;
            let (buf, w, h) = wgpu.display_output().context("no display buffer")?;
            off.blit.show_device_buffer(&device, buf, w, h);
            (f.gpu_ms, f.bytes_read_back, 0)
        }
        Some(be) => {
            let f = be.render_display(frame, kernel)?;
            let up = match &f.colors {
                Some(c) => {
                    off.blit
                        .upload(&device, &queue, c, frame.width, frame.height);
                    c.len() as u64 * 4
                }
                None => 0,
            };
            (f.gpu_ms, f.bytes_read_back, up)
        }
    };
    let timestamps = off.timer.as_ref().map(|t| &t.set);
    off.blit
        .encode_timed(&queue, &mut enc, &off.view, off.size, false, timestamps);
    if let Some(t) = &off.timer {
        t.resolve(&mut enc);
    }
    let idx = queue.submit([enc.finish()]);
    wgpu.after_display_submit(read > 0);
    Ok((gpu, read, up, idx))
}

fn scene_for(args: &crate::bench::BenchArgs) -> Result<Scene> {
    let (cw, cd) = crate::parse_pair(&args.chunks, "--chunks")?;
    let mut scene = Scene::load("overview")?;
    scene.set_world_size([cw, cd], args.chunk_size);
    scene.validate()?;
    Ok(scene)
}

/// The interactive rows for every backend of `backends` (wgpu presents in every case).
pub fn run(
    args: &crate::bench::BenchArgs,
    backends: &[BackendKind],
    mut launches: Vec<InteractiveRow>,
    report: &mut BenchReport,
) -> Result<()> {
    let scene = scene_for(args)?;
    let frames = args.interactive_frames.max(1);
    let mut wgpu = render_wgpu::WgpuBackend::new(&render_wgpu::WgpuOptions {
        adapter: args.device.clone(),
        verbose: false,
        ..Default::default()
    })?;
    crate::backends::hold_clocks_for(&wgpu.info().device);
    crate::backends::wait_for_clock_hold();
    let mut doc = Document::generated(&scene)?;
    for &b in backends {
        let mut other: Option<Box<dyn Backend>> = match b {
            BackendKind::Wgpu => None,
            _ => Some(crate::backends::open(b, args.device.as_deref())?),
        };
        let t = Instant::now();
        let gen_ms = match other.as_mut() {
            None => doc.sync(&mut wgpu)?,
            Some(be) => doc.sync(be.as_mut())?,
        };
        log::info!(
            "bench: {b}: world of {} chunks made on the device in {:.0} ms wall ({} device)",
            doc.chunk_count(),
            t.elapsed().as_secs_f64() * 1e3,
            gen_ms.map(|m| format!("{m:.2} ms")).unwrap_or("n/a".into())
        );
        for &(w, h) in &[(1920u32, 1080u32), (3840, 2160)] {
            let frame = scene.frame(&doc, w, h);
            let kernel = scene.kernel_config();
            let mut off = Offscreen::new(wgpu.device(), wgpu.queue(), w, h);
            let mut times = Vec::new();
            let mut kernels = Vec::new();
            let mut reads = Vec::new();
            let mut blits = Vec::new();
            let mut up = 0;
            for i in 0..frames + args.warmup {
                let t = Instant::now();
                let (g, r, u) = present_frame(
                    &mut wgpu,
                    other.as_mut().map(|b| b.as_mut() as &mut dyn Backend),
                    &mut off,
                    &frame,
                    kernel,
                )?;
                if i >= args.warmup {
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                    if let Some(b) = off.timer.as_ref().and_then(|t| t.read_ms(wgpu.device())) {
                        blits.push(b);
                    }
                    if let Some(g) = g {
                        kernels.push(g);
                    }
                    reads.push(r as f64);
                    up = u;
                }
            }
            let n = times.len();
            let row = InteractiveRow {
                backend: b.to_string(),
                what: "presented-frame".into(),
                width: w,
                height: h,
                samples: n,
                kernel_ms_median: (!kernels.is_empty()).then(|| percentile(&mut kernels, 0.5)),
                ms_median: percentile(&mut times, 0.5),
                ms_p99: percentile(&mut times, 0.99),
                ms_max: percentile(&mut times, 1.0),
                read_back_per_frame: percentile(&mut reads, 0.5) as u64,
                uploaded_per_frame: up,
                added_ms_median: None,
                detail: format!(
                    "overview, all effects, {}; the blit ({} pass) {} of device time (median)",
                    kernel.label(),
                    if off.blit.is_compute() {
                        "compute"
                    } else {
                        "render"
                    },
                    if blits.is_empty() {
                        "n/a".to_string()
                    } else {
                        format!("{:.3} ms", percentile(&mut blits, 0.5))
                    }
                ),
            };
            log::info!(
                "bench: {b:5} presented {w}x{h}: median {:.3} ms, p99 {:.3} ms, kernel {}, read back {} B/frame ({})",
                row.ms_median,
                row.ms_p99,
                row.kernel_ms_median.map(|k| format!("{k:.3} ms")).unwrap_or("n/a".into()),
                row.read_back_per_frame,
                row.detail
            );
            report.interactive.push(row);
            // The same frames as a swapchain with two images shows them: frame i is submitted
            // before frame i − 1 is waited for; the time is the interval between completions.
            let mut intervals = Vec::new();
            let mut pending: Option<wgpu::SubmissionIndex> = None;
            let mut last: Option<Instant> = None;
            for i in 0..frames + args.warmup {
                let (_, _, _, idx) = submit_frame(
                    &mut wgpu,
                    other.as_mut().map(|b| b.as_mut() as &mut dyn Backend),
                    &mut off,
                    &frame,
                    kernel,
                )?;
                if let Some(prev) = pending.replace(idx) {
                    wait_frame(&wgpu, prev)?;
                    // Completion to completion: the first completion only starts the clock.
                    let now = Instant::now();
                    if let (Some(t), true) = (last, i > args.warmup) {
                        intervals.push((now - t).as_secs_f64() * 1e3);
                    }
                    last = Some(now);
                }
            }
            if let Some(prev) = pending {
                wait_frame(&wgpu, prev)?;
            }
            let row = InteractiveRow {
                backend: b.to_string(),
                what: "frame-interval".into(),
                width: w,
                height: h,
                samples: intervals.len(),
                kernel_ms_median: (!kernels.is_empty()).then(|| percentile(&mut kernels, 0.5)),
                ms_median: percentile(&mut intervals, 0.5),
                ms_p99: percentile(&mut intervals, 0.99),
                ms_max: percentile(&mut intervals, 1.0),
                read_back_per_frame: percentile(&mut reads, 0.5) as u64,
                uploaded_per_frame: up,
                added_ms_median: None,
                detail: "two frames in flight, as a swapchain shows them: the interval between \
                         completions (the frame rate the window shows)"
                    .into(),
            };
            log::info!(
                "bench: {b:5} frame interval {w}x{h}: median {:.3} ms, p99 {:.3} ms",
                row.ms_median,
                row.ms_p99
            );
            report.interactive.push(row);
        }
        // Stroke to visible: pick the centre pixel, dig there, render the next frame and wait for it.
        let (w, h) = (1920, 1080);
        let mut off = Offscreen::new(wgpu.device(), wgpu.queue(), w, h);
        let mut times = Vec::new();
        let mut device_ms = Vec::new();
        let mut added = Vec::new();
        let mut paths: std::collections::BTreeSet<String> = std::collections::BTreeSet::new();
        let mut first = None;
        for i in 0..args.strokes.max(1) {
            let mut cam = scene.camera_for(&doc);
            cam.yaw_deg += i as f64 * 3.0;
            let frame = scene.frame_for_camera(&doc, &cam, w, h);
            let kernel = scene.kernel_config();
            present_frame(
                &mut wgpu,
                other.as_mut().map(|b| b.as_mut() as &mut dyn Backend),
                &mut off,
                &frame,
                kernel,
            )?;
            // The same frames without a stroke: what stroke to visible would be without it.
            let lag = other.as_ref().map_or(0, |b| b.display_lag());
            let t_plain = Instant::now();
            present_frames(&mut wgpu, &mut other, &mut off, &frame, kernel, lag + 1)?;
            let plain_ms = t_plain.elapsed().as_secs_f64() * 1e3;
            let be: &mut dyn Backend = match other.as_mut() {
                None => &mut wgpu,
                Some(b) => b.as_mut(),
            };
            let (px, py) = (w / 2, h / 2);
            let Some(d) = be.pick(px, py)?.dist else {
                continue;
            };
            let ray = primary_ray(&frame, px, py);
            let o = frame.frame_origin;
            let p = [
                o[0] as f64 + ray.o.x as f64 + ray.d.x as f64 * d as f64,
                o[1] as f64 + ray.o.y as f64 + ray.d.y as f64 * d as f64,
                o[2] as f64 + ray.o.z as f64 + ray.d.z as f64 * d as f64,
            ];
            let stroke = Stroke::sphere(BrushKind::Remove, p, 6.0);
            let t = Instant::now();
            let fetched_before = doc.host.chunk_count();
            let (_, path) = doc.stroke(be, &stroke)?;
            paths.insert(format!("{path:?}"));
            // Visible: the frame rendered after the stroke is on screen (a backend that hands
            // over frame n − 1 needs its lag in extra frames).
            let lag = be.display_lag();
            present_frames(&mut wgpu, &mut other, &mut off, &frame, kernel, lag + 1)?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let be: &mut dyn Backend = match other.as_mut() {
                None => &mut wgpu,
                Some(b) => b.as_mut(),
            };
            if let Some(g) = doc.last_ticket().and_then(|t| be.edit_gpu_ms(t)) {
                device_ms.push(g);
            }
            if doc.host.chunk_count() > fetched_before && first.is_none() {
                first = Some(ms);
            } else {
                times.push(ms);
                added.push(ms - plain_ms);
            }
        }
        if times.is_empty() {
            bail!("bench: no stroke hit terrain");
        }
        let n = times.len();
        let row = InteractiveRow {
            backend: b.to_string(),
            what: "stroke".into(),
            width: w,
            height: h,
            samples: n,
            kernel_ms_median: (!device_ms.is_empty()).then(|| percentile(&mut device_ms, 0.5)),
            ms_median: percentile(&mut times, 0.5),
            ms_p99: percentile(&mut times, 0.99),
            ms_max: percentile(&mut times, 1.0),
            read_back_per_frame: 0,
            uploaded_per_frame: 0,
            added_ms_median: Some(percentile(&mut added, 0.5)),
            detail: format!(
                "remove r=6 at the picked centre pixel, until the frame rendered after it is shown (OpenCL: \
                 two frames, its colours lag one) (edit path: {}); kernel ms = the \
                 stroke's device work (gather, brush, scatter, occupancy, boxes) by timestamps; strokes that \
                 first fetched host copies excluded (first: {})",
                paths.into_iter().collect::<Vec<_>>().join(", "),
                first.map(|f| format!("{f:.2} ms")).unwrap_or("none".into())
            ),
        };
        log::info!(
            "bench: {b:5} stroke to visible: median {:.2} ms, max {:.2} ms, added to its frames {:.3} ms",
            row.ms_median,
            row.ms_max,
            row.added_ms_median.unwrap_or(f64::NAN)
        );
        report.interactive.push(row);
        if !launches.is_empty() {
            report.interactive.push(launches.remove(0));
        }
    }
    Ok(())
}

/// `isoterra first-frame`: open the backend, make the world on it, render one display frame and
/// wait for its pixels; prints the phases on stdout. Its parent times the whole process. For
/// OpenCL the line ends with the program builds (`; programs built …`, see
/// `render_ocl::BuildStats`): which programs, from source or the program cache, in how long.
pub fn first_frame(
    backend: BackendKind,
    device: Option<&str>,
    scene: &Scene,
    size: (u32, u32),
) -> Result<()> {
    fn phases(
        be: &mut dyn Backend,
        t0: Instant,
        scene: &Scene,
        size: (u32, u32),
    ) -> Result<String> {
        let t_open = t0.elapsed().as_secs_f64() * 1e3;
        let mut doc = Document::generated(scene)?;
        let gen = doc.sync(be)?;
        let t_world = t0.elapsed().as_secs_f64() * 1e3;
        let frame = scene.frame(&doc, size.0, size.1);
        let f = be.render_display(&frame, scene.kernel_config())?;
        // The frame is complete when its pixels can be read: one pixel's distance (a wait).
        be.pick(size.0 / 2, size.1 / 2)?;
        let t_frame = t0.elapsed().as_secs_f64() * 1e3;
        Ok(format!(
            "open {t_open:.0} ms, world {:.0} ms (device {}), first frame {:.0} ms (kernel {}), in-process total {t_frame:.0} ms",
            t_world - t_open,
            gen.map(|g| format!("{g:.2} ms")).unwrap_or("n/a".into()),
            t_frame - t_world,
            f.gpu_ms.map(|g| format!("{g:.2} ms")).unwrap_or("n/a".into()),
        ))
    }
    let t0 = Instant::now();
    let line = match backend {
        // Opened here rather than through `backends::open`, to read its build tally afterwards.
        BackendKind::Ocl => {
            let mut be = render_ocl::OclBackend::new(&crate::backends::ocl_options(device))
                .context("starting the OpenCL backend")?;
            let line = phases(&mut be, t0, scene, size)?;
            format!("{line}; {}", be.build_stats())
        }
        _ => phases(
            crate::backends::open_for_launch(backend, device)?.as_mut(),
            t0,
            scene,
            size,
        )?,
    };
    println!("{line}");
    Ok(())
}

/// The launch rows of every backend of `backends` ([`launch_row`]), in order. The bench calls this
/// before it opens any device: on the H100 a child's OpenCL kernels ran 100–300× slower while the
/// bench process held contexts of its own (world 11.3 s and first frame 217 ms of kernel time, against
/// 37 ms and 2 ms for the same `first-frame` started alone, 2026-12-25), which is not what a user
/// launching the viewer sees.
pub fn launch_rows(
    args: &crate::bench::BenchArgs,
    backends: &[BackendKind],
) -> Result<Vec<InteractiveRow>> {
    backends.iter().map(|&b| launch_row(args, b)).collect()
}

/// Launch to first complete frame of backend `b`: `args.launches` fresh `isoterra first-frame`
/// processes, each timed from spawn to exit.
fn launch_row(args: &crate::bench::BenchArgs, b: BackendKind) -> Result<InteractiveRow> {
    let exe = std::env::current_exe().context("finding the isoterra binary")?;
    let mut times = Vec::new();
    let mut detail = String::new();
    for _ in 0..args.launches.max(1) {
        let mut cmd = Command::new(&exe);
        cmd.args([
            "first-frame",
            "--backend",
            b.name(),
            "--chunks",
            &args.chunks,
        ])
        .args(["--chunk-size", &args.chunk_size.to_string()]);
        if let Some(d) = &args.device {
            cmd.args(["--device", d]);
        }
        let t = Instant::now();
        let out = cmd.output().context("running isoterra first-frame")?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if !out.status.success() {
            bail!(
                "isoterra first-frame --backend {b} failed:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        detail = String::from_utf8_lossy(&out.stdout).trim().to_string();
        times.push(ms);
    }
    let n = times.len();
    let row = InteractiveRow {
        backend: b.to_string(),
        what: "first-frame".into(),
        width: 1920,
        height: 1080,
        samples: n,
        kernel_ms_median: None,
        ms_median: percentile(&mut times, 0.5),
        ms_p99: percentile(&mut times, 0.99),
        ms_max: percentile(&mut times, 1.0),
        read_back_per_frame: 0,
        uploaded_per_frame: 0,
        added_ms_median: None,
        detail,
    };
    log::info!(
        "bench: {b:5} launch to first frame: median {:.0} ms",
        row.ms_median
    );
    Ok(row)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads back a `w × h` texture of 4-byte texels (rows padded to 256 bytes by the copy).
    fn read_texture(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        tex: &wgpu::Texture,
        (w, h): (u32, u32),
    ) -> Vec<[u8; 4]> {
        let row = (w * 4).div_ceil(256) * 256;
        let buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("texture read-back"),
            size: (row * h) as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            tex.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buf,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(h),
                },
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
        queue.submit([enc.finish()]);
        buf.map_async(wgpu::MapMode::Read, .., |_| {});
        device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .expect("poll");
        let data = buf.get_mapped_range(..).expect("mapped").to_vec();
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (y, x)))
            .map(|(y, x)| {
                let i = (y * row + x * 4) as usize;
                [data[i], data[i + 1], data[i + 2], data[i + 3]]
            })
            .collect()
    }

    /// The compute blit shows exactly the frame's colours: the display kernel and the blit in one
    /// submission (as the viewer and the bench record them), the offscreen target read back and
    /// compared with the display buffer's RGBA8 words (the target is BGRA); and it equals the
    /// full-screen render pass on a target of another size (nearest-neighbour scaling).
    #[test]
    fn compute_blit_shows_the_display_frame() {
        render_wgpu::ensure_runtime_dir();
        let require = std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1");
        let mut wgpu = match render_wgpu::WgpuBackend::new(&Default::default()) {
            Ok(b) => b,
            Err(e) if require => panic!("ISOTERRA_REQUIRE_GPU=1 but no wgpu device: {e}"),
            Err(e) => {
                eprintln!("SKIPPED compute_blit_shows_the_display_frame [no wgpu device]: {e}");
                return;
            }
        };
        let device = wgpu.device().clone();
        let queue = wgpu.queue().clone();
        if !crate::viewer::present::storage_blit_format(&device, TARGET_FORMAT) {
            // Such a device never takes the compute path.
            eprintln!("SKIPPED compute_blit_shows_the_display_frame [no storage Bgra8Unorm]");
            return;
        }
        let mut scene = Scene::load("overview").expect("preset");
        scene.set_world_size([2, 2], 16);
        let mut doc = Document::generated(&scene).expect("document");
        doc.sync(&mut wgpu).expect("world on the device");
        let (w, h) = (48u32, 27u32);
        let frame = scene.frame(&doc, w, h);
        let kernel = scene.kernel_config();
        let mut off = Offscreen::new(&device, &queue, w, h);
        assert!(off.blit.is_compute());
        present_frame(&mut wgpu, None, &mut off, &frame, kernel).expect("frame");
        let (_, _, words) = wgpu.read_display().expect("display colours");
        let shown = read_texture(&device, &queue, &off.tex, (w, h));
        let want: Vec<[u8; 4]> = words
            .iter()
            .map(|c| {
                let b = c.to_le_bytes();
                [b[2], b[1], b[0], 255]
            })
            .collect();
        assert_eq!(
            shown, want,
            "the compute blit's target differs from the frame"
        );
        assert!(
            want.iter().any(|p| *p != want[0]),
            "the frame is one colour: nothing was rendered"
        );
        // Scaled onto a larger target: compute pass and render pass give the same pixels.
        let (dw, dh) = (100u32, 61u32);
        let target = |usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some("blit target"),
                size: wgpu::Extent3d {
                    width: dw,
                    height: dh,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: TARGET_FORMAT,
                usage: usage | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            })
        };
        let mut images = Vec::new();
        for compute in [true, false] {
            let (tex, mut blit) = if compute {
                (
                    target(
                        wgpu::TextureUsages::RENDER_ATTACHMENT
                            | wgpu::TextureUsages::STORAGE_BINDING,
                    ),
                    Blit::with_storage_target(&device, TARGET_FORMAT),
                )
            } else {
                (
                    target(wgpu::TextureUsages::RENDER_ATTACHMENT),
                    Blit::new(&device, TARGET_FORMAT),
                )
            };
            assert_eq!(blit.is_compute(), compute);
            blit.upload(&device, &queue, &words, w, h);
            let mut enc = device.create_command_encoder(&Default::default());
            let view = tex.create_view(&Default::default());
            blit.encode(&queue, &mut enc, &view, (dw, dh), false);
            queue.submit([enc.finish()]);
            images.push(read_texture(&device, &queue, &tex, (dw, dh)));
        }
        assert_eq!(
            images[0], images[1],
            "compute and render blits differ when scaling"
        );
    }
}
