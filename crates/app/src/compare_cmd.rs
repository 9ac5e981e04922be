//! `isoterra compare`: one scene, one world, several backends, the differences of every pair.

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Result};
use terrain_core::compare::{compare, write_diff_images};
use terrain_core::scene::Scene;

use crate::backends::BackendKind;

pub fn run(
    scene: &Scene,
    backends: &[BackendKind],
    w: u32,
    h: u32,
    device: Option<&str>,
    diff_dir: Option<&Path>,
) -> Result<()> {
    if backends.len() < 2 {
        let names: Vec<&str> = backends.iter().map(|b| b.name()).collect();
        bail!("compare needs at least two backends, got {names:?}");
    }
    let t = Instant::now();
    let total = (scene.world.chunks[0] * scene.world.chunks[1]) as usize;
    let world = crate::progress::counted(format!("generating {total} chunks"), total, |done| {
        scene.build_world_with_progress(done)
    })?;
    log::info!(
        "scene {}: {} chunks generated in {:.1} s",
        scene.name,
        world.chunk_count(),
        t.elapsed().as_secs_f64()
    );
    let frame = scene.frame(&world, w, h);
    let mut outs = Vec::new();
    for &b in backends {
        let mut be = crate::backends::open(b, device)?;
        let info = be.info();
        be.upload_world(&world)?;
        let t = Instant::now();
        let r = be.render(&frame, scene.kernel_config())?;
        log::info!(
            "{b}: {} — {:.2} s{}",
            info.device,
            t.elapsed().as_secs_f64(),
            r.gpu_ms
                .map(|g| format!(" (kernel {g:.3} ms)"))
                .unwrap_or_default()
        );
        outs.push((b, r.pixels));
    }
    println!("| pair | hit/miss mismatches | voxel id mismatches | max rel. distance | mean rel. distance | max colour diff | mean colour diff | unwritten |");
    println!("|---|---|---|---|---|---|---|---|");
    for (i, (rname, reference)) in outs.iter().enumerate() {
        for (name, px) in &outs[i + 1..] {
            let s = compare(reference, px);
            println!(
                "| {rname} vs {name} | {} | {} | {:.3e} | {:.3e} | {} | {:.4} | {} |",
                s.hit_mismatch,
                s.voxel_mismatch,
                s.max_rel_dist,
                s.mean_rel_dist,
                s.max_color,
                s.mean_color,
                s.unwritten
            );
            if let Some(dir) = diff_dir {
                if s.max_color > 0 || s.voxel_mismatch > 0 {
                    let stem = format!("{}-{rname}-vs-{name}", scene.name);
                    let paths = write_diff_images(dir, &stem, w, h, reference, px)?;
                    log::info!("diff images: {paths:?}");
                }
            }
        }
    }
    Ok(())
}
