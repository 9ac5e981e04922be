//! The viewer's world document: what the world is made from, the host copies of its chunks, the
//! edited chunks and the undo history — one owner for all of it.
//!
//! Design: the world lives on the device. A generated world is its [`GenSpec`] plus the edited
//! chunks; a backend gets it by generating the spec on its own device and receiving the edited
//! chunks ([`Document::sync`]). The host holds only the chunks something needed — an edit, a save,
//! a carved tunnel — fetched from the active backend when first needed ([`Document::ensure_host`]).
//! A loaded imported world (no generator to remake it) is held whole on the host and uploaded.
//! Samples the host does not hold come from the generator ([`Field`] for [`Document`]), which is
//! exactly what the device holds for unedited chunks.

use std::collections::BTreeSet;
use std::path::Path;

use anyhow::{Context, Result};
use terrain_core::backend::Backend;
use terrain_core::edit::{History, Stroke};
use terrain_core::resident::GenSpec;
use terrain_core::scene::Scene;
use terrain_core::world::{Chunk, ChunkCoord, Field, World, WorldDesc};
use terrain_io::worldfile::{self, WorldDoc, WorldSource};

/// Where the document's chunks come from.
#[derive(Clone, Debug)]
pub enum Source {
    /// The generator remakes every chunk; the host holds the fetched and edited ones.
    Generated(GenSpec),
    /// The host holds every chunk (an imported world); `from` names what it was made from.
    Whole { from: String },
}

/// One undoable step: a stroke on host copies (its record is in `Document::history`), or a stroke
/// on the device, whose replaced values arrive from the backend (`ticket`) or are already here.
#[derive(Clone, Debug)]
enum Step {
    Host,
    Device {
        stroke: Stroke,
        lo: [i32; 3],
        dims: [u32; 3],
        ticket: Option<u64>,
        values: Option<Vec<f32>>,
    },
}

impl Step {
    fn cost(&self) -> usize {
        match self {
            Step::Host => 0,
            Step::Device { values, .. } => {
                std::mem::size_of::<Step>() + values.as_ref().map_or(0, |v| v.len() * 4)
            }
        }
    }
}

/// How a stroke reached the world: on the device, or on host copies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EditPath {
    Device,
    Host,
}

#[derive(Debug)]
pub struct Document {
    pub source: Source,
    pub host: World,
    pub edited: BTreeSet<ChunkCoord>,
    /// Host copies a device edit made stale (an imported world keeps them until they are fetched
    /// again; a generated world drops them).
    stale: BTreeSet<ChunkCoord>,
    /// Host strokes' undo records (the `Step::Host` entries of `undo`).
    pub history: History,
    undo: Vec<Step>,
    redo: Vec<(Stroke, bool)>,
    /// Bumped on every change; backends remember the version they hold.
    pub version: u64,
    /// The lock of the world file this document was opened from or last saved to, held for the
    /// session so that no other program writes the file between this one's load and save (its
    /// saves of that file go through; another writer gets `Busy`). `None` when the file was
    /// locked by someone else at open (`lock_note` says so) or the world is not from a file.
    lock: Option<worldfile::WorldLock>,
    /// Why `lock` is `None` for a world opened from a file.
    pub lock_note: Option<String>,
}

impl Document {
    /// The scene's generated world (nothing is generated here: backends generate it on their
    /// device).
    pub fn generated(scene: &Scene) -> Result<Document> {
        scene.validate()?;
        let spec = scene.gen_spec();
        spec.validate()?;
        Ok(Document {
            host: World::new(spec.desc)?,
            source: Source::Generated(spec),
            edited: BTreeSet::new(),
            stale: BTreeSet::new(),
            history: History::default(),
            undo: Vec::new(),
            redo: Vec::new(),
            version: 1,
            lock: None,
            lock_note: None,
        })
    }

    /// A world held whole on the host (an imported world, or a loaded file's).
    pub fn whole(world: World, from: String) -> Document {
        Document {
            host: world,
            source: Source::Whole { from },
            edited: BTreeSet::new(),
            stale: BTreeSet::new(),
            history: History::default(),
            undo: Vec::new(),
            redo: Vec::new(),
            version: 1,
            lock: None,
            lock_note: None,
        }
    }

    /// A world file, loaded read-only and locked for the session ([`Document::lock`]); makes
    /// `scene` describe it.
    pub fn load(path: &Path, scene: &mut Scene) -> Result<Document> {
        let (lock, lock_note) =
            match worldfile::WorldLock::acquire_timeout(path, std::time::Duration::ZERO) {
                Ok(l) => (Some(l), None),
                Err(e) => (
                    None,
                    Some(format!(
                        "{e}: opened for viewing; saving it waits for that writer"
                    )),
                ),
            };
        let mut d = Document::load_unlocked(path, scene)?;
        d.lock = lock;
        d.lock_note = lock_note;
        Ok(d)
    }

    /// Takes the lock of `path` if this document holds none (after it replaced a document that
    /// held that lock while this one was loaded).
    pub fn relock(&mut self, path: &Path) {
        if self.lock.is_none() {
            if let Ok(l) = worldfile::WorldLock::acquire_timeout(path, std::time::Duration::ZERO) {
                self.lock = Some(l);
                self.lock_note = None;
            }
        }
    }

    fn load_unlocked(path: &Path, scene: &mut Scene) -> Result<Document> {
        let doc = WorldDoc::load(path)?;
        doc.apply_to_scene(scene);
        let origin = doc.origin();
        let extent = doc.extent();
        let edited: BTreeSet<ChunkCoord> = doc.edited().collect();
        let source = doc.source().clone();
        let world = doc.into_world();
        Ok(match source {
            WorldSource::Generated { seed, params } => {
                let spec = GenSpec {
                    desc: world.desc,
                    params,
                    seed,
                    origin,
                    extent,
                };
                // Keep only the stored (edited) chunks on the host; the rest regenerates.
                let mut host = World::new(world.desc)?;
                for c in &edited {
                    if let Some(ch) = world.chunk(*c) {
                        host.insert_chunk(ch.clone());
                    }
                }
                Document {
                    host,
                    source: Source::Generated(spec),
                    edited,
                    stale: BTreeSet::new(),
                    history: History::default(),
                    undo: Vec::new(),
                    redo: Vec::new(),
                    version: 1,
                    lock: None,
                    lock_note: None,
                }
            }
            WorldSource::Imported { from } => Document::whole(world, from),
        })
    }

    pub fn desc(&self) -> WorldDesc {
        self.host.desc
    }

    pub fn chunk_count(&self) -> usize {
        match &self.source {
            Source::Generated(s) => s.extent[0] as usize * s.extent[1] as usize,
            Source::Whole { .. } => self.host.chunk_count(),
        }
    }

    /// Every chunk coordinate of the world.
    pub fn coords(&self) -> Vec<ChunkCoord> {
        match &self.source {
            Source::Generated(s) => s.coords(),
            Source::Whole { .. } => self.host.chunks().map(|c| c.coord).collect(),
        }
    }

    /// Makes `be`'s device copy of the world: generate and send the edited chunks, or upload the
    /// whole host world. Returns the device time of generation, if measured.
    pub fn sync(&mut self, be: &mut dyn Backend) -> Result<Option<f64>> {
        match &self.source {
            Source::Generated(spec) => {
                let ms = be.generate_world(spec)?;
                let edited: Vec<&Chunk> = self
                    .edited
                    .iter()
                    .filter_map(|c| self.host.chunk(*c))
                    .collect();
                if !edited.is_empty() {
                    be.write_chunks(&edited)?;
                }
                Ok(ms)
            }
            Source::Whole { .. } => {
                // Stale copies come from `be` itself (it holds the current world: a re-sync after an
                // iso change); a backend switch has fetched them already (`detach`).
                if !self.stale.is_empty() {
                    let stale: Vec<ChunkCoord> = self.stale.iter().copied().collect();
                    self.ensure_host(be, &stale)?;
                }
                be.upload_world(&self.host)?;
                Ok(None)
            }
        }
    }

    /// [`Document::sync`] for the command line, with progress on stderr (`crate::progress`): the
    /// CPU backend's world is generated here on the host, counting chunks; a GPU backend generates
    /// on its device, where chunks cannot be counted as they finish, under a spinner.
    pub fn sync_with_progress(&mut self, be: &mut dyn Backend) -> Result<Option<f64>> {
        let spec = match &self.source {
            Source::Generated(spec) => spec.clone(),
            Source::Whole { .. } => return self.sync(be),
        };
        let total = spec.extent[0] as usize * spec.extent[1] as usize;
        let label = format!(
            "generating {}x{} chunks of {}^3 on {}",
            spec.extent[0],
            spec.extent[1],
            spec.desc.chunk_size,
            be.info().backend
        );
        if be.info().backend != "cpu" {
            return crate::progress::spinner(label, || self.sync(be));
        }
        spec.validate()?;
        let world = crate::progress::counted(label, total, |done| {
            World::generate_with_progress(
                spec.desc,
                &spec.params,
                spec.seed,
                spec.origin,
                spec.extent[0],
                spec.extent[1],
                done,
            )
        })?;
        be.upload_world(&world)?;
        self.finish_sync(be)?;
        Ok(None)
    }

    /// [`Document::sync`] in steps, for a window that shows the world while it grows: a generated
    /// world is begun on `be` nearest to `near` (world x, z) first, the caller steps it
    /// (`Backend::step_generation`) and then calls [`Document::finish_sync`]. Returns `false` when
    /// there is nothing to step (an imported world was uploaded whole).
    pub fn begin_sync(&mut self, be: &mut dyn Backend, near: [f64; 2]) -> Result<bool> {
        match &self.source {
            Source::Generated(spec) => {
                be.begin_generation(spec, near)?;
                Ok(true)
            }
            Source::Whole { .. } => {
                self.sync(be)?;
                Ok(false)
            }
        }
    }

    /// After the last generation step: the edited chunks go in.
    pub fn finish_sync(&mut self, be: &mut dyn Backend) -> Result<()> {
        if let Source::Generated(_) = &self.source {
            let edited: Vec<&Chunk> = self
                .edited
                .iter()
                .filter_map(|c| self.host.chunk(*c))
                .collect();
            if !edited.is_empty() {
                be.write_chunks(&edited)?;
            }
        }
        Ok(())
    }

    /// Fetches the chunks of `coords` the host does not hold yet from `be` (which holds the
    /// current world). Returns how many were fetched.
    pub fn ensure_host(&mut self, be: &mut dyn Backend, coords: &[ChunkCoord]) -> Result<usize> {
        let whole = matches!(self.source, Source::Whole { .. });
        let missing: Vec<ChunkCoord> = coords
            .iter()
            .copied()
            .filter(|c| self.stale.contains(c) || (!whole && self.host.chunk(*c).is_none()))
            .collect();
        if missing.is_empty() {
            return Ok(0);
        }
        let got = be.fetch_chunks(&missing)?;
        let n = got.len();
        for c in got {
            self.stale.remove(&c.coord);
            self.host
                .try_insert_chunk(c)
                .context("a chunk fetched from the device")?;
        }
        Ok(n)
    }

    /// The chunks a stroke may change: its swept box, one sample wider (smoothing reads the
    /// neighbours), and the chunks sharing the box's faces.
    pub fn stroke_chunks(&self, s: &Stroke) -> Vec<ChunkCoord> {
        let n = self.desc().chunk_size as f64;
        let r = s.radius as f64 + 2.0;
        let pts = s.points();
        let lo = |i: usize| pts.iter().map(|p| p[i]).fold(f64::INFINITY, f64::min) - r;
        let hi = |i: usize| pts.iter().map(|p| p[i]).fold(f64::NEG_INFINITY, f64::max) + r;
        let (x0, x1) = (
            (lo(0) / n).floor() as i32 - 1,
            (hi(0) / n).floor() as i32 + 1,
        );
        let (z0, z1) = (
            (lo(2) / n).floor() as i32 - 1,
            (hi(2) / n).floor() as i32 + 1,
        );
        let all: BTreeSet<ChunkCoord> = self.coords().into_iter().collect();
        let mut v = Vec::new();
        for x in x0..=x1 {
            for z in z0..=z1 {
                let c = ChunkCoord { x, z };
                if all.contains(&c) {
                    v.push(c);
                }
            }
        }
        v
    }

    /// Applies `s` (undoable): on the device where the backend can (gather, brush, scatter,
    /// occupancy there; the host copies of the touched chunks are dropped, they are stale), else on
    /// host copies fetched as needed and written back.
    pub fn stroke(
        &mut self,
        be: &mut dyn Backend,
        s: &Stroke,
    ) -> Result<(Vec<ChunkCoord>, EditPath)> {
        let r = self.apply(be, s)?;
        self.redo.clear();
        Ok(r)
    }

    fn apply(&mut self, be: &mut dyn Backend, s: &Stroke) -> Result<(Vec<ChunkCoord>, EditPath)> {
        s.validate()?;
        match be.device_stroke(s) {
            Ok(Some(edit)) => {
                self.mark_stale(&edit.touched);
                self.edited.extend(edit.touched.iter().copied());
                self.version += 1;
                self.undo.push(Step::Device {
                    stroke: s.clone(),
                    lo: edit.undo.lo,
                    dims: edit.undo.dims,
                    ticket: Some(edit.undo.ticket),
                    values: None,
                });
                self.trim_undo(be);
                Ok((edit.touched, EditPath::Device))
            }
            Ok(None) => Ok((Vec::new(), EditPath::Device)),
            Err(terrain_core::backend::BackendError::Unsupported { .. }) => {
                let need = self.stroke_chunks(s);
                self.ensure_host(be, &need)?;
                let a = self.history.apply(&mut self.host, s)?;
                if !a.undoable {
                    log::info!("viewer: stroke too large for the undo budget; it cannot be undone");
                }
                self.undo.push(Step::Host);
                self.commit(be, &a.touched)?;
                Ok((a.touched, EditPath::Host))
            }
            Err(e) => Err(e.into()),
        }
    }

    /// The read-back ticket of the newest step, if it is a device stroke whose values are still on
    /// their way (for its device time: `Backend::edit_gpu_ms`).
    pub fn last_ticket(&self) -> Option<u64> {
        match self.undo.last() {
            Some(Step::Device { ticket, .. }) => *ticket,
            _ => None,
        }
    }

    /// Host copies of `touched` no longer match the device.
    fn mark_stale(&mut self, touched: &[ChunkCoord]) {
        let whole = matches!(self.source, Source::Whole { .. });
        for c in touched {
            if whole {
                self.stale.insert(*c);
            } else {
                self.host.remove_chunk(*c);
            }
        }
    }

    /// Keeps the device steps' values within the history's budget (oldest dropped first).
    fn trim_undo(&mut self, be: &mut dyn Backend) {
        let budget = self.history.budget_bytes();
        let mut used: usize = self.undo.iter().map(Step::cost).sum();
        // Values still on their way are counted once they arrive; collect the finished ones.
        for step in self.undo.iter_mut() {
            if let Step::Device { ticket, values, .. } = step {
                if values.is_none() && ticket.is_some() && used > budget / 2 {
                    if let Ok(v) = be.take_undo(ticket.take().expect("checked")) {
                        used += v.len() * 4;
                        *values = Some(v);
                    }
                }
            }
        }
        while used > budget && !self.undo.is_empty() {
            let s = self.undo.remove(0);
            used -= s.cost();
        }
    }

    /// Undoes (`redo` false) or redoes the newest step; `None` when there is none.
    pub fn undo_redo(
        &mut self,
        be: &mut dyn Backend,
        redo: bool,
    ) -> Result<Option<Vec<ChunkCoord>>> {
        if redo {
            let Some((stroke, _)) = self.redo.pop() else {
                return Ok(None);
            };
            let (t, _) = self.apply(be, &stroke)?;
            return Ok(Some(t));
        }
        let Some(step) = self.undo.pop() else {
            return Ok(None);
        };
        match step {
            Step::Host => {
                let Some(t) = self.history.undo(&mut self.host) else {
                    return Ok(None);
                };
                self.commit(be, &t)?;
                // The host history keeps the stroke for its own redo; replay it through `apply`.
                if let Some(s) = self.history.peek_redo().cloned() {
                    self.redo.push((s, false));
                }
                Ok(Some(t))
            }
            Step::Device {
                stroke,
                lo,
                dims,
                ticket,
                values,
            } => {
                let values = match (values, ticket) {
                    (Some(v), _) => v,
                    (None, Some(t)) => be.take_undo(t)?,
                    (None, None) => anyhow::bail!("the undo values of this stroke were lost"),
                };
                let touched = match be.device_restore(lo, dims, &values) {
                    Ok(t) => {
                        self.mark_stale(&t);
                        self.edited.extend(t.iter().copied());
                        self.version += 1;
                        t
                    }
                    Err(terrain_core::backend::BackendError::Unsupported { .. }) => {
                        self.restore_on_host(be, lo, dims, &values)?
                    }
                    Err(e) => return Err(e.into()),
                };
                self.redo.push((stroke, true));
                Ok(Some(touched))
            }
        }
    }

    /// A device step undone through host copies (the backend cannot edit on its device).
    fn restore_on_host(
        &mut self,
        be: &mut dyn Backend,
        lo: [i32; 3],
        dims: [u32; 3],
        values: &[f32],
    ) -> Result<Vec<ChunkCoord>> {
        let (g_lo, g_dims) = (
            [lo[0] - 1, lo[1] - 1, lo[2] - 1],
            [dims[0] + 2, dims[1] + 2],
        );
        let probe = Stroke::sphere(
            terrain_core::edit::BrushKind::Remove,
            [
                lo[0] as f64 + dims[0] as f64 * 0.5,
                lo[1] as f64 + dims[1] as f64 * 0.5,
                lo[2] as f64 + dims[2] as f64 * 0.5,
            ],
            (dims.iter().copied().max().unwrap_or(1) as f32 * 0.5 + 1.0)
                .min(terrain_core::edit::MAX_RADIUS),
        );
        let need = self.stroke_chunks(&probe);
        self.ensure_host(be, &need)?;
        let absent = terrain_core::reference::brush::BRUSH_ABSENT.to_bits();
        let hi = [
            lo[0] + dims[0] as i32 - 1,
            lo[1] + dims[1] as i32 - 1,
            lo[2] + dims[2] as i32 - 1,
        ];
        let touched = self.host.modify_box(lo, hi, |p, old| {
            let q = [p[0] - g_lo[0], p[1] - g_lo[1], p[2] - g_lo[2]];
            let v = values[(q[0] + g_dims[0] as i32 * (q[1] + g_dims[1] as i32 * q[2])) as usize];
            if v.to_bits() == absent {
                old
            } else {
                v
            }
        });
        self.commit(be, &touched)?;
        Ok(touched)
    }

    /// Before another backend takes over: the host gets the edited chunks (the new backend
    /// receives them), and the device steps' undo values come home.
    pub fn detach(&mut self, be: &mut dyn Backend) -> Result<()> {
        let edited: Vec<ChunkCoord> = self.edited.union(&self.stale).copied().collect();
        self.ensure_host(be, &edited)?;
        for step in self.undo.iter_mut() {
            if let Step::Device { ticket, values, .. } = step {
                if let Some(t) = ticket.take() {
                    *values = Some(be.take_undo(t)?);
                }
            }
        }
        Ok(())
    }

    /// Marks `touched` edited and writes them to `be`.
    fn commit(&mut self, be: &mut dyn Backend, touched: &[ChunkCoord]) -> Result<()> {
        self.edited.extend(touched.iter().copied());
        self.version += 1;
        let chunks: Vec<&Chunk> = touched.iter().filter_map(|c| self.host.chunk(*c)).collect();
        be.write_chunks(&chunks)?;
        Ok(())
    }

    /// Changes iso (generated worlds regenerate on the device at the next sync).
    pub fn set_iso(&mut self, iso: f32) -> Result<()> {
        self.host.set_iso(iso)?;
        if let Source::Generated(spec) = &mut self.source {
            spec.desc.iso = iso;
        }
        self.version += 1;
        Ok(())
    }

    /// Saves atomically: a generated world stores its edited chunks (fetched from `be`, which
    /// holds the current world, where the host has no copy), an imported one every chunk.
    pub fn save(&mut self, be: &mut dyn Backend, path: &Path) -> Result<worldfile::SaveReport> {
        let edited: Vec<ChunkCoord> = self.edited.union(&self.stale).copied().collect();
        self.ensure_host(be, &edited)?;
        let report = match &self.source {
            Source::Generated(spec) => {
                let stored: Vec<&Chunk> = self
                    .edited
                    .iter()
                    .filter_map(|c| self.host.chunk(*c))
                    .collect();
                let source = WorldSource::Generated {
                    seed: spec.seed,
                    params: spec.params.clone(),
                };
                worldfile::save_chunks(
                    path,
                    &spec.desc,
                    &source,
                    spec.origin,
                    spec.extent,
                    &stored,
                )?
            }
            Source::Whole { from } => {
                let (lo, hi) = self
                    .host
                    .chunk_bounds()
                    .context("the world has no chunks to save")?;
                let stored: Vec<&Chunk> = self.host.chunks().collect();
                let source = WorldSource::Imported { from: from.clone() };
                let extent = [(hi.x - lo.x) as u32, (hi.z - lo.z) as u32];
                worldfile::save_chunks(path, &self.host.desc, &source, lo, extent, &stored)?
            }
        };
        // The saved file is this document's now: hold its lock for the session (the old one is
        // released), unless another program holds it.
        let same = match (&self.lock, std::fs::canonicalize(path)) {
            (Some(l), Ok(p)) => l.path() == p,
            _ => false,
        };
        if !same {
            if let Ok(l) = worldfile::WorldLock::acquire_timeout(path, std::time::Duration::ZERO) {
                self.lock = Some(l);
                self.lock_note = None;
            }
        }
        Ok(report)
    }

    /// [`Document::save`] as a status line.
    pub fn save_status(&mut self, be: &mut dyn Backend, path: &Path) -> Result<String> {
        let r = self.save(be, path)?;
        Ok(format!(
            "saved {}: {:.2} MiB, {} chunks stored, {:.0} ms",
            path.display(),
            r.bytes as f64 / 1048576.0,
            r.chunks_stored,
            r.seconds * 1e3
        ))
    }
}

impl Field for Document {
    fn desc(&self) -> WorldDesc {
        self.host.desc
    }
    fn chunk_bounds(&self) -> Option<(ChunkCoord, ChunkCoord)> {
        match &self.source {
            Source::Generated(s) => s.chunk_bounds(),
            Source::Whole { .. } => self.host.chunk_bounds(),
        }
    }
    fn sample(&self, p: [i32; 3]) -> Option<f32> {
        match (&self.source, self.host.sample(p)) {
            (_, Some(v)) => Some(v),
            (Source::Generated(s), None) => Field::sample(s, p),
            (Source::Whole { .. }, None) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A world opened in the viewer stays locked for the session: another writer gets `Busy`
    /// (here: another thread, as another process would), the lock goes with the document, and a
    /// second viewer of a locked file opens it for viewing with a note.
    #[test]
    fn an_open_world_is_locked_for_the_session() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.isoterra");
        let mut scene = Scene::preset("overview").unwrap();
        scene.set_world_size([2, 2], 16);
        let spec = Document::generated(&scene).unwrap();
        let Source::Generated(g) = &spec.source else {
            unreachable!()
        };
        let source = WorldSource::Generated {
            seed: g.seed,
            params: g.params.clone(),
        };
        worldfile::save_chunks(&path, &g.desc, &source, g.origin, g.extent, &[]).unwrap();
        let mut s = scene.clone();
        let doc = Document::load(&path, &mut s).unwrap();
        assert!(doc.lock.is_some() && doc.lock_note.is_none());
        let p = path.clone();
        let other = std::thread::spawn(move || {
            let busy = worldfile::WorldLock::acquire_timeout(&p, std::time::Duration::ZERO);
            let mut s = Scene::preset("overview").unwrap();
            let second = Document::load(&p, &mut s).unwrap();
            (
                busy.is_err(),
                second.lock.is_none(),
                second.lock_note.is_some(),
            )
        })
        .join()
        .unwrap();
        assert_eq!(other, (true, true, true), "another writer must be refused");
        drop(doc);
        let again = worldfile::WorldLock::acquire_timeout(&path, std::time::Duration::ZERO);
        assert!(again.is_ok(), "the lock goes with the document");
    }
}
