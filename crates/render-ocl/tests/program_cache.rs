//! The on-disk program cache on the device (`render_ocl::program_cache`): a fresh backend builds
//! from source and saves the binaries, a second fresh backend in the same directory builds from
//! them and renders the same image bit for bit; corrupt, truncated, foreign and driver-refused
//! entries are rejected, deleted and rebuilt from source, the image still the same.
//!
//! Each test has a directory of its own under Cargo's test temporary directory, set on its backends
//! (`OclBackend::set_program_cache`), never through the environment. The programs are the compute
//! program (device generation) and one render variant: what `isoterra first-frame` builds.
//!
//! Without a device the tests print SKIPPED and pass, unless `ISOTERRA_REQUIRE_GPU=1`.

mod common;

use std::path::{Path, PathBuf};

use render_ocl::program_cache::{encode_entry, entry_key, HEADER_LEN};
use render_ocl::{BuildOrigin, BuildStats, OclBackend};
use terrain_core::backend::Backend;
use terrain_core::layout::NO_HIT;

use common::{frame_for, world_spec};

/// An empty directory for `test` (removed first if a previous run left it).
fn cache_dir(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("program-cache-{test}"));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The cache entries in `dir`, sorted (temporary files are not entries and must not be there).
fn entries(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| r.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default();
    v.sort();
    for p in &v {
        assert!(
            p.extension().is_some_and(|e| e == "clbin"),
            "unexpected file in the cache: {}",
            p.display()
        );
    }
    v
}

/// Generates the test world on `b`'s device and renders one frame: the frame's words and the
/// backend's build tally.
fn render(b: &mut OclBackend) -> (Vec<u32>, BuildStats) {
    let s = world_spec();
    b.generate_world(&s).unwrap();
    let (scene, frame) = frame_for(&s, 48, 32);
    let pixels = b.render(&frame, scene.kernel_config()).unwrap().pixels;
    // An image without hits would compare equal for a broken kernel too.
    let hits = pixels.iter().filter(|p| p.chunk != NO_HIT).count();
    assert!(hits > pixels.len() / 4, "only {hits} hits");
    let words = bytemuck::cast_slice(&pixels).to_vec();
    let stats = b.build_stats();
    eprintln!("{stats}");
    (words, stats)
}

/// Every program of `stats` came about as `origin`.
fn all(stats: &BuildStats, origin: BuildOrigin) -> bool {
    stats.count() > 0 && stats.programs.iter().all(|p| p.origin == origin)
}

#[test]
fn a_second_backend_builds_from_the_cache() {
    const TEST: &str = "a_second_backend_builds_from_the_cache";
    let dir = cache_dir(TEST);
    let Some(mut first) = common::fresh_backend(TEST, Some(dir.clone())) else {
        return;
    };
    assert_eq!(first.program_cache_dir(), Some(dir.as_path()));
    let (image, stats) = render(&mut first);
    assert!(stats.misses() >= 2, "{stats}");
    assert!(all(&stats, BuildOrigin::Miss), "{stats}");
    assert_eq!(entries(&dir).len(), stats.count(), "one entry a program");
    drop(first);

    let mut second = common::fresh_backend(TEST, Some(dir.clone())).unwrap();
    let (again, stats2) = render(&mut second);
    assert!(stats2.hits() > 0, "{stats2}");
    assert!(all(&stats2, BuildOrigin::Hit), "{stats2}");
    assert_eq!(stats2.count(), stats.count());
    assert!(again == image, "the image from cached binaries differs");
    eprintln!(
        "from source {:.0} ms, from the cache {:.0} ms ({})",
        stats.total_ms(),
        stats2.total_ms(),
        second.info().device
    );

    // With the cache off nothing is read or written.
    let mut off = common::fresh_backend(TEST, None).unwrap();
    let (image_off, stats_off) = render(&mut off);
    assert!(all(&stats_off, BuildOrigin::Source), "{stats_off}");
    assert!(image_off == image);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Damages the cache of `dir` (two entries) by `damage`, then checks that a fresh backend rejects
/// both, renders `image` and leaves valid entries behind.
fn rejects(test: &str, dir: &Path, image: &[u32], what: &str, damage: impl Fn(&Path, &Path)) {
    let e = entries(dir);
    assert_eq!(e.len(), 2, "compute and render entries");
    damage(&e[0], &e[1]);
    let mut b = common::fresh_backend(test, Some(dir.to_path_buf())).unwrap();
    let (again, stats) = render(&mut b);
    assert_eq!(stats.rejected(), 2, "{what}: {stats}");
    assert_eq!(stats.hits(), 0, "{what}: {stats}");
    assert!(again == image, "{what}: the image differs after rebuilding");
    assert_eq!(entries(dir).len(), 2, "{what}: rebuilt entries saved again");
}

#[test]
fn damaged_entries_are_rejected_and_rebuilt() {
    const TEST: &str = "damaged_entries_are_rejected_and_rebuilt";
    let dir = cache_dir(TEST);
    let Some(mut first) = common::fresh_backend(TEST, Some(dir.clone())) else {
        return;
    };
    let (image, _) = render(&mut first);
    drop(first);

    // Bytes of one binary overwritten (checksum), the other truncated inside its binary.
    rejects(TEST, &dir, &image, "overwritten / truncated", |a, b| {
        let mut bytes = std::fs::read(a).unwrap();
        let mid = HEADER_LEN + (bytes.len() - HEADER_LEN) / 2;
        bytes[mid..mid + 4].copy_from_slice(&[0xde, 0xad, 0xbe, 0xef]);
        std::fs::write(a, bytes).unwrap();
        let bytes = std::fs::read(b).unwrap();
        std::fs::write(b, &bytes[..bytes.len() - 7]).unwrap();
    });
    // One entry replaced by the other's (a foreign key); the other forged: a valid header and
    // checksum around bytes that are no binary, which only the driver can refuse.
    rejects(TEST, &dir, &image, "foreign / forged", |a, b| {
        let bytes_a = std::fs::read(a).unwrap();
        let key = entry_key(&bytes_a).expect("a valid entry");
        std::fs::write(b, &bytes_a).unwrap();
        let junk: Vec<u8> = (0..4096u32).map(|i| (i * 31 + 7) as u8).collect();
        std::fs::write(a, encode_entry(&key, &junk)).unwrap();
    });
    // Header-only and empty files.
    rejects(TEST, &dir, &image, "header only / empty", |a, b| {
        let bytes = std::fs::read(a).unwrap();
        std::fs::write(a, &bytes[..HEADER_LEN]).unwrap();
        std::fs::write(b, b"").unwrap();
    });

    // What was saved after the rejections is good again.
    let mut last = common::fresh_backend(TEST, Some(dir.clone())).unwrap();
    let (again, stats) = render(&mut last);
    assert!(all(&stats, BuildOrigin::Hit), "{stats}");
    assert!(again == image);
    let _ = std::fs::remove_dir_all(&dir);
}
