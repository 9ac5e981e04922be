//! World files: bit-exact round trips, only edited chunks stored, atomic replacement, and clear
//! errors (never a write) for truncated, corrupted, foreign and mismatched files. The thesis
//! scenario — dig a tunnel at water level, save, load, the tunnel is there — is the last test.

use std::path::{Path, PathBuf};

use rusqlite::Connection;
use terrain_core::edit::{BrushKind, History, Stroke};
use terrain_core::generator::GeneratorParams;
use terrain_core::reference::generate::GENERATOR_VERSION;
use terrain_core::scene::Scene;
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;
use terrain_io::worldfile::{WorldDoc, WorldFileError, WorldLock, WorldSource, FORMAT_VERSION};

fn desc(n: u32, p: Precision) -> WorldDesc {
    WorldDesc {
        chunk_size: n,
        precision: p,
        iso: 0.5,
    }
}

fn doc(n: u32, p: Precision) -> WorldDoc {
    WorldDoc::generate(
        desc(n, p),
        &GeneratorParams::for_height(n),
        42,
        ChunkCoord { x: -1, z: 3 },
        [2, 2],
    )
    .unwrap()
}

fn chunks(w: &World) -> Vec<Chunk> {
    w.chunks().cloned().collect()
}

fn file(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

/// A small edited world saved to `path`; returns the document.
fn saved(path: &Path) -> WorldDoc {
    let mut d = doc(16, Precision::F32);
    let mut h = History::default();
    d.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Remove, [-10.0, 8.0, 56.0], 4.0),
    )
    .unwrap();
    d.save(path).unwrap();
    d
}

#[test]
fn round_trip_is_bit_exact_in_every_precision() {
    let dir = tempfile::tempdir().unwrap();
    for p in Precision::ALL {
        let path = file(&dir, &format!("w-{}.isoterra", p.label()));
        let mut d = doc(16, p);
        let mut h = History::default();
        // One stroke inside chunk (-1, 3) only, one smooth across all four chunks' corner.
        d.stroke(
            &mut h,
            &Stroke::sphere(BrushKind::Remove, [-10.0, 8.0, 56.0], 3.0),
        )
        .unwrap();
        let a = d
            .stroke(
                &mut h,
                &Stroke::sphere(BrushKind::Smooth, [0.0, 8.0, 64.0], 4.0),
            )
            .unwrap();
        assert_eq!(a.touched.len(), 4);
        let r = d.save(&path).unwrap();
        assert_eq!(r.bytes, std::fs::metadata(&path).unwrap().len());
        assert_eq!(r.chunks_stored, 4);
        let back = WorldDoc::load(&path).unwrap();
        assert_eq!(back.world().desc, d.world().desc, "{p:?}");
        assert_eq!(
            chunks(back.world()),
            chunks(d.world()),
            "{p:?}: samples and occupancy"
        );
        assert_eq!(back.source(), d.source());
        assert_eq!((back.origin(), back.extent()), (d.origin(), d.extent()));
        assert_eq!(
            back.edited().collect::<Vec<_>>(),
            d.edited().collect::<Vec<_>>()
        );
        eprintln!(
            "{p:?}: 2×2 chunks of 16³, 4 stored: {} bytes ({} raw sample bytes), save {:.1} ms",
            r.bytes,
            r.raw_sample_bytes,
            r.seconds * 1e3
        );
    }
}

#[test]
fn only_edited_chunks_are_stored() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "w.isoterra");
    let d = doc(32, Precision::F32);
    let empty = d.save(&path).unwrap();
    assert_eq!(empty.chunks_stored, 0);
    assert_eq!(
        chunks(WorldDoc::load(&path).unwrap().world()),
        chunks(d.world())
    );
    let mut d = d;
    let mut h = History::default();
    // Inside chunk (0, 4) only: world x 0..32, z 128..160.
    d.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Add, [16.0, 16.0, 144.0], 5.0),
    )
    .unwrap();
    let one = d.save(&path).unwrap();
    assert_eq!(one.chunks_stored, 1);
    assert_eq!(
        d.edited().collect::<Vec<_>>(),
        vec![ChunkCoord { x: 0, z: 4 }]
    );
    let back = WorldDoc::load(&path).unwrap();
    assert_eq!(chunks(back.world()), chunks(d.world()));
    // The file grows by about one compressed chunk, far less than four raw ones.
    let raw_all = 4 * 33u64.pow(3) * 4;
    assert!(
        one.bytes > empty.bytes && one.bytes < raw_all / 2,
        "{} {}",
        empty.bytes,
        one.bytes
    );
    eprintln!(
        "32³ f32: unedited file {} bytes, one edited chunk {} bytes ({} raw)",
        empty.bytes, one.bytes, one.raw_sample_bytes
    );
}

#[test]
fn imported_worlds_store_every_chunk_and_uniform_ones_cheaply() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "imp.isoterra");
    let mut w = World::new(desc(16, Precision::U8)).unwrap();
    let g = World::generate(
        desc(16, Precision::U8),
        &GeneratorParams::for_height(16),
        3,
        ChunkCoord { x: 0, z: 0 },
        2,
        1,
    )
    .unwrap();
    for c in g.chunks() {
        w.insert_chunk(c.clone());
    }
    for x in 0..2 {
        w.insert_chunk(Chunk {
            coord: ChunkCoord { x, z: 1 },
            data: ChunkData::Uniform { value: 0.0 },
        });
    }
    let d = WorldDoc::imported(w, "test");
    let r = d.save(&path).unwrap();
    assert_eq!((r.chunks_stored, r.uniform_chunks), (4, 2));
    let back = WorldDoc::load(&path).unwrap();
    assert_eq!(chunks(back.world()), chunks(d.world()));
    assert_eq!(
        back.source(),
        &WorldSource::Imported {
            from: "test".into()
        }
    );
}

#[test]
fn undone_edits_load_as_the_original() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "u.isoterra");
    let mut d = doc(16, Precision::F16);
    let original = chunks(d.world());
    let mut h = History::default();
    d.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Remove, [0.0, 8.0, 64.0], 5.0),
    )
    .unwrap();
    assert_ne!(chunks(d.world()), original);
    d.undo(&mut h).unwrap();
    d.save(&path).unwrap();
    assert_eq!(chunks(WorldDoc::load(&path).unwrap().world()), original);
    d.redo(&mut h).unwrap();
    d.save(&path).unwrap();
    assert_eq!(
        chunks(WorldDoc::load(&path).unwrap().world()),
        chunks(d.world())
    );
}

#[test]
fn save_replaces_atomically_and_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "a.isoterra");
    let d = saved(&path);
    // A temporary left by a dead process (no such pid) is removed by the next save.
    let stale = file(&dir, ".a.isoterra.tmp-4294967-7");
    std::fs::write(&stale, b"half a database").unwrap();
    let mut d2 = d.clone();
    let mut h = History::default();
    d2.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Add, [-20.0, 4.0, 50.0], 3.0),
    )
    .unwrap();
    d2.save(&path).unwrap();
    assert!(!stale.exists(), "stale temporary removed");
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["a.isoterra".to_string()], "no temporaries left");
    assert_eq!(
        chunks(WorldDoc::load(&path).unwrap().world()),
        chunks(d2.world())
    );
    // A save into a missing directory fails and leaves nothing behind.
    let bad = dir.path().join("missing/dir/w.isoterra");
    assert!(matches!(d.save(&bad), Err(WorldFileError::Write { .. })));
}

/// Loads `path`, expecting an error; checks the file was not touched and returns the error.
fn load_err(path: &Path) -> WorldFileError {
    let before = std::fs::read(path).ok();
    let mtime = std::fs::metadata(path).and_then(|m| m.modified()).ok();
    let e = match WorldDoc::load(path) {
        Ok(_) => panic!("{} loaded", path.display()),
        Err(e) => e,
    };
    assert_eq!(
        std::fs::read(path).ok(),
        before,
        "a failed load changed the file"
    );
    assert_eq!(
        std::fs::metadata(path).and_then(|m| m.modified()).ok(),
        mtime
    );
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "error names the file: {msg}"
    );
    e
}

#[test]
fn truncated_files_are_reported_as_truncated() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "t.isoterra");
    saved(&path);
    let full = std::fs::read(&path).unwrap();
    for keep in [full.len() / 2, full.len() - 1, 4096, 1000, 60] {
        std::fs::write(&path, &full[..keep]).unwrap();
        let e = load_err(&path);
        assert!(
            matches!(e, WorldFileError::Truncated { .. }),
            "{keep} bytes of {}: {e}",
            full.len()
        );
        assert!(e.to_string().contains("truncated"), "{e}");
    }
    // Garbage appended is corruption too.
    let mut longer = full.clone();
    longer.extend_from_slice(&[0xAB; 700]);
    std::fs::write(&path, &longer).unwrap();
    assert!(matches!(load_err(&path), WorldFileError::Corrupt { .. }));
}

#[test]
fn flipped_bytes_never_load_a_different_world() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "c.isoterra");
    let d = saved(&path);
    let want = chunks(d.world());
    let full = std::fs::read(&path).unwrap();
    let (mut rejected, mut harmless) = (0, 0);
    // Every 37th byte past SQLite's header (the header itself is covered by the tests above and
    // below): each flip is rejected with an error, or lands in unused space and loads the same world.
    for at in (100..full.len()).step_by(37) {
        let mut bad = full.clone();
        bad[at] ^= 0x5A;
        std::fs::write(&path, &bad).unwrap();
        match WorldDoc::load(&path) {
            Ok(back) => {
                assert_eq!(
                    chunks(back.world()),
                    want,
                    "flip at {at} loaded a different world"
                );
                harmless += 1;
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.contains("c.isoterra"), "{msg}");
                rejected += 1;
            }
        }
        assert_eq!(std::fs::read(&path).unwrap(), bad, "load wrote the file");
    }
    assert!(rejected > 10, "rejected {rejected}, harmless {harmless}");
    eprintln!("byte flips: {rejected} rejected, {harmless} in unused space");
}

fn edit_header(path: &Path, f: impl FnOnce(&mut serde_json::Value), fix_crc: bool) {
    let c = Connection::open(path).unwrap();
    let json: String = c
        .query_row("SELECT json FROM header WHERE id = 0", [], |r| r.get(0))
        .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    f(&mut v);
    let text = serde_json::to_string(&v).unwrap();
    let crc = if fix_crc {
        let mut h = flate2::Crc::new();
        h.update(text.as_bytes());
        h.sum() as i64
    } else {
        c.query_row("SELECT crc FROM header WHERE id = 0", [], |r| r.get(0))
            .unwrap()
    };
    c.execute(
        "UPDATE header SET json = ?1, crc = ?2 WHERE id = 0",
        rusqlite::params![text, crc],
    )
    .unwrap();
}

#[test]
fn header_tampering_is_corruption() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "h.isoterra");
    saved(&path);
    edit_header(&path, |v| v["iso"] = serde_json::json!(0.25), false);
    let e = load_err(&path);
    assert!(
        matches!(&e, WorldFileError::Corrupt { detail, .. } if detail.contains("header")),
        "{e}"
    );
    // A chunk's data replaced by other valid zlib data fails its checksum.
    saved(&path);
    let c = Connection::open(&path).unwrap();
    let data: Vec<u8> = c
        .query_row("SELECT data FROM chunks LIMIT 1", [], |r| r.get(0))
        .unwrap();
    let mut planes = Vec::new();
    use std::io::Read;
    flate2::read::ZlibDecoder::new(data.as_slice())
        .read_to_end(&mut planes)
        .unwrap();
    planes[1234] ^= 1;
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut z, &planes).unwrap();
    c.execute("UPDATE chunks SET data = ?1", [z.finish().unwrap()])
        .unwrap();
    drop(c);
    let e = load_err(&path);
    assert!(e.to_string().contains("checksum"), "{e}");
    // A deleted chunk row: the header's list no longer matches.
    saved(&path);
    Connection::open(&path)
        .unwrap()
        .execute("DELETE FROM chunks", [])
        .unwrap();
    let e = load_err(&path);
    assert!(e.to_string().contains("stored chunks"), "{e}");
}

#[test]
fn wrong_format_version_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "v.isoterra");
    saved(&path);
    Connection::open(&path)
        .unwrap()
        .execute_batch("PRAGMA user_version = 99")
        .unwrap();
    let e = load_err(&path);
    assert!(
        matches!(e, WorldFileError::FormatVersion { found: 99, supported, .. } if supported == FORMAT_VERSION),
        "{e}"
    );
    assert!(e.to_string().contains("format version 99"), "{e}");
}

#[test]
fn different_generator_version_is_refused_for_generated_worlds() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "g.isoterra");
    saved(&path);
    edit_header(
        &path,
        |v| v["generator_version"] = serde_json::json!(GENERATOR_VERSION + 1),
        true,
    );
    let e = load_err(&path);
    assert!(
        matches!(e, WorldFileError::GeneratorVersion { found, current, .. }
            if found == GENERATOR_VERSION + 1 && current == GENERATOR_VERSION),
        "{e}"
    );
    assert!(e.to_string().contains("generator version"), "{e}");
    // An imported world does not depend on the generator: the same change is accepted.
    let mut w = World::new(desc(8, Precision::F32)).unwrap();
    w.insert_chunk(Chunk {
        coord: ChunkCoord { x: 0, z: 0 },
        data: ChunkData::Uniform { value: 1.0 },
    });
    WorldDoc::imported(w, "x").save(&path).unwrap();
    edit_header(
        &path,
        |v| v["generator_version"] = serde_json::json!(GENERATOR_VERSION + 1),
        true,
    );
    assert!(WorldDoc::load(&path).is_ok());
}

#[test]
fn non_world_files_are_named_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let text = file(&dir, "notes.isoterra");
    std::fs::write(
        &text,
        "just some text, long enough to fill a header ".repeat(10),
    )
    .unwrap();
    let e = load_err(&text);
    assert!(matches!(e, WorldFileError::NotAWorld { .. }), "{e}");
    assert!(e.to_string().contains("not an isoterra world file"), "{e}");

    let empty = file(&dir, "empty.isoterra");
    std::fs::write(&empty, b"").unwrap();
    assert!(load_err(&empty).to_string().contains("empty"));

    let other = file(&dir, "other.sqlite");
    Connection::open(&other)
        .unwrap()
        .execute_batch("CREATE TABLE t (a); INSERT INTO t VALUES (1);")
        .unwrap();
    let e = load_err(&other);
    assert!(matches!(e, WorldFileError::NotAWorld { .. }), "{e}");
    assert!(e.to_string().contains("application id"), "{e}");

    let missing = file(&dir, "missing.isoterra");
    let e = WorldDoc::load(&missing).unwrap_err();
    assert!(matches!(e, WorldFileError::Io { .. }), "{e}");
    assert!(!missing.exists(), "a failed load never creates the file");
}

/// The thesis scenario: dig a tunnel at water level, save, start again (load): the tunnel is there.
#[test]
fn tunnel_at_water_level_survives_save_and_load() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "tunnel.isoterra");
    let mut scene = Scene::preset("water").unwrap();
    scene.set_world_size([2, 2], 32);
    let mut d = WorldDoc::from_scene(&scene).unwrap();
    let water = scene.water_level(d.world()) as f64;
    let (z, r) = (32.0, 3.0);
    let axis: Vec<[i32; 3]> = (4..=60)
        .map(|x| [x, water.round() as i32, z as i32])
        .collect();
    let solid_before = axis
        .iter()
        .filter(|p| d.world().sample(**p).unwrap() >= 0.5)
        .count();
    assert!(
        solid_before * 3 > axis.len(),
        "the tunnel must go through ground: {solid_before} of {} axis samples solid",
        axis.len()
    );
    let mut h = History::default();
    let tunnel = Stroke::line(
        BrushKind::Remove,
        [4.0, water, z],
        [60.0, water, z],
        r as f32,
    );
    d.stroke(&mut h, &tunnel).unwrap();
    let r = d.save(&path).unwrap();
    let edited = chunks(d.world());
    drop(d);
    drop(h);

    let back = WorldDoc::load(&path).unwrap();
    assert_eq!(chunks(back.world()), edited, "bit-exact after load");
    for p in &axis {
        assert!(
            back.world().sample(*p).unwrap() < 0.5,
            "tunnel open at {p:?}"
        );
    }
    // Loading again into a scene frames the same world.
    let mut again = Scene::preset("water").unwrap();
    back.apply_to_scene(&mut again);
    assert_eq!(again.world.chunks, [2, 2]);
    assert_eq!(again.world.chunk_size, 32);
    assert_eq!(
        chunks(&again.build_world().unwrap()).len(),
        edited.len(),
        "the scene describes the world's size"
    );
    eprintln!(
        "tunnel world: {} bytes, {} chunks stored, saved in {:.1} ms",
        r.bytes,
        r.chunks_stored,
        r.seconds * 1e3
    );
}

// ---- File safety (README "File safety"): each test below reproduces a reported defect. ----

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// `saved` with a second, different edit: a world that differs from `saved(path)`'s.
fn resaved(path: &Path, base: &WorldDoc) -> WorldDoc {
    let mut d = base.clone();
    let mut h = History::default();
    d.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Add, [-20.0, 4.0, 50.0], 3.0),
    )
    .unwrap();
    d.save(path).unwrap();
    d
}

/// The effective user id (the owner of `/proc/self`).
#[cfg(target_os = "linux")]
fn euid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").unwrap().uid()
}

/// Defect 1: a symlink given as the output became a regular file and its target was never
/// updated. A save follows the link (relative, chained, or dangling) and replaces the target.
#[cfg(unix)]
#[test]
fn save_through_a_symlink_writes_its_target() {
    use std::os::unix::fs::symlink;
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("store")).unwrap();
    let target = dir.path().join("store/real.isoterra");
    let base = saved(&target);
    // link -> store/real.isoterra (relative), chain -> link (absolute).
    let link = file(&dir, "link.isoterra");
    symlink("store/real.isoterra", &link).unwrap();
    let chain = file(&dir, "chain.isoterra");
    symlink(&link, &chain).unwrap();
    let edited = resaved(&chain, &base);
    for l in [&link, &chain] {
        assert!(
            std::fs::symlink_metadata(l)
                .unwrap()
                .file_type()
                .is_symlink(),
            "{} is still a link",
            l.display()
        );
    }
    assert_eq!(
        std::fs::read_link(&link).unwrap(),
        Path::new("store/real.isoterra")
    );
    assert_eq!(
        chunks(WorldDoc::load(&target).unwrap().world()),
        chunks(edited.world()),
        "the target holds the new world"
    );
    assert_eq!(
        names(dir.path()),
        ["chain.isoterra", "link.isoterra", "store"]
    );
    assert_eq!(
        names(&dir.path().join("store")),
        ["real.isoterra"],
        "no temporaries"
    );
    // A dangling link names the file to create; the link stays a link.
    let dangling = file(&dir, "dangling.isoterra");
    symlink("store/new.isoterra", &dangling).unwrap();
    base.save(&dangling).unwrap();
    assert!(std::fs::symlink_metadata(&dangling)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(
        chunks(
            WorldDoc::load(&dir.path().join("store/new.isoterra"))
                .unwrap()
                .world()
        ),
        chunks(base.world())
    );
}

/// Defect 2: a character device, a directory or any other non-regular file given as the output
/// was replaced by a regular file. A save refuses, naming the path and what it is, and touches
/// nothing (no temporary, no lock file, the special file as it was).
#[cfg(unix)]
#[test]
fn non_regular_outputs_are_refused_and_left_alone() {
    use std::os::unix::fs::{symlink, FileTypeExt};
    let dir = tempfile::tempdir().unwrap();
    let d = doc(16, Precision::F32);
    let sub = file(&dir, "sub.isoterra");
    std::fs::create_dir(&sub).unwrap();
    std::fs::write(sub.join("inside"), b"x").unwrap();
    let fifo = file(&dir, "fifo.isoterra");
    let st = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(st.success());
    let sock = file(&dir, "sock.isoterra");
    let _listener = std::os::unix::net::UnixListener::bind(&sock).unwrap();
    // A link to /dev/null: followed, and /dev/null is refused (safe to run as root on any
    // build: the link itself is all an unfixed save could replace).
    let null_link = file(&dir, "null.isoterra");
    symlink("/dev/null", &null_link).unwrap();
    let before = names(dir.path());
    let mut cases: Vec<(PathBuf, &str)> = vec![
        (sub.clone(), "a directory"),
        (fifo.clone(), "a FIFO"),
        (sock.clone(), "a socket"),
        (null_link.clone(), "a character device"),
    ];
    // /dev/null itself only where an unfixed build could not replace it (not root).
    #[cfg(target_os = "linux")]
    if euid() != 0 {
        cases.push((PathBuf::from("/dev/null"), "a character device"));
    }
    for (path, kind) in &cases {
        let e = d.save(path).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, WorldFileError::NotRegular { .. }),
            "{}: {msg}",
            path.display()
        );
        assert!(
            msg.contains(kind) && msg.contains("not a regular file"),
            "{msg}"
        );
        let shown = if path == &null_link {
            "/dev/null".to_string()
        } else {
            path.display().to_string()
        };
        assert!(msg.contains(&shown), "names the file: {msg}");
    }
    assert_eq!(names(dir.path()), before, "nothing created or replaced");
    assert_eq!(names(&sub), ["inside"]);
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    assert!(std::fs::metadata(&sock).unwrap().file_type().is_socket());
    assert!(std::fs::symlink_metadata(&null_link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());
    assert!(!Path::new("/dev/null.lock").exists());
}

/// Defect 3: the saved file came back 0644 whatever its mode was. A save keeps the replaced
/// file's permission bits and (where the process may) its owner; a new file gets the mode any
/// new file gets (0666 less the umask).
#[cfg(unix)]
#[test]
fn save_keeps_mode_and_owner_of_the_replaced_file() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "private.isoterra");
    let base = saved(&path);
    let reference = file(&dir, "reference");
    std::fs::File::create(&reference).unwrap();
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o7777;
    assert_eq!(
        mode(&path),
        mode(&reference),
        "a new file gets the umask's mode"
    );
    std::fs::remove_file(&reference).unwrap();
    for m in [0o600, 0o640, 0o444] {
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(m)).unwrap();
        resaved(&path, &base);
        assert_eq!(mode(&path), m, "mode {m:o} kept");
    }
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    #[cfg(target_os = "linux")]
    if euid() == 0 {
        // Root may give the file away: the replacement keeps the owner and group.
        std::os::unix::fs::chown(&path, Some(65534), Some(65534)).unwrap();
        resaved(&path, &base);
        let m = std::fs::metadata(&path).unwrap();
        assert_eq!((m.uid(), m.gid()), (65534, 65534), "owner kept");
        assert_eq!(m.permissions().mode() & 0o7777, 0o600);
    }
    assert_eq!(names(dir.path()), ["private.isoterra"]);
}

/// Defect 5 (readers): a read of a WAL-mode world left `-wal` and `-shm` files behind. A load
/// leaves none, still reads a live WAL's commits, and a save over a WAL-mode world with a stale
/// WAL leaves a rollback-mode file and no side file that a later reader could apply to it.
#[test]
fn reading_a_wal_world_leaves_no_side_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "w.isoterra");
    let d = saved(&path);
    {
        let c = Connection::open(&path).unwrap();
        let mode: String = c
            .query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
    }
    assert_eq!(
        names(dir.path()),
        ["w.isoterra"],
        "sqlite cleaned up on close"
    );
    let back = WorldDoc::load(&path).unwrap();
    assert_eq!(chunks(back.world()), chunks(d.world()));
    assert_eq!(
        names(dir.path()),
        ["w.isoterra"],
        "a load leaves no side files"
    );

    // A live WAL (another connection's commits, not checkpointed) is read, not ignored.
    let c = Connection::open(&path).unwrap();
    c.execute_batch(
        "PRAGMA wal_autocheckpoint = 0;
         UPDATE chunks SET crc = crc + 1 WHERE rowid = (SELECT min(rowid) FROM chunks);",
    )
    .unwrap();
    let wal = file(&dir, "w.isoterra-wal");
    assert!(std::fs::metadata(&wal).unwrap().len() > 0);
    let e = WorldDoc::load(&path).unwrap_err();
    assert!(e.to_string().contains("checksum"), "{e}");
    // Keep a copy of the WAL and the index, let the connection close (it checkpoints and
    // removes them), and put them back: a stale WAL of the old file.
    let shm = file(&dir, "w.isoterra-shm");
    let (wal_bytes, shm_bytes) = (std::fs::read(&wal).unwrap(), std::fs::read(&shm).unwrap());
    drop(c);
    std::fs::write(&wal, &wal_bytes).unwrap();
    std::fs::write(&shm, &shm_bytes).unwrap();
    let d2 = resaved(&path, &d);
    assert_eq!(
        names(dir.path()),
        ["w.isoterra"],
        "the old file's side files are gone"
    );
    let head = std::fs::read(&path).unwrap();
    assert_eq!(
        (head[18], head[19]),
        (1, 1),
        "a save writes a rollback-mode file"
    );
    assert_eq!(
        chunks(WorldDoc::load(&path).unwrap().world()),
        chunks(d2.world())
    );
    assert_eq!(names(dir.path()), ["w.isoterra"]);
}

/// Defect 5 (temporaries): a save killed before its rename left its temporary until a save
/// happened to run while no live process had that pid. Temporaries of this world are removed
/// when their process is gone or when they are older than a few minutes (pids are reused);
/// fresh ones of live processes, and other worlds' ones, are kept.
#[cfg(target_os = "linux")]
#[test]
fn old_temporaries_of_live_pids_are_removed_too() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "a.isoterra");
    let base = saved(&path);
    let hour_ago = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
    // pid 1 is always alive.
    let old = file(&dir, ".a.isoterra.tmp-1-0");
    std::fs::File::create(&old)
        .unwrap()
        .set_modified(hour_ago)
        .unwrap();
    let fresh = file(&dir, ".a.isoterra.tmp-1-1");
    std::fs::write(&fresh, b"being written").unwrap();
    let dead = file(&dir, ".a.isoterra.tmp-4294967-2");
    std::fs::write(&dead, b"half a database").unwrap();
    let other = file(&dir, ".b.isoterra.tmp-4294967-0");
    std::fs::write(&other, b"another world's").unwrap();
    resaved(&path, &base);
    assert!(
        !old.exists(),
        "an hour-old temporary is stale whatever its pid"
    );
    assert!(!dead.exists(), "a dead process's temporary is stale");
    assert!(
        fresh.exists(),
        "a fresh temporary of a live process is kept"
    );
    assert!(
        other.exists(),
        "another world's temporaries are not touched"
    );
}

/// A world whose edit touches four chunks: (-1, 3), (0, 3), (-1, 4), (0, 4).
fn saved4(path: &Path) -> WorldDoc {
    let mut d = doc(16, Precision::F32);
    let mut h = History::default();
    d.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Smooth, [0.0, 8.0, 64.0], 4.0),
    )
    .unwrap();
    d.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Remove, [0.0, 8.0, 64.0], 3.0),
    )
    .unwrap();
    assert_eq!(d.save(path).unwrap().chunks_stored, 4);
    d
}

fn row(c: &Connection, x: i32, z: i32) -> (Vec<u8>, i64) {
    c.query_row(
        "SELECT data, crc FROM chunks WHERE x = ?1 AND z = ?2",
        [x, z],
        |r| Ok((r.get(0)?, r.get(1)?)),
    )
    .unwrap()
}

fn set_row(c: &Connection, x: i32, z: i32, data: &[u8], crc: i64) {
    c.execute(
        "UPDATE chunks SET data = ?1, crc = ?2 WHERE x = ?3 AND z = ?4",
        rusqlite::params![data, crc, x, z],
    )
    .unwrap();
}

/// Defect 6: a CRC mismatch or swapped chunk blobs were reported as "header lists 16 stored
/// chunks, the file holds 16". The error says which chunk is wrong and how.
#[test]
fn chunk_errors_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "c.isoterra");
    let corrupt = |path: &Path| {
        let e = load_err(path);
        let msg = e.to_string();
        assert!(matches!(e, WorldFileError::Corrupt { .. }), "{msg}");
        assert!(!msg.contains("stored chunks, the file holds"), "{msg}");
        eprintln!("{msg}");
        msg
    };

    // One row's CRC changed: that chunk, the CRC recorded and the one its samples give.
    saved4(&path);
    let c = Connection::open(&path).unwrap();
    let (data, crc) = row(&c, 0, 3);
    let bad = (crc as u32).wrapping_add(1) as i64;
    set_row(&c, 0, 3, &data, bad);
    drop(c);
    let msg = corrupt(&path);
    assert!(msg.contains("chunk (0, 3)"), "{msg}");
    assert!(
        msg.contains(&format!("{:08x}", crc as u32))
            && msg.contains(&format!("{:08x}", bad as u32)),
        "CRC expected and found: {msg}"
    );

    // Two rows' blobs and CRCs swapped: each row holds the other chunk's data.
    saved4(&path);
    let c = Connection::open(&path).unwrap();
    let (a, b) = (row(&c, -1, 3), row(&c, 0, 3));
    set_row(&c, -1, 3, &b.0, b.1);
    set_row(&c, 0, 3, &a.0, a.1);
    drop(c);
    let msg = corrupt(&path);
    assert!(
        msg.contains("chunk (-1, 3)") && msg.contains("chunk (0, 3)"),
        "both coordinates named: {msg}"
    );
    assert!(msg.contains("belong"), "{msg}");

    // Only the blobs swapped (CRCs in place): the samples are the other chunk's.
    saved4(&path);
    let c = Connection::open(&path).unwrap();
    let (a, b) = (row(&c, -1, 4), row(&c, 0, 4));
    set_row(&c, -1, 4, &b.0, a.1);
    set_row(&c, 0, 4, &a.0, b.1);
    drop(c);
    let msg = corrupt(&path);
    assert!(
        msg.contains("chunk (-1, 4)") && msg.contains("chunk (0, 4)") && msg.contains("samples"),
        "{msg}"
    );

    // A row replaced by a valid chunk of another world: each chunk checks out, the list does
    // not match the header's.
    let other = file(&dir, "other.isoterra");
    let mut d = doc(16, Precision::F32);
    let mut h = History::default();
    d.stroke(
        &mut h,
        &Stroke::sphere(BrushKind::Add, [0.0, 8.0, 64.0], 5.0),
    )
    .unwrap();
    d.save(&other).unwrap();
    let foreign = row(&Connection::open(&other).unwrap(), 0, 4);
    saved4(&path);
    let c = Connection::open(&path).unwrap();
    set_row(&c, 0, 4, &foreign.0, foreign.1);
    drop(c);
    let msg = corrupt(&path);
    assert!(
        msg.contains("chunk list") && msg.contains("header"),
        "{msg}"
    );
}

/// Defect 7: a header whose redundant fields disagree (`iso` and `iso_bits`, the JSON's format
/// version and SQLite's user_version) loaded silently. It is refused.
#[test]
fn inconsistent_headers_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "h.isoterra");
    saved(&path);
    edit_header(&path, |v| v["iso"] = serde_json::json!(0.25), true);
    let e = load_err(&path);
    let msg = e.to_string();
    assert!(matches!(e, WorldFileError::Corrupt { .. }), "{msg}");
    assert!(
        msg.contains("iso") && msg.contains("iso_bits") && msg.contains("0.25"),
        "{msg}"
    );
    saved(&path);
    edit_header(
        &path,
        |v| v["iso_bits"] = serde_json::json!(0.75f32.to_bits()),
        true,
    );
    let msg = load_err(&path).to_string();
    assert!(
        msg.contains("iso_bits") && msg.contains("disagree"),
        "{msg}"
    );
    saved(&path);
    edit_header(&path, |v| v["format_version"] = serde_json::json!(2), true);
    let msg = load_err(&path).to_string();
    assert!(msg.contains("user_version"), "{msg}");
}
/// Defect 4: two writers doing read-modify-write of one world at once both succeeded and one
/// edit was lost. Writers holding [`WorldLock`] for the whole load-edit-save serialise: four
/// threads, four edits each, and all sixteen are in the file.
#[test]
fn concurrent_read_modify_writes_lose_no_edit() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "rmw.isoterra");
    let base = doc(16, Precision::F32);
    base.save(&path).unwrap();
    // Solid points 4 apart inside the 2×2 chunks at (-1, 3): x -16..16, z 48..80.
    let pts: Vec<[i32; 3]> = (0..8)
        .flat_map(|i| (0..8).map(move |k| [-14 + 4 * i, 3, 50 + 4 * k]))
        .filter(|p| base.world().sample(*p).unwrap() >= 0.5)
        .take(16)
        .collect();
    assert_eq!(pts.len(), 16, "enough solid points");
    std::thread::scope(|s| {
        for mine in pts.chunks(4) {
            let path = &path;
            s.spawn(move || {
                for p in mine {
                    let _lock = WorldLock::acquire(path).unwrap();
                    let mut d = WorldDoc::load(path).unwrap();
                    let mut h = History::default();
                    let mut st = Stroke::sphere(
                        BrushKind::Remove,
                        [p[0] as f64, p[1] as f64, p[2] as f64],
                        1.5,
                    );
                    st.falloff = 0.0;
                    d.stroke(&mut h, &st).unwrap();
                    std::thread::yield_now();
                    d.save(path).unwrap();
                }
            });
        }
    });
    let back = WorldDoc::load(&path).unwrap();
    for p in &pts {
        assert!(
            back.world().sample(*p).unwrap() < 0.5,
            "the edit at {p:?} was lost"
        );
    }
    assert_eq!(
        names(dir.path()),
        ["rmw.isoterra"],
        "no lock file or temporary left"
    );
}

/// Defect 4: a writer that cannot get the lock waits (a save from another thread blocks until
/// the holder is done) or, past its timeout, fails clearly naming the world and the holder. The
/// holder's own saves go through; the lock is the target's when the world is reached by a link.
#[cfg(unix)]
#[test]
fn a_held_lock_makes_other_writers_wait_or_fail_clearly() {
    use std::sync::mpsc;
    use std::time::Duration;
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "l.isoterra");
    let base = saved(&path);
    let link = file(&dir, "link.isoterra");
    std::os::unix::fs::symlink("l.isoterra", &link).unwrap();
    let lock = WorldLock::acquire(&link).unwrap();
    assert!(file(&dir, "l.isoterra.lock").exists(), "the target's lock");
    assert!(!file(&dir, "link.isoterra.lock").exists());
    // The holder's own save: no self-deadlock.
    let edited = resaved(&path, &base);
    std::thread::scope(|s| {
        let e = s
            .spawn(|| WorldLock::acquire_timeout(&path, Duration::from_millis(200)).unwrap_err())
            .join()
            .unwrap();
        let msg = e.to_string();
        assert!(matches!(e, WorldFileError::Busy { .. }), "{msg}");
        assert!(
            msg.contains("is being written by another")
                && msg.contains(&format!("pid {}", std::process::id()))
                && msg.contains("l.isoterra"),
            "{msg}"
        );
        // A save from another thread waits for the lock instead of overwriting the holder's work.
        let (tx, rx) = mpsc::channel();
        let (b, p) = (&base, &path);
        s.spawn(move || {
            b.save(p).unwrap();
            tx.send(()).unwrap();
        });
        assert!(
            rx.recv_timeout(Duration::from_millis(500)).is_err(),
            "the save waited for the lock"
        );
        assert_eq!(
            chunks(WorldDoc::load(&path).unwrap().world()),
            chunks(edited.world())
        );
        drop(lock);
        rx.recv_timeout(Duration::from_secs(30))
            .expect("the save ran once the lock was released");
    });
    assert_eq!(
        chunks(WorldDoc::load(&path).unwrap().world()),
        chunks(base.world())
    );
    assert_eq!(names(dir.path()), ["l.isoterra", "link.isoterra"]);
    // Nothing to lock: a directory is refused before anything is created.
    let e = WorldLock::acquire(dir.path()).unwrap_err();
    assert!(matches!(e, WorldFileError::NotRegular { .. }), "{e}");
}

/// Defect 5: taking the lock (the start of an edit) also removes the world's stale temporaries.
#[cfg(target_os = "linux")]
#[test]
fn taking_the_lock_removes_stale_temporaries() {
    let dir = tempfile::tempdir().unwrap();
    let path = file(&dir, "a.isoterra");
    saved(&path);
    let dead = file(&dir, ".a.isoterra.tmp-4294967-0");
    std::fs::write(&dead, b"half a database").unwrap();
    let lock = WorldLock::acquire(&path).unwrap();
    assert!(!dead.exists());
    assert_eq!(lock.path(), std::fs::canonicalize(&path).unwrap());
    drop(lock);
    assert_eq!(names(dir.path()), ["a.isoterra"]);
}
