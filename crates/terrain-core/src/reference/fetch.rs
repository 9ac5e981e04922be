//! CPU twin of the Table 6.1 fetch kernels (`shaders/wgsl/fetch.wgsl`, `shaders/cl/fetch.cl`): the
//! addressing orders, the mapping of invocations to voxels, and the per-voxel sums the kernels
//! must reproduce bit for bit. Both backends' `fetch` modules re-export these.

/// The six addressing orders, in the thesis' row order.
pub const ORDERS: [&str; 6] = ["ijk", "ikj", "jik", "jki", "kij", "kji"];

/// Largest n (voxels per edge) the fetch kernels of either backend accept (the (n+1)³ texture fits
/// the 3D textures of 2048 that every wgpu device has).
pub const MAX_N: u32 = 1024;

/// `Err` (why) unless `n` is in `1..=MAX_N` and `samples` holds the (n+1)³ values of one chunk: the
/// input checks of both backends' fetch runners, before any device memory is made.
pub fn check_input(n: u32, samples: &[f32]) -> Result<(), String> {
    if !(1..=MAX_N).contains(&n) {
        return Err(format!("n = {n}, not in 1..={MAX_N}"));
    }
    let count = (n as usize + 1).pow(3);
    if samples.len() != count {
        return Err(format!(
            "{} samples, n = {n} needs (n+1)^3 = {count}",
            samples.len()
        ));
    }
    Ok(())
}

/// `Err` (why) unless the bench times at least one run per variant (its medians need one).
pub fn check_reps(reps: usize) -> Result<(), String> {
    if reps == 0 {
        return Err("reps must be at least 1".into());
    }
    Ok(())
}

/// One row of the table.
#[derive(Clone, Debug, PartialEq)]
pub struct FetchTiming {
    /// One of [`ORDERS`].
    pub order: &'static str,
    /// `"buffer"`, or `"texture"` (wgpu) / `"image"` (OpenCL).
    pub storage: &'static str,
    /// Median kernel time (timestamp queries / event profiling), `None` where the device has no timer.
    pub gpu_ms_median: Option<f64>,
    /// Median time from submit to idle device.
    pub wall_ms_median: f64,
    /// Sum (f64, voxel order) of the per-voxel sums: the same in all 12 rows when they are right.
    pub checksum: f64,
}

/// The per-voxel sums of one variant, in voxel order `x + n * (y + n * z)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FetchSums {
    pub order: &'static str,
    pub storage: &'static str,
    pub sums: Vec<f32>,
}

/// (outer, middle, inner) axis numbers (0 = x, 1 = y, 2 = z) of an order such as `"kji"`.
pub fn order_axes(order: &str) -> Option<[u32; 3]> {
    let b = order.as_bytes();
    if b.len() != 3 {
        return None;
    }
    let mut axes = [0u32; 3];
    for (a, c) in axes.iter_mut().zip(b) {
        *a = match c {
            b'i' => 0,
            b'j' => 1,
            b'k' => 2,
            _ => return None,
        };
    }
    let mut seen = [false; 3];
    for &a in &axes {
        seen[a as usize] = true;
    }
    seen.iter().all(|&s| s).then_some(axes)
}

/// Invocations per workgroup along `gid.x`: 64, or n when smaller.
pub fn group_size(n: u32) -> u32 {
    n.clamp(1, 64)
}

/// The voxel `[x, y, z]` of invocation `gid` under `axes` (see [`order_axes`]).
pub fn voxel_of(axes: [u32; 3], gid: [u32; 3]) -> [u32; 3] {
    let mut p = [0u32; 3];
    p[axes[2] as usize] = gid[0];
    p[axes[1] as usize] = gid[1];
    p[axes[0] as usize] = gid[2];
    p
}

/// The kernels' computation on the CPU, in voxel order: with `c(a, b, c) = sample(x + a, y + b, z + c)`,
/// `((((((c(0,0,0) + c(1,0,0)) + c(0,1,0)) + c(1,1,0)) + c(0,0,1)) + c(1,0,1)) + c(0,1,1)) + c(1,1,1)`.
/// `samples` must hold (n+1)³ values.
pub fn cpu_sums(n: u32, samples: &[f32]) -> Vec<f32> {
    let n = n as usize;
    let s = n + 1;
    assert_eq!(samples.len(), s * s * s, "cpu_sums: (n+1)^3 samples");
    let at = |x: usize, y: usize, z: usize| samples[x + s * (y + s * z)];
    let mut out = Vec::with_capacity(n * n * n);
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let mut t = at(x, y, z);
                t += at(x + 1, y, z);
                t += at(x, y + 1, z);
                t += at(x + 1, y + 1, z);
                t += at(x, y, z + 1);
                t += at(x + 1, y, z + 1);
                t += at(x, y + 1, z + 1);
                t += at(x + 1, y + 1, z + 1);
                out.push(t);
            }
        }
    }
    out
}

/// A device's fetch kernels (the part its API forces); the bench and the sums around them are
/// written once ([`bench_variants`], [`sum_variants`]).
/// Kernel ms and wall ms of each timed dispatch, and the raw sums in dispatch order.
pub type RawRun = (Vec<f64>, Vec<f64>, Vec<f32>);

pub trait FetchRunner {
    type Error;
    /// Voxels per edge of the chunk the runner holds.
    fn edge(&self) -> u32;
    /// Dispatches variant `(order, storage)` once untimed, then `reps` times timed, and reads the
    /// sums back: kernel ms of the timed dispatches (where the device times them), their wall ms,
    /// and the raw sums in dispatch order (invocation `g` at `g0 + n (g1 + n g2)`).
    fn run_raw(
        &self,
        order: &'static str,
        storage: usize,
        reps: usize,
    ) -> Result<RawRun, Self::Error>;
}

/// One variant: the medians over `reps` dispatches (`None` / 0 when `reps` is 0 or the device did
/// not time them all) and the sums in voxel order.
pub fn run_variant<R: FetchRunner + ?Sized>(
    r: &R,
    order: &'static str,
    storage: usize,
    reps: usize,
) -> Result<(Option<f64>, f64, Vec<f32>), R::Error> {
    let (mut gpu, mut wall, raw) = r.run_raw(order, storage, reps)?;
    let n = r.edge();
    let axes = order_axes(order).expect("the runner checked the order");
    let nu = n as usize;
    let mut sums = vec![0f32; nu * nu * nu];
    for g2 in 0..n {
        for g1 in 0..n {
            for g0 in 0..n {
                let [x, y, z] = voxel_of(axes, [g0, g1, g2]).map(|c| c as usize);
                let o = g0 as usize + nu * (g1 as usize + nu * g2 as usize);
                sums[x + nu * (y + nu * z)] = raw[o];
            }
        }
    }
    let gpu_ms = (reps > 0 && gpu.len() == reps).then(|| crate::stats::median(&mut gpu));
    let wall_ms = if reps > 0 {
        crate::stats::median(&mut wall)
    } else {
        0.0
    };
    Ok((gpu_ms, wall_ms, sums))
}

/// The 12 variants (orders × `storages`, order-major) with their medians over `reps` dispatches.
pub fn bench_variants<R: FetchRunner + ?Sized>(
    r: &R,
    storages: [&'static str; 2],
    reps: usize,
) -> Result<Vec<FetchTiming>, R::Error> {
    let mut rows = Vec::with_capacity(12);
    for order in ORDERS {
        for (storage, name) in storages.into_iter().enumerate() {
            let (gpu_ms_median, wall_ms_median, sums) = run_variant(r, order, storage, reps)?;
            rows.push(FetchTiming {
                order,
                storage: name,
                gpu_ms_median,
                wall_ms_median,
                checksum: sums.iter().map(|&v| v as f64).sum(),
            });
        }
    }
    Ok(rows)
}

/// The per-voxel sums of the 12 variants (order-major), one dispatch each.
pub fn sum_variants<R: FetchRunner + ?Sized>(
    r: &R,
    storages: [&'static str; 2],
) -> Result<Vec<FetchSums>, R::Error> {
    let mut out = Vec::with_capacity(12);
    for order in ORDERS {
        for (storage, name) in storages.into_iter().enumerate() {
            let (_, _, sums) = run_variant(r, order, storage, 0)?;
            out.push(FetchSums {
                order,
                storage: name,
                sums,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_map_ids_to_axes() {
        // The letters are the loop nest, outermost first: invocation id 0 (WGSL `gid.x`, OpenCL
        // `get_global_id(0)`) drives the last letter's axis.
        assert_eq!(order_axes("ijk"), Some([0, 1, 2]));
        assert_eq!(order_axes("kji"), Some([2, 1, 0]));
        assert_eq!(voxel_of([2, 1, 0], [5, 6, 7]), [5, 6, 7]); // kji: id 0 -> x
        assert_eq!(voxel_of([0, 1, 2], [5, 6, 7]), [7, 6, 5]); // ijk: id 0 -> z
        assert_eq!(voxel_of([1, 2, 0], [5, 6, 7]), [5, 7, 6]); // jki: id 0 -> x, id 1 -> z
        assert_eq!(order_axes("iij"), None);
        assert_eq!(order_axes("kki"), None);
        assert_eq!(order_axes("ij"), None);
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
    fn input_checks() {
        assert_eq!(check_input(1, &[0.0; 8]), Ok(()));
        assert!(check_input(0, &[0.0; 1]).is_err());
        assert!(check_input(1, &[0.0; 7]).is_err());
        assert!(check_input(MAX_N + 1, &[0.0; 8]).is_err());
        assert_eq!(check_reps(1), Ok(()));
        assert!(check_reps(0).is_err());
    }

    #[test]
    fn cpu_sums_adds_left_to_right() {
        // n = 1: one voxel; corners in the order (0,0,0), (1,0,0), (0,1,0), (1,1,0), (0,0,1), ...
        // Left to right: (1 + 1e8) rounds to 1e8, minus 1e8 is 0. Any other grouping keeps the 1.
        let mut s = [0.0f32; 8];
        s[0] = 1.0; // (0,0,0)
        s[1] = 1.0e8; // (1,0,0)
        s[2] = -1.0e8; // (0,1,0)
        assert_eq!(cpu_sums(1, &s), [0.0]);
        s[0] = 0.0;
        s[7] = 0.5; // (1,1,1)
        assert_eq!(cpu_sums(1, &s), [0.5]);
    }
}
