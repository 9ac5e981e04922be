//! Issue 18: mutation fuzzing of every loader a user's file reaches — world files, scene TOML,
//! brush TOML, `.npy` volumes, PNG heightmaps. Each case takes a valid input, flips, overwrites,
//! inserts or truncates bytes, and feeds it to the loader: it must return (a value or an error),
//! never panic or hang. Bounded: `PROPTEST_CASES` (default 256 per loader here; 4000 each ran clean on 2026-12-15) so `.ci/run` stays
//! quick; raise it for a longer local run. Findings are kept in `fuzz_loaders.proptest-regressions`.

use std::path::Path;

use proptest::prelude::*;
use terrain_core::config::Precision;
use terrain_core::edit::BrushFile;
use terrain_core::generator::GeneratorParams;
use terrain_core::scene::Scene;
use terrain_core::world::{ChunkCoord, WorldDesc};
use terrain_io::import::{npy, parse_npy, read_heightmap, NpyOptions};
use terrain_io::worldfile::WorldDoc;

/// A mutation: (kind, position fraction, byte).
fn mutations() -> impl Strategy<Value = Vec<(u8, f64, u8)>> {
    prop::collection::vec((0u8..4, 0.0f64..1.0, any::<u8>()), 1..8)
}

fn mutate(src: &[u8], muts: &[(u8, f64, u8)]) -> Vec<u8> {
    let mut v = src.to_vec();
    for &(kind, at, b) in muts {
        if v.is_empty() {
            v.push(b);
            continue;
        }
        let i = ((at * v.len() as f64) as usize).min(v.len() - 1);
        match kind {
            0 => v[i] ^= 1 << (b % 8),
            1 => v[i] = b,
            2 => v.insert(i, b),
            _ => v.truncate(i),
        }
    }
    v
}

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256);
    ProptestConfig {
        cases,
        failure_persistence: Some(Box::new(
            prop::test_runner::FileFailurePersistence::WithSource("proptest-regressions"),
        )),
        ..ProptestConfig::default()
    }
}

fn world_file_bytes() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.isoterra");
    let desc = WorldDesc {
        chunk_size: 8,
        precision: Precision::U8,
        iso: 0.5,
    };
    let doc = WorldDoc::generate(
        desc,
        &GeneratorParams::for_height(8),
        3,
        ChunkCoord { x: 0, z: 0 },
        [2, 1],
    )
    .unwrap();
    doc.save(&path).unwrap();
    std::fs::read(&path).unwrap()
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn npy_bytes() -> Vec<u8> {
    let d = 6usize;
    let mut data = Vec::new();
    for i in 0..d * d * d {
        let y = (i / d) % d;
        data.extend_from_slice(&(3.0f32 - y as f32).to_le_bytes());
    }
    let mut h = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({d}, {d}, {d}), }}");
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(&data);
    out
}

fn png_bytes() -> Vec<u8> {
    let img = image::GrayImage::from_fn(9, 7, |x, y| image::Luma([(x * 20 + y * 9) as u8]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn world_files(m in mutations()) {
        let src = world_file_bytes();
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "m.isoterra", &mutate(&src, &m));
        let _ = WorldDoc::load(&p);
    }

    #[test]
    fn scene_files(m in mutations(), preset in 0usize..5) {
        let name = terrain_core::scene::PRESETS[preset];
        let src = Scene::preset(name).unwrap().to_toml();
        let dir = tempfile::tempdir().unwrap();
        let text = String::from_utf8_lossy(&mutate(src.as_bytes(), &m)).into_owned();
        let p = write(dir.path(), "m.toml", text.as_bytes());
        if let Ok(s) = Scene::load(p.to_str().unwrap()) {
            // A scene that loads validates, and serialises again.
            prop_assert!(s.validate().is_ok());
            let _ = s.to_toml();
        }
    }

    #[test]
    fn brush_files(m in mutations()) {
        let src = "[[stroke]]\nkind = \"remove\"\ncenter = [10.0, 8.0, 12.0]\nradius = 3.0\nstrength = 0.5\n";
        let text = String::from_utf8_lossy(&mutate(src.as_bytes(), &m)).into_owned();
        let _ = BrushFile::parse(&text, "m.toml");
    }

    #[test]
    fn npy_volumes(m in mutations()) {
        let bytes = mutate(&npy_bytes(), &m);
        if parse_npy(&bytes, "m.npy").is_ok() {
            let dir = tempfile::tempdir().unwrap();
            let p = write(dir.path(), "m.npy", &bytes);
            let o = NpyOptions { iso: 0.0, ..NpyOptions::default() };
            let _ = npy(&p, &o);
        }
    }

    #[test]
    fn png_heightmaps(m in mutations()) {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "m.png", &mutate(&png_bytes(), &m));
        let _ = read_heightmap(&p);
    }
}
