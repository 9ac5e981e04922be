//! Storage micro-benchmark: storage buffer vs 3D texture, in six addressing orders — the analogue of
//! the 2014 thesis' Table 6.1 ("Buffers vs 3D textures": a test kernel reading the 8 corners of every
//! voxel of one 129³-sample chunk). Kernel: `shaders/wgsl/fetch.wgsl` (twin of `shaders/cl/fetch.cl`).
//!
//! Data: one chunk of n³ voxels, (n+1)³ f32 samples, x fastest: sample (x, y, z) is
//! `samples[x + s * (y + s * z)]` with s = n + 1, bound either as `var<storage, read> array<f32>`
//! (`"buffer"`) or as an R32Float `texture_3d<f32>` read with `textureLoad` (`"texture"`).
//!
//! Orders ([`ORDERS`]): an order "abc" names the axes (i = x, j = y, k = z) as a loop nest, outermost
//! first. The invocation id drives them so: `gid.x` (fastest-varying, along the workgroup's row of
//! [`group_size`] invocations) → the last letter's axis, `gid.y` → the middle letter's, `gid.z`
//! → the first letter's. So "jki"/"kji" put x, the buffer's contiguous axis, on neighbouring
//! invocations, and "ijk"/"jik" put z there (stride s²). The axes are `override` constants
//! (`OUTER`, `MIDDLE`, `INNER`, with `N` and `GROUP`) fixed when each pipeline is created: no
//! run-time branch in the index math.
//!
//! Output: per voxel the sum of its 8 corner samples in the fixed order of [`cpu_sums`], written at
//! the invocation's linear index `gid.x + n * (gid.y + n * gid.z)` (contiguous in every order, so
//! the orders differ only in their reads); [`fetch_sums`] permutes it back to voxel order
//! `x + n * (y + n * z)`.
//!
//! Timing ([`fetch_bench`]): per variant one untimed warm-up dispatch, then `reps` dispatches, each
//! its own submission: `gpu_ms` from timestamp queries around the compute pass (when the backend has
//! `TIMESTAMP_QUERY`), `wall_ms` from submit to the device being idle (`poll` wait). Medians.

use std::num::NonZeroU64;
use std::time::Instant;

use terrain_core::backend::BackendError;

use crate::backend::{device_error, pop_scope, push_error_scopes, Timer, WgpuBackend};

/// `shaders/wgsl/fetch.wgsl`, embedded.
pub const FETCH_WGSL: &str = include_str!("../../../shaders/wgsl/fetch.wgsl");
/// Entry points: storage buffer, 3D texture.
pub const BUFFER_ENTRY: &str = "fetch_buffer";
pub const TEXTURE_ENTRY: &str = "fetch_texture";
use terrain_core::reference::fetch::{
    bench_variants, check_input, check_reps, sum_variants, FetchRunner, RawRun,
};
pub use terrain_core::reference::fetch::{
    cpu_sums, group_size, order_axes, voxel_of, FetchSums, FetchTiming, MAX_N, ORDERS,
};
/// The two storages, as [`FetchTiming::storage`] names them.
pub const STORAGES: [&str; 2] = ["buffer", "texture"];

/// What a fetch call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum FetchError {
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error("invalid fetch input: {0}")]
    Invalid(String),
}

/// The resources of one chunk: both storages, the output and the pipeline layouts.
struct Fetcher<'a> {
    device: &'a wgpu::Device,
    queue: &'a wgpu::Queue,
    n: u32,
    module: wgpu::ShaderModule,
    layouts: [wgpu::PipelineLayout; 2],
    groups: [wgpu::BindGroup; 2],
    output: wgpu::Buffer,
    readback: wgpu::Buffer,
    timer: Option<Timer>,
}

fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: NonZeroU64::new(4),
        },
        count: None,
    }
}

impl<'a> Fetcher<'a> {
    fn new(backend: &'a WgpuBackend, n: u32, samples: &[f32]) -> Result<Fetcher<'a>, FetchError> {
        check_input(n, samples).map_err(FetchError::Invalid)?;
        let s = n + 1;
        let count = (s as usize).pow(3);
        let limits = backend.limits();
        let bytes = count as u64 * 4;
        let max_binding = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        if bytes > max_binding || (n as u64).pow(3) * 4 > max_binding {
            return Err(FetchError::Invalid(format!(
                "n = {n}: {bytes} bytes of samples, more than a storage binding holds ({max_binding})"
            )));
        }
        if s > limits.max_texture_dimension_3d {
            return Err(FetchError::Invalid(format!(
                "n = {n}: 3D textures of this device are at most {} texels per axis",
                limits.max_texture_dimension_3d
            )));
        }
        if n > limits.max_compute_workgroups_per_dimension {
            return Err(FetchError::Invalid(format!(
                "n = {n}: more workgroups than {} per dimension",
                limits.max_compute_workgroups_per_dimension
            )));
        }
        let device = backend.device();
        let queue = backend.queue();
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("fetch.wgsl"),
            source: wgpu::ShaderSource::Wgsl(FETCH_WGSL.into()),
        });
        let out_entry = storage_entry(2, false);
        let buffer_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("fetch buffer"),
            entries: &[storage_entry(0, true), out_entry],
        });
        let texture_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("fetch texture"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D3,
                        multisampled: false,
                    },
                    count: None,
                },
                out_entry,
            ],
        });
        let pipeline_layout = |label, layout: &wgpu::BindGroupLayout| {
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &[Some(layout)],
                immediate_size: 0,
            })
        };
        let layouts = [
            pipeline_layout("fetch buffer", &buffer_layout),
            pipeline_layout("fetch texture", &texture_layout),
        ];
        let sample_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fetch samples"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        queue.write_buffer(&sample_buffer, 0, bytemuck::cast_slice(samples));
        let size = wgpu::Extent3d {
            width: s,
            height: s,
            depth_or_array_layers: s,
        };
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("fetch volume"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D3,
            format: wgpu::TextureFormat::R32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            bytemuck::cast_slice(samples),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(4 * s),
                rows_per_image: Some(s),
            },
            size,
        );
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        let out_bytes = (n as u64).pow(3) * 4;
        let output = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fetch sums"),
            size: out_bytes,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fetch sums readback"),
            size: out_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let groups = [
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("fetch buffer"),
                layout: &buffer_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: sample_buffer.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: output.as_entire_binding(),
                    },
                ],
            }),
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("fetch texture"),
                layout: &texture_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::TextureView(&view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: output.as_entire_binding(),
                    },
                ],
            }),
        ];
        let timer = backend
            .has_timestamps()
            .then(|| Timer::new(device, queue, "fetch"));
        pop_scope(scope, "creating the fetch resources")?;
        Ok(Fetcher {
            device,
            queue,
            n,
            module,
            layouts,
            groups,
            output,
            readback,
            timer,
        })
    }

    fn pipeline(&self, order: &str, storage: usize) -> Result<wgpu::ComputePipeline, FetchError> {
        let axes = order_axes(order)
            .ok_or_else(|| FetchError::Invalid(format!("unknown order `{order}`")))?;
        let constants = [
            ("N", self.n as f64),
            ("OUTER", axes[0] as f64),
            ("MIDDLE", axes[1] as f64),
            ("INNER", axes[2] as f64),
            ("GROUP", group_size(self.n) as f64),
        ];
        let label = format!("fetch {} {order}", STORAGES[storage]);
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&label),
                layout: Some(&self.layouts[storage]),
                module: &self.module,
                entry_point: Some([BUFFER_ENTRY, TEXTURE_ENTRY][storage]),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(BackendError::Build {
                kernel: label,
                log: e.to_string(),
            }
            .into());
        }
        Ok(pipeline)
    }

    fn wait(&self) -> Result<(), BackendError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| device_error(format!("waiting for the GPU: {e}")))
    }

    /// Maps `buffer` (after the submission that filled it) and returns its bytes.
    fn read(&self, buffer: &wgpu::Buffer, what: &str) -> Result<Vec<u8>, BackendError> {
        let (tx, rx) = std::sync::mpsc::channel();
        buffer.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        match rx.try_recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(device_error(format!("mapping {what}: {e}"))),
            Err(_) => return Err(device_error(format!("mapping {what}: no callback"))),
        }
        let bytes = buffer
            .get_mapped_range(..)
            .map_err(|e| device_error(format!("reading {what}: {e}")))?
            .to_vec();
        buffer.unmap();
        Ok(bytes)
    }

    /// One dispatch in its own submission: (kernel ms if timed, wall ms submit → idle).
    fn dispatch(
        &self,
        pipeline: &wgpu::ComputePipeline,
        storage: usize,
        timed: bool,
    ) -> Result<(Option<f64>, f64), BackendError> {
        let timer = self.timer.as_ref().filter(|_| timed);
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("fetch"),
            });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("fetch"),
                timestamp_writes: timer.map(|t| t.writes()),
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &self.groups[storage], &[]);
            pass.dispatch_workgroups(self.n.div_ceil(group_size(self.n)), self.n, self.n);
        }
        if let Some(t) = timer {
            t.resolve(&mut encoder);
        }
        let command = encoder.finish();
        let start = Instant::now();
        self.queue.submit([command]);
        self.wait()?;
        let wall_ms = start.elapsed().as_secs_f64() * 1e3;
        let gpu_ms = match timer {
            None => None,
            Some(t) => {
                let ticks: Vec<u64> =
                    bytemuck::pod_collect_to_vec(&self.read(&t.readback, "timestamps")?);
                t.ms(&ticks)
            }
        };
        Ok((gpu_ms, wall_ms))
    }

    /// Runs one variant (`reps` timed dispatches after a warm-up, or one dispatch when `reps` is 0)
    /// and returns the medians and the sums in voxel order.
    fn run_dispatches(
        &self,
        order: &'static str,
        storage: usize,
        reps: usize,
    ) -> Result<RawRun, FetchError> {
        let pipeline = self.pipeline(order, storage)?;
        let n = self.n as usize;
        let scopes = push_error_scopes(self.device);
        // Poisoned, so a sum the kernel never wrote cannot pass.
        self.queue.write_buffer(
            &self.output,
            0,
            bytemuck::cast_slice(&vec![u32::MAX; n * n * n]),
        );
        self.dispatch(&pipeline, storage, false)?;
        let mut gpu = Vec::with_capacity(reps);
        let mut wall = Vec::with_capacity(reps);
        for _ in 0..reps {
            let (g, w) = self.dispatch(&pipeline, storage, true)?;
            gpu.extend(g);
            wall.push(w);
        }
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("fetch readback"),
            });
        encoder.copy_buffer_to_buffer(&self.output, 0, &self.readback, 0, self.output.size());
        self.queue.submit([encoder.finish()]);
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&self.read(&self.readback, "sums")?);
        scopes.pop("fetch dispatch")?;
        Ok((gpu, wall, raw))
    }
}

/// The 12 variants (orders × {buffer, texture}, order-major) with their medians over `reps`
/// dispatches (`reps` ≥ 1) of the chunk `samples` ((n+1)³ values, x fastest).
pub fn fetch_bench(
    backend: &WgpuBackend,
    n: u32,
    samples: &[f32],
    reps: usize,
) -> Result<Vec<FetchTiming>, FetchError> {
    check_reps(reps).map_err(FetchError::Invalid)?;
    let f = Fetcher::new(backend, n, samples)?;
    bench_variants(&f, STORAGES, reps)
}

/// The per-voxel sums of the 12 variants (order-major, as [`fetch_bench`]), one dispatch each, for
/// comparison with [`cpu_sums`].
pub fn fetch_sums(
    backend: &WgpuBackend,
    n: u32,
    samples: &[f32],
) -> Result<Vec<FetchSums>, FetchError> {
    let f = Fetcher::new(backend, n, samples)?;
    sum_variants(&f, STORAGES)
}

impl FetchRunner for Fetcher<'_> {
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
