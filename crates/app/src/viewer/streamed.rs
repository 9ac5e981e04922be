//! The viewer over a streamed world (`view --stream`, a scene with `[world.stream]`, issue 13):
//! every frame moves the window to the camera and makes the next chunks on the active backend's
//! device (`terrain_core::stream`), the frame is built over the window, and strokes edit the
//! resident chunks (on the device where the backend can, else on host copies written back).
//! Edited chunks go to the store (the `--world` file, else memory) as they leave the window, on a
//! save, on a backend switch (the new backend's stream starts from the store) and on quitting.
//! Undo, walk mode and the ball demo need a host document and are off while streaming.

use anyhow::Result;
use terrain_core::backend::Backend;
use terrain_core::edit::Stroke;
use terrain_core::stream::{ChunkStore, StreamStats, Streamer};
use terrain_core::world::{ChunkCoord, World};

use super::State;
use crate::backends::BackendKind;

/// The stream of the active backend and what it keeps between backends.
pub struct ViewStream {
    /// `None` between a backend's stream ending and the next one starting.
    pub st: Option<Streamer>,
    /// The backend the stream's pool lives on (while `st` runs; the one it starts on next).
    pub backend: BackendKind,
    /// Where edits go when no stream holds the store.
    pub store: Option<Box<dyn ChunkStore>>,
    /// The store is the `--world` file (saves write it).
    pub file: Option<std::path::PathBuf>,
    pub water: Option<f32>,
    /// Chunks made or restored since the start (part of the progressive key).
    pub made: u64,
    pub last: StreamStats,
}

impl ViewStream {
    pub fn new(
        store: Box<dyn ChunkStore>,
        file: Option<std::path::PathBuf>,
        backend: BackendKind,
    ) -> ViewStream {
        ViewStream {
            st: None,
            backend,
            store: Some(store),
            file,
            water: None,
            made: 0,
            last: StreamStats::default(),
        }
    }
}

impl State {
    /// Starts (or moves) the stream onto the active backend: the old backend's stream stores its
    /// edited chunks first, and the new one starts from that store.
    pub(super) fn stream_sync(&mut self) -> Result<()> {
        let Some(vs) = self.stream.as_mut() else {
            return Ok(());
        };
        if vs.st.is_some() && vs.backend == self.backends.active {
            return Ok(());
        }
        if let Some(old) = vs.st.take() {
            let be = self.backends.get_mut(vs.backend);
            vs.store = Some(old.finish(be)?);
        }
        let store = vs
            .store
            .take()
            .unwrap_or_else(crate::stream_cmd::memory_store);
        let be = self.backends.active_mut();
        let st = crate::stream_cmd::begin(be, &self.scene, store)?;
        log::info!(
            "viewer: {} streams a window of radius {} ({} slots, {} edited chunks stored)",
            self.backends.active,
            st.radius(),
            st.stats().pool,
            st.stored_count()
        );
        vs.st = Some(st);
        vs.backend = self.backends.active;
        Ok(())
    }

    /// This frame's stream update (before the frame is built).
    pub(super) fn stream_update(&mut self, aspect: f64) {
        let Some(vs) = self.stream.as_mut() else {
            return;
        };
        let Some(st) = vs.st.as_mut() else {
            return;
        };
        let be = self.backends.active_mut();
        match st.update(be, &self.camera, aspect) {
            Ok(s) => {
                vs.made += (s.generated + s.restored) as u64;
                vs.last = s;
                if vs.water.is_none() {
                    vs.water = Some(self.scene.water_level(st));
                }
            }
            Err(e) => self.status = format!("stream: {e}"),
        }
    }

    /// The streamer as the frame's field, with its water level (streaming only).
    pub(super) fn stream_field(&self) -> Option<(&Streamer, f32)> {
        let vs = self.stream.as_ref()?;
        let st = vs.st.as_ref()?;
        Some((st, vs.water.unwrap_or(0.0)))
    }

    /// A stroke on a streamed world: on the device where the backend edits there, else on host
    /// copies of the chunks it reaches, written back. Returns the chunks changed.
    pub(super) fn stream_stroke(&mut self, stroke: &Stroke) -> Result<Vec<ChunkCoord>> {
        let vs = self.stream.as_mut().expect("streaming");
        let st = vs
            .st
            .as_mut()
            .ok_or_else(|| anyhow::anyhow!("the stream is not running"))?;
        let be = self.backends.active_mut();
        let touched = stroke_resident(be, st, stroke)?;
        st.mark_edited(&touched);
        vs.made += 1;
        Ok(touched)
    }

    /// Saves a streamed world's edits: into the `--world` file, or into `path` (which becomes
    /// the store from now on).
    pub(super) fn stream_save(&mut self, path: &std::path::Path) -> Result<String> {
        let vs = self.stream.as_mut().expect("streaming");
        let st = vs
            .st
            .as_mut()
            .ok_or_else(|| anyhow::anyhow!("the stream is not running"))?;
        let be = self.backends.active_mut();
        if vs.file.as_deref() != Some(path) {
            let file = terrain_io::stream_file::StreamFile::open(path, st.source())?;
            st.replace_store(Box::new(file))?;
            vs.file = Some(path.to_path_buf());
        }
        let n = st.save_all(be)?;
        Ok(format!(
            "saved the streamed world's edits to {} ({n} chunks written now, {} stored)",
            path.display(),
            st.stored_count()
        ))
    }

    /// Ends the stream (quitting): every edited chunk into the store.
    pub(super) fn stream_finish(&mut self) {
        let Some(vs) = self.stream.as_mut() else {
            return;
        };
        if let Some(st) = vs.st.take() {
            let be = self.backends.get_mut(vs.backend);
            match st.finish(be) {
                Ok(store) => vs.store = Some(store),
                Err(e) => log::error!("viewer: storing the streamed world's edits failed: {e}"),
            }
        }
    }
}

/// Applies `stroke` to the resident chunks of `st` on `be`: `device_stroke` where the backend
/// edits on the device, else the host brush on fetched copies written back.
pub fn stroke_resident(
    be: &mut dyn Backend,
    st: &Streamer,
    stroke: &Stroke,
) -> Result<Vec<ChunkCoord>> {
    match be.device_stroke(stroke) {
        Ok(Some(edit)) => return Ok(edit.touched),
        Ok(None) | Err(terrain_core::backend::BackendError::Unsupported { .. }) => {}
        Err(e) => return Err(e.into()),
    }
    // The resident window chunks within reach of the stroke's points (and one sample beyond).
    let n = st.source().desc.chunk_size as f64;
    let r = stroke.radius as f64 + 2.0;
    let pts: Vec<[f64; 3]> = std::iter::once(stroke.center)
        .chain(stroke.to)
        .chain(stroke.path.iter().copied())
        .collect();
    let lo = |a: usize| pts.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min) - r;
    let hi = |a: usize| pts.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max) + r;
    let coords: Vec<ChunkCoord> = st
        .resident_in_window()
        .into_iter()
        .filter(|c| {
            let (x0, z0) = (c.x as f64 * n, c.z as f64 * n);
            x0 <= hi(0) && x0 + n >= lo(0) && z0 <= hi(2) && z0 + n >= lo(2)
        })
        .collect();
    let mut host = World::new(st.source().desc)?;
    for c in be.fetch_chunks(&coords)? {
        host.insert_chunk(c);
    }
    let edit = terrain_core::edit::apply_stroke(&mut host, stroke)?;
    let chunks: Vec<&terrain_core::world::Chunk> =
        edit.touched.iter().filter_map(|c| host.chunk(*c)).collect();
    be.write_chunks(&chunks)?;
    Ok(edit.touched)
}
