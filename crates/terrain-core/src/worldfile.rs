//! World files (`.isoterra`): an SQLite database (bundled SQLite, through rusqlite) holding what it
//! takes to rebuild a world bit for bit, and [`WorldDoc`], a world together with that knowledge.
//!
//! Contents:
//! - `PRAGMA application_id` = [`APPLICATION_ID`] ("ISOT") marks the file as a world, and
//!   `PRAGMA user_version` = [`FORMAT_VERSION`]; both live in SQLite's own header, so a reader can
//!   tell a foreign or a future file apart before touching any table.
//! - Table `header`: one JSON row (format and generator version, chunk size, precision, iso as bits,
//!   origin and extent in chunks, the source: generator parameters and seed, or the import it came
//!   from; and the count and a CRC of the stored chunk list) with a CRC32 of the JSON.
//! - Table `chunks`: one row per stored chunk: its coordinate, either the uniform value (as bits) or
//!   the samples compressed (delta of the stored integers along the sample index, split into byte
//!   planes, zlib), and a CRC32 over coordinate, kind and the *decoded* samples.
//!   Generated worlds store only the chunks that were edited (the rest is regenerated from the
//!   parameters and seed, which is why a different [`GENERATOR_VERSION`] is refused); imported
//!   worlds store every chunk.
//!
//! Guarantees:
//! - **Atomic save.** A save writes a complete database to a temporary file beside the target
//!   (`.NAME.tmp-PID-N`), closes it, fsyncs it, renames it over the target (atomic on POSIX) and
//!   fsyncs the directory. A process killed at any moment leaves the old file or the new one,
//!   never a mix, and never a hot journal that a later reader would have to roll back (the final
//!   file is always a closed database). Stale temporaries of dead processes are removed by the
//!   next save of the same file.
//! - **Read-only load.** Loading opens the file read-only and never writes it, so a failed load
//!   leaves it as it was.
//! - **Bit-exact load.** Stored values are the packed words themselves and every chunk's CRC is
//!   checked after decompression; generated chunks come from the same deterministic generator.
//! - **Clear errors** ([`WorldFileError`]): missing or unreadable file, not an SQLite database,
//!   SQLite but not a world, truncated (the file is shorter than SQLite's header says), corrupted
//!   (SQLite's `quick_check`, a CRC, a JSON or a length mismatch), a wrong format version, a
//!   different generator version — each naming the file.

use std::collections::BTreeSet;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use rusqlite::{Connection, OpenFlags};
use serde::{Deserialize, Serialize};

use crate::config::Precision;
use crate::edit::{Applied, History, Stroke, StrokeError};
use crate::reference::generate::{GeneratorParams, GENERATOR_VERSION};
use crate::scene::{Scene, SceneError, WorldSpec};
use crate::world::{
    chunk_from_samples, generate_chunk, words_for, Chunk, ChunkCoord, ChunkData, World, WorldDesc,
    WorldError,
};

/// Version of the file layout described in the module docs.
pub const FORMAT_VERSION: u32 = 1;
/// SQLite `application_id` of world files: "ISOT".
pub const APPLICATION_ID: i32 = 0x4953_4F54;
/// zlib level for chunk samples (1 = fastest; the delta + byte-plane transform does most of the work).
pub const COMPRESSION_LEVEL: u32 = 1;
const ENCODING: &str = "delta-byteplanes-zlib";

/// Where a world's chunks come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum WorldSource {
    /// Generated from parameters and a seed: only edited chunks are stored.
    Generated { seed: u64, params: GeneratorParams },
    /// Imported (heightmap, volume): every chunk is stored. `from` says what it was made from.
    Imported { from: String },
}

#[derive(Debug, thiserror::Error)]
pub enum WorldFileError {
    #[error("cannot read world file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not an isoterra world file: {detail}")]
    NotAWorld { path: String, detail: String },
    #[error("world file {path} is truncated: it has {actual} bytes but its SQLite header says {expected}")]
    Truncated {
        path: String,
        expected: u64,
        actual: u64,
    },
    #[error("world file {path} is corrupted: {detail}")]
    Corrupt { path: String, detail: String },
    #[error(
        "world file {path} has format version {found}; this build reads format version {supported}"
    )]
    FormatVersion {
        path: String,
        found: i64,
        supported: u32,
    },
    #[error(
        "world file {path} was made with generator version {found} but this build has generator \
         version {current}: its unedited chunks cannot be regenerated as they were"
    )]
    GeneratorVersion {
        path: String,
        found: u32,
        current: u32,
    },
    #[error("world file {path}: SQLite error: {source}")]
    Sqlite {
        path: String,
        source: rusqlite::Error,
    },
    #[error("cannot write world file {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("world file {path} describes an invalid world: {source}")]
    World { path: String, source: WorldError },
    #[error("cannot save {path}: {detail}")]
    Unsavable { path: String, detail: String },
}

/// What a save did.
#[derive(Clone, Debug, PartialEq)]
pub struct SaveReport {
    pub path: PathBuf,
    /// Size of the file written.
    pub bytes: u64,
    pub chunks_stored: usize,
    /// Of which uniform (no samples).
    pub uniform_chunks: usize,
    /// Bytes of the stored chunks' samples before compression.
    pub raw_sample_bytes: u64,
    pub seconds: f64,
}

/// The header row, as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format_version: u32,
    generator_version: u32,
    chunk_size: u32,
    precision: Precision,
    /// Exact: the bits of the iso value (`iso` beside it is for people reading the file).
    iso_bits: u32,
    iso: f32,
    origin: [i32; 2],
    extent: [u32; 2],
    source: WorldSource,
    encoding: String,
    stored_chunks: u64,
    /// CRC32 over the stored chunks' coordinates and CRCs, in coordinate order.
    stored_crc: u32,
}

/// A world with what it takes to save it: its source and the chunks edited since it was made.
#[derive(Clone, Debug)]
pub struct WorldDoc {
    world: World,
    source: WorldSource,
    /// First chunk and size in chunks of the world's rectangle.
    origin: ChunkCoord,
    extent: [u32; 2],
    edited: BTreeSet<ChunkCoord>,
}

fn crc32(parts: &[&[u8]]) -> u32 {
    let mut c = flate2::Crc::new();
    for p in parts {
        c.update(p);
    }
    c.sum()
}

fn sample_width(p: Precision) -> usize {
    match p {
        Precision::F32 => 4,
        Precision::F16 | Precision::U16 => 2,
        Precision::U8 => 1,
    }
}

/// The stored integers of a chunk's samples (low `8·width` bits of each).
fn stored_value(p: Precision, words: &[u32], i: usize) -> u32 {
    match p {
        Precision::F32 => words[i],
        Precision::F16 | Precision::U16 => (words[i >> 1] >> ((i & 1) * 16)) & 0xFFFF,
        Precision::U8 => (words[i >> 2] >> ((i & 3) * 8)) & 0xFF,
    }
}

fn set_stored_value(p: Precision, words: &mut [u32], i: usize, e: u32) {
    match p {
        Precision::F32 => words[i] = e,
        Precision::F16 | Precision::U16 => {
            let sh = (i & 1) * 16;
            words[i >> 1] = (words[i >> 1] & !(0xFFFF << sh)) | (e << sh);
        }
        Precision::U8 => {
            let sh = (i & 3) * 8;
            words[i >> 2] = (words[i >> 2] & !(0xFF << sh)) | (e << sh);
        }
    }
}

/// One stored chunk row.
struct Row {
    coord: ChunkCoord,
    /// Bits of the uniform value, or `None` for samples in `data`.
    uniform: Option<u32>,
    data: Vec<u8>,
    crc: u32,
    raw_bytes: usize,
}

fn chunk_crc(c: ChunkCoord, uniform: Option<u32>, raw: &[u8]) -> u32 {
    let kind = [uniform.is_some() as u8];
    let u = uniform.unwrap_or(0).to_le_bytes();
    crc32(&[&c.x.to_le_bytes(), &c.z.to_le_bytes(), &kind, &u, raw])
}

fn encode_chunk(desc: &WorldDesc, chunk: &Chunk) -> Row {
    match &chunk.data {
        ChunkData::Uniform { value } => {
            let bits = value.to_bits();
            Row {
                coord: chunk.coord,
                uniform: Some(bits),
                data: Vec::new(),
                crc: chunk_crc(chunk.coord, Some(bits), &[]),
                raw_bytes: 0,
            }
        }
        ChunkData::Dense { samples, .. } => {
            let p = desc.precision;
            let w = sample_width(p);
            let s = desc.chunk_size as usize + 1;
            let count = s * s * s;
            let mask = if w == 4 {
                u32::MAX
            } else {
                (1u32 << (8 * w)) - 1
            };
            let mut raw = Vec::with_capacity(count * w);
            let mut planes = vec![0u8; count * w];
            let mut prev = 0u32;
            for i in 0..count {
                let e = stored_value(p, samples, i);
                raw.extend_from_slice(&e.to_le_bytes()[..w]);
                let d = e.wrapping_sub(prev) & mask;
                prev = e;
                for (b, byte) in d.to_le_bytes()[..w].iter().enumerate() {
                    planes[b * count + i] = *byte;
                }
            }
            let mut z = flate2::write::ZlibEncoder::new(
                Vec::with_capacity(count / 4),
                flate2::Compression::new(COMPRESSION_LEVEL),
            );
            z.write_all(&planes).expect("writing to a Vec cannot fail");
            let data = z.finish().expect("writing to a Vec cannot fail");
            Row {
                coord: chunk.coord,
                uniform: None,
                crc: chunk_crc(chunk.coord, None, &raw),
                data,
                raw_bytes: raw.len(),
            }
        }
    }
}

fn decode_chunk(desc: &WorldDesc, row: &Row) -> Result<Chunk, String> {
    let c = row.coord;
    if let Some(bits) = row.uniform {
        if chunk_crc(c, Some(bits), &[]) != row.crc {
            return Err(format!("chunk ({}, {}) fails its checksum", c.x, c.z));
        }
        return Ok(Chunk {
            coord: c,
            data: ChunkData::Uniform {
                value: f32::from_bits(bits),
            },
        });
    }
    let p = desc.precision;
    let w = sample_width(p);
    let s = desc.chunk_size as usize + 1;
    let count = s * s * s;
    let mut planes = Vec::with_capacity(count * w);
    flate2::read::ZlibDecoder::new(row.data.as_slice())
        .take(count as u64 * w as u64 + 1)
        .read_to_end(&mut planes)
        .map_err(|e| format!("chunk ({}, {}) does not decompress: {e}", c.x, c.z))?;
    if planes.len() != count * w {
        return Err(format!(
            "chunk ({}, {}) holds {} bytes of samples, expected {}",
            c.x,
            c.z,
            planes.len(),
            count * w
        ));
    }
    let mask = if w == 4 {
        u32::MAX
    } else {
        (1u32 << (8 * w)) - 1
    };
    let mut samples = vec![0u32; words_for(p, count)];
    let mut raw = Vec::with_capacity(count * w);
    let mut prev = 0u32;
    for i in 0..count {
        let mut b = [0u8; 4];
        for (k, byte) in b[..w].iter_mut().enumerate() {
            *byte = planes[k * count + i];
        }
        let e = prev.wrapping_add(u32::from_le_bytes(b)) & mask;
        prev = e;
        raw.extend_from_slice(&e.to_le_bytes()[..w]);
        set_stored_value(p, &mut samples, i, e);
    }
    if chunk_crc(c, None, &raw) != row.crc {
        return Err(format!("chunk ({}, {}) fails its checksum", c.x, c.z));
    }
    Ok(chunk_from_samples(desc, c, samples, None))
}

fn stored_list_crc(rows: &[(ChunkCoord, u32)]) -> u32 {
    let mut c = flate2::Crc::new();
    for (coord, crc) in rows {
        c.update(&coord.x.to_le_bytes());
        c.update(&coord.z.to_le_bytes());
        c.update(&crc.to_le_bytes());
    }
    c.sum()
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

fn tmp_prefix(path: &Path) -> Option<String> {
    Some(format!(".{}.tmp-", path.file_name()?.to_str()?))
}

/// Removes temporaries of this file left by processes that no longer run (Linux: `/proc/PID`).
fn remove_stale_temporaries(path: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let (Some(dir), Some(prefix)) = (path.parent(), tmp_prefix(path)) else {
        return;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn sqlite_err(path: &str, e: rusqlite::Error) -> WorldFileError {
    use rusqlite::ErrorCode;
    match e.sqlite_error_code() {
        Some(ErrorCode::NotADatabase) => WorldFileError::NotAWorld {
            path: path.into(),
            detail: "not an SQLite database".into(),
        },
        Some(ErrorCode::DatabaseCorrupt) => WorldFileError::Corrupt {
            path: path.into(),
            detail: e.to_string(),
        },
        _ => WorldFileError::Sqlite {
            path: path.into(),
            source: e,
        },
    }
}

/// Checks SQLite's 100-byte header: the magic, and that the file is as long as the header says.
fn check_sqlite_header(path: &Path, p: &str) -> Result<(), WorldFileError> {
    let io = |source| WorldFileError::Io {
        path: p.into(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let actual = f.metadata().map_err(io)?.len();
    if actual == 0 {
        return Err(WorldFileError::NotAWorld {
            path: p.into(),
            detail: "the file is empty".into(),
        });
    }
    let mut h = [0u8; 100];
    let got = f.read(&mut h).map_err(io)?;
    let got = got
        + if got < 100 {
            f.read(&mut h[got..]).map_err(io)?
        } else {
            0
        };
    if got < 16 || &h[..16] != b"SQLite format 3\0" {
        return Err(WorldFileError::NotAWorld {
            path: p.into(),
            detail: "not an SQLite database (no SQLite header)".into(),
        });
    }
    if got < 100 {
        return Err(WorldFileError::Truncated {
            path: p.into(),
            expected: 100,
            actual,
        });
    }
    let be32 = |o: usize| u32::from_be_bytes([h[o], h[o + 1], h[o + 2], h[o + 3]]);
    let page = match u16::from_be_bytes([h[16], h[17]]) {
        1 => 65536u64,
        v if v >= 512 && v.is_power_of_two() => v as u64,
        v => {
            return Err(WorldFileError::Corrupt {
                path: p.into(),
                detail: format!("SQLite header: invalid page size {v}"),
            })
        }
    };
    let pages = be32(28) as u64;
    // The in-header size is valid when "version-valid-for" equals the change counter.
    if pages > 0 && be32(92) == be32(24) {
        let expected = pages * page;
        if actual < expected {
            return Err(WorldFileError::Truncated {
                path: p.into(),
                expected,
                actual,
            });
        }
        if actual > expected {
            return Err(WorldFileError::Corrupt {
                path: p.into(),
                detail: format!(
                    "{} bytes beyond the end of the database ({expected} bytes)",
                    actual - expected
                ),
            });
        }
    }
    Ok(())
}

impl WorldDoc {
    /// A generated world (nothing edited yet).
    pub fn generate(
        desc: WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        origin: ChunkCoord,
        extent: [u32; 2],
    ) -> Result<WorldDoc, WorldError> {
        let world = World::generate(desc, params, seed, origin, extent[0], extent[1])?;
        Ok(WorldDoc {
            world,
            source: WorldSource::Generated {
                seed,
                params: params.clone(),
            },
            origin,
            extent,
            edited: BTreeSet::new(),
        })
    }

    /// The scene's world, generated (without the tunnel the cave preset carves into cave-less
    /// worlds: a document holds only the generator's output and the user's edits).
    pub fn from_scene(scene: &Scene) -> Result<WorldDoc, SceneError> {
        scene.validate()?;
        let w = &scene.world;
        Ok(WorldDoc::generate(
            scene.world_desc(),
            &scene.generator(),
            w.seed,
            ChunkCoord {
                x: w.origin[0],
                z: w.origin[1],
            },
            w.chunks,
        )?)
    }

    /// An imported world: every chunk is stored on save. The rectangle is the chunks' bounds.
    pub fn imported(world: World, from: impl Into<String>) -> WorldDoc {
        let (lo, hi) = world
            .chunk_bounds()
            .unwrap_or((ChunkCoord { x: 0, z: 0 }, ChunkCoord { x: 0, z: 0 }));
        WorldDoc {
            world,
            source: WorldSource::Imported { from: from.into() },
            origin: lo,
            extent: [(hi.x - lo.x) as u32, (hi.z - lo.z) as u32],
            edited: BTreeSet::new(),
        }
    }

    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn into_world(self) -> World {
        self.world
    }
    pub fn source(&self) -> &WorldSource {
        &self.source
    }
    pub fn origin(&self) -> ChunkCoord {
        self.origin
    }
    pub fn extent(&self) -> [u32; 2] {
        self.extent
    }
    /// Chunks edited since the world was made (stored on save for generated worlds).
    pub fn edited(&self) -> impl Iterator<Item = ChunkCoord> + '_ {
        self.edited.iter().copied()
    }

    /// Runs an edit that reports the chunks it touched, and marks them edited.
    pub fn modify(&mut self, f: impl FnOnce(&mut World) -> Vec<ChunkCoord>) -> Vec<ChunkCoord> {
        let touched = f(&mut self.world);
        self.edited.extend(touched.iter().copied());
        touched
    }

    /// Applies a stroke through `history` (undoable) and marks the chunks it touched.
    pub fn stroke(&mut self, history: &mut History, s: &Stroke) -> Result<Applied, StrokeError> {
        let a = history.apply(&mut self.world, s)?;
        self.edited.extend(a.touched.iter().copied());
        Ok(a)
    }

    pub fn undo(&mut self, history: &mut History) -> Option<Vec<ChunkCoord>> {
        let t = history.undo(&mut self.world)?;
        self.edited.extend(t.iter().copied());
        Some(t)
    }

    pub fn redo(&mut self, history: &mut History) -> Option<Vec<ChunkCoord>> {
        let t = history.redo(&mut self.world)?;
        self.edited.extend(t.iter().copied());
        Some(t)
    }

    /// Makes `scene` describe this world (size, precision, iso, seed, generator), so presets frame
    /// it and its kernel variant matches the world's precision.
    pub fn apply_to_scene(&self, scene: &mut Scene) {
        let d = &self.world.desc;
        let mut spec = WorldSpec {
            chunks: self.extent,
            chunk_size: d.chunk_size,
            origin: [self.origin.x, self.origin.z],
            precision: d.precision,
            iso: d.iso,
            ..scene.world.clone()
        };
        if let WorldSource::Generated { seed, params } = &self.source {
            spec.seed = *seed;
            spec.generator = Some(params.clone());
        }
        scene.world = spec;
    }

    /// The chunks a save stores.
    fn stored_chunks(&self) -> Vec<&Chunk> {
        match self.source {
            WorldSource::Generated { .. } => self
                .edited
                .iter()
                .filter_map(|c| self.world.chunk(*c))
                .collect(),
            WorldSource::Imported { .. } => self.world.chunks().collect(),
        }
    }

    /// Saves atomically (see the module docs); returns the file size and what was stored.
    pub fn save(&self, path: &Path) -> Result<SaveReport, WorldFileError> {
        save_chunks(
            path,
            &self.world.desc,
            &self.source,
            self.origin,
            self.extent,
            &self.stored_chunks(),
        )
    }

    /// Loads a world file, read-only; every check in the module docs applies.
    pub fn load(path: &Path) -> Result<WorldDoc, WorldFileError> {
        let p = path.display().to_string();
        check_sqlite_header(path, &p)?;
        let corrupt = |detail: String| WorldFileError::Corrupt {
            path: p.clone(),
            detail,
        };
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(|e| sqlite_err(&p, e))?;
        let q = |sql: &str| -> Result<i64, WorldFileError> {
            conn.query_row(sql, [], |r| r.get(0))
                .map_err(|e| sqlite_err(&p, e))
        };
        let app = q("PRAGMA application_id")?;
        if app != APPLICATION_ID as i64 {
            return Err(WorldFileError::NotAWorld {
                path: p.clone(),
                detail: format!(
                    "an SQLite database, but its application id is {app:#x}, not isoterra's {APPLICATION_ID:#x}"
                ),
            });
        }
        let version = q("PRAGMA user_version")?;
        if version != FORMAT_VERSION as i64 {
            return Err(WorldFileError::FormatVersion {
                path: p.clone(),
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        let check: String = conn
            .query_row("PRAGMA quick_check", [], |r| r.get(0))
            .map_err(|e| sqlite_err(&p, e))?;
        if check != "ok" {
            return Err(corrupt(format!("SQLite integrity check: {check}")));
        }
        let (json, crc): (String, i64) = conn
            .query_row("SELECT json, crc FROM header WHERE id = 0", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .map_err(|e| match e {
                rusqlite::Error::QueryReturnedNoRows => corrupt("the header row is missing".into()),
                e => sqlite_err(&p, e),
            })?;
        if crc32(&[json.as_bytes()]) as i64 != crc {
            return Err(corrupt("the header fails its checksum".into()));
        }
        let h: Header = serde_json::from_str(&json)
            .map_err(|e| corrupt(format!("the header is not valid: {e}")))?;
        if h.format_version != FORMAT_VERSION || h.encoding != ENCODING {
            return Err(corrupt(format!(
                "the header says format {} / encoding `{}`",
                h.format_version, h.encoding
            )));
        }
        if let WorldSource::Generated { .. } = h.source {
            if h.generator_version != GENERATOR_VERSION {
                return Err(WorldFileError::GeneratorVersion {
                    path: p.clone(),
                    found: h.generator_version,
                    current: GENERATOR_VERSION,
                });
            }
        }
        let desc = WorldDesc {
            chunk_size: h.chunk_size,
            precision: h.precision,
            iso: f32::from_bits(h.iso_bits),
        };
        let invalid = |source| WorldFileError::World {
            path: p.clone(),
            source,
        };
        let origin = ChunkCoord {
            x: h.origin[0],
            z: h.origin[1],
        };
        let mut world = World::new(desc).map_err(invalid)?;
        if !(1..=4096).contains(&h.extent[0]) || !(1..=4096).contains(&h.extent[1]) {
            return Err(invalid(WorldError::Extent(h.extent[0], h.extent[1])));
        }
        // Stored chunks.
        let mut stmt = conn
            .prepare("SELECT x, z, uniform, data, crc FROM chunks ORDER BY x, z")
            .map_err(|e| sqlite_err(&p, e))?;
        let rows = stmt
            .query_map([], |r| {
                let uniform: Option<i64> = r.get(2)?;
                let data: Option<Vec<u8>> = r.get(3)?;
                let crc: i64 = r.get(4)?;
                Ok(Row {
                    coord: ChunkCoord {
                        x: r.get(0)?,
                        z: r.get(1)?,
                    },
                    uniform: uniform.map(|u| u as u32),
                    data: data.unwrap_or_default(),
                    crc: crc as u32,
                    raw_bytes: 0,
                })
            })
            .map_err(|e| sqlite_err(&p, e))?
            .collect::<Result<Vec<Row>, _>>()
            .map_err(|e| sqlite_err(&p, e))?;
        let mut list: Vec<(ChunkCoord, u32)> = rows.iter().map(|r| (r.coord, r.crc)).collect();
        list.sort();
        if rows.len() as u64 != h.stored_chunks || stored_list_crc(&list) != h.stored_crc {
            return Err(corrupt(format!(
                "the header lists {} stored chunks, the file holds {} (or others)",
                h.stored_chunks,
                rows.len()
            )));
        }
        let in_rect = |c: &ChunkCoord| {
            c.x >= origin.x
                && c.z >= origin.z
                && ((c.x - origin.x) as i64) < h.extent[0] as i64
                && ((c.z - origin.z) as i64) < h.extent[1] as i64
        };
        if let Some(r) = rows.iter().find(|r| !in_rect(&r.coord)) {
            return Err(corrupt(format!(
                "chunk ({}, {}) lies outside the world's rectangle",
                r.coord.x, r.coord.z
            )));
        }
        let chunks: Vec<Chunk> = rows
            .par_iter()
            .map(|r| decode_chunk(&desc, r))
            .collect::<Result<_, String>>()
            .map_err(corrupt)?;
        let stored: BTreeSet<ChunkCoord> = chunks.iter().map(|c| c.coord).collect();
        let all: Vec<ChunkCoord> = (0..h.extent[1] as i32)
            .flat_map(|z| {
                (0..h.extent[0] as i32).map(move |x| ChunkCoord {
                    x: origin.x + x,
                    z: origin.z + z,
                })
            })
            .collect();
        match &h.source {
            WorldSource::Generated { seed, params } => {
                params
                    .validate()
                    .map_err(|e| invalid(WorldError::Params(e)))?;
                let missing: Vec<ChunkCoord> = all
                    .iter()
                    .copied()
                    .filter(|c| !stored.contains(c))
                    .collect();
                let generated: Vec<Chunk> = missing
                    .par_iter()
                    .map(|&c| generate_chunk(&desc, params, *seed, c))
                    .collect();
                for c in generated {
                    world.try_insert_chunk(c).map_err(invalid)?;
                }
            }
            WorldSource::Imported { .. } => {
                if stored.len() != all.len() {
                    return Err(corrupt(format!(
                        "an imported world needs all {} chunks, the file holds {}",
                        all.len(),
                        stored.len()
                    )));
                }
            }
        }
        for c in chunks {
            world.try_insert_chunk(c).map_err(invalid)?;
        }
        let edited = match h.source {
            WorldSource::Generated { .. } => stored,
            WorldSource::Imported { .. } => BTreeSet::new(),
        };
        Ok(WorldDoc {
            world,
            source: h.source,
            origin,
            extent: h.extent,
            edited,
        })
    }
}

/// Saves a world given by parts, atomically (see the module docs): `chunks` are the chunks to
/// store — the edited ones of a generated world (the rest regenerates from `source`), or every chunk
/// of the `origin`/`extent` rectangle of an imported world. [`WorldDoc::save`] is this with the
/// document's own parts; it exists separately for worlds held elsewhere (the viewer), so that they
/// need not be copied into a document.
pub fn save_chunks(
    path: &Path,
    desc: &WorldDesc,
    source: &WorldSource,
    origin: ChunkCoord,
    extent: [u32; 2],
    chunks: &[&Chunk],
) -> Result<SaveReport, WorldFileError> {
    let t0 = Instant::now();
    let p = path.display().to_string();
    let Some(prefix) = tmp_prefix(path) else {
        return Err(WorldFileError::Unsavable {
            path: p,
            detail: "the path has no file name".into(),
        });
    };
    let in_rect = |c: ChunkCoord| {
        c.x >= origin.x
            && c.z >= origin.z
            && ((c.x as i64 - origin.x as i64) as u64) < extent[0] as u64
            && ((c.z as i64 - origin.z as i64) as u64) < extent[1] as u64
    };
    if let Some(c) = chunks.iter().find(|c| !in_rect(c.coord)) {
        return Err(WorldFileError::Unsavable {
            path: p,
            detail: format!(
                "chunk ({}, {}) lies outside the world's rectangle",
                c.coord.x, c.coord.z
            ),
        });
    }
    let all = extent[0] as u64 * extent[1] as u64;
    if matches!(source, WorldSource::Imported { .. }) && chunks.len() as u64 != all {
        return Err(WorldFileError::Unsavable {
            path: p,
            detail: format!(
                "an imported world stores all {all} chunks of its rectangle, {} were given",
                chunks.len()
            ),
        });
    }
    let desc = *desc;
    let rows: Vec<Row> = chunks.par_iter().map(|c| encode_chunk(&desc, c)).collect();
    let list: Vec<(ChunkCoord, u32)> = rows.iter().map(|r| (r.coord, r.crc)).collect();
    let header = Header {
        format_version: FORMAT_VERSION,
        generator_version: GENERATOR_VERSION,
        chunk_size: desc.chunk_size,
        precision: desc.precision,
        iso_bits: desc.iso.to_bits(),
        iso: desc.iso,
        origin: [origin.x, origin.z],
        extent,
        source: source.clone(),
        encoding: ENCODING.into(),
        stored_chunks: rows.len() as u64,
        stored_crc: stored_list_crc(&list),
    };
    let json = serde_json::to_string_pretty(&header).map_err(|e| WorldFileError::Unsavable {
        path: p.clone(),
        detail: e.to_string(),
    })?;
    // Parameters must come back exactly, or regenerated chunks would differ.
    if serde_json::from_str::<Header>(&json).ok().as_ref() != Some(&header) {
        return Err(WorldFileError::Unsavable {
            path: p,
            detail: "the world's parameters do not survive serialisation exactly".into(),
        });
    }
    remove_stale_temporaries(path);
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = path.with_file_name(format!("{prefix}{}-{n}", std::process::id()));
    let result = write_database(&tmp, &json, &rows).and_then(|()| {
        std::fs::rename(&tmp, path)?;
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        // Make the rename durable; not every platform can open a directory, so best effort.
        if let Ok(d) = std::fs::File::open(dir.unwrap_or(Path::new("."))) {
            let _ = d.sync_all();
        }
        Ok(())
    });
    if let Err(source) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(WorldFileError::Write { path: p, source });
    }
    let bytes = std::fs::metadata(path)
        .map_err(|source| WorldFileError::Write {
            path: p.clone(),
            source,
        })?
        .len();
    Ok(SaveReport {
        path: path.to_path_buf(),
        bytes,
        chunks_stored: rows.len(),
        uniform_chunks: rows.iter().filter(|r| r.uniform.is_some()).count(),
        raw_sample_bytes: rows.iter().map(|r| r.raw_bytes as u64).sum(),
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The chunks of `world` whose samples differ from what the generator makes from `seed` and
/// `params` (every chunk is regenerated to compare, in parallel): what a save of a generated world
/// must store when its edits were not tracked (a world carved or edited behind a document's back).
pub fn changed_chunks(world: &World, seed: u64, params: &GeneratorParams) -> Vec<ChunkCoord> {
    let desc = world.desc;
    let chunks: Vec<&Chunk> = world.chunks().collect();
    chunks
        .par_iter()
        .filter(|c| {
            let g = generate_chunk(&desc, params, seed, c.coord);
            match (&c.data, &g.data) {
                (ChunkData::Uniform { value: a }, ChunkData::Uniform { value: b }) => {
                    a.to_bits() != b.to_bits()
                }
                (ChunkData::Dense { samples: a, .. }, ChunkData::Dense { samples: b, .. }) => {
                    a != b
                }
                _ => true,
            }
        })
        .map(|c| c.coord)
        .collect()
}

/// Writes a complete world database to `tmp` and makes it durable.
fn write_database(tmp: &Path, json: &str, rows: &[Row]) -> std::io::Result<()> {
    let to_io = |e: rusqlite::Error| std::io::Error::other(e.to_string());
    let _ = std::fs::remove_file(tmp);
    let mut conn = Connection::open(tmp).map_err(to_io)?;
    // No journal: this file is not the world until it is complete and renamed; a crash before
    // that leaves only a temporary.
    conn.execute_batch(&format!(
        "PRAGMA journal_mode = OFF;
         PRAGMA synchronous = OFF;
         PRAGMA application_id = {APPLICATION_ID};
         PRAGMA user_version = {FORMAT_VERSION};
         CREATE TABLE header (id INTEGER PRIMARY KEY CHECK (id = 0), json TEXT NOT NULL,
                              crc INTEGER NOT NULL);
         CREATE TABLE chunks (x INTEGER NOT NULL, z INTEGER NOT NULL, uniform INTEGER,
                              data BLOB, crc INTEGER NOT NULL, PRIMARY KEY (x, z));"
    ))
    .map_err(to_io)?;
    let tx = conn.transaction().map_err(to_io)?;
    tx.execute(
        "INSERT INTO header (id, json, crc) VALUES (0, ?1, ?2)",
        rusqlite::params![json, crc32(&[json.as_bytes()]) as i64],
    )
    .map_err(to_io)?;
    {
        let mut stmt = tx
            .prepare("INSERT INTO chunks (x, z, uniform, data, crc) VALUES (?1, ?2, ?3, ?4, ?5)")
            .map_err(to_io)?;
        for r in rows {
            let data: Option<&[u8]> = r.uniform.is_none().then_some(r.data.as_slice());
            stmt.execute(rusqlite::params![
                r.coord.x,
                r.coord.z,
                r.uniform.map(|u| u as i64),
                data,
                r.crc as i64
            ])
            .map_err(to_io)?;
        }
    }
    tx.commit().map_err(to_io)?;
    conn.close().map_err(|(_, e)| to_io(e))?;
    std::fs::File::open(tmp)?.sync_all()
}
