//! The storage micro-benchmark (`shaders/cl/fetch.cl`, `render_ocl::fetch`): every one of the 12
//! variants (6 orders × {buffer, image}) must return exactly `cpu_sums`, bit for bit, on small chunks
//! (16³, 32³); a perturbed sample must show up in exactly the 8 voxels around it. The n = 128 table
//! is `--ignored` (`cargo test -p render-ocl --test fetch -- --ignored --nocapture`).
//!
//! Without a device the device tests print SKIPPED and pass, unless `ISOTERRA_REQUIRE_GPU=1`. A
//! device without 3D images fails them with `FetchError::ImagesUnsupported` and the reason.

mod common;

use render_ocl::fetch::{
    cpu_sums, fetch_bench, fetch_sums, image_support, order_axes, voxel_of, FetchSums, FETCH_CL,
    ORDERS, STORAGES,
};

/// (n+1)³ hashed samples: random sign and mantissa, exponents 2^-20..2^3, so no partial sum is
/// subnormal (every value is a multiple of 2^-43) and a wrong addition order changes the bits.
fn samples(n: u32, seed: u64) -> Vec<f32> {
    let count = (n as usize + 1).pow(3);
    (0..count as u64)
        .map(|i| {
            let mut h = (i ^ seed.rotate_left(17)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            h ^= h >> 31;
            h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            h ^= h >> 29;
            let mantissa = (h & 0x7F_FFFF) as u32;
            let exponent = 127 - 20 + ((h >> 23) % 24) as u32;
            let sign = ((h >> 40) & 1) as u32;
            f32::from_bits(sign << 31 | exponent << 23 | mantissa)
        })
        .collect()
}

/// Voxels whose device sum differs (in bits) from `want`, with the first one.
fn mismatches(got: &FetchSums, want: &[f32]) -> (usize, Option<(usize, f32, f32)>) {
    assert_eq!(got.sums.len(), want.len(), "{} {}", got.order, got.storage);
    let mut count = 0;
    let mut first = None;
    for (i, (g, w)) in got.sums.iter().zip(want).enumerate() {
        if g.to_bits() != w.to_bits() {
            count += 1;
            first.get_or_insert((i, *g, *w));
        }
    }
    (count, first)
}

#[test]
fn source_has_a_kernel_pair_per_order() {
    assert!(FETCH_CL.contains("#pragma OPENCL FP_CONTRACT OFF"));
    assert!(FETCH_CL
        .contains("CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST"));
    for order in ORDERS {
        let [o, m, i] = order_axes(order).unwrap();
        let line = format!("FETCH_ORDER({order}, {o}, {m}, {i})");
        assert!(FETCH_CL.contains(&line), "fetch.cl lacks `{line}`");
    }
}

#[test]
fn orders_map_ids_to_axes() {
    // The letters are the loop nest, outermost first: get_global_id(0) drives the last letter's axis.
    assert_eq!(order_axes("ijk"), Some([0, 1, 2]));
    assert_eq!(order_axes("kji"), Some([2, 1, 0]));
    assert_eq!(voxel_of([2, 1, 0], [5, 6, 7]), [5, 6, 7]); // kji: id 0 -> x
    assert_eq!(voxel_of([0, 1, 2], [5, 6, 7]), [7, 6, 5]); // ijk: id 0 -> z
    assert_eq!(voxel_of([1, 2, 0], [5, 6, 7]), [5, 7, 6]); // jki: id 0 -> x, id 1 -> z
    assert_eq!(order_axes("kki"), None);
    for order in ORDERS {
        let axes = order_axes(order).unwrap();
        let mut seen = [false; 64];
        for g in 0..64u32 {
            let [x, y, z] = voxel_of(axes, [g % 4, (g / 4) % 4, g / 16]);
            let v = (x + 4 * (y + 4 * z)) as usize;
            assert!(!seen[v], "{order} maps two ids to voxel {v}");
            seen[v] = true;
        }
    }
}

#[test]
fn cpu_sums_adds_left_to_right() {
    // Left to right: (1 + 1e8) rounds to 1e8, minus 1e8 is 0. Any other grouping keeps the 1.
    let mut s = [0.0f32; 8];
    s[0] = 1.0; // (0,0,0)
    s[1] = 1.0e8; // (1,0,0)
    s[2] = -1.0e8; // (0,1,0)
    assert_eq!(cpu_sums(1, &s), [0.0]);
}

#[test]
fn every_variant_matches_cpu() {
    let Some(b) = common::backend("every_variant_matches_cpu") else {
        return;
    };
    if let Err(why) = image_support(&b, 32) {
        common::loud(&format!("render-ocl fetch: 3D images unsupported: {why}"));
    }
    for n in [16, 32] {
        let data = samples(n, n as u64);
        let want = cpu_sums(n, &data);
        let got = fetch_sums(&b, n, &data).unwrap_or_else(|e| panic!("n = {n}: {e}"));
        assert_eq!(got.len(), 12);
        for (k, g) in got.iter().enumerate() {
            assert_eq!(
                (g.order, g.storage),
                (ORDERS[k / 2], STORAGES[k % 2]),
                "row order"
            );
            let (count, first) = mismatches(g, &want);
            assert_eq!(
                count, 0,
                "n = {n}, {} {}: {count} voxels differ, first (voxel, device, cpu) {first:?}",
                g.order, g.storage
            );
        }
    }
}

#[test]
fn perturbed_sample_changes_its_eight_voxels() {
    let Some(b) = common::backend("perturbed_sample_changes_its_eight_voxels") else {
        return;
    };
    let n = 16u32;
    let s = (n + 1) as usize;
    let data = samples(n, 7);
    let want = cpu_sums(n, &data);
    let (x, y, z) = (5usize, 6usize, 7usize);
    let mut perturbed = data.clone();
    perturbed[x + s * (y + s * z)] += 1.0;
    let got = fetch_sums(&b, n, &perturbed).unwrap_or_else(|e| panic!("{e}"));
    let n = n as usize;
    let mut expected: Vec<usize> = (0..8)
        .map(|c| {
            let (dx, dy, dz) = (c & 1, (c >> 1) & 1, c >> 2);
            (x - dx) + n * ((y - dy) + n * (z - dz))
        })
        .collect();
    expected.sort_unstable();
    for g in &got {
        let differ: Vec<usize> = (0..want.len())
            .filter(|&i| g.sums[i].to_bits() != want[i].to_bits())
            .collect();
        assert_eq!(
            differ, expected,
            "{} {}: the perturbed sample must change exactly the 8 voxels around it",
            g.order, g.storage
        );
    }
}

/// The Table 6.1 analogue at the thesis' size (129³ samples); prints the 12 rows.
#[test]
#[ignore = "timing table; run with --ignored --nocapture"]
fn fetch_table_n128() {
    let Some(b) = common::backend("fetch_table_n128") else {
        return;
    };
    let n = 128;
    let data = samples(n, 1);
    let reps = std::env::var("ISOTERRA_FETCH_REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(5);
    let rows = fetch_bench(&b, n, &data, reps).unwrap_or_else(|e| panic!("{e}"));
    let want: f64 = cpu_sums(n, &data).iter().map(|&v| v as f64).sum();
    println!("ocl fetch table, n = {n}, reps = {reps}");
    println!("order  storage   gpu_ms   wall_ms   checksum");
    for r in &rows {
        let gpu = r
            .gpu_ms_median
            .map_or_else(|| "-".to_string(), |g| format!("{g:.3}"));
        println!(
            "{:<6} {:<8} {gpu:>8} {:>9.3}   {:.6e}",
            r.order, r.storage, r.wall_ms_median, r.checksum
        );
        assert_eq!(r.checksum, want, "{} {}", r.order, r.storage);
    }
}
