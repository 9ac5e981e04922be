//! The viewer's connection to terrain-core's editing ([`terrain_core::edit`]: brush strokes,
//! undo/redo within a memory budget) and world files ([`terrain_core::worldfile`]).
//!
//! The viewer owns its `World` and replaces it on its own (regeneration, loading), so the glue keeps
//! its editing session (the undo history) beside it and guards it: after every history operation it
//! remembers a fingerprint of the chunks that operation touched, and before the next one it checks
//! them; a world changed behind its back (regenerated) drops the history instead of undoing stale
//! values into it. Saving does not trust any tracking either: it regenerates every chunk from the
//! scene's seed and parameters and stores exactly the chunks that differ (edits, a carved cave
//! tunnel); a world that does not match the scene's generator at all is saved as an imported world
//! (every chunk stored).

use std::path::Path;
use std::sync::Mutex;

use anyhow::Result;
use terrain_core::edit::{History, Stroke};
use terrain_core::scene::Scene;
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, World};
use terrain_core::worldfile::{self, WorldDoc, WorldSource};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BrushKind {
    Remove,
    Add,
    Smooth,
    Flatten,
}

impl BrushKind {
    pub const ALL: [BrushKind; 4] = [
        BrushKind::Remove,
        BrushKind::Add,
        BrushKind::Smooth,
        BrushKind::Flatten,
    ];
    pub fn label(self) -> &'static str {
        match self {
            BrushKind::Remove => "remove",
            BrushKind::Add => "add",
            BrushKind::Smooth => "smooth",
            BrushKind::Flatten => "flatten",
        }
    }
    pub fn parse(s: &str) -> Option<BrushKind> {
        Self::ALL.into_iter().find(|k| k.label() == s)
    }
    fn core(self) -> terrain_core::edit::BrushKind {
        use terrain_core::edit::BrushKind as K;
        match self {
            BrushKind::Remove => K::Remove,
            BrushKind::Add => K::Add,
            BrushKind::Smooth => K::Smooth,
            BrushKind::Flatten => K::Flatten,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BrushSettings {
    pub kind: BrushKind,
    pub radius: f32,
    pub strength: f32,
    /// Fraction of the radius over which the brush fades out.
    pub falloff: f32,
}

impl Default for BrushSettings {
    fn default() -> Self {
        BrushSettings {
            kind: BrushKind::Remove,
            radius: 6.0,
            strength: 0.8,
            falloff: 0.5,
        }
    }
}

/// The undo history and the fingerprint of the chunks its last operation left behind.
struct Session {
    history: History,
    last: Vec<(ChunkCoord, u64)>,
    /// What an imported world was made from (kept when it is saved again).
    imported_from: Option<String>,
}

static SESSION: Mutex<Option<Session>> = Mutex::new(None);

fn fingerprint(c: Option<&Chunk>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut mix = |v: u64| h = (h ^ v).wrapping_mul(0x100_0000_01b3).rotate_left(29);
    match c.map(|c| &c.data) {
        None => mix(1),
        Some(ChunkData::Uniform { value }) => mix(value.to_bits() as u64 | 2 << 32),
        Some(ChunkData::Dense { samples, .. }) => samples.iter().for_each(|&w| mix(w as u64)),
    }
    h
}

/// Runs a history operation on `world`, first dropping a history whose world was replaced.
fn with_history<T>(
    world: &mut World,
    f: impl FnOnce(&mut History, &mut World) -> (T, Vec<ChunkCoord>),
) -> T {
    let mut guard = SESSION.lock().unwrap_or_else(|e| e.into_inner());
    let s = guard.get_or_insert_with(|| Session {
        history: History::default(),
        last: Vec::new(),
        imported_from: None,
    });
    if s.last
        .iter()
        .any(|&(c, fp)| fingerprint(world.chunk(c)) != fp)
    {
        eprintln!("viewer: the world changed outside the editor; undo history cleared");
        s.history = History::default();
    }
    let (out, touched) = f(&mut s.history, world);
    if !touched.is_empty() {
        s.last = touched
            .iter()
            .map(|&c| (c, fingerprint(world.chunk(c))))
            .collect();
    }
    out
}

/// Applies the brush at `center` (world voxels) as one undoable stroke; returns the chunks touched.
pub fn apply_brush(world: &mut World, center: [f64; 3], b: &BrushSettings) -> Vec<ChunkCoord> {
    let mut stroke = Stroke::sphere(b.kind.core(), center, b.radius);
    stroke.strength = b.strength.clamp(0.0, 1.0);
    stroke.falloff = b.falloff.clamp(0.0, 1.0);
    with_history(world, |h, w| match h.apply(w, &stroke) {
        Ok(a) => {
            if !a.undoable {
                eprintln!("viewer: stroke too large for the undo budget; it cannot be undone");
            }
            (a.touched.clone(), a.touched)
        }
        Err(e) => {
            eprintln!("viewer: brush: {e}");
            (Vec::new(), Vec::new())
        }
    })
}

/// Undoes the newest stroke; `None` when there is nothing to undo.
pub fn undo(world: &mut World) -> Option<Vec<ChunkCoord>> {
    with_history(world, |h, w| {
        let t = h.undo(w);
        let touched = t.clone().unwrap_or_default();
        (t, touched)
    })
}

/// Redoes the newest undone stroke; `None` when there is nothing to redo.
pub fn redo(world: &mut World) -> Option<Vec<ChunkCoord>> {
    with_history(world, |h, w| {
        let t = h.redo(w);
        let touched = t.clone().unwrap_or_default();
        (t, touched)
    })
}

/// Saves the viewer's world (see the module docs for what is stored); returns a status line.
pub fn save_world(world: &World, scene: &Scene, path: &Path) -> Result<String> {
    let w = &scene.world;
    let origin = ChunkCoord {
        x: w.origin[0],
        z: w.origin[1],
    };
    let bounds = world.chunk_bounds();
    let full = (w.chunks[0] as usize * w.chunks[1] as usize) == world.chunk_count();
    let matches_scene = full
        && world.chunk_size() == w.chunk_size
        && world.desc.precision == w.precision
        && bounds
            == Some((
                origin,
                ChunkCoord {
                    x: origin.x + w.chunks[0] as i32,
                    z: origin.z + w.chunks[1] as i32,
                },
            ));
    let params = scene.generator();
    let changed = if matches_scene {
        worldfile::changed_chunks(world, w.seed, &params)
    } else {
        Vec::new()
    };
    let report = if matches_scene && changed.len() < world.chunk_count() {
        let stored: Vec<&Chunk> = changed.iter().filter_map(|c| world.chunk(*c)).collect();
        let source = WorldSource::Generated {
            seed: w.seed,
            params,
        };
        worldfile::save_chunks(path, &world.desc, &source, origin, w.chunks, &stored)?
    } else {
        let (lo, hi) = bounds.ok_or_else(|| anyhow::anyhow!("the world has no chunks to save"))?;
        let from = SESSION
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .and_then(|s| s.imported_from.clone());
        let source = WorldSource::Imported {
            from: from.unwrap_or_else(|| "the isoterra viewer".into()),
        };
        let stored: Vec<&Chunk> = world.chunks().collect();
        let extent = [(hi.x - lo.x) as u32, (hi.z - lo.z) as u32];
        worldfile::save_chunks(path, &world.desc, &source, lo, extent, &stored)?
    };
    Ok(format!(
        "saved {}: {:.2} MiB, {} chunks stored, {:.0} ms",
        path.display(),
        report.bytes as f64 / 1048576.0,
        report.chunks_stored,
        report.seconds * 1e3
    ))
}

/// Loads a world file (read-only; a failed load changes nothing), makes `scene` describe it and
/// starts a fresh undo history for it.
pub fn load_world(path: &Path, scene: &mut Scene) -> Result<World> {
    let doc = WorldDoc::load(path)?;
    doc.apply_to_scene(scene);
    let imported_from = match doc.source() {
        WorldSource::Imported { from } => Some(from.clone()),
        WorldSource::Generated { .. } => None,
    };
    *SESSION.lock().unwrap_or_else(|e| e.into_inner()) = Some(Session {
        history: History::default(),
        last: Vec::new(),
        imported_from,
    });
    Ok(doc.into_world())
}
