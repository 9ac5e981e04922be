//! Batched queries on the GPU backends (`query.wgsl`, `query.cl`) against the CPU twin
//! (`terrain_core::reference::query`), one body per property expanded for wgpu and OpenCL: the
//! same batch of random rays and sphere casts on a small edited world, in one and in several sample
//! pages, dense and sparse, and the no-tunnelling property of balls stepped by the kernel's sphere
//! casts (fewer cases than the CPU's `terrain-core/tests/query.rs`: every step is a dispatch on
//! lavapipe and PoCL). The CPU backend answers with the twin itself, so it is not compared here.

use isoterra_tests::{on_gpu_backends, GpuBackend};
use terrain_core::backend::with_reference_view_as;
use terrain_core::layout::*;
use terrain_core::packed::Storage;
use terrain_core::query::*;
use terrain_core::reference::query::query_batch;
use terrain_core::world::World;

/// The small test world (4 × 4 chunks of 32³, as the other GPU tests), edited by random strokes.
fn world() -> World {
    edited_world(21, [4, 4], 32, 8)
}

/// A GPU kernel against the CPU twin. With IEEE `/` and `sqrt` (lavapipe: a CPU adapter; OpenCL
/// with `FP_CONTRACT OFF` and `-cl-fp32-correctly-rounded-divide-sqrt`, which PoCL has) every
/// operation of the query kernels is IEEE-exact as in Rust (products rounded by `exact()` in WGSL),
/// so the results are expected bit for bit; the tolerance only admits what a device with 2.5-ULP
/// division (the floor of Vulkan and of OpenCL 1.2) can move: a march step count (hence a sphere's
/// free position by up to one bisection interval, `QUERY_TOLERANCE` = 1/64 voxel) or a ray across a
/// cell face.
const GPU_VS_CPU: QueryTolerance = QueryTolerance {
    // 0.5 %: 15 of 3000. A wrong probe pattern, bound or traversal breaks far more.
    id_fraction: 0.005,
    max_t: 1e-3,
    max_pos: 2e-2,
    max_normal: 1e-3,
};

/// `d` (of `n` queries) within the GPU tolerance, and on a device with IEEE division and sqrt
/// bit for bit (nothing is left for the tolerance there).
fn agree(b: &dyn GpuBackend, d: &QueryDiff, n: usize, label: &str) {
    d.check(&GPU_VS_CPU)
        .unwrap_or_else(|e| panic!("{label}: {e}\n{d:?}"));
    if b.ieee_divide_sqrt() {
        assert_eq!(d.identical, n, "{label}: not bit-equal on this device");
    }
}

fn check_batch(
    b: &mut dyn GpuBackend,
    world: &World,
    label: &str,
    flags_off: u32,
    storage: Storage,
) {
    let (mut f, k) = query_setup(world);
    // The generic variant reads the flags at run time: with occupancy off every probe interpolates.
    f.flags &= !flags_off;
    let queries = random_queries(&f, 3000, 5);
    b.upload_world_as(world, storage).unwrap();
    let got = b.query(&f, k, &queries).unwrap_or_else(|e| panic!("{e}"));
    let want = with_reference_view_as(world, storage, |v| query_batch(&f, v, &queries)).unwrap();
    let d = compare_queries(&queries, &want, &got.results);
    eprintln!("{label}: {d:?}");
    agree(b, &d, queries.len(), label);
    // The batch exercises every outcome.
    for code in [QUERY_MISS, QUERY_HIT, QUERY_STARTED_INSIDE] {
        let n = want.iter().filter(|o| o.hit == code).count();
        assert!(n > 100, "{label}: only {n} results with hit code {code}");
    }
    // A batch of one kind (sphere casts alone run the kernel built for them, `QueryKinds`): the
    // same answers.
    for spheres in [false, true] {
        let idx: Vec<usize> = (0..queries.len())
            .filter(|&i| (queries[i].kind == QUERY_SPHERE) == spheres)
            .collect();
        let part: Vec<QueryIn> = idx.iter().map(|&i| queries[i]).collect();
        let part_want: Vec<QueryOut> = idx.iter().map(|&i| want[i]).collect();
        assert_eq!(
            QueryKinds::of(&part),
            if spheres {
                QueryKinds::Spheres
            } else {
                QueryKinds::Mixed
            }
        );
        let got = b.query(&f, k, &part).unwrap_or_else(|e| panic!("{e}"));
        let d = compare_queries(&part, &part_want, &got.results);
        agree(
            b,
            &d,
            part.len(),
            &format!("{label}, one kind (spheres: {spheres})"),
        );
    }
    // A smaller batch after a larger one reuses the buffers: exactly its own results come back.
    let few = &queries[1000..1007];
    let small = b.query(&f, k, few).unwrap().results;
    assert_eq!(small.len(), few.len());
    let d = compare_queries(few, &want[1000..1007], &small);
    d.check(&GPU_VS_CPU)
        .unwrap_or_else(|e| panic!("{label}: small batch: {e}"));
    // The comparison can fail: the same batch with one sphere moved 3 voxels is caught.
    let mut moved = queries.clone();
    let i = (0..moved.len())
        .find(|&i| moved[i].kind == QUERY_SPHERE && want[i].hit == QUERY_HIT)
        .unwrap();
    moved[i].origin[1] += 3.0;
    let other = b.query(&f, k, &moved).unwrap();
    let d = compare_queries(&queries, &want, &other.results);
    assert!(d.check(&GPU_VS_CPU).is_ok() == (d.identical == queries.len()));
    assert!(
        d.identical < queries.len(),
        "{label}: a moved query went unnoticed"
    );
}

fn queries_equal_the_cpu_twin(b: &mut dyn GpuBackend) {
    let w = world();
    check_batch(b, &w, "one page", 0, Storage::Dense);
    // Sparse storage (a brick table): the SPARSE variant against the twin on the same layout.
    check_batch(b, &w, "sparse", 0, Storage::Sparse);
    check_batch(
        b,
        &w,
        "one page, no occupancy bits",
        FLAG_OCCUPANCY | FLAG_BRICKS,
        Storage::Dense,
    );
    // Several sample pages: the MULTI_PAGE variant's page switch.
    let words = terrain_core::resident::sample_words(&w.desc);
    b.set_max_page_words(Some(words * 5));
    check_batch(b, &w, "pages of 5 chunks", 0, Storage::Dense);
    b.set_max_page_words(None);
}

fn balls_never_tunnel(b: &mut dyn GpuBackend) {
    let (mut checked, mut contacts) = (0, 0);
    for seed in 0..3u64 {
        let mut world = edited_world(seed + 100, [3, 3], 16, 6);
        b.upload_world(&world).unwrap();
        let (c, h) =
            run_property_case(b, &mut world, seed + 100, 48, 18).unwrap_or_else(|e| panic!("{e}"));
        checked += c;
        contacts += h;
    }
    eprintln!(
        "balls_never_tunnel on {}: {checked} ball steps, {contacts} contacts",
        isoterra_tests::device_of(b)
    );
    assert!(
        checked >= 1000 && contacts > checked / 10,
        "{checked} steps, {contacts} contacts"
    );
}

on_gpu_backends!(queries_equal_the_cpu_twin, balls_never_tunnel);
