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
    /// Host time of packing the world sparsely (ms).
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
    let t = Instant::now();
    let sparse = PackedWorld::layout_storage(world, PagePolicy::PerChunk, Storage::Sparse)?;
    let pack_ms = t.elapsed().as_secs_f64() * 1e3;
    be.upload_world_as(world, Storage::Sparse)?;
    let mut times = Vec::new();
    for &(w, h) in sizes {
        let frame = variant_scene.frame(world, w, h);
        let (gmed, _, wall, _) =
            time_frames(be, &frame, variant_scene.kernel_config(), warmup, frames)?;
        times.push((w, h, gmed.unwrap_or(wall)));
    }
    let st = sparse.sparse_stats;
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
