//! `bench --sections flight` (issue 13): a scripted streamed flight. The `overview` preset's
//! generator at `--chunk-size`, streamed (`terrain_core::stream`) in a window of radius
//! `--stream-radius` chunks with `--stream-budget` chunks made per frame, while the camera flies a
//! straight line at `--flight-speed` voxels/s for `--flight-seconds` of simulated time at
//! `--flight-hz` frames per second (every frame rendered at `--flight-size` with the display
//! kernel, then one pixel picked so that the frame's wall time is the device's real time).
//!
//! Reported: frame time median, p99 and max (stream update + frame + pick, wall), the display
//! kernel's median, chunks made and slots reused, the pool's occupancy over the flight and the
//! device memory at the start, once the pool is full, and at the end. **Holes**: at
//! `--flight-checks` frames spread over the flight, a second backend of the same kind makes the
//! window's chunks as a dense world (`generate_world`) and displays the same frame; every pixel's
//! colour must equal the streamed frame's, else the frame had a hole. (The check's read-backs and
//! the second backend are outside the timed frames.)
//!
//! Timing lives here, never in tests.

use std::fmt::Write as _;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use terrain_core::camera::Camera;
use terrain_core::resident::GenSpec;
use terrain_core::scene::Scene;
use terrain_core::stream::{MemoryStore, StreamConfig, StreamSource, Streamer};

use crate::backends::BackendKind;
use crate::bench::{BenchArgs, BenchReport};
use terrain_core::stats::percentile;

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct FlightRow {
    pub backend: String,
    pub chunk_size: u32,
    pub radius: u32,
    pub pool: usize,
    pub budget: usize,
    pub width: u32,
    pub height: u32,
    pub frames: usize,
    /// Simulated seconds of flight and voxels flown.
    pub seconds: f64,
    pub distance: f64,
    pub ms_median: f64,
    pub ms_p99: f64,
    pub ms_max: f64,
    pub kernel_ms_median: Option<f64>,
    pub generated: usize,
    pub evicted: usize,
    /// Device memory at the start, when the pool first filled, and at the end.
    pub device_bytes: [Option<u64>; 3],
    /// `(frame, resident slots)` every 1/20 of the flight.
    pub occupancy: Vec<(usize, usize)>,
    /// Checked frames, and those with a pixel differing from the dense render (and how many).
    pub checks: usize,
    pub checks_with_holes: usize,
    pub hole_pixels: usize,
}

/// The flight's camera at time `t` (seconds): a straight line at 1.5 chunks above the ground's
/// base, heading 30° off +z, looking 12° down.
fn camera_at(n: f64, speed: f64, t: f64) -> Camera {
    let (dx, dz) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
    Camera {
        position: [0.5 * n + dx * speed * t, 1.5 * n, 0.5 * n + dz * speed * t],
        yaw_deg: 30.0,
        pitch_deg: -12.0,
        fov_y_deg: 60.0,
    }
}

pub fn run(args: &BenchArgs, backends: &[BackendKind], report: &mut BenchReport) -> Result<()> {
    let (w, h) = crate::parse_pair(&args.flight_size, "--flight-size")?;
    crate::check_count(args.stream_budget, "--stream-budget")?;
    let mut scene = Scene::load("overview")?;
    scene.set_world_size([1, 1], args.chunk_size);
    scene.validate()?;
    let source = StreamSource {
        desc: scene.world_desc(),
        params: scene.generator(),
        seed: scene.world.seed,
    };
    let n = args.chunk_size as f64;
    let frames = (args.flight_seconds * args.flight_hz).round().max(1.0) as usize;
    let dt = 1.0 / args.flight_hz;
    let cfg = StreamConfig::with_radius(args.stream_radius, args.stream_budget);
    let kernel = scene.kernel_config();
    for &b in backends.iter().filter(|&&b| b != BackendKind::Cpu) {
        let mut be = crate::backends::open(b, args.device.as_deref())?;
        let mut check = crate::backends::open(b, args.device.as_deref())?;
        let start_bytes = be.gpu_memory_bytes();
        let mut st = Streamer::begin(
            be.as_mut(),
            source.clone(),
            cfg,
            Box::new(MemoryStore::default()),
        )
        .with_context(|| format!("{b}: starting the stream"))?;
        let every = (frames / 20).max(1);
        let check_every = (frames / args.flight_checks.max(1)).max(1);
        let (mut times, mut kernel_ms) = (Vec::with_capacity(frames), Vec::new());
        let mut occupancy = Vec::new();
        let (mut generated, mut evicted) = (0, 0);
        let mut filled_bytes = None;
        let (mut checks, mut holes, mut hole_pixels) = (0, 0, 0);
        let water = scene.water_level(&st);
        for i in 0..frames {
            let cam = camera_at(n, args.flight_speed, i as f64 * dt);
            let t = Instant::now();
            let s = st.update(be.as_mut(), &cam, w as f64 / h as f64)?;
            let frame = crate::stream_cmd::frame(&scene, &st, &cam, (w, h), water);
            let shown = be.render_display(&frame, kernel)?;
            be.pick(w / 2, h / 2)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            kernel_ms.extend(shown.gpu_ms);
            generated += s.generated;
            evicted += s.evicted;
            if filled_bytes.is_none()
                && s.resident == s.pool.min(st.window().1.iter().product::<u32>() as usize)
            {
                filled_bytes = Some(be.gpu_memory_bytes());
            }
            if i % every == 0 || i + 1 == frames {
                occupancy.push((i, s.resident));
            }
            if i > 0 && i % check_every == 0 {
                let (origin, dims) = st.window();
                check
                    .generate_world(&GenSpec {
                        desc: source.desc,
                        params: source.params.clone(),
                        seed: source.seed,
                        origin,
                        extent: dims,
                    })
                    .with_context(|| format!("{b}: the dense world of a checked frame"))?;
                // Twice each: a backend that shows frame n - 1 then shows this frame.
                let mut shown = Vec::new();
                for x in [&mut be, &mut check] {
                    x.render_display(&frame, kernel)?;
                    x.render_display(&frame, kernel)?;
                    shown.push(x.read_display()?.2);
                }
                let differ = shown[0]
                    .iter()
                    .zip(&shown[1])
                    .filter(|(a, b)| a != b)
                    .count();
                checks += 1;
                holes += (differ > 0) as usize;
                hole_pixels += differ;
            }
        }
        let mut sorted = times.clone();
        let row = FlightRow {
            backend: b.to_string(),
            chunk_size: args.chunk_size,
            radius: st.radius(),
            pool: st.stats().pool,
            budget: cfg.budget,
            width: w,
            height: h,
            frames,
            seconds: frames as f64 * dt,
            distance: frames as f64 * dt * args.flight_speed,
            ms_median: percentile(&mut sorted, 0.5),
            ms_p99: percentile(&mut sorted, 0.99),
            ms_max: percentile(&mut sorted, 1.0),
            kernel_ms_median: (!kernel_ms.is_empty()).then(|| percentile(&mut kernel_ms, 0.5)),
            generated,
            evicted,
            device_bytes: [start_bytes, filled_bytes.flatten(), be.gpu_memory_bytes()],
            occupancy,
            checks,
            checks_with_holes: holes,
            hole_pixels,
        };
        log::info!(
            "bench: {b:5} flight: {} frames, median {:.2} ms, p99 {:.2} ms, max {:.2} ms; {} chunks made, {} slots reused; {} of {} checked frames with holes",
            row.frames, row.ms_median, row.ms_p99, row.ms_max, row.generated, row.evicted,
            row.checks_with_holes, row.checks
        );
        report.flight.push(row);
    }
    Ok(())
}

fn mib(b: Option<u64>) -> String {
    b.map_or("–".into(), |b| {
        format!("{:.0}", b as f64 / (1 << 20) as f64)
    })
}

pub fn markdown(rows: &[FlightRow]) -> String {
    let mut s = String::new();
    if rows.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "\n## Streamed flight (issue 13)\n\n\
         | backend | chunk | radius | pool | budget | size | frames (s) | median ms | p99 ms | max ms | kernel ms | made | reused | MiB start / full / end | holes |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {}³ | {} | {} | {} | {}×{} | {} ({:.0}) | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} / {} / {} | {} of {} frames ({} px) |",
            r.backend,
            r.chunk_size,
            r.radius,
            r.pool,
            r.budget,
            r.width,
            r.height,
            r.frames,
            r.seconds,
            r.ms_median,
            r.ms_p99,
            r.ms_max,
            r.kernel_ms_median.map_or("–".into(), |k| format!("{k:.3}")),
            r.generated,
            r.evicted,
            mib(r.device_bytes[0]),
            mib(r.device_bytes[1]),
            mib(r.device_bytes[2]),
            r.checks_with_holes,
            r.checks,
            r.hole_pixels
        );
    }
    for r in rows {
        let occ: Vec<String> = r
            .occupancy
            .iter()
            .map(|(f, n)| format!("{f}:{n}"))
            .collect();
        let _ = writeln!(
            s,
            "\n- {} pool occupancy (frame:slots): {}",
            r.backend,
            occ.join(" ")
        );
    }
    s
}
