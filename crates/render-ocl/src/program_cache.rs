//! On-disk cache of built program binaries, and the tally of program builds.
//!
//! Why: a driver that compiles OpenCL C at `clBuildProgram` (NVIDIA's does, for seconds per
//! program) pays that in every fresh process. After a build from source the device binary
//! (`CL_PROGRAM_BINARIES`) is saved; the next process creates the program from it and builds that.
//!
//! Contract:
//! - Key: a 128-bit hash of (format version, source text, build options, platform name and
//!   version, device name and version, driver version), each part length-prefixed. Any change of
//!   kernel source, options or driver is a different entry; stale entries are never read again (and
//!   never evicted: they are small, and the directory is the user's to clear).
//! - Entry: one file `<label>-<key hex>.clbin` = header (magic, key, binary length, checksum of the
//!   binary) + binary. An entry is used only if all four match; otherwise, or if the driver refuses
//!   to create or build a program from it, one warning is logged, the file is deleted and the
//!   program is built from source (and saved again). A bad file therefore costs one source build,
//!   never a crash or a kernel of other source.
//! - Writes are atomic (a temporary file in the same directory, then `rename`), so a reader sees a
//!   whole entry or none; a crash mid-write leaves at most a `.tmp` file. An unwritable directory is
//!   warned about once per backend; building goes on without saving.
//! - Directory: `$XDG_CACHE_HOME/isoterra/ocl/`, else `$HOME/.cache/isoterra/ocl/`;
//!   `ISOTERRA_OCL_CACHE=0` disables the cache ([`default_dir`]). A backend's directory can be set
//!   explicitly (`OclBackend::set_program_cache`), which is what tests do.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Environment variable that disables the cache when `0`.
pub const CACHE_ENV: &str = "ISOTERRA_OCL_CACHE";
/// First bytes of every entry; the digit is the entry format's version.
pub const MAGIC: [u8; 8] = *b"ISOCLBN1";
/// Header bytes: magic, key (16), binary length (u64 LE), binary checksum (16).
pub const HEADER_LEN: usize = 8 + 16 + 8 + 16;
/// Part of every key, so that a change of the entry format or of what the key covers cannot read
/// old entries as new ones.
const KEY_VERSION: &[u8] = b"isoterra-ocl-program-cache-1";

/// The default cache directory: `None` if `ISOTERRA_OCL_CACHE=0` or neither `XDG_CACHE_HOME` (an
/// absolute path, as the XDG spec requires) nor `HOME` is set.
pub fn default_dir() -> Option<PathBuf> {
    if std::env::var(CACHE_ENV).is_ok_and(|v| v.trim() == "0") {
        return None;
    }
    let xdg = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute());
    let base = xdg.or_else(|| {
        std::env::var_os("HOME")
            .filter(|h| !h.is_empty())
            .map(|h| PathBuf::from(h).join(".cache"))
    })?;
    Some(base.join("isoterra").join("ocl"))
}

/// FNV-1a, 128 bits: stable across Rust versions and platforms (unlike `DefaultHasher`), and
/// wide enough that an accidental collision of keys or checksums is not a concern. Not a defence
/// against someone who crafts collisions — whoever can write the cache directory can replace the
/// binaries anyway.
pub fn fnv1a_128(parts: &[&[u8]]) -> [u8; 16] {
    const OFFSET: u128 = 0x6c62272e07bb014262b821756295c58d;
    const PRIME: u128 = 0x0000000001000000000000000000013B;
    let mut h = OFFSET;
    for b in parts.iter().flat_map(|p| p.iter()) {
        h ^= u128::from(*b);
        h = h.wrapping_mul(PRIME);
    }
    h.to_le_bytes()
}

/// The key of one program build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CacheKey(pub [u8; 16]);

impl CacheKey {
    /// The key of `parts` (source, options, platform, device, driver …), each length-prefixed so
    /// that moving bytes from one part to the next changes the key.
    pub fn new(parts: &[&[u8]]) -> CacheKey {
        let mut framed: Vec<Vec<u8>> = Vec::with_capacity(parts.len() * 2 + 1);
        framed.push(KEY_VERSION.to_vec());
        for p in parts {
            framed.push((p.len() as u64).to_le_bytes().to_vec());
            framed.push(p.to_vec());
        }
        let refs: Vec<&[u8]> = framed.iter().map(Vec::as_slice).collect();
        CacheKey(fnv1a_128(&refs))
    }

    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Why an entry was not used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EntryError {
    /// Fewer bytes than a header.
    #[error("{0} bytes, shorter than the {HEADER_LEN}-byte header")]
    Truncated(usize),
    /// Not an entry of this format.
    #[error("bad magic (not an isoterra program cache entry of this version)")]
    Magic,
    /// An entry of another source, options or device.
    #[error("key {found} does not match {expected}")]
    Key { expected: String, found: String },
    /// The header's binary length is not what follows it.
    #[error("header says {header} binary bytes, the file holds {actual}")]
    Length { header: u64, actual: usize },
    /// A zero-length binary (no driver builds that).
    #[error("empty binary")]
    Empty,
    /// The binary's bytes changed since it was written.
    #[error("binary checksum mismatch")]
    Checksum,
    /// The driver refused the binary (create or build).
    #[error("the driver rejected the binary: {0}")]
    Driver(String),
}

/// An entry's bytes: header and `binary`.
pub fn encode_entry(key: &CacheKey, binary: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + binary.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&key.0);
    out.extend_from_slice(&(binary.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a_128(&[binary]));
    out.extend_from_slice(binary);
    out
}

/// The key an entry's header names, if it has a header of this format (tests use it to forge
/// entries).
pub fn entry_key(bytes: &[u8]) -> Option<CacheKey> {
    if bytes.len() < HEADER_LEN || bytes[..8] != MAGIC {
        return None;
    }
    Some(CacheKey(bytes[8..24].try_into().ok()?))
}

/// The binary of entry `bytes` if its header is valid for `key` and matches the binary.
pub fn decode_entry<'a>(bytes: &'a [u8], key: &CacheKey) -> Result<&'a [u8], EntryError> {
    if bytes.len() < HEADER_LEN {
        return Err(EntryError::Truncated(bytes.len()));
    }
    if bytes[..8] != MAGIC {
        return Err(EntryError::Magic);
    }
    let found = entry_key(bytes).ok_or(EntryError::Magic)?;
    if found != *key {
        return Err(EntryError::Key {
            expected: key.hex(),
            found: found.hex(),
        });
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[24..32]);
    let len = u64::from_le_bytes(len);
    let binary = &bytes[HEADER_LEN..];
    if len != binary.len() as u64 {
        return Err(EntryError::Length {
            header: len,
            actual: binary.len(),
        });
    }
    if binary.is_empty() {
        return Err(EntryError::Empty);
    }
    if bytes[32..48] != fnv1a_128(&[binary]) {
        return Err(EntryError::Checksum);
    }
    Ok(binary)
}

/// What looking an entry up found.
#[derive(Debug)]
pub(crate) enum Lookup {
    /// No entry (or the cache is off).
    Missing,
    /// An entry that failed verification (already warned about and deleted).
    Rejected,
    /// A verified binary.
    Found(Vec<u8>),
}

/// One backend's view of the cache directory.
#[derive(Debug)]
pub(crate) struct ProgramCache {
    dir: Option<PathBuf>,
    /// Whether an unreadable or unwritable directory was warned about.
    warned_dir: AtomicBool,
}

/// Makes temporary names unique between threads of one process (the pid separates processes).
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// File-name-safe form of a program label (`traverse[generic f32, display]` →
/// `traverse-generic-f32--display-`).
fn slug(label: &str) -> String {
    label
        .chars()
        .take(80)
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect()
}

impl ProgramCache {
    pub(crate) fn new(dir: Option<PathBuf>) -> ProgramCache {
        ProgramCache {
            dir,
            warned_dir: AtomicBool::new(false),
        }
    }

    pub(crate) fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    fn path(&self, key: &CacheKey, label: &str) -> Option<PathBuf> {
        self.dir
            .as_ref()
            .map(|d| d.join(format!("{}-{}.clbin", slug(label), key.hex())))
    }

    /// The verified binary of `key`; a bad entry is warned about, deleted and reported as
    /// [`Lookup::Rejected`].
    pub(crate) fn load(&self, key: &CacheKey, label: &str) -> Lookup {
        let Some(path) = self.path(key, label) else {
            return Lookup::Missing;
        };
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Lookup::Missing,
            Err(e) => {
                // A directory problem (permissions, a file in its place), not a bad entry.
                self.warn_dir_once("read", &e);
                return Lookup::Missing;
            }
        };
        match decode_entry(&bytes, key) {
            Ok(binary) => Lookup::Found(binary.to_vec()),
            Err(why) => {
                self.reject(key, label, &why);
                Lookup::Rejected
            }
        }
    }

    /// Logs one warning and deletes the entry of `key`.
    pub(crate) fn reject(&self, key: &CacheKey, label: &str, why: &EntryError) {
        let Some(path) = self.path(key, label) else {
            return;
        };
        let removed = match std::fs::remove_file(&path) {
            Ok(()) => "deleted it".to_string(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => "it is gone".to_string(),
            Err(e) => format!("could not delete it: {e}"),
        };
        log::warn!(
            "render-ocl: program cache entry {} of `{label}` rejected ({why}); {removed}; \
             building from source",
            path.display()
        );
    }

    /// Saves `binary` as the entry of `key`, atomically. Failures are warned about once.
    pub(crate) fn store(&self, key: &CacheKey, label: &str, binary: &[u8]) {
        let (Some(dir), Some(path)) = (self.dir.as_ref(), self.path(key, label)) else {
            return;
        };
        if binary.is_empty() {
            // Nothing to save (a driver that returns no binary); not an error of the directory.
            return;
        }
        if let Err(e) = write_atomic(dir, &path, &encode_entry(key, binary)) {
            self.warn_dir_once("write", &e);
        }
    }

    /// One warning per backend about an unusable directory.
    fn warn_dir_once(&self, what: &str, e: &std::io::Error) {
        if !self.warned_dir.swap(true, Ordering::Relaxed) {
            log::warn!(
                "render-ocl: cannot {what} the program cache in {} ({e}); going on without it \
                 (set {CACHE_ENV}=0 to silence this)",
                self.dir.as_deref().unwrap_or(Path::new("?")).display()
            );
        }
    }
}

/// Writes `bytes` to a temporary file in `dir` and renames it to `path`.
fn write_atomic(dir: &Path, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(
        ".{}.{}-{}.tmp",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("entry"),
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| f.write_all(bytes));
    let result = written.and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// How one program came to be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuildOrigin {
    /// From source, the cache being off.
    Source,
    /// From source: no entry in the cache (the binary was then saved).
    Miss,
    /// From source after an entry was rejected (bad file or refused by the driver).
    Rejected,
    /// From the cached binary.
    Hit,
}

impl BuildOrigin {
    pub fn label(self) -> &'static str {
        match self {
            BuildOrigin::Source => "source",
            BuildOrigin::Miss => "miss",
            BuildOrigin::Rejected => "rejected",
            BuildOrigin::Hit => "hit",
        }
    }
}

/// One successful program build.
#[derive(Clone, Debug, PartialEq)]
pub struct ProgramBuild {
    /// The program's label (`compute`, `traverse[…]`, `fetch`, `query[…]`).
    pub label: String,
    pub origin: BuildOrigin,
    /// Wall time of creating and building the program (every attempt: a rejected binary's failed
    /// build included).
    pub build_ms: f64,
    /// Wall time of reading and verifying the entry, and of fetching and saving the binary.
    pub cache_ms: f64,
    /// Bytes of the device binary read or saved (0 with the cache off).
    pub binary_bytes: usize,
}

/// The programs a backend built, in order ([`crate::OclBackend::build_stats`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BuildStats {
    pub programs: Vec<ProgramBuild>,
}

impl BuildStats {
    pub fn count(&self) -> usize {
        self.programs.len()
    }
    fn count_of(&self, origin: BuildOrigin) -> usize {
        self.programs.iter().filter(|p| p.origin == origin).count()
    }
    /// Programs made from a cached binary.
    pub fn hits(&self) -> usize {
        self.count_of(BuildOrigin::Hit)
    }
    /// Programs built from source with the cache on (no entry, or a rejected one).
    pub fn misses(&self) -> usize {
        self.count_of(BuildOrigin::Miss) + self.count_of(BuildOrigin::Rejected)
    }
    /// Entries rejected (each then built from source).
    pub fn rejected(&self) -> usize {
        self.count_of(BuildOrigin::Rejected)
    }
    /// Build and cache wall time of every program, ms.
    pub fn total_ms(&self) -> f64 {
        self.programs.iter().map(|p| p.build_ms + p.cache_ms).sum()
    }
}

/// `programs built 2 in 9800 ms (cache hits 0, misses 2, rejected 0: compute miss 4000+3 ms, …)`:
/// one line, for the benchmarks' phase lines.
impl fmt::Display for BuildStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "programs built {} in {:.0} ms (cache hits {}, misses {}, rejected {}",
            self.count(),
            self.total_ms(),
            self.hits(),
            self.misses(),
            self.rejected()
        )?;
        for (i, p) in self.programs.iter().enumerate() {
            write!(
                f,
                "{} {} {} {:.0}+{:.0} ms",
                if i == 0 { ":" } else { ";" },
                p.label,
                p.origin.label(),
                p.build_ms,
                p.cache_ms
            )?;
        }
        write!(f, ")")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key() -> CacheKey {
        CacheKey::new(&[b"__kernel void k() {}", b"-cl-std=CL1.2", b"PoCL"])
    }

    #[test]
    fn fnv_matches_the_published_vectors() {
        // FNV-1a 128 of "" and "a" (the reference implementation's test vectors).
        let hex = |b: [u8; 16]| format!("{:032x}", u128::from_le_bytes(b));
        assert_eq!(hex(fnv1a_128(&[])), "6c62272e07bb014262b821756295c58d");
        assert_eq!(hex(fnv1a_128(&[b"a"])), "d228cb696f1a8caf78912b704e4a8964");
    }

    #[test]
    fn key_parts_are_framed() {
        assert_ne!(CacheKey::new(&[b"ab", b"c"]), CacheKey::new(&[b"a", b"bc"]));
        assert_ne!(CacheKey::new(&[b"a"]), CacheKey::new(&[b"a", b""]));
        assert_eq!(CacheKey::new(&[b"a", b"b"]), CacheKey::new(&[b"a", b"b"]));
    }

    #[test]
    fn an_entry_round_trips() {
        let bin = b"\x7fELF some device code".to_vec();
        let e = encode_entry(&key(), &bin);
        assert_eq!(decode_entry(&e, &key()), Ok(&bin[..]));
        assert_eq!(entry_key(&e), Some(key()));
    }

    #[test]
    fn every_truncation_and_every_flipped_bit_is_rejected() {
        let bin: Vec<u8> = (0..200u32).map(|i| (i * 7 + 3) as u8).collect();
        let e = encode_entry(&key(), &bin);
        for len in 0..e.len() {
            assert!(
                decode_entry(&e[..len], &key()).is_err(),
                "truncated to {len}"
            );
        }
        let mut longer = e.clone();
        longer.push(0);
        assert!(matches!(
            decode_entry(&longer, &key()),
            Err(EntryError::Length { .. })
        ));
        for byte in 0..e.len() {
            for bit in 0..8 {
                let mut bad = e.clone();
                bad[byte] ^= 1 << bit;
                assert!(
                    decode_entry(&bad, &key()).is_err(),
                    "bit {bit} of byte {byte} flipped"
                );
            }
        }
    }

    #[test]
    fn a_foreign_or_empty_entry_is_rejected() {
        let other = CacheKey::new(&[b"other source"]);
        let e = encode_entry(&other, b"binary");
        assert!(matches!(
            decode_entry(&e, &key()),
            Err(EntryError::Key { .. })
        ));
        assert_eq!(
            decode_entry(&encode_entry(&key(), b""), &key()),
            Err(EntryError::Empty)
        );
        assert_eq!(
            decode_entry(&[0u8; HEADER_LEN + 4], &key()),
            Err(EntryError::Magic)
        );
    }

    /// A path under the temporary directory that no other test (or process) uses.
    fn unique_temp(stem: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!(
            "{stem}-{}-{}",
            std::process::id(),
            TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
        ))
    }

    #[test]
    fn store_then_load_and_reject() {
        let dir = unique_temp("isoterra-cache-unit");
        let c = ProgramCache::new(Some(dir.join("nested")));
        assert!(matches!(c.load(&key(), "k"), Lookup::Missing));
        c.store(&key(), "k", b"binary");
        assert!(matches!(c.load(&key(), "k"), Lookup::Found(b) if b == b"binary"));
        let path = c.path(&key(), "k").unwrap();
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.join("nested"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![path.file_name().unwrap().to_owned()]);
        std::fs::write(&path, b"garbage").unwrap();
        assert!(matches!(c.load(&key(), "k"), Lookup::Rejected));
        assert!(!path.exists(), "a rejected entry is deleted");
        assert!(matches!(c.load(&key(), "k"), Lookup::Missing));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_unwritable_directory_is_survived() {
        // A file where the directory should be: create_dir_all fails, whoever runs the test.
        let file = unique_temp("isoterra-cache-unit-file");
        std::fs::write(&file, b"x").unwrap();
        let c = ProgramCache::new(Some(file.join("ocl")));
        c.store(&key(), "k", b"binary");
        c.store(&key(), "k", b"binary");
        assert!(c.warned_dir.load(Ordering::Relaxed));
        assert!(matches!(c.load(&key(), "k"), Lookup::Missing));
        let _ = std::fs::remove_file(&file);
    }
}
