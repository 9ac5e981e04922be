//! The DDA against brute force: every cell a segment passes through is visited, in order, and no
//! other; axis-parallel (with +0.0 and −0.0), diagonal and random rays, across chunk borders.

use glam::Vec3;
use proptest::prelude::*;
use terrain_core::backend::with_reference_view;
use terrain_core::layout::*;
use terrain_core::reference::traverse::{ray_box_entry, trace_world, Ray};
use terrain_core::world::{
    chunk_from_samples, store_sample, words_for, ChunkCoord, World, WorldDesc,
};
use terrain_core::Precision;

const N: u32 = 8;
const GRID: i32 = 2;

/// A 2×2-chunk world whose density depends on the sample's y only.
fn layered_world(density: impl Fn(f32) -> f32) -> World {
    let desc = WorldDesc {
        chunk_size: N,
        precision: Precision::F32,
        iso: 0.5,
    };
    let mut w = World::new(desc).unwrap();
    let s = (N + 1) as usize;
    for z in 0..GRID {
        for x in 0..GRID {
            let mut samples = vec![0u32; words_for(Precision::F32, s * s * s)];
            for i in 0..s * s * s {
                let y = ((i / s) % s) as f32;
                store_sample(Precision::F32, &mut samples, i, density(y));
            }
            w.insert_chunk(chunk_from_samples(
                &desc,
                ChunkCoord { x, z },
                samples,
                None,
            ));
        }
    }
    w
}

/// A 2×2-chunk world of constant density `fill`, with sample `spike` (world coords) set to 1.
fn world(fill: f32, spike: Option<[i32; 3]>) -> World {
    let mut w = layered_world(|_| fill);
    if let Some(p) = spike {
        w.modify_box(p, p, |_, _| 1.0);
    }
    w
}

fn frame(flags: u32) -> FrameUniform {
    FrameUniform {
        grid: [0, 0, GRID, GRID],
        chunk_size: N,
        max_steps: 10_000,
        iso: 0.5,
        method: METHOD_LINEAR,
        flags,
        precision: PRECISION_F32,
        ..Default::default()
    }
}

fn trace(
    w: &World,
    f: &FrameUniform,
    ray: &Ray,
) -> (Option<terrain_core::reference::traverse::Hit>, u32) {
    with_reference_view(w, |view| {
        let mut steps = 0;
        let h = trace_world(f, view, ray, 0.0, BIG, false, &mut steps);
        (h, steps)
    })
    .unwrap()
}

/// Cells (world coords) whose box overlaps the ray inside the world box by more than `eps`, with
/// their entry parameter, sorted by entry.
fn brute_force(ray: &Ray, eps: f32) -> Vec<([i32; 3], f32)> {
    let n = N as i32;
    let (w0, w1, _) = ray_box_entry(
        ray.o,
        ray.d,
        Vec3::ZERO,
        Vec3::new((GRID * n) as f32, n as f32, (GRID * n) as f32),
    );
    let mut v = Vec::new();
    for z in 0..GRID * n {
        for y in 0..n {
            for x in 0..GRID * n {
                let lo = Vec3::new(x as f32, y as f32, z as f32);
                let (a, b, _) = ray_box_entry(ray.o, ray.d, lo, lo + Vec3::ONE);
                let a = a.max(w0).max(0.0);
                let b = b.min(w1);
                if b - a > eps {
                    v.push(([x, y, z], a));
                }
            }
        }
    }
    v.sort_by(|p, q| p.1.total_cmp(&q.1));
    v
}

fn component() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(0.0f32),
        Just(-0.0f32),
        Just(1.0),
        Just(-1.0),
        -1.0f32..1.0
    ]
}

fn ray_strategy() -> impl Strategy<Value = Ray> {
    (
        (-6.0f32..22.0, -4.0f32..12.0, -6.0f32..22.0),
        (component(), component(), component()),
    )
        .prop_filter("direction must not vanish", |(_, d)| {
            d.0.abs() + d.1.abs() + d.2.abs() > 0.05
        })
        .prop_map(|(o, d)| {
            let d = Vec3::new(d.0, d.1, d.2);
            Ray {
                o: Vec3::new(o.0, o.1, o.2),
                d: d / d.length(),
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// With every sample exactly at iso, every cell's bit is set and no cell has a crossing, so the
    /// step count is the number of cells visited: it lies between the cells the segment passes
    /// through by more than 1e-4 and those it touches at all.
    #[test]
    fn dda_visits_exactly_the_crossed_cells(ray in ray_strategy()) {
        let w = world(0.5, None);
        for flags in [FLAG_OCCUPANCY | FLAG_TIGHT_BOX, 0] {
            let (hit, steps) = trace(&w, &frame(flags), &ray);
            prop_assert!(hit.is_none());
            let strict = brute_force(&ray, 1e-4).len() as u32;
            let loose = brute_force(&ray, -1e-6).len() as u32;
            prop_assert!(strict <= steps && steps <= loose, "steps {} not in [{}, {}] for {:?}", steps, strict, loose, ray);
        }
    }

    /// One sample set to 1 in an all-air world: in cube mode the hit is the first cell along the ray
    /// that has the sample as a corner — the DDA's order and cell identity, across chunk borders
    /// (`first_cell_case`).
    #[test]
    fn dda_first_cell_matches_brute_force(
        spike in (1i32..16, 1i32..8, 1i32..16),
        ray in ray_strategy(),
        aim in (-0.9f32..0.9, -0.9f32..0.9, -0.9f32..0.9),
    ) {
        let case = first_cell_case([spike.0, spike.1, spike.2], ray.o, Vec3::new(aim.0, aim.1, aim.2));
        prop_assume!(case != Ok(false));
        prop_assert_eq!(case, Ok(true));
    }
}

/// One case of `dda_first_cell_matches_brute_force`: the ray from `o` aimed at the spike plus
/// `aim`. `Ok(false)`: not a case (the ray misses the spike's cells, or two of them are entered
/// within 1e-3 of each other); `Err`: what the traversal got wrong.
fn first_cell_case(spike: [i32; 3], o: Vec3, aim: Vec3) -> Result<bool, String> {
    let w = world(0.0, Some(spike));
    let target = Vec3::new(spike[0] as f32, spike[1] as f32, spike[2] as f32) + aim;
    let d = target - o;
    if d.length() <= 0.5 {
        return Ok(false);
    }
    let ray = Ray {
        o,
        d: d / d.length(),
    };
    let at_spike = |c: [i32; 3]| (0..3).all(|i| c[i] == spike[i] || c[i] == spike[i] - 1);
    let touching: Vec<([i32; 3], f32)> = brute_force(&ray, 1e-4)
        .into_iter()
        .filter(|(c, _)| at_spike(*c))
        .collect();
    // Skip near-ties in entry order (ray through an edge or corner of two candidate cells).
    if touching.is_empty() || (touching.len() >= 2 && touching[1].1 - touching[0].1 <= 1e-3) {
        return Ok(false);
    }
    let (hit, _) = trace(
        &w,
        &frame(FLAG_OCCUPANCY | FLAG_TIGHT_BOX | FLAG_CUBE),
        &ray,
    );
    let h = hit.ok_or_else(|| format!("missed the spike cell for {ray:?}"))?;
    let slot = h.slot as i32;
    let world_cell = [
        (slot % GRID) * N as i32 + h.cell[0] as i32,
        h.cell[1] as i32,
        (slot / GRID) * N as i32 + h.cell[2] as i32,
    ];
    if world_cell != touching[0].0 {
        // A ray within rounding of an edge of the first touching cell: the DDA may enter the cell
        // across that edge first, one the ray only grazes (by less than the strict overlap, so
        // `touching` lacks it). It must touch the spike too, in the loose set at the same entry.
        let grazed = brute_force(&ray, -1e-4)
            .into_iter()
            .find(|(c, _)| *c == world_cell)
            .map(|(_, t)| t);
        if !(at_spike(world_cell) && grazed.is_some_and(|t| (t - touching[0].1).abs() < 1e-3)) {
            return Err(format!(
                "{ray:?}: hit {world_cell:?} (loose entry {grazed:?}), first touching {:?}",
                touching[0]
            ));
        }
    }
    if (h.t - touching[0].1).abs() >= 1e-3 {
        return Err(format!(
            "{ray:?}: hit at t {} , first touching {:?}",
            h.t, touching[0]
        ));
    }
    Ok(true)
}

/// The case proptest found on 2026-12-25: the ray crosses x = 5 within rounding of y = 3, and the
/// DDA enters the grazed cell [4, 2, 0] before [4, 3, 0] at the same t.
#[test]
fn dda_first_cell_through_an_edge() {
    let case = first_cell_case(
        [4, 3, 1],
        Vec3::new(21.728_905, -0.347_495_17, 0.0),
        Vec3::new(0.408_693_2, 0.118_315_21, 0.0),
    );
    assert_eq!(case, Ok(true));
}

#[test]
fn axis_parallel_and_diagonal_rays_through_corners() {
    let w = world(0.5, None);
    let f = frame(FLAG_OCCUPANCY | FLAG_TIGHT_BOX);
    let cases = [
        (Vec3::new(-1.0, 3.5, 4.5), Vec3::X),
        (Vec3::new(20.0, 3.5, 4.5), Vec3::NEG_X),
        (Vec3::new(4.5, 12.0, 9.5), Vec3::NEG_Y),
        (Vec3::new(4.5, 3.5, -0.0), Vec3::new(0.0, -0.0, 1.0)),
        (Vec3::new(-1.0, -1.0, -1.0), Vec3::ONE / 3f32.sqrt()),
        (Vec3::new(0.0, 0.0, 0.0), Vec3::ONE / 3f32.sqrt()),
    ];
    for (o, d) in cases {
        let ray = Ray { o, d };
        let (hit, steps) = trace(&w, &f, &ray);
        assert!(hit.is_none());
        let strict = brute_force(&ray, 1e-4).len() as u32;
        let loose = brute_force(&ray, -1e-6).len() as u32;
        assert!(
            strict <= steps && steps <= loose,
            "{o} {d}: {steps} not in [{strict}, {loose}]"
        );
        assert!(steps > 0);
    }
}

#[test]
fn step_bound_is_enforced() {
    let w = world(0.5, None);
    let mut f = frame(0);
    f.max_steps = 5;
    let (_, steps) = trace(
        &w,
        &f,
        &Ray {
            o: Vec3::new(-1.0, 3.5, 4.5),
            d: Vec3::X,
        },
    );
    assert_eq!(steps, 5);
}

/// A world whose surface is the plane y = `k` exactly, on a sample layer: density
/// `0.5 + 0.05 · (k − y)` (solid below, iso 0.5).
fn plane_world(k: f32) -> World {
    layered_world(|y| 0.5 + 0.05 * (k - y))
}

/// Issue 14: a crossing exactly on a cell face. The cell above ends at g = 0 only up to the
/// rounding of its exit point, so either cell may see the crossing or neither: the walk must report
/// it at the face then (before the fix, rays whose exit rounded below the plane ran on through the
/// solid and missed or hit far behind). Every method, with and without bricks and bits.
#[test]
fn a_crossing_on_a_cell_face_is_never_missed() {
    let w = plane_world(3.0);
    let mut k = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = || {
        k = k
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((k >> 40) as f32) / (1u64 << 24) as f32
    };
    for method in [METHOD_LINEAR, METHOD_NEUBAUER, METHOD_EXACT] {
        for flags in [
            FLAG_OCCUPANCY | FLAG_TIGHT_BOX | FLAG_BRICKS,
            FLAG_OCCUPANCY,
            0,
        ] {
            let mut f = frame(flags);
            f.method = method;
            f.neubauer_iters = 2;
            for _ in 0..4000 {
                let o = Vec3::new(2.0 + rnd() * 12.0, 7.5, 2.0 + rnd() * 12.0);
                let d = Vec3::new(rnd() - 0.5, -0.3 - rnd(), rnd() - 0.5).normalize();
                let ray = Ray { o, d };
                let want = (3.0 - o.y) / d.y;
                let p = o + d * want;
                if p.x < 0.0 || p.z < 0.0 || p.x > 16.0 || p.z > 16.0 {
                    continue;
                }
                let (hit, _) = trace(&w, &f, &ray);
                let t = hit.map(|h| h.t);
                assert!(
                    t.is_some_and(|t| (t - want).abs() < 1e-3),
                    "method {method} flags {flags:#x}: ray {ray:?} hit {t:?}, plane at {want}"
                );
            }
        }
    }
}
