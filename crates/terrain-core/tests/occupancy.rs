//! Occupancy bits and tight boxes against brute force, and incremental updates against full ones.

use proptest::prelude::*;
use terrain_core::generator::GeneratorParams;
use terrain_core::occupancy::{cell_corners, Occupancy};
use terrain_core::world::{ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;

fn world(n: u32, p: Precision) -> World {
    World::generate(
        WorldDesc {
            chunk_size: n,
            precision: p,
            iso: 0.5,
        },
        &GeneratorParams::for_height(n),
        11,
        ChunkCoord { x: 0, z: 0 },
        2,
        2,
    )
    .unwrap()
}

#[test]
fn occupancy_equals_brute_force() {
    for p in Precision::ALL {
        let w = world(16, p);
        for c in w.chunks() {
            let ChunkData::Dense { samples, occupancy } = &c.data else {
                continue;
            };
            let n = 16;
            let (mut ymin, mut ymax) = (u32::MAX, 0);
            let mut set = 0;
            for z in 0..n {
                for y in 0..n {
                    for x in 0..n {
                        let corners = cell_corners(p, samples, n, x, y, z);
                        let lo = corners.iter().cloned().fold(f32::MAX, f32::min);
                        let hi = corners.iter().cloned().fold(f32::MIN, f32::max);
                        let expect = lo <= 0.5 && 0.5 <= hi;
                        assert_eq!(occupancy.bit(x, y, z), expect, "{p:?} cell {x} {y} {z}");
                        if expect {
                            set += 1;
                            ymin = ymin.min(y);
                            ymax = ymax.max(y + 1);
                        }
                    }
                }
            }
            assert!(set > 0, "a generated ground chunk has surface cells");
            assert_eq!((occupancy.y_min, occupancy.y_max), (ymin, ymax));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Random edits (add or remove material in random boxes, across chunk borders): the incremental
    /// occupancy and tight boxes equal a full recomputation, and shared faces stay equal.
    #[test]
    fn incremental_occupancy_equals_full(edits in prop::collection::vec(
        (0i32..33, 0i32..17, 0i32..33, 1i32..6, prop::bool::ANY), 1..6)) {
        let mut w = world(16, Precision::U16);
        for (x, y, z, r, add) in edits {
            w.modify_box([x - r, y - r, z - r], [x + r, y + r, z + r], |_, old| {
                if add { (old + 0.4).min(1.0) } else { (old - 0.4).max(0.0) }
            });
        }
        for c in w.chunks() {
            if let ChunkData::Dense { samples, occupancy } = &c.data {
                let full = Occupancy::compute(Precision::U16, samples, 16, 0.5);
                prop_assert_eq!(occupancy, &full);
            }
        }
        for cz in 0..2 {
            for y in 0..=16 {
                for lz in 0..=16 {
                    let a = sample_local(&w, ChunkCoord { x: 0, z: cz }, [16, y, lz]);
                    let b = sample_local(&w, ChunkCoord { x: 1, z: cz }, [0, y, lz]);
                    prop_assert_eq!(a, b, "x face, chunk row {} at {} {}", cz, y, lz);
                }
            }
        }
    }
}

fn sample_local(w: &World, c: ChunkCoord, l: [i32; 3]) -> f32 {
    let s = 17;
    match &w.chunk(c).unwrap().data {
        ChunkData::Uniform { value } => *value,
        ChunkData::Dense { samples, .. } => terrain_core::world::load_sample(
            Precision::U16,
            samples,
            l[0] as usize + s * (l[1] as usize + s * l[2] as usize),
        ),
    }
}
