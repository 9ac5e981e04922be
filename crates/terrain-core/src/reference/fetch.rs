//! CPU twin of the Table 6.1 fetch kernels (`shaders/wgsl/fetch.wgsl`, `shaders/cl/fetch.cl`): the
//! addressing orders, the mapping of invocations to voxels, and the per-voxel sums the kernels
//! must reproduce bit for bit. Both backends' `fetch` modules re-export these.

/// The six addressing orders, in the thesis' row order.
pub const ORDERS: [&str; 6] = ["ijk", "ikj", "jik", "jki", "kij", "kji"];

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
