//! Times CPU generation of a few default-size chunks: `cargo run --release --example gen_time`.
use std::time::Instant;
use terrain_core::reference::generate::GeneratorParams;
use terrain_core::world::{ChunkCoord, World, WorldDesc};

fn main() {
    let desc = WorldDesc {
        chunk_size: 128,
        precision: terrain_core::Precision::F32,
        iso: 0.5,
    };
    let t = Instant::now();
    let w = World::generate(
        desc,
        &GeneratorParams::default(),
        1,
        ChunkCoord { x: 0, z: 0 },
        2,
        2,
    )
    .unwrap();
    let s = t.elapsed().as_secs_f64();
    println!(
        "{} chunks of 129^3 in {s:.2} s ({:.2} s per chunk, {} threads)",
        w.chunk_count(),
        s / w.chunk_count() as f64,
        rayon::current_num_threads()
    );
}
