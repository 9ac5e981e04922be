//! Batched queries on the CPU twin (`reference::query`): rays equal the renderer's traversal, sphere
//! casts stop on hand-built floors and walls where the overlap test says, and the no-tunnelling
//! property of balls stepped by sphere casts on random terrain with random edits (thousands of ball
//! steps at speeds up to 500 voxels/s and step rates 10–240 Hz). The GPU twins are held to these
//! results in `tests/tests/query.rs` (one body for wgpu and OpenCL).

use glam::Vec3;
use terrain_core::backend::{with_reference_view, Backend, CpuBackend};
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::*;
use terrain_core::query::*;
use terrain_core::reference::query::{
    point_record, point_solid, probe_dir, query_batch, query_one, sample_solid, sphere_cells,
    sphere_chunk, sphere_in_empty_air, sphere_overlaps,
};
use terrain_core::reference::traverse::{trace_world, Ray};
use terrain_core::world::sdf_world;
use terrain_core::world::{ChunkCoord, World, WorldDesc};
use terrain_core::Precision;

fn rel(f: &FrameUniform, p: [f64; 3]) -> [f32; 3] {
    [
        (p[0] - f.frame_origin[0] as f64) as f32,
        (p[1] - f.frame_origin[1] as f64) as f32,
        (p[2] - f.frame_origin[2] as f64) as f32,
    ]
}

#[test]
fn rays_are_the_renderers_traversal() {
    let world = World::generate(
        WorldDesc {
            chunk_size: 16,
            precision: Precision::U16,
            iso: 0.5,
        },
        &GeneratorParams::for_height(16),
        5,
        ChunkCoord { x: -1, z: 0 },
        3,
        3,
    )
    .unwrap();
    let (f, _) = query_setup(&world);
    let queries: Vec<QueryIn> = random_queries(&f, 600, 9)
        .into_iter()
        .filter(|q| q.kind != QUERY_SPHERE)
        .collect();
    with_reference_view(&world, |view| {
        let mut hits = 0;
        for q in &queries {
            let o = query_one(&f, view, q);
            let ray = Ray {
                o: Vec3::new(q.origin[0], q.origin[1], q.origin[2]),
                d: Vec3::new(q.dir[0], q.dir[1], q.dir[2]),
            };
            let mut steps = 0;
            let h = trace_world(
                &f,
                view,
                &ray,
                0.0,
                q.dir[3],
                q.kind == QUERY_RAY_ANY,
                &mut steps,
            );
            assert_eq!(o.steps, steps);
            match h {
                Some(h) => {
                    hits += 1;
                    assert_eq!((o.hit, o.t, o.slot), (QUERY_HIT, h.t, h.slot));
                    let n = Vec3::new(o.normal[0], o.normal[1], o.normal[2]);
                    assert!((n.length() - 1.0).abs() < 1e-5, "{n:?}");
                    assert!(h.t <= q.dir[3]);
                }
                None => assert_eq!((o.hit, o.t, o.slot), (QUERY_MISS, MISS_DISTANCE, NO_HIT)),
            }
        }
        // The batch must exercise both outcomes.
        assert!(
            hits > 50 && hits < queries.len() - 50,
            "{hits} of {}",
            queries.len()
        );
    })
    .unwrap();
}

/// A sphere dropped on a flat floor stops with its lowest probe just above it, a sphere moved
/// along the floor slides unhindered, a wall stops a fast sphere before it, and the contact normals
/// point away from the solid.
#[test]
fn spheres_stop_on_floors_and_walls() {
    // Floor: solid below y = 10 (sdf = 10 - y); wall: solid for x > 40.
    let world = sdf_world(4, 2, 16, |p| (10.0 - p.y).max(p.x - 40.0));
    let mut cpu = CpuBackend::new();
    cpu.upload_world(&world).unwrap();
    let (f, k) = query_setup(&world);
    let r = 1.0f32;
    let queries = [
        QueryIn::sphere(rel(&f, [20.0, 14.0, 16.0]), r, [0.0, -8.0, 0.0]),
        QueryIn::sphere(rel(&f, [20.0, 11.5, 16.0]), r, [6.0, 0.0, 3.0]),
        QueryIn::sphere(rel(&f, [30.0, 14.0, 16.0]), r, [30.0, 0.0, 0.0]),
        QueryIn::sphere(rel(&f, [20.0, 9.0, 16.0]), r, [0.0, 5.0, 0.0]),
    ];
    let out = cpu.query(&f, k, &queries).unwrap().results;
    let y0 = f.frame_origin[1] as f32;
    // Dropped: contact, rests between 10 + r (touching) and 10 + r + the bisection's slack.
    assert_eq!(out[0].hit, QUERY_HIT);
    let rest = out[0].pos[1] + y0;
    assert!((11.0..11.05).contains(&rest), "rests at {rest}");
    assert!(out[0].normal[1] > 0.99, "{:?}", out[0].normal);
    assert!(out[0].t < 1.0 && out[0].t > 0.3);
    // Sliding 0.5 above the floor: free all the way.
    assert_eq!((out[1].hit, out[1].t), (QUERY_MISS, 1.0));
    // The wall at x = 40 stops the sphere's centre before x = 39.
    assert_eq!(out[2].hit, QUERY_HIT);
    let x = out[2].pos[0] + f.frame_origin[0] as f32;
    assert!((38.95..39.0).contains(&x), "stops at {x}");
    assert!(out[2].normal[0] < -0.99, "{:?}", out[2].normal);
    // Started inside the floor: does not move.
    assert_eq!((out[3].hit, out[3].t), (QUERY_STARTED_INSIDE, 0.0));
    assert_eq!(out[3].pos[..3], queries[3].origin[..3]);
    // Every end position is free by the twin's own test.
    with_reference_view(&world, |view| {
        for (q, o) in queries.iter().zip(&out).take(3) {
            let p = Vec3::new(o.pos[0], o.pos[1], o.pos[2]);
            assert!(!sphere_overlaps(&f, view, p, q.origin[3]));
        }
    })
    .unwrap();
}

/// A displacement longer than `QUERY_MAX_MARCH` half-radius steps is cut short, never stretched.
#[test]
fn long_casts_are_cut_short() {
    let world = sdf_world(8, 2, 16, |p| 2.0 - p.y);
    let (f, k) = query_setup(&world);
    let mut cpu = CpuBackend::new();
    cpu.upload_world(&world).unwrap();
    let r = 0.5;
    let q = QueryIn::sphere(rel(&f, [4.0, 8.0, 16.0]), r, [100.0, 0.0, 0.0]);
    let o = cpu.query(&f, k, &[q]).unwrap().results[0];
    assert_eq!(o.hit, QUERY_MISS);
    let want = QUERY_MAX_MARCH as f32 * r * 0.5 / 100.0;
    assert!((o.t - want).abs() < 1e-5, "{} vs {want}", o.t);
    assert_eq!(o.steps, 1 + QUERY_MAX_MARCH);
}

/// Malformed batches and frames of another world are refused before anything runs.
#[test]
fn bad_batches_are_refused() {
    let world = sdf_world(2, 2, 16, |p| 4.0 - p.y);
    let (f, k) = query_setup(&world);
    let mut cpu = CpuBackend::new();
    cpu.upload_world(&world).unwrap();
    let mut q = QueryIn::sphere([1.0; 3], 1.0, [0.0; 3]);
    q.kind = 9;
    assert!(cpu.query(&f, k, &[q]).is_err());
    let mut g = f;
    g.grid[2] += 1;
    assert!(cpu.query(&g, k, &[]).is_err());
    assert!(cpu.query(&f, k, &[]).unwrap().results.is_empty());
}

/// No tunnelling on the CPU twin: thousands of ball steps on random terrain with random edits.
#[test]
fn balls_never_tunnel_cpu() {
    let (mut checked, mut contacts) = (0, 0);
    for seed in 0..16u64 {
        let mut world = edited_world(seed, [3, 3], 16, 6);
        let mut cpu = CpuBackend::new();
        cpu.upload_world(&world).unwrap();
        let (c, h) = run_property_case(&mut cpu, &mut world, seed, 64, 24).unwrap();
        checked += c;
        contacts += h;
    }
    assert!(checked >= 3000, "{checked} ball steps checked");
    // The case must actually collide a lot, or it proves nothing.
    assert!(contacts > checked / 8, "{contacts} contacts of {checked}");
    eprintln!("balls_never_tunnel_cpu: {checked} ball steps, {contacts} contacts");
}

/// The property check can fail: a result that teleports a ball through the floor, or into it, is
/// reported.
#[test]
fn the_tunnelling_check_can_fail() {
    let world = sdf_world(2, 2, 16, |p| 6.0 - p.y);
    let (f, k) = query_setup(&world);
    let mut cpu = CpuBackend::new();
    cpu.upload_world(&world).unwrap();
    let queries = vec![QueryIn::sphere(
        rel(&f, [16.0, 12.0, 16.0]),
        1.0,
        [0.0, -20.0, 0.0],
    )];
    let mut results = cpu.query(&f, k, &queries).unwrap().results;
    let ok = BallStep {
        queries: queries.clone(),
        results: results.clone(),
        gpu_ms: None,
    };
    assert!(check_ball_step(&world, &f, &ok, 1e-5).unwrap().is_empty());
    // Into the floor: the end overlaps and the path crosses solid.
    results[0].pos[1] -= 5.0;
    let bad = BallStep {
        queries: queries.clone(),
        results: results.clone(),
        gpu_ms: None,
    };
    let errs = check_ball_step(&world, &f, &bad, 1e-5).unwrap();
    assert!(errs.iter().any(|e| e.contains("passes solid")), "{errs:?}");
    assert!(errs.iter().any(|e| e.contains("overlapping")), "{errs:?}");
}

/// The batch of the GPU tests is answered the same by the batch function and one query at a time.
#[test]
fn the_batch_is_the_per_query_function() {
    let world = edited_world(3, [3, 3], 16, 4);
    let (f, _) = query_setup(&world);
    let qs = random_queries(&f, 300, 4);
    with_reference_view(&world, |view| {
        let batch = query_batch(&f, view, &qs);
        for (q, o) in qs.iter().zip(&batch) {
            assert_eq!(
                bytemuck::bytes_of(o),
                bytemuck::bytes_of(&query_one(&f, view, q))
            );
        }
        let d = compare_queries(&qs, &batch, &batch);
        assert_eq!(d.identical, qs.len());
        // The comparison can fail: one flipped hit code is seen.
        let mut worse = batch.clone();
        worse[2].hit = if worse[2].hit == QUERY_HIT {
            QUERY_MISS
        } else {
            QUERY_HIT
        };
        let d = compare_queries(&qs, &batch, &worse);
        assert_eq!(d.hit_mismatch, 1);
        assert!(d
            .check(&QueryTolerance {
                id_fraction: 0.0,
                max_t: 0.0,
                max_pos: 0.0,
                max_normal: 0.0
            })
            .is_err());
    })
    .unwrap();
}

/// `sphere_chunk` holds every probe and lattice point of the spheres it names, and the occupancy
/// fast path of the overlap test (`sphere_in_empty_air`) only answers where the full
/// test would say "free": wherever it fires, the centre, the 26 + 6 shell probes, a 9³ grid of points
/// through the sphere's box and every lattice sample within the radius are air. It must fire often
/// in free air and never near the surface, or it proves nothing.
#[test]
fn empty_air_fast_path_changes_no_answer() {
    let (mut fired, mut total, mut in_chunk) = (0, 0, 0);
    for seed in 0..4u64 {
        let world = edited_world(seed, [3, 3], 16, 6);
        let (f, _) = query_setup(&world);
        let (lo, hi) = terrain_core::reference::traverse::world_box(&f);
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut rnd = move || {
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / 16_777_216.0
        };
        with_reference_view(&world, |view| {
            for _ in 0..4000 {
                let c = lo + (hi - lo) * Vec3::new(rnd(), rnd(), rnd());
                let r = QUERY_MIN_RADIUS + (QUERY_MAX_RADIUS - QUERY_MIN_RADIUS) * rnd();
                total += 1;
                let s = sphere_chunk(&f, view, c, r);
                let known = s.ri;
                if known != NO_CHUNK {
                    // The box is `sphere_cells`' (whole, non-negative), and every point the test
                    // reads lies in that chunk.
                    let (blo, bhi) = sphere_cells(&f, &view.records[known as usize], c, r);
                    assert_eq!(s.lo, blo.to_array().map(|v| v as u32), "{c} r {r}");
                    assert_eq!(s.hi, bhi.to_array().map(|v| v as u32), "{c} r {r}");
                    in_chunk += 1;
                    let (a, b) = ((c - Vec3::splat(r)).floor(), (c + Vec3::splat(r)).floor());
                    for k in (0..27).filter(|&k| k != 13) {
                        let (u, _) = probe_dir(k);
                        for p in [c + u * r, c + u * (r * 0.5)] {
                            assert_eq!(point_record(&f, view, p), known, "probe {p} of {c} r {r}");
                        }
                    }
                    for q in [a, b, Vec3::new(a.x, b.y, a.z), Vec3::new(b.x, a.y, b.z)] {
                        assert_eq!(point_record(&f, view, q), known, "lattice {q} of {c} r {r}");
                    }
                }
                if !sphere_in_empty_air(&f, view, &s) {
                    continue;
                }
                fired += 1;
                assert!(!sphere_overlaps(&f, view, c, r));
                let mut points = vec![c];
                for k in (0..27).filter(|&k| k != 13) {
                    let (u, m) = probe_dir(k);
                    points.push(c + u * r);
                    if m == 1 {
                        points.push(c + u * (r * 0.5));
                    }
                }
                for i in 0..9 * 9 * 9 {
                    let g = Vec3::new((i % 9) as f32, (i / 9 % 9) as f32, (i / 81) as f32);
                    points.push(c + (g / 4.0 - Vec3::ONE) * r);
                }
                for p in points {
                    assert!(
                        !point_solid(&f, view, p),
                        "fast path at {c} r {r}: {p} is solid"
                    );
                }
                let (a, b) = ((c - Vec3::splat(r)).floor(), (c + Vec3::splat(r)).floor());
                for z in a.z as i32..=b.z as i32 {
                    for y in a.y as i32..=b.y as i32 {
                        for x in a.x as i32..=b.x as i32 {
                            let q = Vec3::new(x as f32, y as f32, z as f32);
                            if (q - c).length_squared() <= r * r {
                                assert!(!sample_solid(&f, view, q), "fast path at {c}: sample {q}");
                            }
                        }
                    }
                }
            }
        })
        .unwrap();
    }
    // Chunks of 16 voxels: the margin keeps the path off a third of each chunk; half the box is solid.
    assert!(
        fired > total / 20,
        "the fast path fired for {fired} of {total} spheres"
    );
    assert!(fired < total, "the fast path fired for every sphere");
    assert!(
        in_chunk > fired,
        "one-chunk spheres {in_chunk}, fast path {fired}"
    );
    eprintln!("empty_air_fast_path_changes_no_answer: fast path for {fired} of {total} spheres");
}
