//! The lighting rows of `bench --sections render` (issue 15): what ambient occlusion, soft shadows
//! and the lamp cost, and how fast secondary rays are against primary rays on the same frame.
//!
//! Three kernels per scene and size, all with the hierarchical walk, each specialised to its
//! features: `primary` (Phong, triplanar, bump; no secondary rays), `ao` (the same plus
//! `ao_rays` AO rays per hit) and `full` (AO, soft sun shadows, water with reflections: the target
//! row). AO rays per second are the AO frame's extra kernel time divided into the AO rays it traced
//! (counted by the kernel itself, `PixelOut::secondary_rays`), so the ratio to primary rays per
//! second compares the same work a ray does, on the same frame.

use std::fmt::Write as _;

use anyhow::Result;
use serde::{Deserialize, Serialize};
use terrain_core::backend::Backend;
use terrain_core::compare::StepStats;
use terrain_core::scene::Scene;
use terrain_core::world::World;

use crate::bench::time_frames;

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct LightRow {
    pub backend: String,
    pub scene: String,
    pub width: u32,
    pub height: u32,
    /// AO rays per primary hit of the `ao` and `full` kernels.
    pub ao_rays: u32,
    /// Kernel ms (device clock, median) of the three kernels.
    pub primary_ms: f64,
    pub ao_ms: f64,
    pub full_ms: f64,
    /// Primary rays per second of the `primary` kernel.
    pub primary_rays_per_s: f64,
    /// AO rays traced per pixel (mean) and AO rays per second of extra kernel time.
    pub ao_rays_per_pixel: f64,
    pub ao_rays_per_s: f64,
    /// Mean steps per AO ray.
    pub ao_mean_steps: f64,
}

/// Times the three lighting kernels of `scene` at `w`×`h` on `be` (its world already uploaded).
#[allow(clippy::too_many_arguments)]
pub fn rows(
    be: &mut dyn Backend,
    backend: &str,
    name: &str,
    scene: &Scene,
    world: &World,
    (w, h): (u32, u32),
    warmup: usize,
    frames: usize,
) -> Result<LightRow> {
    let base = |ao: bool, full: bool| {
        let mut s = scene.clone();
        let f = &mut s.render.features;
        f.occupancy = true;
        f.tight_box = true;
        f.bricks = true;
        f.phong = true;
        f.triplanar = true;
        f.bump = true;
        f.cube = false;
        f.lamp = false;
        f.ao = ao;
        f.shadows = full;
        f.soft_shadows = full;
        f.water = full;
        f.reflections = full;
        s
    };
    let mut time = |s: &Scene| -> Result<(f64, StepStats)> {
        let frame = s.frame(world, w, h);
        let (gmed, _, wall, last) = time_frames(be, &frame, s.kernel_config(), warmup, frames)?;
        Ok((gmed.unwrap_or(wall), StepStats::of(&last.pixels)))
    };
    let primary = base(false, false);
    let ao = base(true, false);
    let (primary_ms, _) = time(&primary)?;
    let (ao_ms, ao_stats) = time(&ao)?;
    let (full_ms, _) = time(&base(true, true))?;
    let pixels = w as f64 * h as f64;
    // The `ao` kernel traces no sun shadow rays, so its "shadow" rays are exactly its AO rays.
    let ao_rays = ao_stats.shadow_rays * pixels;
    let extra_s = (ao_ms - primary_ms).max(1e-6) * 1e-3;
    let row = LightRow {
        backend: backend.into(),
        scene: name.into(),
        width: w,
        height: h,
        ao_rays: ao.render.ao_rays,
        primary_ms,
        ao_ms,
        full_ms,
        primary_rays_per_s: pixels / (primary_ms * 1e-3),
        ao_rays_per_pixel: ao_stats.shadow_rays,
        ao_rays_per_s: ao_rays / extra_s,
        ao_mean_steps: ao_stats.shadow_mean,
    };
    log::info!(
        "bench: {backend:5} {name:10} {w}x{h} light: primary {primary_ms:.3} ms, +{} AO {ao_ms:.3} ms, full {full_ms:.3} ms; AO rays {:.2}/px at {:.0} Mrays/s vs primary {:.0} Mrays/s",
        row.ao_rays,
        row.ao_rays_per_pixel,
        row.ao_rays_per_s / 1e6,
        row.primary_rays_per_s / 1e6
    );
    Ok(row)
}

/// The markdown section of the lighting rows (empty when there are none).
pub fn markdown(rows: &[LightRow]) -> String {
    let mut s = String::new();
    if rows.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "\n## Light: ambient occlusion and soft shadows — kernel ms\n\n\
         `primary`: Phong, triplanar, bump, no secondary rays; `+AO`: the same with the AO rays;\n\
         `full`: AO, soft sun shadows (one ray towards a point of the sun's disc), water and\n\
         reflections. AO rays/s: AO rays traced (counted by the kernel) over the extra kernel time of\n\
         `+AO`; the ratio is against the primary rays/s of `primary` on the same frame.\n\n\
         | scene | size | backend | primary | +AO (rays) | full | primary Mrays/s | AO Mrays/s | AO / primary | steps per AO ray |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {}×{} | {} | {:.3} | {:.3} ({}) | {:.3} | {:.0} | {:.0} | {:.2}× | {:.1} |",
            r.scene,
            r.width,
            r.height,
            r.backend,
            r.primary_ms,
            r.ao_ms,
            r.ao_rays,
            r.full_ms,
            r.primary_rays_per_s / 1e6,
            r.ao_rays_per_s / 1e6,
            r.ao_rays_per_s / r.primary_rays_per_s.max(1.0),
            r.ao_mean_steps
        );
    }
    s
}
