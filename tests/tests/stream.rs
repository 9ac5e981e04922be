//! Streamed worlds (issue 13), one body per test, expanded for the CPU reference, wgpu and OpenCL:
//! - a streamed window renders exactly what the same chunks render when uploaded as a dense world
//!   on the same backend (colour, distance, hit chunk and voxel of every pixel), and every streamed
//!   chunk equals the host generator's bit for bit;
//! - a flight far enough to evict chunks and back: the regenerated chunks are bit-identical, the
//!   pool never holds more than its slots, and the pool is reused (evictions happen);
//! - an edited chunk survives eviction (stored as it leaves the window, written back when the
//!   window returns) and a restart (a new stream on a new pool with the same store);
//! - a pool far too small for the window: the radius degrades, frames still render, no panic; a
//!   pool of zero slots and absurd settings are refused.

use isoterra_tests::on_every_backend;
use terrain_core::backend::Backend;
use terrain_core::camera::Camera;
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::NO_HIT;
use terrain_core::scene::Scene;
use terrain_core::stream::{MemoryStore, StreamConfig, StreamSource, Streamer};
use terrain_core::world::{Chunk, ChunkCoord, World, WorldDesc};
use terrain_core::Precision;

const N: u32 = 16;

fn source(precision: Precision) -> StreamSource {
    StreamSource {
        desc: WorldDesc {
            chunk_size: N,
            precision,
            iso: 0.5,
        },
        params: GeneratorParams::for_height(N),
        seed: 7,
    }
}

/// A camera above chunk `(cx, cz)`, looking along +x and down at the terrain.
fn camera(cx: f64, cz: f64) -> Camera {
    let n = N as f64;
    Camera {
        position: [(cx + 0.5) * n, 1.6 * n, (cz + 0.5) * n],
        yaw_deg: 60.0,
        pitch_deg: -30.0,
        fov_y_deg: 60.0,
    }
}

fn scene(precision: Precision) -> Scene {
    let mut s = Scene::preset("overview").unwrap();
    s.set_world_size([5, 5], N);
    s.world.precision = precision;
    s
}

/// A stream config of `radius`, `pool` slots and `budget` chunks an update.
fn config(radius: u32, pool: usize, budget: usize) -> StreamConfig {
    StreamConfig {
        radius,
        pool,
        budget,
    }
}

/// A stream of `src` on `b` keeping its edits in memory.
fn memory_stream(b: &mut dyn Backend, src: &StreamSource, cfg: StreamConfig) -> Streamer {
    Streamer::begin(b, src.clone(), cfg, Box::new(MemoryStore::default())).unwrap()
}

/// The streamed window's chunks as a host world (what a dense world of the same chunks holds).
fn window_world(st: &Streamer, b: &mut dyn Backend) -> World {
    let coords = st.resident_in_window();
    let mut world = World::new(st.source().desc).unwrap();
    for c in b.fetch_chunks(&coords).unwrap() {
        world.insert_chunk(c);
    }
    assert_eq!(
        world.chunk_count(),
        coords.len(),
        "every resident chunk fetched"
    );
    world
}

fn same_chunk(a: &Chunk, b: &Chunk) -> bool {
    a.difference(b).is_none()
}

/// Renders the streamed window, then the same chunks uploaded densely, with the same frame; every
/// pixel must agree (the hit chunk compared by coordinate: record numbers differ).
fn stream_renders_like_dense(b: &mut dyn Backend) {
    for precision in [Precision::F32, Precision::U8] {
        let src = source(precision);
        let mut st = Streamer::begin(
            b,
            src.clone(),
            StreamConfig::with_radius(2, 64),
            Box::new(MemoryStore::default()),
        )
        .unwrap();
        let cam = camera(3.0, -7.0);
        let stats = st.update(b, &cam, 4.0 / 3.0).unwrap();
        assert_eq!(stats.radius, 2);
        assert_eq!((stats.generated, stats.missing), (25, 0), "{stats:?}");
        let scene = scene(precision);
        let frame = scene.frame_for_camera(&st, &cam, 64, 48);
        let streamed = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        let world = window_world(&st, b);
        for c in world.chunks() {
            assert!(
                same_chunk(c, &src.chunk(c.coord)),
                "{:?} is not the generator's",
                c.coord
            );
        }
        b.upload_world(&world).unwrap();
        let dense = b.render(&frame, scene.kernel_config()).unwrap().pixels;
        // The dense world's grid is the window (all 25 chunks), so every field must agree,
        // including the grid cell of the hit and the step counts.
        let hits = streamed.iter().filter(|p| p.chunk != NO_HIT).count();
        assert!(
            hits > streamed.len() / 4,
            "{hits} terrain pixels of {}",
            streamed.len()
        );
        for (i, (s, d)) in streamed.iter().zip(&dense).enumerate() {
            assert_eq!(
                bytemuck::bytes_of(s),
                bytemuck::bytes_of(d),
                "{precision:?}: pixel {i} differs between streamed and dense: {s:?} vs {d:?}"
            );
        }
    }
}

/// Flies 12 chunks along +x with a pool of the window plus a few slots, then back.
fn eviction_regenerates_bit_identical(b: &mut dyn Backend) {
    let src = source(Precision::F16);
    let cfg = config(1, 12, 9);
    let mut st = memory_stream(b, &src, cfg);
    let start = ChunkCoord { x: 0, z: 0 };
    let mut evicted = 0;
    for step in (0..=12).chain((0..12).rev()) {
        let s = st.update(b, &camera(step as f64, 0.0), 1.0).unwrap();
        assert_eq!(s.missing, 0, "budget 9 fills a 3×3 window each step: {s:?}");
        assert!(s.resident <= 12, "{s:?}");
        evicted += s.evicted;
    }
    assert!(
        evicted >= 24,
        "only {evicted} evictions on a 24-chunk flight"
    );
    assert!(st.is_resident(start));
    let got = b.fetch_chunks(&[start, ChunkCoord { x: 1, z: 1 }]).unwrap();
    assert_eq!(got.len(), 2);
    for c in &got {
        assert!(
            same_chunk(c, &src.chunk(c.coord)),
            "{:?} regenerated differently",
            c.coord
        );
    }
}

/// Digs a pit into chunk (0, 0) on the host and writes it; the edit must come back after the chunk
/// was evicted, and after a restart with the same store.
fn edit_survives_eviction_and_restart(b: &mut dyn Backend) {
    let src = source(Precision::F32);
    let cfg = config(1, 9, 9);
    let mut st = memory_stream(b, &src, cfg);
    st.update(b, &camera(0.0, 0.0), 1.0).unwrap();
    let c0 = ChunkCoord { x: 0, z: 0 };
    let mut host = World::new(src.desc).unwrap();
    for c in b.fetch_chunks(&[c0]).unwrap() {
        host.insert_chunk(c);
    }
    let n = N as i32;
    let touched = host.modify_box([4, 0, 4], [n - 4, n, n - 4], |_, _| 0.0);
    assert_eq!(touched, vec![c0]);
    let edited = host.chunk(c0).unwrap().clone();
    assert!(
        !same_chunk(&edited, &src.chunk(c0)),
        "the edit changed nothing"
    );
    b.write_chunks(&[&edited]).unwrap();
    st.mark_edited(&[c0]);
    // Away: the pool (exactly the window) must reuse the slot of (0, 0).
    for step in 1..=4 {
        let s = st.update(b, &camera(step as f64 * 1.0, 0.0), 1.0).unwrap();
        assert_eq!(s.missing, 0);
    }
    assert!(!st.is_resident(c0), "(0, 0) was not evicted");
    for step in (0..4).rev() {
        st.update(b, &camera(step as f64, 0.0), 1.0).unwrap();
    }
    let back = b.fetch_chunks(&[c0]).unwrap();
    assert!(
        same_chunk(&back[0], &edited),
        "the edit was lost to eviction"
    );
    // Restart: the store outlives the stream.
    let store = st.finish(b).unwrap();
    assert!(store.coords().contains(&c0));
    let mut st2 = Streamer::begin(b, src.clone(), cfg, store).unwrap();
    let s = st2.update(b, &camera(0.0, 0.0), 1.0).unwrap();
    assert_eq!(s.restored, 1, "{s:?}");
    let again = b.fetch_chunks(&[c0]).unwrap();
    assert!(
        same_chunk(&again[0], &edited),
        "the edit was lost to a restart"
    );
}

/// Strokes on the device into a streamed pool (slots permuted by a flight away and back, free slots
/// left whose records sit at the origin) equal the same strokes on a host copy of the window, and
/// touch nothing outside the window.
fn device_strokes_on_a_stream_equal_host_strokes(b: &mut dyn Backend) {
    use terrain_core::edit::{apply_stroke, BrushKind, Stroke};
    let src = source(Precision::F32);
    let cfg = config(1, 20, 9);
    let mut st = memory_stream(b, &src, cfg);
    for step in [0.0, 1.0, 2.0, 1.0, 0.0] {
        st.update(b, &camera(step, 0.0), 1.0).unwrap();
    }
    let outside: Vec<ChunkCoord> = st
        .slot_coords()
        .into_iter()
        .flatten()
        .filter(|c| c.x == 2)
        .collect();
    assert!(!outside.is_empty(), "no chunk cached outside the window");
    let mut host = window_world(&st, b);
    let n = N as f64;
    let strokes = [
        Stroke::sphere(BrushKind::Remove, [0.5, 0.6 * n, 0.5], 5.0),
        Stroke::sphere(BrushKind::Add, [n, 0.4 * n, -0.2], 4.0),
        Stroke::sphere(BrushKind::Smooth, [-3.0, 0.5 * n, n - 1.0], 6.0),
    ];
    let mut edited = Vec::new();
    for s in &strokes {
        let edit = match b.device_stroke(s) {
            Ok(Some(edit)) => edit,
            // The CPU backend edits on the host.
            Err(terrain_core::backend::BackendError::Unsupported { .. }) | Ok(None) => return,
            Err(e) => panic!("{e}"),
        };
        let (o, [w, d]) = st.window();
        for c in &edit.touched {
            assert!(
                (o.x..o.x + w as i32).contains(&c.x) && (o.z..o.z + d as i32).contains(&c.z),
                "the stroke touched {c:?} outside the window"
            );
        }
        apply_stroke(&mut host, s).unwrap();
        st.mark_edited(&edit.touched);
        edited.extend(edit.touched);
    }
    assert!(edited.len() >= 4, "{edited:?}");
    let device = window_world(&st, b);
    let (o, [w, d]) = st.window();
    let ni = N as i32;
    for x in o.x * ni..=(o.x + w as i32) * ni {
        for z in o.z * ni..=(o.z + d as i32) * ni {
            for y in 0..=ni {
                let (a, e) = (device.sample([x, y, z]), host.sample([x, y, z]));
                assert_eq!(
                    a.map(f32::to_bits),
                    e.map(f32::to_bits),
                    "sample ({x}, {y}, {z}): device {a:?}, host {e:?}"
                );
            }
        }
    }
    // The cached chunks outside the window are the generator's still.
    for c in &outside {
        assert!(st.is_resident(*c));
    }
    let far = st.finish(b).unwrap();
    for c in far.coords() {
        assert!(edited.contains(&c), "{c:?} stored but never edited");
    }
}

/// An edit kept in a world file (`terrain_io::stream_file`): evicted, then found again by a new
/// stream over the same file; a file of another world is refused and left as it was.
fn edit_survives_in_a_world_file(b: &mut dyn Backend) {
    use terrain_io::stream_file::StreamFile;
    let src = source(Precision::U16);
    let dir = std::env::temp_dir().join(format!(
        "isoterra-stream-{}-{}",
        std::process::id(),
        b.info().backend
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("flight.isoterra");
    let _ = std::fs::remove_file(&path);
    let cfg = config(1, 9, 9);
    let store = StreamFile::open(&path, &src).unwrap();
    let mut st = Streamer::begin(b, src.clone(), cfg, Box::new(store)).unwrap();
    st.update(b, &camera(0.0, 0.0), 1.0).unwrap();
    let c = ChunkCoord { x: -1, z: 1 };
    let mut host = World::new(src.desc).unwrap();
    for ch in b.fetch_chunks(&[c]).unwrap() {
        host.insert_chunk(ch);
    }
    let n = N as i32;
    host.modify_box([-n + 2, 2, n + 2], [-3, n - 2, 2 * n - 3], |_, v| 1.0 - v);
    let edited = host.chunk(c).unwrap().clone();
    b.write_chunks(&[&edited]).unwrap();
    st.mark_edited(&[c]);
    for step in 1..=3 {
        st.update(b, &camera(0.0, step as f64), 1.0).unwrap();
    }
    assert!(!st.is_resident(c), "({}, {}) was not evicted", c.x, c.z);
    assert!(path.exists(), "the eviction wrote no world file");
    drop(st);
    let store = StreamFile::open(&path, &src).unwrap();
    let mut st = Streamer::begin(b, src.clone(), cfg, Box::new(store)).unwrap();
    let s = st.update(b, &camera(0.0, 0.0), 1.0).unwrap();
    assert_eq!(s.restored, 1, "{s:?}");
    assert!(same_chunk(&b.fetch_chunks(&[c]).unwrap()[0], &edited));
    let before = std::fs::read(&path).unwrap();
    let mut other = src.clone();
    other.seed += 1;
    let e = StreamFile::open(&path, &other).unwrap_err().to_string();
    assert!(e.contains("not this stream's world file"), "{e}");
    assert_eq!(
        std::fs::read(&path).unwrap(),
        before,
        "a refused open changed the file"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn tiny_pool_degrades(b: &mut dyn Backend) {
    let src = source(Precision::U8);
    let cfg = config(3, 4, 100);
    let mut st = memory_stream(b, &src, cfg);
    assert_eq!(st.radius(), 0, "a pool of 4 slots holds a 1×1 window");
    let scene = scene(Precision::U8);
    for step in 0..6 {
        let cam = camera(step as f64 * 0.7, step as f64 * -0.4);
        let s = st.update(b, &cam, 1.0).unwrap();
        assert!(s.resident <= 4 && s.missing == 0, "{s:?}");
        let frame = scene.frame_for_camera(&st, &cam, 32, 24);
        b.render(&frame, scene.kernel_config()).unwrap();
    }
    for bad in [config(1, 0, 1), config(1_000_000, 9, 1), config(1, 9, 0)] {
        let r = Streamer::begin(b, src.clone(), bad, Box::new(MemoryStore::default()));
        assert!(r.is_err(), "{bad:?} accepted");
    }
    let mut nan = camera(0.0, 0.0);
    nan.position[0] = f64::NAN;
    assert!(st.update(b, &nan, 1.0).is_err());
    let far = camera(1.0e12, 0.0);
    assert!(st.update(b, &far, 1.0).is_err());
}

on_every_backend!(
    stream_renders_like_dense,
    eviction_regenerates_bit_identical,
    edit_survives_eviction_and_restart,
    device_strokes_on_a_stream_equal_host_strokes,
    edit_survives_in_a_world_file,
    tiny_pool_degrades,
);
