//! The sparse-storage rows of `bench --sections render` (issue 13): what a world holds dense and
//! sparse (a brick table and only the 4³-voxel bricks with surface, `terrain_core::sparse`), what
//! the packing costs on the host, and what the same frame costs on the device in either storage.
//!
//! Per scene and backend: the world is uploaded sparse, every size is timed with the kernel of the
//! `bricks` render row (every effect, the hierarchical walk), so each sparse frame time stands next to
//! the dense one of the same run (`RenderRow` with variant `bricks`).

use std::fmt::Write as _;
use std::time::Instant;

use anyhow::Result;
use serde::{Deserialize, Serialize};
use terrain_core::backend::Backend;
use terrain_core::packed::{PackedWorld, PagePolicy, Storage};
use terrain_core::scene::Scene;
use terrain_core::world::World;

use crate::bench::{time_frames, RenderRow};

#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct SparseRow {
    pub backend: String,
    pub scene: String,
    pub chunks: usize,
    /// Sample bytes of the dense chunks stored densely, and sparsely (table, constant bricks and
    /// stored bricks).
    pub dense_sample_bytes: usize,
    pub sparse_sample_bytes: usize,
    /// Bricks with surface (stored) out of all bricks of the dense chunks.
    pub stored_bricks: usize,
    pub bricks: usize,
    /// Host time of packing the world sparsely (ms): the backend's upload (layout, occupancy and
    /// pages, `Backend::last_pack`), or the layout alone where the backend does not report it.
    pub pack_ms: f64,
    /// Device memory the backend reports with the sparse world uploaded.
    pub device_bytes: Option<u64>,
    /// Kernel ms (median) of the `bricks` variant per size, sparse storage: `(w, h, ms)`.
    pub frames: Vec<(u32, u32, f64)>,
}

/// Uploads `world` sparsely to `be` and times `scene` (the `bricks` variant, as `variant_scene`
/// makes it) at every size. Leaves the sparse world uploaded.
#[allow(clippy::too_many_arguments)]
pub fn rows(
    be: &mut dyn Backend,
    backend: &str,
    name: &str,
    variant_scene: &Scene,
    world: &World,
    sizes: &[(u32, u32)],
    warmup: usize,
    frames: usize,
) -> Result<SparseRow> {
    let dense = PackedWorld::layout(world, PagePolicy::PerChunk)?;
    be.upload_world_as(world, Storage::Sparse)?;
    // The backend's own packing where it reports it; the world is packed here only where not.
    let pack = match be.last_pack() {
        Some(p) => p,
        None => {
            let t = Instant::now();
            let sparse = PackedWorld::layout_storage(world, PagePolicy::PerChunk, Storage::Sparse)?;
            terrain_core::backend::HostPack {
                sparse: sparse.sparse_stats,
                ms: t.elapsed().as_secs_f64() * 1e3,
            }
        }
    };
    let pack_ms = pack.ms;
    let mut times = Vec::new();
    for &(w, h) in sizes {
        let frame = variant_scene.frame(world, w, h);
        let (gmed, _, wall, _) =
            time_frames(be, &frame, variant_scene.kernel_config(), warmup, frames)?;
        times.push((w, h, gmed.unwrap_or(wall)));
    }
    let st = pack.sparse;
    let row = SparseRow {
        backend: backend.into(),
        scene: name.into(),
        chunks: world.chunk_count(),
        dense_sample_bytes: dense.page_words.iter().sum::<usize>() * 4,
        sparse_sample_bytes: st.words * 4,
        stored_bricks: st.stored,
        bricks: st.bricks,
        pack_ms,
        device_bytes: be.gpu_memory_bytes(),
        frames: times,
    };
    log::info!(
        "bench: {backend:5} {name:10} sparse: {:.1} MiB of samples (dense {:.1} MiB), {} of {} bricks stored, packed in {pack_ms:.0} ms; frames {:?}",
        row.sparse_sample_bytes as f64 / (1 << 20) as f64,
        row.dense_sample_bytes as f64 / (1 << 20) as f64,
        row.stored_bricks,
        row.bricks,
        row.frames
    );
    Ok(row)
}

/// The markdown section of the sparse rows (empty when there are none), with the dense `bricks`
/// frame of the same run beside each sparse one.
pub fn markdown(rows: &[SparseRow], render: &[RenderRow]) -> String {
    let mut s = String::new();
    if rows.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "\n## Sparse storage — samples held and the same frame in either storage\n\n\
         Sparse: a table of 4³-voxel bricks per chunk; only bricks with surface store their 5³\n\
         samples, empty ones point at a shared constant brick (`terrain_core::sparse`). Frames:\n\
         kernel ms of the `bricks` variant (every effect), dense from the render rows of this run.\n\n\
         | scene | backend | chunks | dense MiB | sparse MiB | sparse / dense | bricks stored | pack ms | size | dense ms | sparse ms | sparse / dense |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let mib = |b: usize| b as f64 / (1 << 20) as f64;
    for r in rows {
        for &(w, h, ms) in &r.frames {
            let dense = render
                .iter()
                .find(|x| {
                    x.backend == r.backend
                        && x.scene == r.scene
                        && x.width == w
                        && x.height == h
                        && x.variant == "bricks"
                })
                .map(|x| x.gpu_ms_median.unwrap_or(x.wall_ms_median));
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.1} | {:.1} | {:.2} | {:.1}% | {:.0} | {w}×{h} | {} | {ms:.3} | {} |",
                r.scene,
                r.backend,
                r.chunks,
                mib(r.dense_sample_bytes),
                mib(r.sparse_sample_bytes),
                r.sparse_sample_bytes as f64 / r.dense_sample_bytes.max(1) as f64,
                100.0 * r.stored_bricks as f64 / r.bricks.max(1) as f64,
                r.pack_ms,
                dense.map_or("–".into(), |d| format!("{d:.3}")),
                dense.map_or("–".into(), |d| format!("{:.2}×", ms / d)),
            );
        }
    }
    s
}

/// One world size of `bench --sections sparse`: what its samples take dense and sparse.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct SparseWorldRow {
    pub backend: String,
    pub chunks: [u32; 2],
    pub chunk_size: u32,
    pub precision: String,
    /// Sample bytes of every chunk stored densely (what a dense resident world needs).
    pub dense_sample_bytes: u64,
    /// Sample bytes of the same chunks stored sparsely, and the bricks stored.
    pub sparse_sample_bytes: u64,
    pub stored_bricks: u64,
    pub bricks: u64,
    /// Generation in strips that fit the device densely: kernel ms summed (when the backend
    /// times its kernels) and wall-clock seconds of generating the strips.
    pub generate_gpu_ms: Option<f64>,
    pub generate_wall_s: f64,
    /// Host seconds of fetching the strips' chunks and packing them sparsely (0 where the world
    /// was packed on the device).
    pub fetch_pack_s: f64,
    /// Packed on the device (`sparse::device_generate_sparse`: the world stays resident
    /// sparsely and `generate_wall_s` includes the packing); false: strips fetched and packed on
    /// the host (nothing stays resident).
    #[serde(default)]
    pub device_packed: bool,
    /// Device memory the backend reports with the sparse world resident (device packing only).
    #[serde(default)]
    pub resident_bytes: Option<u64>,
    /// Kernel ms (median) of the scene's frame at 1920×1080 seen from the camera that frames the
    /// first world of the sweep (the same view at every size), sparse world resident.
    #[serde(default)]
    pub same_view_ms: Option<f64>,
    /// The same frame with the far view on (`features.lod`, the scene's `lod_pixels`): far chunks
    /// walked in cells of 2³ and 4³ voxels.
    #[serde(default)]
    pub same_view_lod_ms: Option<f64>,
}

/// Chunks per strip: as many whole rows of `depth` chunks as fit in `budget` bytes of samples.
fn strip_width(desc: &terrain_core::world::WorldDesc, depth: u32, budget: u64) -> u32 {
    let per_chunk = terrain_core::resident::sample_words(desc) as u64 * 4;
    ((budget / (per_chunk * depth as u64).max(1)) as u32).max(1)
}

/// Generates `chunks` worlds on `be` strip by strip (each strip replaces the last on the device),
/// fetches every strip's chunks and packs them sparsely on the host: the dense and sparse sample
/// bytes of worlds larger than what the device holds densely, and what generating them costs.
pub fn world_rows(
    be: &mut dyn Backend,
    backend: &str,
    scene: &Scene,
    worlds: &[(u32, u32)],
    strip_budget: u64,
) -> Result<Vec<SparseWorldRow>> {
    use rayon::prelude::*;
    use terrain_core::world::ChunkData;
    let mut rows = Vec::new();
    // The camera of the sweep's first world: the same view at every size.
    let mut first = scene.clone();
    if let Some(&(wx, wz)) = worlds.first() {
        first.set_world_size([wx, wz], scene.world.chunk_size);
    }
    let cam = first.camera_for(&first.gen_spec());
    for &(wx, wz) in worlds {
        let mut s = scene.clone();
        s.set_world_size([wx, wz], scene.world.chunk_size);
        s.validate()?;
        let desc = s.world_desc();
        if be.pack_device().is_some() {
            rows.push(device_row(be, backend, &s, &cam)?);
            continue;
        }
        let strip = strip_width(&desc, wz, strip_budget).min(wx);
        let (mut gpu_ms, mut timed, mut gen_s, mut pack_s) = (0.0, true, 0.0, 0.0);
        let mut stats = terrain_core::sparse::SparseStats::default();
        let mut dense_bytes = 0u64;
        let mut x0 = 0;
        while x0 < wx {
            let w = strip.min(wx - x0);
            // One strip of the scene's world.
            let mut spec = s.gen_spec();
            spec.origin.x += x0 as i32;
            spec.extent = [w, wz];
            let t = Instant::now();
            match be.generate_world(&spec)? {
                Some(ms) => gpu_ms += ms,
                None => timed = false,
            }
            gen_s += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let chunks = be.fetch_chunks(&spec.coords())?;
            let per: Vec<(terrain_core::sparse::SparseStats, u64)> = chunks
                .par_iter()
                .map(|c| match &c.data {
                    ChunkData::Dense { samples, occupancy } => (
                        terrain_core::sparse::pack(&desc, samples, occupancy).1,
                        samples.len() as u64 * 4,
                    ),
                    ChunkData::Uniform { .. } => Default::default(),
                })
                .collect();
            for (st, d) in per {
                stats += st;
                dense_bytes += d;
            }
            pack_s += t.elapsed().as_secs_f64();
            x0 += w;
        }
        let row = SparseWorldRow {
            backend: backend.into(),
            chunks: [wx, wz],
            chunk_size: desc.chunk_size,
            precision: desc.precision.label().into(),
            dense_sample_bytes: dense_bytes,
            sparse_sample_bytes: stats.words as u64 * 4,
            stored_bricks: stats.stored as u64,
            bricks: stats.bricks as u64,
            generate_gpu_ms: timed.then_some(gpu_ms),
            generate_wall_s: gen_s,
            fetch_pack_s: pack_s,
            device_packed: false,
            resident_bytes: None,
            same_view_ms: None,
            same_view_lod_ms: None,
        };
        log::info!(
            "bench: {backend:5} sparse world {wx}x{wz} of {}^3 {}: dense {:.0} MiB, sparse {:.0} MiB ({:.1}% of bricks stored); generated in {:.2} s ({}), fetched and packed in {:.2} s",
            desc.chunk_size,
            row.precision,
            dense_bytes as f64 / (1 << 20) as f64,
            row.sparse_sample_bytes as f64 / (1 << 20) as f64,
            100.0 * stats.stored as f64 / stats.bricks.max(1) as f64,
            gen_s,
            row.generate_gpu_ms
                .map_or("no kernel clock".into(), |m| format!("{m:.1} ms of kernels")),
            pack_s
        );
        rows.push(row);
    }
    Ok(rows)
}

/// One world size made sparsely on the device (`Backend::pack_device`): generation and packing
/// timed together, the resident memory, and the same view's frame.
fn device_row(
    be: &mut dyn Backend,
    backend: &str,
    s: &Scene,
    cam: &terrain_core::camera::Camera,
) -> Result<SparseWorldRow> {
    let spec = s.gen_spec();
    let desc = spec.desc;
    let t = Instant::now();
    let dev = be.pack_device().expect("checked by the caller");
    let pack = terrain_core::sparse::device_generate_sparse(dev, &spec)?;
    let gen_s = t.elapsed().as_secs_f64();
    let frame = s.frame_for_camera(&spec, cam, 1920, 1080);
    let (gmed, _, wall, _) = time_frames(be, &frame, s.kernel_config(), 2, 5)?;
    let mut far = s.clone();
    far.render.features.lod = true;
    let frame = far.frame_for_camera(&spec, cam, 1920, 1080);
    let (lod_med, _, lod_wall, _) = time_frames(be, &frame, far.kernel_config(), 2, 5)?;
    let per_chunk = terrain_core::resident::sample_words(&desc) as u64 * 4;
    let row = SparseWorldRow {
        backend: backend.into(),
        chunks: s.world.chunks,
        chunk_size: desc.chunk_size,
        precision: desc.precision.label().into(),
        dense_sample_bytes: pack.dense_chunks as u64 * per_chunk,
        sparse_sample_bytes: pack.sparse.words as u64 * 4,
        stored_bricks: pack.sparse.stored as u64,
        bricks: pack.sparse.bricks as u64,
        generate_gpu_ms: pack.generate_gpu_ms,
        generate_wall_s: gen_s,
        fetch_pack_s: 0.0,
        device_packed: true,
        resident_bytes: be.gpu_memory_bytes(),
        same_view_ms: Some(gmed.unwrap_or(wall)),
        same_view_lod_ms: Some(lod_med.unwrap_or(lod_wall)),
    };
    log::info!(
        "bench: {backend:5} sparse world {}x{} of {}^3 {} packed on the device: {:.0} MiB of samples ({:.1}% of bricks stored), {} MiB resident, made in {:.2} s ({} strips; phases s: generate {:.3}, tables {:.3}, place {:.3}, copy {:.3}, install {:.3}), same view {:.3} ms, with the far view {:.3} ms",
        row.chunks[0],
        row.chunks[1],
        desc.chunk_size,
        row.precision,
        row.sparse_sample_bytes as f64 / (1 << 20) as f64,
        100.0 * pack.sparse.stored as f64 / pack.sparse.bricks.max(1) as f64,
        row.resident_bytes.map_or("?".into(), |b| format!("{:.0}", b as f64 / (1 << 20) as f64)),
        gen_s,
        pack.strips,
        pack.phases.generate_s,
        pack.phases.tables_s,
        pack.phases.place_s,
        pack.phases.copy_s,
        pack.phases.install_s,
        row.same_view_ms.unwrap_or(f64::NAN),
        row.same_view_lod_ms.unwrap_or(f64::NAN),
    );
    Ok(row)
}

/// The markdown section of the world-size rows (empty when there are none).
pub fn world_markdown(rows: &[SparseWorldRow]) -> String {
    let mut s = String::new();
    if rows.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "\n## Sparse storage by world size — samples held and generation\n\n\
         GPU backends make each world on the device, strip by strip, and pack it there\n\
         (`sparse::device_generate_sparse`: only 8 header words a chunk come back); the world\n\
         stays resident sparsely, `generation s` includes the packing, `resident MiB` is what the\n\
         backend holds, `same view ms` the frame at 1920×1080 from the camera of the sweep's first\n\
         world. Elsewhere strips are fetched and packed on the host (`fetch + pack s`). Dense MiB:\n\
         what the world's chunks take stored densely. `far view ms`: the same frame with\n\
         `features.lod` (far chunks walked in cells of 2³ and 4³ voxels of the same samples).\n\n\
         | backend | chunks | chunk | precision | packed on | dense MiB | sparse MiB | sparse / dense | bricks stored | generation kernels ms | generation s | fetch + pack s | resident MiB | same view ms | far view ms |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {}×{} | {}³ | {} | {} | {:.1} | {:.1} | {:.2} | {:.1}% | {} | {:.2} | {:.2} | {} | {} | {} |",
            r.backend,
            r.chunks[0],
            r.chunks[1],
            r.chunk_size,
            r.precision,
            if r.device_packed { "device" } else { "host" },
            mib(r.dense_sample_bytes),
            mib(r.sparse_sample_bytes),
            r.sparse_sample_bytes as f64 / r.dense_sample_bytes.max(1) as f64,
            100.0 * r.stored_bricks as f64 / r.bricks.max(1) as f64,
            r.generate_gpu_ms.map_or("–".into(), |m| format!("{m:.1}")),
            r.generate_wall_s,
            r.fetch_pack_s,
            r.resident_bytes
                .map_or("–".into(), |b| format!("{:.0}", mib(b))),
            r.same_view_ms.map_or("–".into(), |m| format!("{m:.3}")),
            r.same_view_lod_ms.map_or("–".into(), |m| format!("{m:.3}")),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Strips cover the world, fit the budget, and the packed sizes equal a whole-world layout's.
    #[test]
    fn strips_count_what_the_whole_world_holds() {
        let mut scene = Scene::preset("overview").unwrap();
        scene.set_world_size([3, 2], 16);
        let mut be = terrain_core::backend::CpuBackend::new();
        let desc = scene.world_desc();
        let per_chunk = terrain_core::resident::sample_words(&desc) as u64 * 4;
        // Two chunks of samples per strip: one column of depth 2 at a time.
        let rows = world_rows(&mut be, "cpu", &scene, &[(3, 2)], 2 * per_chunk).unwrap();
        let world = scene.build_world().unwrap();
        let sparse =
            PackedWorld::layout_storage(&world, PagePolicy::PerChunk, Storage::Sparse).unwrap();
        let dense = PackedWorld::layout(&world, PagePolicy::PerChunk).unwrap();
        let r = &rows[0];
        assert_eq!(r.sparse_sample_bytes, sparse.sparse_stats.words as u64 * 4);
        assert_eq!(r.stored_bricks, sparse.sparse_stats.stored as u64);
        assert_eq!(
            r.dense_sample_bytes,
            dense.page_words.iter().sum::<usize>() as u64 * 4
        );
        assert!(r.sparse_sample_bytes < r.dense_sample_bytes);
        assert_eq!(strip_width(&desc, 2, 2 * per_chunk), 1);
        assert!(world_markdown(&rows).contains("| cpu | 3×2 | 16³ | f32 | host |"));
    }
}
