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
//!   file is always a closed database in rollback-journal mode; side files of the replaced file,
//!   `-wal`, `-shm` and `-journal`, are removed after the rename so that no reader applies them
//!   to the new one).
//! - **The file stays what it was.** A symlink given as the path is followed (a chain of them,
//!   relative or absolute; a dangling one names the file to create): the target is replaced, the
//!   link stays a link. A path that is not a regular file (a directory, a device such as
//!   `/dev/null`, a FIFO, a socket) is refused ([`WorldFileError::NotRegular`]) before anything
//!   is created. The replacement gets the replaced file's permission bits and, where the process
//!   may (root, or a group it is in), its owner and group; a new file gets 0666 less the umask.
//!   The temporary is private (0600) until it has those, so a private world is never readable
//!   through its temporary.
//! - **Writers serialise.** Every save holds an exclusive advisory lock (`flock` on `NAME.lock`
//!   beside the target, removed when released) while it writes and renames; [`WorldLock`] takes
//!   the same lock for a whole read-modify-write (`isoterra edit` holds it from the load to the
//!   save), and a save by the thread holding it goes through. A writer that finds the lock taken
//!   waits up to [`LOCK_TIMEOUT`], then fails with [`WorldFileError::Busy`], naming the holder's
//!   pid; no edit is lost silently. The lock dies with its process (`kill -9` included).
//! - **Stale temporaries are cleaned.** Temporaries of the same world whose process is gone, or
//!   that are older than [`STALE_TEMPORARY_AGE`] (pids are reused), are removed by the next save
//!   and whenever the lock is taken; other worlds' temporaries are left alone.
//! - **Read-only load, no side files.** Loading opens the file read-only and never writes it, so a
//!   failed load leaves it as it was. A WAL-mode world (converted by another tool) without a live
//!   WAL is opened immutable, so no `-wal` or `-shm` appears; one with a live WAL (another
//!   connection's commits, not yet checkpointed) is read through it, as SQLite must.
//! - **Bit-exact load.** Stored values are the packed words themselves and every chunk's CRC is
//!   checked after decompression; generated chunks come from the same deterministic generator.
//! - **Clear errors** ([`WorldFileError`]): missing or unreadable file, not an SQLite database,
//!   SQLite but not a world, truncated (the file is shorter than SQLite's header says), corrupted
//!   (SQLite's `quick_check`, a chunk's CRC — naming the chunk, the CRC recorded and the one its
//!   samples give, or the chunk its data belongs to when rows were swapped —, a header whose
//!   redundant fields disagree, a JSON or a length mismatch), a wrong format version, a different
//!   generator version, a path that is not a regular file, a world locked by another writer —
//!   each naming the file.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Seek, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::thread::ThreadId;
use std::time::{Duration, Instant};

use rayon::prelude::*;
use rusqlite::{Connection, OpenFlags};
use serde::{Deserialize, Serialize};

use terrain_core::config::Precision;
use terrain_core::edit::{Applied, History, Stroke, StrokeError};
use terrain_core::generator::GeneratorParams;
use terrain_core::reference::generate::GENERATOR_VERSION;
use terrain_core::scene::{Scene, SceneError, WorldSpec};
use terrain_core::world::{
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
/// How long a writer waits for another one's lock before it fails with [`WorldFileError::Busy`].
pub const LOCK_TIMEOUT: Duration = Duration::from_secs(60);
/// Temporaries of a world older than this are stale even when a process with their pid runs
/// (pids are reused; a save in progress keeps its temporary's modification time fresh).
pub const STALE_TEMPORARY_AGE: Duration = Duration::from_secs(10 * 60);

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
    /// The path (or the file a symlink there leads to, `target`) exists and is not a regular
    /// file: nothing was written.
    #[error(
        "cannot save {path}: {} is {kind}, not a regular file; nothing was written",
        it_or(.path, .target)
    )]
    NotRegular {
        path: String,
        target: String,
        kind: &'static str,
    },
    /// Another writer holds the world's lock (`holder` says who, with its pid).
    #[error("world {path} is being written by {holder}; gave up after waiting {waited_s:.1} s")]
    Busy {
        path: String,
        holder: String,
        waited_s: f64,
    },
}

fn it_or<'a>(path: &str, target: &'a str) -> &'a str {
    if path == target {
        "it"
    } else {
        target
    }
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

/// Why a stored chunk does not decode.
enum ChunkFault {
    /// The row's CRC (`stored`) is not the one of what it holds (`found`): the uniform value, or
    /// the decoded samples `raw`.
    Checksum {
        uniform: Option<u32>,
        raw: Vec<u8>,
        stored: u32,
        found: u32,
    },
    Other(String),
}

fn decode_chunk(desc: &WorldDesc, row: &Row) -> Result<Chunk, ChunkFault> {
    let c = row.coord;
    if let Some(bits) = row.uniform {
        let found = chunk_crc(c, Some(bits), &[]);
        if found != row.crc {
            return Err(ChunkFault::Checksum {
                uniform: Some(bits),
                raw: Vec::new(),
                stored: row.crc,
                found,
            });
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
        .map_err(|e| {
            ChunkFault::Other(format!("chunk ({}, {}) does not decompress: {e}", c.x, c.z))
        })?;
    if planes.len() != count * w {
        return Err(ChunkFault::Other(format!(
            "chunk ({}, {}) holds {} bytes of samples, expected {} ({}³ samples of {})",
            c.x,
            c.z,
            planes.len(),
            count * w,
            s,
            p.label()
        )));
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
    let found = chunk_crc(c, None, &raw);
    if found != row.crc {
        return Err(ChunkFault::Checksum {
            uniform: None,
            raw,
            stored: row.crc,
            found,
        });
    }
    Ok(chunk_from_samples(desc, c, samples, None))
}

/// Most coordinates a checksum failure is tried against, to find the chunk the data belongs to.
const OWNER_CANDIDATES: usize = 1 << 16;

/// Says what is wrong with `row`: for a checksum failure, whether its data (and CRC) belong to
/// another chunk, i.e. rows were swapped or a coordinate changed, else the CRCs recorded and found.
fn describe_fault(row: &Row, fault: ChunkFault, rows: &[Row], candidates: &[ChunkCoord]) -> String {
    let c = row.coord;
    let (uniform, raw, stored, found) = match fault {
        ChunkFault::Other(s) => return s,
        ChunkFault::Checksum {
            uniform,
            raw,
            stored,
            found,
        } => (uniform, raw, stored, found),
    };
    let what = if uniform.is_some() {
        "uniform value"
    } else {
        "samples"
    };
    let crc_at: BTreeMap<ChunkCoord, u32> = rows.iter().map(|r| (r.coord, r.crc)).collect();
    // `chunk_crc` at another coordinate without going over the samples again: the CRC of the
    // part after the coordinate, combined.
    let mut rest = flate2::Crc::new();
    rest.update(&[uniform.is_some() as u8]);
    rest.update(&uniform.unwrap_or(0).to_le_bytes());
    rest.update(&raw);
    let crc_of = |o: ChunkCoord| {
        let mut h = flate2::Crc::new();
        h.update(&o.x.to_le_bytes());
        h.update(&o.z.to_le_bytes());
        h.combine(&rest);
        h.sum()
    };
    debug_assert_eq!(crc_of(c), found);
    let mut seen = BTreeSet::new();
    for &o in candidates.iter().filter(|&&o| o != c && seen.insert(o)) {
        let crc = crc_of(o);
        if crc == stored {
            return format!(
                "chunk ({}, {}) holds the data of chunk ({}, {}): its {what} and CRC belong to that \
                 chunk (rows swapped or a coordinate changed)",
                c.x, c.z, o.x, o.z
            );
        }
        if crc_at.get(&o) == Some(&crc) {
            return format!(
                "chunk ({}, {}) holds the {what} of chunk ({}, {}) (its CRC {stored:#010x} is its \
                 own, its {what} give {found:#010x}; blobs swapped between rows?)",
                c.x, c.z, o.x, o.z
            );
        }
    }
    format!(
        "chunk ({}, {}) fails its checksum: the file records CRC {stored:#010x}, its {what} give \
         {found:#010x}",
        c.x, c.z
    )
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

/// `path` with `suffix` appended to its file name (`NAME.lock`, `NAME-wal`).
fn beside(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

/// Whether a process with this pid runs, where the platform can tell (Linux: `/proc/PID`).
fn pid_alive(pid: u32) -> Option<bool> {
    Path::new("/proc/self")
        .exists()
        .then(|| Path::new(&format!("/proc/{pid}")).exists())
}

/// Removes temporaries of this file (`.NAME.tmp-PID-N`) whose process no longer runs or that are
/// older than [`STALE_TEMPORARY_AGE`]. Called with the world's lock held, so no save of this
/// world by a lock-taking writer is in progress.
fn remove_stale_temporaries(path: &Path) {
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
        let Ok(meta) = e.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        let old = meta
            .modified()
            .ok()
            .and_then(|m| m.elapsed().ok())
            .is_some_and(|age| age > STALE_TEMPORARY_AGE);
        if old || pid_alive(pid) == Some(false) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// What a file type is, for [`WorldFileError::NotRegular`].
fn kind_of(ft: std::fs::FileType) -> &'static str {
    if ft.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_char_device() {
            return "a character device";
        }
        if ft.is_block_device() {
            return "a block device";
        }
        if ft.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if ft.is_socket() {
            return "a socket";
        }
    }
    "a special file"
}

/// The file a save of `path` replaces or creates.
#[derive(Clone, Debug)]
struct Target {
    /// `path` as given, for messages.
    shown: String,
    /// The regular file at the end of `path`'s symlinks: its directory made canonical (so that
    /// every spelling of a world has one lock), its own name kept.
    file: PathBuf,
    /// The existing file's metadata; `None` when the save creates it.
    existing: Option<std::fs::Metadata>,
}

/// Follows `path`'s symlinks (relative ones from the link's directory; at most 40) to the file a
/// save writes, and checks that it is a regular file or does not exist yet. Creates nothing.
fn resolve_target(path: &Path) -> Result<Target, WorldFileError> {
    let shown = path.display().to_string();
    let write_err = |source| WorldFileError::Write {
        path: shown.clone(),
        source,
    };
    let mut p = path.to_path_buf();
    let mut links = 0;
    let existing = loop {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                links += 1;
                if links > 40 {
                    return Err(write_err(std::io::Error::other(
                        "too many levels of symbolic links",
                    )));
                }
                let t = std::fs::read_link(&p).map_err(write_err)?;
                p = match p.parent() {
                    Some(dir) if t.is_relative() => dir.join(t),
                    _ => t,
                };
            }
            Ok(m) if m.is_file() => break Some(m),
            Ok(m) => {
                return Err(WorldFileError::NotRegular {
                    target: p.display().to_string(),
                    path: shown,
                    kind: kind_of(m.file_type()),
                })
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => break None,
            Err(e) => return Err(write_err(e)),
        }
    };
    let Some(name) = p.file_name().filter(|n| n.to_str().is_some()) else {
        return Err(WorldFileError::Unsavable {
            path: shown,
            detail: "the path has no (UTF-8) file name".into(),
        });
    };
    let dir = p.parent().filter(|d| !d.as_os_str().is_empty());
    let dir = std::fs::canonicalize(dir.unwrap_or(Path::new("."))).map_err(write_err)?;
    Ok(Target {
        file: dir.join(name),
        shown,
        existing,
    })
}

/// Locks held by this process: the locked file and the thread holding it.
static HELD: Mutex<Vec<(PathBuf, ThreadId)>> = Mutex::new(Vec::new());

fn held_by_this_thread(file: &Path) -> bool {
    let me = std::thread::current().id();
    HELD.lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .any(|(f, t)| f == file && *t == me)
}

/// Whether `f` (open) is the file at `path` now (not one removed and made again meanwhile).
fn same_file(f: &std::fs::File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (f.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (f, path);
        true
    }
}

/// An exclusive advisory lock on a world: `flock` on `NAME.lock` beside the file a save of it
/// writes (symlinks followed), holding the holder's pid. Every save takes it for its write and
/// rename; hold one across a load, an edit and the save to make the read-modify-write atomic
/// with respect to every other writer (other processes and other threads). A save of the same
/// world by the thread holding it goes through without waiting. Released (and the lock file
/// removed) on drop, and by the kernel when the process dies. Not `Send`: it belongs to the
/// thread that took it.
#[derive(Debug)]
pub struct WorldLock {
    file: std::fs::File,
    lock_path: PathBuf,
    target: PathBuf,
    _thread_bound: PhantomData<*const ()>,
}

impl WorldLock {
    /// Takes the lock of the world at `path`, waiting up to [`LOCK_TIMEOUT`] for another writer.
    /// Refuses a path that is not a regular file (or a link to one, or a file to create).
    pub fn acquire(path: &Path) -> Result<WorldLock, WorldFileError> {
        WorldLock::acquire_timeout(path, LOCK_TIMEOUT)
    }

    /// [`WorldLock::acquire`], waiting at most `timeout` (zero: try once).
    pub fn acquire_timeout(path: &Path, timeout: Duration) -> Result<WorldLock, WorldFileError> {
        let t = resolve_target(path)?;
        WorldLock::lock(&t, timeout)
    }

    /// The locked world: the regular file that saves write (symlinks followed, its directory
    /// canonical).
    pub fn path(&self) -> &Path {
        &self.target
    }

    fn lock(t: &Target, timeout: Duration) -> Result<WorldLock, WorldFileError> {
        let write_err = |source| WorldFileError::Write {
            path: t.shown.clone(),
            source,
        };
        if held_by_this_thread(&t.file) {
            return Err(write_err(std::io::Error::other(
                "this thread already holds the world's lock",
            )));
        }
        let lock_path = beside(&t.file, ".lock");
        let start = Instant::now();
        loop {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&lock_path)
                .map_err(write_err)?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let waited = start.elapsed();
                    if waited >= timeout {
                        return Err(WorldFileError::Busy {
                            path: t.shown.clone(),
                            holder: holder(&mut file),
                            waited_s: waited.as_secs_f64(),
                        });
                    }
                    std::thread::sleep((timeout - waited).min(Duration::from_millis(20)));
                    continue;
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(write_err(e)),
            }
            // The holder before us removes the file as it releases: if it did, we locked a
            // file nobody else will look at; lock the new one instead.
            if !same_file(&file, &lock_path) {
                continue;
            }
            file.set_len(0).map_err(write_err)?;
            file.write_all(format!("{}\n", std::process::id()).as_bytes())
                .map_err(write_err)?;
            HELD.lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((t.file.clone(), std::thread::current().id()));
            remove_stale_temporaries(&t.file);
            return Ok(WorldLock {
                file,
                lock_path,
                target: t.file.clone(),
                _thread_bound: PhantomData,
            });
        }
    }
}

/// Who holds the lock in `f`: its pid as the holder wrote it.
fn holder(f: &mut std::fs::File) -> String {
    let mut pid = String::new();
    // The holder truncates and then writes: a read in between finds nothing; look again.
    for _ in 0..5 {
        pid.clear();
        let _ = f.rewind();
        let _ = f.read_to_string(&mut pid);
        if !pid.trim().is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    match pid.trim().parse::<u32>() {
        Ok(p) if p == std::process::id() => format!("another thread of this process (pid {p})"),
        Ok(p) => format!("another process (pid {p})"),
        Err(_) => "another process (pid unknown)".into(),
    }
}

impl Drop for WorldLock {
    fn drop(&mut self) {
        let me = std::thread::current().id();
        let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = held.iter().position(|(f, t)| *f == self.target && *t == me) {
            held.swap_remove(i);
        }
        drop(held);
        // Removed while still locked (closing the file unlocks it); a waiter that opened it
        // sees that it was removed and locks a new one. Only where that check exists.
        if cfg!(unix) && same_file(&self.file, &self.lock_path) {
            let _ = std::fs::remove_file(&self.lock_path);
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
/// Returns whether the database is in WAL mode (read and write versions 2).
fn check_sqlite_header(path: &Path, p: &str) -> Result<bool, WorldFileError> {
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
    Ok(h[18] == 2 || h[19] == 2)
}

/// Opens a world read-only so that closing it leaves nothing behind. A rollback-mode database
/// opened read-only creates no side file. A WAL-mode one would get `-wal` and `-shm` files that a
/// read-only connection cannot remove: without a live WAL (none, or an empty one) everything is
/// in the main file, which isoterra never changes in place (saves replace it), so it is opened
/// `immutable` (no locks, no WAL, no index). With a live WAL (another connection's commits not yet
/// checkpointed), it is read through it, the only way to see those commits.
fn open_read_only(path: &Path, p: &str, wal_mode: bool) -> Result<Connection, WorldFileError> {
    let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    let live_wal = std::fs::metadata(beside(path, "-wal")).is_ok_and(|m| m.len() > 0);
    if !wal_mode || live_wal {
        return Connection::open_with_flags(path, flags).map_err(|e| sqlite_err(p, e));
    }
    // A URI: `file:` and the path with `%`, `?` and `#` escaped (an absolute path keeps its
    // leading `/`, a relative one stays relative).
    let mut uri = String::from("file:");
    for ch in path
        .to_str()
        .ok_or_else(|| WorldFileError::Io {
            path: p.into(),
            source: std::io::Error::other("the path is not UTF-8"),
        })?
        .chars()
    {
        match ch {
            '%' => uri.push_str("%25"),
            '?' => uri.push_str("%3f"),
            '#' => uri.push_str("%23"),
            c => uri.push(c),
        }
    }
    uri.push_str("?immutable=1");
    Connection::open_with_flags(uri, flags | OpenFlags::SQLITE_OPEN_URI)
        .map_err(|e| sqlite_err(p, e))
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
        Self::generate_with_progress(
            desc,
            params,
            seed,
            origin,
            extent,
            &std::sync::atomic::AtomicUsize::new(0),
        )
    }

    /// [`WorldDoc::generate`], counting generated chunks in `progress` (for progress bars).
    pub fn generate_with_progress(
        desc: WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        origin: ChunkCoord,
        extent: [u32; 2],
        progress: &std::sync::atomic::AtomicUsize,
    ) -> Result<WorldDoc, WorldError> {
        let world = World::generate_with_progress(
            desc, params, seed, origin, extent[0], extent[1], progress,
        )?;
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
        Self::from_scene_with_progress(scene, &std::sync::atomic::AtomicUsize::new(0))
    }

    /// [`WorldDoc::from_scene`], counting generated chunks in `progress` (for progress bars).
    pub fn from_scene_with_progress(
        scene: &Scene,
        progress: &std::sync::atomic::AtomicUsize,
    ) -> Result<WorldDoc, SceneError> {
        scene.validate()?;
        let w = &scene.world;
        Ok(WorldDoc::generate_with_progress(
            scene.world_desc(),
            &scene.generator(),
            w.seed,
            ChunkCoord {
                x: w.origin[0],
                z: w.origin[1],
            },
            w.chunks,
            progress,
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
        let StoredWorld {
            desc,
            source,
            origin,
            extent,
            chunks,
        } = load_stored(path)?;
        let p = path.display().to_string();
        let corrupt = |detail: String| WorldFileError::Corrupt {
            path: p.clone(),
            detail,
        };
        let invalid = |source| WorldFileError::World {
            path: p.clone(),
            source,
        };
        let mut world = World::new(desc).map_err(invalid)?;
        let h_source = source;

        let stored: BTreeSet<ChunkCoord> = chunks.iter().map(|c| c.coord).collect();
        let all: Vec<ChunkCoord> = (0..extent[1] as i32)
            .flat_map(|z| {
                (0..extent[0] as i32).map(move |x| ChunkCoord {
                    x: origin.x + x,
                    z: origin.z + z,
                })
            })
            .collect();
        match &h_source {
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
        let edited = match h_source {
            WorldSource::Generated { .. } => stored,
            WorldSource::Imported { .. } => BTreeSet::new(),
        };
        Ok(WorldDoc {
            world,
            source: h_source,
            origin,
            extent,
            edited,
        })
    }
}

/// A world file's settings, source, rectangle and stored chunks (each checked), without the
/// chunks a generated world regenerates.
#[derive(Clone, Debug)]
pub struct StoredWorld {
    pub desc: WorldDesc,
    pub source: WorldSource,
    pub origin: ChunkCoord,
    pub extent: [u32; 2],
    pub chunks: Vec<Chunk>,
}

/// Loads the stored part of a world file, read-only, with every check of [`WorldDoc::load`].
pub fn load_stored(path: &Path) -> Result<StoredWorld, WorldFileError> {
    let p = path.display().to_string();
    let wal_mode = check_sqlite_header(path, &p)?;
    let corrupt = |detail: String| WorldFileError::Corrupt {
        path: p.clone(),
        detail,
    };
    let conn = open_read_only(path, &p, wal_mode)?;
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
    // Redundant fields must agree: a header that contradicts itself or the file is not
    // trusted for either value.
    if h.format_version != FORMAT_VERSION {
        return Err(corrupt(format!(
            "the header says format version {} but the file's user_version says {version}",
            h.format_version
        )));
    }
    if h.encoding != ENCODING {
        return Err(corrupt(format!(
            "the header names chunk encoding `{}`, this build writes and reads `{ENCODING}`",
            h.encoding
        )));
    }
    if h.iso.to_bits() != h.iso_bits {
        return Err(corrupt(format!(
            "the header's iso ({}) and iso_bits ({:#010x}, that is {}) disagree",
            h.iso,
            h.iso_bits,
            f32::from_bits(h.iso_bits)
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
    World::new(desc).map_err(invalid)?;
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
    // Every chunk checks itself first, so that an error names the chunk that is wrong.
    let decoded: Vec<Result<Chunk, ChunkFault>> =
        rows.par_iter().map(|r| decode_chunk(&desc, r)).collect();
    let failed = decoded.iter().filter(|d| d.is_err()).count();
    if failed > 0 {
        let (row, fault) = rows
            .iter()
            .zip(decoded)
            .find_map(|(r, d)| d.err().map(|f| (r, f)))
            .expect("a failure");
        // Where the data could belong: the stored chunks, then the rest of the rectangle.
        let mut candidates: Vec<ChunkCoord> = rows.iter().map(|r| r.coord).collect();
        let rect = (0..h.extent[1] as i32).flat_map(|z| {
            (0..h.extent[0] as i32).map(move |x| ChunkCoord {
                x: origin.x + x,
                z: origin.z + z,
            })
        });
        candidates.extend(rect.take(OWNER_CANDIDATES));
        candidates.truncate(OWNER_CANDIDATES);
        let mut detail = describe_fault(row, fault, &rows, &candidates);
        if failed > 1 {
            detail += &format!(
                " (and {} more of the {} stored chunks fail)",
                failed - 1,
                rows.len()
            );
        }
        return Err(corrupt(detail));
    }
    let chunks: Vec<Chunk> = decoded.into_iter().filter_map(Result::ok).collect();
    // Each chunk is sound; the list must still be the one the header records.
    if rows.len() as u64 != h.stored_chunks {
        return Err(corrupt(format!(
            "the header lists {} stored chunks, the file holds {}",
            h.stored_chunks,
            rows.len()
        )));
    }
    let mut list: Vec<(ChunkCoord, u32)> = rows.iter().map(|r| (r.coord, r.crc)).collect();
    list.sort();
    let list_crc = stored_list_crc(&list);
    if list_crc != h.stored_crc {
        return Err(corrupt(format!(
            "the stored chunk list is not the one the header records (CRC {:#010x} recorded, \
             {list_crc:#010x} found): every chunk checks out, so one was replaced by another \
             valid chunk",
            h.stored_crc
        )));
    }
    Ok(StoredWorld {
        desc,
        source: h.source,
        origin,
        extent: h.extent,
        chunks,
    })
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
    // Symlinks followed, a non-regular file refused: before anything is made.
    let target = resolve_target(path)?;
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
    // Writers serialise: this thread's lock (a read-modify-write in progress), or our own.
    let _lock = if held_by_this_thread(&target.file) {
        None
    } else {
        Some(WorldLock::lock(&target, LOCK_TIMEOUT)?)
    };
    // Under the lock, the file is what it is now (another writer may have made or replaced it).
    let target = match resolve_target(&target.file) {
        Ok(t) if t.file == target.file => Target {
            shown: p.clone(),
            ..t
        },
        Ok(t) => {
            return Err(WorldFileError::Unsavable {
                path: p,
                detail: format!(
                    "{} became a symlink to {} while the save waited for its lock",
                    target.file.display(),
                    t.file.display()
                ),
            })
        }
        Err(WorldFileError::NotRegular { target, kind, .. }) => {
            return Err(WorldFileError::NotRegular {
                path: p,
                target,
                kind,
            })
        }
        Err(e) => return Err(e),
    };
    let file = &target.file;
    remove_stale_temporaries(file);
    let prefix = tmp_prefix(file).expect("resolve_target checked the name");
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = file.with_file_name(format!("{prefix}{}-{n}", std::process::id()));
    let result = write_database(&tmp, &json, &rows, target.existing.as_ref()).and_then(|()| {
        std::fs::rename(&tmp, file)?;
        // The replaced file's side files would be applied to the new one by the next reader
        // (SQLite opens a `-wal` it finds whatever the header says; a hot `-journal` is rolled
        // back): they belonged to the old file, whose contents the new one supersedes.
        for side in ["-wal", "-shm", "-journal"] {
            let _ = std::fs::remove_file(beside(file, side));
        }
        // Make the rename durable; not every platform can open a directory, so best effort.
        if let Ok(d) = std::fs::File::open(file.parent().unwrap_or(Path::new("."))) {
            let _ = d.sync_all();
        }
        Ok(())
    });
    if let Err(source) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(WorldFileError::Write { path: p, source });
    }
    let bytes = std::fs::metadata(file)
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

/// Writes a complete world database to `tmp` and makes it durable. The temporary is made new
/// (never an existing file's contents reused): private (0600) when it replaces `existing`, whose
/// owner (best effort) and permission bits it gets once written; else 0666 less the umask, like
/// any new file.
fn write_database(
    tmp: &Path,
    json: &str,
    rows: &[Row],
    existing: Option<&std::fs::Metadata>,
) -> std::io::Result<()> {
    let to_io = |e: rusqlite::Error| std::io::Error::other(e.to_string());
    let _ = std::fs::remove_file(tmp);
    let mut create = std::fs::OpenOptions::new();
    create.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        create.mode(if existing.is_some() { 0o600 } else { 0o666 });
    }
    drop(create.open(tmp)?);
    // SQLite takes an empty file for an empty database.
    let mut conn = Connection::open_with_flags(
        tmp,
        OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(to_io)?;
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
    if let Some(m) = existing {
        // Owner first (a change of owner may clear set-id bits), then the mode. Only root or
        // the owner in the file's group may give the file away; otherwise the save's own
        // owner stays, as for any rewritten file.
        #[cfg(unix)]
        {
            use std::os::unix::fs::MetadataExt;
            let _ = std::os::unix::fs::chown(tmp, Some(m.uid()), Some(m.gid()));
        }
        std::fs::set_permissions(tmp, m.permissions())?;
    }
    std::fs::File::open(tmp)?.sync_all()
}
