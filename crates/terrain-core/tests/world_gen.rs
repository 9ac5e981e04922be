//! Generation: determinism, shared chunk borders, independence of chunk size, uniform elision.

use terrain_core::generator::GeneratorParams;
use terrain_core::reference::generate::density;
use terrain_core::world::{ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;

fn desc(n: u32, p: Precision) -> WorldDesc {
    WorldDesc {
        chunk_size: n,
        precision: p,
        iso: 0.5,
    }
}

fn gen(n: u32, w: u32, p: Precision, seed: u64) -> World {
    World::generate(
        desc(n, p),
        &GeneratorParams::for_height(32),
        seed,
        ChunkCoord { x: -1, z: 0 },
        w,
        2,
    )
    .unwrap()
}

#[test]
fn generation_is_deterministic_and_seed_dependent() {
    let a = gen(16, 2, Precision::F32, 7);
    let b = gen(16, 2, Precision::F32, 7);
    let c = gen(16, 2, Precision::F32, 8);
    let mut differs = false;
    for (x, y) in a.chunks().zip(b.chunks()) {
        assert_eq!(x, y);
    }
    for (x, y) in a.chunks().zip(c.chunks()) {
        differs |= x != y;
    }
    assert!(differs, "another seed must give another terrain");
}

#[test]
fn shared_chunk_faces_are_equal() {
    for p in Precision::ALL {
        let w = gen(16, 3, p, 3);
        let n = 16;
        let mut checked = 0;
        for cx in -1..2 {
            for y in 0..=n {
                for t in 0..=n {
                    // x face between chunk cx and cx + 1, and z face between z 0 and 1.
                    let xf = (cx + 1) * n;
                    let a = w.chunk(ChunkCoord { x: cx, z: 0 }).unwrap();
                    let b = w.chunk(ChunkCoord { x: cx + 1, z: 0 });
                    if let Some(b) = b {
                        let va = sample_in(&w, a, [n, y, t]);
                        let vb = sample_in(&w, b, [0, y, t]);
                        assert_eq!(va.to_bits(), vb.to_bits(), "{p:?} x-face {xf} {y} {t}");
                        checked += 1;
                    }
                    let c0 = w.chunk(ChunkCoord { x: cx, z: 0 }).unwrap();
                    let c1 = w.chunk(ChunkCoord { x: cx, z: 1 }).unwrap();
                    assert_eq!(
                        sample_in(&w, c0, [t, y, n]).to_bits(),
                        sample_in(&w, c1, [t, y, 0]).to_bits()
                    );
                }
            }
        }
        assert!(checked > 0);
    }
}

/// A chunk's own stored sample at local `l` (not through the world's lookup, which picks one owner).
fn sample_in(w: &World, c: &terrain_core::world::Chunk, l: [i32; 3]) -> f32 {
    let s = w.samples_per_edge();
    match &c.data {
        ChunkData::Uniform { value } => *value,
        ChunkData::Dense { samples, .. } => terrain_core::world::load_sample(
            w.desc.precision,
            samples,
            l[0] as usize + s * (l[1] as usize + s * l[2] as usize),
        ),
    }
}

#[test]
fn generation_does_not_depend_on_chunk_size() {
    // Same generator parameters, chunks of 8 and of 16: every common world sample is equal.
    let params = GeneratorParams::for_height(16);
    let small = World::generate(
        desc(8, Precision::F32),
        &params,
        5,
        ChunkCoord { x: 0, z: 0 },
        4,
        4,
    )
    .unwrap();
    let big = World::generate(
        desc(16, Precision::F32),
        &params,
        5,
        ChunkCoord { x: 0, z: 0 },
        2,
        2,
    )
    .unwrap();
    for z in 0..=32 {
        for x in 0..=32 {
            for y in 0..=8 {
                let a = small.sample([x, y, z]).unwrap();
                let b = big.sample([x, y, z]).unwrap();
                assert_eq!(a.to_bits(), b.to_bits(), "({x},{y},{z})");
                assert_eq!(a, density(&params, 5, [x, y, z]).clamp(0.0, 1.0));
            }
        }
    }
}

#[test]
fn uniform_chunks_store_nothing_and_expand_on_edit() {
    // A world whose generator puts the ground far below: every chunk is all air (exactly 0).
    let mut params = GeneratorParams::for_height(16);
    params.ground_level = -1000.0;
    params.bedrock_slope = 0.0;
    let mut w = World::generate(
        desc(16, Precision::U8),
        &params,
        1,
        ChunkCoord { x: 0, z: 0 },
        2,
        1,
    )
    .unwrap();
    assert!(w
        .chunks()
        .all(|c| matches!(c.data, ChunkData::Uniform { value } if value == 0.0)));
    assert_eq!(w.storage_bytes(), (0, 0));
    // An edit across the shared face expands both chunks and keeps the face equal.
    let touched = w.modify_box([15, 4, 4], [17, 6, 6], |_, _| 1.0);
    assert_eq!(touched.len(), 2);
    assert!(w
        .chunks()
        .all(|c| matches!(c.data, ChunkData::Dense { .. })));
    let a = w.chunk(ChunkCoord { x: 0, z: 0 }).unwrap();
    let b = w.chunk(ChunkCoord { x: 1, z: 0 }).unwrap();
    for y in 0..=16 {
        for z in 0..=16 {
            assert_eq!(sample_in(&w, a, [16, y, z]), sample_in(&w, b, [0, y, z]));
        }
    }
    assert_eq!(sample_in(&w, b, [0, 5, 5]), 1.0);
}
