//! Diagnoses the hits `Exact` misses against the f64 oracle in the accuracy views: for each, the
//! oracle's distance, the kernel's, and how deep the oracle's crossing goes (a tangency at f32
//! rounding level is not a real miss). `cargo run --release -p terrain-core --example accuracy_misses`
use terrain_core::accuracy::{oracle_frame, DenseField, SAME_SURFACE};
use terrain_core::backend::render_reference;
use terrain_core::scene::Scene;
use terrain_core::Method;

fn main() {
    let mut base = Scene::preset("overview").unwrap();
    base.set_world_size([4, 4], 32);
    let world = base.build_world().unwrap();
    let field = DenseField::from_world(&world).unwrap();
    for v in ["close-up", "birds-eye", "overview", "cave"] {
        let mut s = Scene::preset(v).unwrap();
        s.world = base.world.clone();
        s.render.method = Method::Exact;
        s.render.features.water = false;
        s.render.features.shadows = false;
        s.render.features.reflections = false;
        let frame = s.frame(&world, 192, 128);
        let oracle = oracle_frame(&field, &frame);
        let px = render_reference(&world, &frame).unwrap();
        for (i, (o, p)) in oracle.iter().zip(&px).enumerate() {
            if let Some(t) = o {
                let k = p.dist as f64;
                if p.dist < 0.0 || k - t > SAME_SURFACE {
                    let ray = terrain_core::reference::raygen::primary_ray(
                        &frame,
                        (i % 192) as u32,
                        (i / 192) as u32,
                    );
                    let o = frame.frame_origin;
                    let len = ray.d.length() as f64;
                    let q = [0, 1, 2]
                        .map(|a| o[a] as f64 + ray.o[a] as f64 + ray.d[a] as f64 * t / len);
                    let cell = q.map(|x| x.floor() as i32);
                    let corners: Vec<f32> = (0..8)
                        .map(|k| {
                            world
                                .sample([
                                    cell[0] + (k & 1),
                                    cell[1] + ((k >> 1) & 1),
                                    cell[2] + ((k >> 2) & 1),
                                ])
                                .unwrap_or(f32::NAN)
                        })
                        .collect();
                    let n = world.chunk_size() as i32;
                    let cc = terrain_core::world::ChunkCoord {
                        x: cell[0].div_euclid(n),
                        z: cell[2].div_euclid(n),
                    };
                    let Some(ch) = world.chunk(cc) else {
                        println!("{v}: pixel {i}: hit outside resident chunks at {q:?}");
                        continue;
                    };
                    // The ray's segment through the cell, in cell-local coordinates.
                    let a0 = [0, 1, 2].map(|a| o[a] as f64 + ray.o[a] as f64 - cell[a] as f64);
                    let d0 = [0, 1, 2].map(|a| ray.d[a] as f64);
                    let (mut t0, mut t1) = (f64::MIN, f64::MAX);
                    for a in 0..3 {
                        if d0[a] != 0.0 {
                            let (x, y) = ((0.0 - a0[a]) / d0[a], (1.0 - a0[a]) / d0[a]);
                            t0 = t0.max(x.min(y));
                            t1 = t1.min(x.max(y));
                        }
                    }
                    let qa = [0, 1, 2].map(|a| a0[a] + d0[a] * t0);
                    let qb = [0, 1, 2].map(|a| a0[a] + d0[a] * t1);
                    let c8: [f32; 8] = corners.clone().try_into().unwrap();
                    let f64root = terrain_core::reference::oracle::first_root_f64(&c8, qa, qb, 0.5);
                    let depth =
                        terrain_core::reference::oracle::crossing_depth_f64(&c8, qa, qb, 0.5);
                    let v3 = |q: [f64; 3]| glam::Vec3::new(q[0] as f32, q[1] as f32, q[2] as f32);
                    let ex = terrain_core::reference::intersect::intersect_exact(
                        &c8,
                        v3(qa),
                        v3(qb),
                        0.5,
                    );
                    let fo = field.origin;
                    let hc = field.first_hit_cell(
                        [0, 1, 2].map(|a| (o[a] - fo[a]) as f64 + ray.o[a] as f64),
                        d0,
                    );
                    println!("   oracle cell/s: {hc:?}");
                    println!("   cell segment t {t0:.4}..{t1:.4}: f64 root {f64root:?}, exact {ex:?}, crossing depth {depth:.3e}");
                    let occ = match &ch.data {
                        terrain_core::world::ChunkData::Dense { occupancy, .. } => {
                            format!("y {}..{}", occupancy.y_min, occupancy.y_max)
                        }
                        _ => "uniform".into(),
                    };
                    println!("{v}: pixel {} {}: oracle {t:.6}, kernel {k:.6}, steps {} at {q:.3?} cell {cell:?} chunk {cc:?} {occ} corners {corners:?} dir {:?}", i % 192, i / 192, p.steps, ray.d);
                }
            }
        }
    }
}
