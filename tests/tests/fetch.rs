//! The storage micro-benchmark of both GPU backends (`shaders/wgsl/fetch.wgsl` through
//! `render_wgpu::fetch`, `shaders/cl/fetch.cl` through `render_ocl::fetch`), one body per property
//! expanded for wgpu and OpenCL: every one of the 12 variants (6 orders × {buffer, texture/image})
//! must return exactly `cpu_sums`, bit for bit, on small chunks (16³, 32³); a perturbed sample must
//! show up in exactly the 8 voxels around it. The n = 128 table is `--ignored`
//! (`cargo test -p isoterra-tests --test fetch -- --ignored --nocapture`). The CPU twin's own tests
//! (orders, `cpu_sums`) are in `terrain_core::reference::fetch`; each API's source checks stay in
//! `crates/render-wgpu/tests/fetch.rs` (naga) and `crates/render-ocl/tests/fetch.rs`.
//!
//! Without a device the tests print SKIPPED and pass, unless `ISOTERRA_REQUIRE_GPU=1`. An OpenCL
//! device without 3D images fails them with `FetchError::ImagesUnsupported` and the reason.

use isoterra_tests::{loud, on_gpu_backends};
use render_ocl::OclBackend;
use render_wgpu::WgpuBackend;
use terrain_core::backend::Backend;
use terrain_core::reference::fetch::{cpu_sums, FetchSums, FetchTiming, MAX_N, ORDERS};

/// A backend's fetch kernels as the bodies take them: `fetch_sums` and `fetch_bench` of its
/// `fetch` module (the same signatures in both), with its storage names.
trait Fetch {
    /// The two storages in row order (the module's `STORAGES`).
    fn storages(&self) -> [&'static str; 2];
    fn sums(&self, n: u32, samples: &[f32]) -> Result<Vec<FetchSums>, String>;
    fn bench(&self, n: u32, samples: &[f32], reps: usize) -> Result<Vec<FetchTiming>, String>;
    /// Why the second storage cannot hold an (n+1)³ chunk on this device, where the API can say so
    /// before a run (OpenCL: 3D image support and sizes).
    fn unsupported(&self, _n: u32) -> Option<String> {
        None
    }
    /// The API and device, for the table's title.
    fn describe(&self) -> String;
}

impl Fetch for WgpuBackend {
    fn storages(&self) -> [&'static str; 2] {
        render_wgpu::fetch::STORAGES
    }
    fn sums(&self, n: u32, samples: &[f32]) -> Result<Vec<FetchSums>, String> {
        render_wgpu::fetch::fetch_sums(self, n, samples).map_err(|e| e.to_string())
    }
    fn bench(&self, n: u32, samples: &[f32], reps: usize) -> Result<Vec<FetchTiming>, String> {
        render_wgpu::fetch::fetch_bench(self, n, samples, reps).map_err(|e| e.to_string())
    }
    fn describe(&self) -> String {
        let a = self.adapter_info();
        format!("wgpu on {} ({:?})", a.name, a.backend)
    }
}

impl Fetch for OclBackend {
    fn storages(&self) -> [&'static str; 2] {
        render_ocl::fetch::STORAGES
    }
    fn sums(&self, n: u32, samples: &[f32]) -> Result<Vec<FetchSums>, String> {
        render_ocl::fetch::fetch_sums(self, n, samples).map_err(|e| e.to_string())
    }
    fn bench(&self, n: u32, samples: &[f32], reps: usize) -> Result<Vec<FetchTiming>, String> {
        render_ocl::fetch::fetch_bench(self, n, samples, reps).map_err(|e| e.to_string())
    }
    fn unsupported(&self, n: u32) -> Option<String> {
        render_ocl::fetch::image_support(self, n)
            .err()
            .map(|why| format!("3D images unsupported: {why}"))
    }
    fn describe(&self) -> String {
        format!("ocl on {}", self.info().device)
    }
}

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

fn every_variant_matches_cpu(b: &mut dyn Fetch) {
    if let Some(why) = b.unsupported(32) {
        loud(&format!("{} fetch: {why}", b.describe()));
    }
    let storages = b.storages();
    for n in [16, 32] {
        let data = samples(n, n as u64);
        let want = cpu_sums(n, &data);
        let got = b.sums(n, &data).unwrap_or_else(|e| panic!("n = {n}: {e}"));
        assert_eq!(got.len(), 12);
        for (k, g) in got.iter().enumerate() {
            assert_eq!(
                (g.order, g.storage),
                (ORDERS[k / 2], storages[k % 2]),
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

fn perturbed_sample_changes_its_eight_voxels(b: &mut dyn Fetch) {
    let n = 16u32;
    let s = (n + 1) as usize;
    let data = samples(n, 7);
    let want = cpu_sums(n, &data);
    let (x, y, z) = (5usize, 6usize, 7usize);
    let mut perturbed = data.clone();
    perturbed[x + s * (y + s * z)] += 1.0;
    let got = b.sums(n, &perturbed).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(got.len(), 12);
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

/// Refused before any device memory is made: n out of range, a sample short, no timed run.
fn bad_input_is_refused(b: &mut dyn Fetch) {
    let data = samples(4, 1);
    assert!(b.sums(4, &data).is_ok());
    for (n, len, what) in [
        (0, 1, "n = 0"),
        (4, data.len() - 1, "a sample short"),
        (MAX_N + 1, data.len(), "n above MAX_N"),
    ] {
        let e = b.sums(n, &data[..len]).err();
        assert!(e.is_some(), "{what}: accepted");
        eprintln!("{what}: {}", e.unwrap_or_default());
    }
    assert!(b.bench(4, &data, 0).is_err(), "reps = 0: accepted");
}

/// The Table 6.1 analogue at the thesis' size (129³ samples); prints the 12 rows.
fn fetch_table_n128(b: &mut dyn Fetch) {
    let n = 128;
    let data = samples(n, 1);
    let reps = std::env::var("ISOTERRA_FETCH_REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(5);
    let rows = b.bench(n, &data, reps).unwrap_or_else(|e| panic!("{e}"));
    let want: f64 = cpu_sums(n, &data).iter().map(|&v| v as f64).sum();
    println!("{} fetch table, n = {n}, reps = {reps}", b.describe());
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

on_gpu_backends!(
    every_variant_matches_cpu,
    perturbed_sample_changes_its_eight_voxels,
    bad_input_is_refused,
    #[ignore = "timing table; run with --ignored --nocapture"]
    fetch_table_n128,
);
