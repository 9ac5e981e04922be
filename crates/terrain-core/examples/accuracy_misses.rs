//! Lists the rays where a method misses the f64 oracle's hit in the accuracy views, with the
//! oracle's first crossing, its first solid (non-graze) crossing and the kernel's distance, so a miss
//! can be told from a tangential graze that no f32 kernel resolves.
//!
//! `cargo run --release -p terrain-core --example accuracy_misses -- [CHUNKS] [CHUNK_SIZE] [SIZE] [METHOD]`
//! (defaults 4 32 192 exact; the accuracy report's card run uses 12 128 768).
use terrain_core::accuracy::{hit_errors, oracle_frame, DenseField, SAME_SURFACE};
use terrain_core::backend::render_reference;
use terrain_core::scene::Scene;
use terrain_core::Method;

fn main() {
    let arg = |i: usize, d: &str| std::env::args().nth(i).unwrap_or_else(|| d.to_string());
    let chunks: u32 = arg(1, "4").parse().expect("CHUNKS");
    let n: u32 = arg(2, "32").parse().expect("CHUNK_SIZE");
    let size: u32 = arg(3, "192").parse().expect("SIZE");
    let method = Method::parse(&arg(4, "exact")).expect("METHOD: linear, neubauer-K, exact");
    let mut base = Scene::preset("overview").unwrap();
    base.set_world_size([chunks, chunks], n);
    let world = base.build_world().unwrap();
    let field = DenseField::from_world(&world).unwrap();
    for v in ["close-up", "birds-eye", "overview", "cave"] {
        let mut s = Scene::preset(v).unwrap();
        s.world = base.world.clone();
        s.render.method = method;
        for f in [
            &mut s.render.features.water,
            &mut s.render.features.shadows,
            &mut s.render.features.reflections,
        ] {
            *f = false;
        }
        let frame = s.frame(&world, size, size);
        let oracle = oracle_frame(&field, &frame);
        let px = render_reference(&world, &frame).unwrap();
        let e = hit_errors(&oracle, &px);
        println!(
            "{v}: {} oracle hits, {} missed, {} false, {} grazes stepped over",
            e.oracle_hits, e.missed, e.false_hits, e.grazes
        );
        for (i, (o, p)) in oracle.iter().zip(&px).enumerate() {
            let k = (p.dist >= 0.0).then_some(p.dist as f64);
            let far = |t: Option<f64>| match (t, k) {
                (Some(t), Some(s)) => (s - t).abs() > SAME_SURFACE,
                (Some(_), None) => true,
                _ => false,
            };
            if o.first.is_some() && far(o.first) {
                println!(
                    "  pixel ({}, {}): oracle first {:?}, solid {:?} ({} grazes); kernel {:?}, {} steps{}",
                    i as u32 % size,
                    i as u32 / size,
                    o.first,
                    o.solid,
                    o.grazes,
                    k,
                    p.steps,
                    if o.grazes > 0 && !far(o.solid) { " — a graze, not a miss" } else { "" }
                );
            }
        }
    }
}
