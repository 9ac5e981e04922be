//! A streamed world's edits in a world file: [`StreamFile`] is the [`ChunkStore`] of
//! `terrain_core::stream` backed by a `.isoterra` file, so that an edited chunk evicted from the
//! device pool is on disk, and a later session over the same file finds it again.
//!
//! The file is an ordinary generated world file (see [`crate::worldfile`]): the generator and seed
//! of the stream, and as stored chunks every edited chunk; its rectangle is the bounding rectangle
//! of those chunks (at most 4096 chunks a side, the format's limit: an edit beyond it is refused
//! with an error, never dropped). Every [`ChunkStore::save`] rewrites the file atomically (the
//! world file's own guarantees: a crash leaves the old file or the new one), so a save costs the
//! whole file; saves happen when an edited chunk leaves the window, not per stroke.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use terrain_core::stream::{ChunkStore, StreamSource};
use terrain_core::world::{Chunk, ChunkCoord};

use crate::worldfile::{load_stored, save_chunks, WorldFileError, WorldSource};

/// The edited chunks of a streamed world, kept in a world file.
#[derive(Debug)]
pub struct StreamFile {
    path: PathBuf,
    source: StreamSource,
    chunks: BTreeMap<ChunkCoord, Chunk>,
}

impl StreamFile {
    /// Opens `path` for the stream of `source`: an existing file must be a generated world of the
    /// same settings, generator and seed (else an error naming what differs, and the file is left
    /// as it is); a missing file is created at the first save.
    pub fn open(path: &Path, source: &StreamSource) -> Result<StreamFile, WorldFileError> {
        let mut chunks = BTreeMap::new();
        if path.exists() {
            let stored = load_stored(path)?;
            let mismatch = |detail: String| WorldFileError::Corrupt {
                path: path.display().to_string(),
                detail: format!("not this stream's world file: {detail}"),
            };
            if stored.desc != source.desc {
                return Err(mismatch(format!(
                    "its chunks are {:?}, the stream's {:?}",
                    stored.desc, source.desc
                )));
            }
            match &stored.source {
                WorldSource::Generated { seed, params }
                    if *seed == source.seed && *params == source.params => {}
                WorldSource::Generated { seed, .. } => {
                    return Err(mismatch(format!(
                    "generated with seed {seed} or other parameters than the stream's (seed {})",
                    source.seed
                )))
                }
                WorldSource::Imported { from } => {
                    return Err(mismatch(format!("an imported world (from {from})")))
                }
            }
            for c in stored.chunks {
                chunks.insert(c.coord, c);
            }
        }
        Ok(StreamFile {
            path: path.to_path_buf(),
            source: source.clone(),
            chunks,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&self) -> Result<(), WorldFileError> {
        let Some((lo, end)) = terrain_core::world::bounding_rect(self.chunks.keys().copied())
        else {
            return Ok(());
        };
        let extent = [
            (end.x as i64 - lo.x as i64) as u64,
            (end.z as i64 - lo.z as i64) as u64,
        ];
        if extent[0] > 4096 || extent[1] > 4096 {
            return Err(WorldFileError::Corrupt {
                path: self.path.display().to_string(),
                detail: format!(
                    "the edited chunks span {}×{} chunks, more than a world file's 4096×4096",
                    extent[0], extent[1]
                ),
            });
        }
        let list: Vec<&Chunk> = self.chunks.values().collect();
        save_chunks(
            &self.path,
            &self.source.desc,
            &WorldSource::Generated {
                seed: self.source.seed,
                params: self.source.params.clone(),
            },
            lo,
            [extent[0] as u32, extent[1] as u32],
            &list,
        )?;
        Ok(())
    }
}

impl ChunkStore for StreamFile {
    fn save(&mut self, chunk: &Chunk) -> Result<(), String> {
        let old = self.chunks.insert(chunk.coord, chunk.clone());
        if let Err(e) = self.write() {
            // Keep memory and file in step: the chunk stays stored in memory only if the file
            // took it; the caller keeps the chunk resident and reports the error.
            match old {
                Some(o) => self.chunks.insert(chunk.coord, o),
                None => self.chunks.remove(&chunk.coord),
            };
            return Err(e.to_string());
        }
        Ok(())
    }
    fn load(&mut self, c: ChunkCoord) -> Result<Option<Chunk>, String> {
        Ok(self.chunks.get(&c).cloned())
    }
    fn coords(&self) -> Vec<ChunkCoord> {
        self.chunks.keys().copied().collect()
    }
}
