//! World files: bit-exact round trips, only edited chunks stored, atomic replacement, and clear
//! errors (never a write) for truncated, corrupted, foreign and mismatched files. The thesis
//! scenario — dig a tunnel at water level, save, load, the tunnel is there — is the last test.

use std::path::{Path, PathBuf};

use rusqlite::Connection;
use terrain_core::edit::{BrushKind, History, Stroke};
use terrain_core::reference::generate::{GeneratorParams, GENERATOR_VERSION};
use terrain_core::scene::Scene;
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::worldfile::{WorldDoc, WorldFileError, WorldSource, FORMAT_VERSION};
use terrain_core::Precision;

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
