//! Storage micro-benchmark: `__global const float*` buffer vs `image3d_t`, in six addressing orders —
//! the analogue of the 2014 thesis' Table 6.1 ("Buffers vs 3D textures": a test kernel reading the
//! 8 corners of every voxel of one 129³-sample chunk). Kernel: `shaders/cl/fetch.cl` (twin of
//! `shaders/wgsl/fetch.wgsl`), a standalone program built per call with `-D FETCH_N=<n>`.
//!
//! Data: one chunk of n³ voxels, (n+1)³ f32 samples, x fastest: sample (x, y, z) is
//! `samples[x + s * (y + s * z)]` with s = n + 1, passed either as a buffer (`"buffer"`) or as a
//! CL_R / CL_FLOAT 3D image read with `read_imagef` and a `CLK_NORMALIZED_COORDS_FALSE |
//! CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST` sampler (`"image"`). Images need
//! `CL_DEVICE_IMAGE_SUPPORT` and the CL_R / CL_FLOAT 3D format ([`image_support`]); without them
//! [`fetch_bench`] and [`fetch_sums`] fail with [`FetchError::ImagesUnsupported`].
//!
//! Orders ([`ORDERS`]): an order "abc" names the axes (i = x, j = y, k = z) as a loop nest, outermost
//! first. The work-item id drives them so: `get_global_id(0)` (fastest-varying, along a work-group
//! row of [`group_size`] items) → the last letter's axis, `get_global_id(1)` → the middle letter's,
//! `get_global_id(2)` → the first letter's. So "jki"/"kji" put x, the buffer's contiguous axis, on
//! neighbouring work-items, and "ijk"/"jik" put z there (stride s²). Each order is its own pair of
//! kernels (`fetch_buffer_<order>`, `fetch_image_<order>`) with the axes as literal constants.
//!
//! Output: per voxel the sum of its 8 corner samples in the fixed order of [`cpu_sums`] (no
//! contraction: `FP_CONTRACT OFF`, no fast-math options), written at the work-item's linear index
//! `g0 + n * (g1 + n * g2)` (contiguous in every order, so the orders differ only in their reads);
//! [`fetch_sums`] permutes it back to voxel order `x + n * (y + n * z)`.
//!
//! Timing ([`fetch_bench`]): per variant one untimed warm-up run, then `reps` runs, each enqueued and
//! waited for (`clFinish`) alone: `gpu_ms` is the kernel event's profiling interval (start → end),
//! `wall_ms` enqueue → finish. Medians.

use std::time::Instant;

use ocl::core::{DeviceInfo, DeviceInfoResult};
use ocl::enums::{ImageChannelDataType, ImageChannelOrder, MemObjectType};
use ocl::flags::MemFlags;
use ocl::{Buffer, Event, Image, Kernel, Program, Queue};

use terrain_core::backend::BackendError;

use crate::backend::OclBackend;
use crate::compute::{dev, event_ms};

/// `shaders/cl/fetch.cl`, embedded.
pub const FETCH_CL: &str = include_str!("../../../shaders/cl/fetch.cl");
use terrain_core::reference::fetch::{
    bench_variants, check_input, check_reps, sum_variants, FetchRunner, RawRun,
};
pub use terrain_core::reference::fetch::{
    cpu_sums, group_size, order_axes, voxel_of, FetchSums, FetchTiming, MAX_N, ORDERS,
};
/// The two storages, as [`FetchTiming::storage`] names them.
pub const STORAGES: [&str; 2] = ["buffer", "image"];

/// What a fetch call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum FetchError {
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error("invalid fetch input: {0}")]
    Invalid(String),
    #[error("the OpenCL device has no usable 3D images: {0}")]
    ImagesUnsupported(String),
}

/// `Ok` when the device can hold an (n+1)³ CL_R / CL_FLOAT 3D image, else why not.
pub fn image_support(backend: &OclBackend, n: u32) -> Result<(), String> {
    let device = backend.device();
    match device.info(DeviceInfo::ImageSupport) {
        Ok(DeviceInfoResult::ImageSupport(true)) => {}
        Ok(DeviceInfoResult::ImageSupport(false)) => {
            return Err("CL_DEVICE_IMAGE_SUPPORT is false".into())
        }
        Ok(other) => return Err(format!("CL_DEVICE_IMAGE_SUPPORT: unexpected {other:?}")),
        Err(e) => return Err(format!("CL_DEVICE_IMAGE_SUPPORT: {e}")),
    }
    let s = n as usize + 1;
    for (info, name) in [
        (DeviceInfo::Image3dMaxWidth, "width"),
        (DeviceInfo::Image3dMaxHeight, "height"),
        (DeviceInfo::Image3dMaxDepth, "depth"),
    ] {
        let max = match device.info(info) {
            Ok(DeviceInfoResult::Image3dMaxWidth(m))
            | Ok(DeviceInfoResult::Image3dMaxHeight(m))
            | Ok(DeviceInfoResult::Image3dMaxDepth(m)) => m,
            Ok(other) => return Err(format!("3D image max {name}: unexpected {other:?}")),
            Err(e) => return Err(format!("3D image max {name}: {e}")),
        };
        if s > max {
            return Err(format!(
                "3D images are at most {max} pixels of {name}, {s} needed"
            ));
        }
    }
    let formats = Image::<f32>::supported_formats(
        backend.context(),
        MemFlags::new().read_only(),
        MemObjectType::Image3d,
    )
    .map_err(|e| format!("clGetSupportedImageFormats: {e}"))?;
    let found = formats.iter().flatten().any(|f| {
        f.channel_order == ImageChannelOrder::R
            && f.channel_data_type == ImageChannelDataType::Float
    });
    if !found {
        return Err("CL_R / CL_FLOAT is not a supported read-only 3D image format".into());
    }
    Ok(())
}

/// The program and memory objects of one chunk.
struct Fetcher {
    n: u32,
    queue: Queue,
    program: Program,
    samples: Buffer<f32>,
    image: Image<f32>,
    output: Buffer<f32>,
}

impl Fetcher {
    fn new(backend: &OclBackend, n: u32, samples: &[f32]) -> Result<Fetcher, FetchError> {
        check_input(n, samples).map_err(FetchError::Invalid)?;
        let s = n as usize + 1;
        if s * s * s > backend.max_page_words() {
            return Err(FetchError::Invalid(format!(
                "n = {n}: more samples than this device allocates at once"
            )));
        }
        image_support(backend, n).map_err(FetchError::ImagesUnsupported)?;
        let options = format!(
            "{} -D FETCH_N={n}u -D FETCH_IMAGES=1",
            backend.base_build_options()
        );
        let program = backend.build_program("fetch", FETCH_CL, &options)?;
        let queue = backend.queue().clone();
        let buffer = Buffer::<f32>::builder()
            .queue(queue.clone())
            .flags(MemFlags::new().read_only())
            .len(samples.len())
            .copy_host_slice(samples)
            .build()
            .map_err(|e| dev("allocating the sample buffer", e))?;
        let image = Image::<f32>::builder()
            .channel_order(ImageChannelOrder::R)
            .channel_data_type(ImageChannelDataType::Float)
            .image_type(MemObjectType::Image3d)
            .dims((s, s, s))
            .flags(MemFlags::new().read_only())
            .copy_host_slice(samples)
            .queue(queue.clone())
            .build()
            .map_err(|e| dev("creating the 3D sample image", e))?;
        let output = Buffer::<f32>::builder()
            .queue(queue.clone())
            .flags(MemFlags::new().write_only())
            .len((n as usize).pow(3))
            .build()
            .map_err(|e| dev("allocating the sums", e))?;
        Ok(Fetcher {
            n,
            queue,
            program,
            samples: buffer,
            image,
            output,
        })
    }

    fn kernel(&self, order: &str, storage: usize) -> Result<Kernel, FetchError> {
        let name = format!("fetch_{}_{order}", STORAGES[storage]);
        let mut b = Kernel::builder();
        b.program(&self.program)
            .name(&name)
            .queue(self.queue.clone());
        if storage == 0 {
            b.arg(&self.samples);
        } else {
            b.arg(&self.image);
        }
        b.arg(&self.output);
        b.build()
            .map_err(|e| dev(&format!("creating kernel {name}"), e).into())
    }

    /// One enqueue, waited for: (kernel ms, wall ms enqueue → finish).
    fn dispatch(&self, kernel: &Kernel) -> Result<(Option<f64>, f64), BackendError> {
        let g = group_size(self.n) as usize;
        let n = self.n as usize;
        let mut event = Event::empty();
        let cmd = kernel
            .cmd()
            .global_work_size([n.next_multiple_of(g), n, n])
            .local_work_size([g, 1, 1])
            .enew(&mut event);
        let start = Instant::now();
        // SAFETY: the arguments are the live sample buffer ((n+1)³ floats) or the (n+1)³ image, and
        // the n³-float output; the kernel reads corners of voxels < n per axis and writes ids < n³
        // (dimension 0 is bounds-checked).
        unsafe { cmd.enq() }.map_err(|e| dev("enqueueing the fetch kernel", e))?;
        self.queue
            .finish()
            .map_err(|e| dev("waiting for the fetch kernel", e))?;
        let wall_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok((event_ms(&event), wall_ms))
    }

    /// One variant: `reps` timed runs after a warm-up (or one run when `reps` is 0); medians and the
    /// sums in voxel order.
    fn run_dispatches(
        &self,
        order: &'static str,
        storage: usize,
        reps: usize,
    ) -> Result<RawRun, FetchError> {
        // The order is checked before anything is dispatched (`run_variant` relies on it).
        order_axes(order).ok_or_else(|| FetchError::Invalid(format!("unknown order `{order}`")))?;
        let kernel = self.kernel(order, storage)?;
        // Poisoned, so a sum the kernel never wrote cannot pass.
        self.output
            .cmd()
            .fill(f32::from_bits(u32::MAX), None)
            .enq()
            .map_err(|e| dev("poisoning the sums", e))?;
        self.dispatch(&kernel)?;
        let mut gpu = Vec::with_capacity(reps);
        let mut wall = Vec::with_capacity(reps);
        for _ in 0..reps {
            let (g, w) = self.dispatch(&kernel)?;
            gpu.extend(g);
            wall.push(w);
        }
        let n = self.n as usize;
        let mut raw = vec![0f32; n * n * n];
        self.output
            .read(&mut raw)
            .enq()
            .map_err(|e| dev("reading back the sums", e))?;
        Ok((gpu, wall, raw))
    }
}

/// The 12 variants (orders × {buffer, image}, order-major) with their medians over `reps` runs
/// (`reps` ≥ 1) of the chunk `samples` ((n+1)³ values, x fastest).
pub fn fetch_bench(
    backend: &OclBackend,
    n: u32,
    samples: &[f32],
    reps: usize,
) -> Result<Vec<FetchTiming>, FetchError> {
    check_reps(reps).map_err(FetchError::Invalid)?;
    let f = Fetcher::new(backend, n, samples)?;
    bench_variants(&f, STORAGES, reps)
}

/// The per-voxel sums of the 12 variants (order-major, as [`fetch_bench`]), one run each, for
/// comparison with [`cpu_sums`].
pub fn fetch_sums(
    backend: &OclBackend,
    n: u32,
    samples: &[f32],
) -> Result<Vec<FetchSums>, FetchError> {
    let f = Fetcher::new(backend, n, samples)?;
    sum_variants(&f, STORAGES)
}

impl FetchRunner for Fetcher {
    type Error = FetchError;
    fn edge(&self) -> u32 {
        self.n
    }
    fn run_raw(
        &self,
        order: &'static str,
        storage: usize,
        reps: usize,
    ) -> Result<RawRun, FetchError> {
        self.run_dispatches(order, storage, reps)
    }
}
