//! GPU compute kernels beside the renderer: chunk generation (`shaders/wgsl/generate.wgsl`, twin of
//! `terrain_core::reference::generate` and of the sample packing of `terrain_core::world`) and the
//! brush (`shaders/wgsl/brush.wgsl`, twin of `terrain_core::reference::brush`).
//!
//! Design: [`GpuCompute`] shares the renderer's device and queue ([`GpuCompute::new`] takes a
//! [`WgpuBackend`]) and owns its own two pipelines, bind group layouts and timestamp queries; the
//! render path is untouched. Buffers are made per call (these are one-shot jobs: generating a world,
//! applying a stroke). GPU time comes from timestamp queries around the compute pass when the device
//! has `TIMESTAMP_QUERY` (else `gpu_ms` is `None`).
//!
//! Contract: [`GpuCompute::generate_chunks`] returns exactly the chunks `world::generate_chunk`
//! returns, and [`GpuCompute::brush`] exactly the samples `reference::brush::run_brush` returns, bit for
//! bit: the kernels use the same float operations in the same order, keep every product that feeds a
//! sum out of FMA contraction (`exact()` in the WGSL, see the files' headers), and build constants from
//! their f32 bit patterns. Every wgpu error inside a call is caught with an error scope and returned.

use std::num::NonZeroU64;

use terrain_core::backend::BackendError;
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::BrushUniform;
use terrain_core::world::{WorldDesc, WorldError};

use crate::backend::{device_error, pop_scope, push_error_scopes, Timer, WgpuBackend};
use crate::spirv::ShaderFactory;

/// `shaders/wgsl/generate.wgsl`, embedded.
pub const GENERATE_WGSL: &str = include_str!("../../../shaders/wgsl/generate.wgsl");
/// `shaders/wgsl/edit.wgsl`, embedded (composed after the generator: [`edit_source`]).
pub const EDIT_WGSL: &str = include_str!("../../../shaders/wgsl/edit.wgsl");

/// The generator module: the generated header, then `generate_wgsl` (normally [`GENERATE_WGSL`]).
pub fn generate_source(generate_wgsl: &str) -> String {
    format!("{}\n{generate_wgsl}", crate::shaders::SHARED_WGSL)
}

/// The resident-edit module: the generator module (for its packing and contraction barrier),
/// then `edit.wgsl`.
pub fn edit_source() -> String {
    format!("{}\n{EDIT_WGSL}", generate_source(GENERATE_WGSL))
}

/// `shaders/wgsl/brush.wgsl`, embedded.
pub const BRUSH_WGSL: &str = include_str!("../../../shaders/wgsl/brush.wgsl");

/// The brush module: the generated header (`BrushUniform`, `BRUSH_*`), then `brush_wgsl` (normally
/// [`BRUSH_WGSL`]).
pub fn brush_source(brush_wgsl: &str) -> String {
    format!("{}\n{brush_wgsl}", crate::shaders::SHARED_WGSL)
}

/// Entry points.
pub const GENERATE_ENTRY: &str = "generate_chunk";
pub const BRUSH_ENTRY: &str = "brush";
/// Workgroup sizes of `generate_chunk` (one invocation per packed word) and of `brush` (per axis),
/// shared with the kernels through the generated header.
pub use terrain_core::layout::{BRUSH_GROUP, GENERATE_GROUP};

/// f32 constants the kernels spell as bit patterns, with the Rust expression they stand for (a test
/// checks each against Rust and against the shader text).
pub fn kernel_constants() -> [(&'static str, u32, f32); 5] {
    [
        ("INV_CAVE_PROFILE_BITS", 0x4164_9249, 1.0f32 / 0.07f32),
        ("INV_65535_BITS", 0x3780_0080, 1.0f32 / 65535.0),
        ("INV_255_BITS", 0x3b80_8081, 1.0f32 / 255.0),
        (
            "BRUSH_ABSENT_BITS",
            0xff61_b1e6,
            terrain_core::reference::brush::BRUSH_ABSENT,
        ),
        ("INV_27_BITS", 0x3d17_b426, 1.0f32 / 27.0),
    ]
}

pub use terrain_core::compute::{
    uniform_value, BrushOutput, ComputeDevice, ComputeError, GenOctave, GenUniform,
    GeneratedChunks, GeneratedSamples,
};

/// Parses and validates a compute shader with naga (no GPU needed); the error is naga's report.
pub fn validate_wgsl(name: &str, text: &str) -> Result<naga::Module, String> {
    validate_wgsl_info(name, text).map(|(module, _)| module)
}

/// [`validate_wgsl`] with the validator's module info (what naga's writers take).
pub fn validate_wgsl_info(
    name: &str,
    text: &str,
) -> Result<(naga::Module, naga::valid::ModuleInfo), String> {
    let module = naga::front::wgsl::parse_str(text)
        .map_err(|e| format!("{name} failed to parse:\n{}", e.emit_to_string(text)))?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .map_err(|e| format!("{name} failed naga validation:\n{}", e.emit_to_string(text)))?;
    Ok((module, info))
}

/// The compute kernels on a wgpu device.
pub struct GpuCompute {
    device: wgpu::Device,
    queue: wgpu::Queue,
    limits: wgpu::Limits,
    gen_layout: wgpu::BindGroupLayout,
    gen_pipeline: wgpu::ComputePipeline,
    brush_layout: wgpu::BindGroupLayout,
    brush_pipeline: wgpu::ComputePipeline,
    timer: Option<Timer>,
}

impl std::fmt::Debug for GpuCompute {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuCompute")
            .field("timestamps", &self.timer.is_some())
            .finish_non_exhaustive()
    }
}

/// The compute pipelines `entry_points` of one WGSL module (`file`, already composed into `text`)
/// over one bind-group layout of `entries`: the text validated by naga first, then the layout and
/// the pipelines, the device's validation errors while they are made reported as one
/// `BackendError::Build` naming the entry points.
pub(crate) fn module_pipelines<const N: usize>(
    b: &WgpuBackend,
    file: &str,
    text: &str,
    entries: &[wgpu::BindGroupLayoutEntry],
    entry_points: [&str; N],
) -> Result<(wgpu::BindGroupLayout, [wgpu::ComputePipeline; N]), BackendError> {
    let build = |log| BackendError::Build {
        kernel: file.into(),
        log,
    };
    validate_wgsl(file, text).map_err(build)?;
    let device = b.device();
    let label = file.trim_end_matches(".wgsl");
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries,
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let bindings: Vec<u32> = entries.iter().map(|e| e.binding).collect();
    let mut pipelines = Vec::with_capacity(N);
    for name in entry_points {
        pipelines.push(
            b.shaders()
                .compute_pipeline(device, name, text, &pipeline_layout, &bindings, name)
                .map_err(build)?,
        );
    }
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(BackendError::Build {
            kernel: entry_points.join("/"),
            log: e.to_string(),
        });
    }
    let Ok(pipelines) = <[wgpu::ComputePipeline; N]>::try_from(pipelines) else {
        unreachable!("one pipeline per entry point");
    };
    Ok((layout, pipelines))
}

/// One compute-visible buffer binding of a bind group layout.
pub fn layout_entry(
    binding: u32,
    ty: wgpu::BufferBindingType,
    min: u64,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: NonZeroU64::new(min),
        },
        count: None,
    }
}

const UNIFORM: wgpu::BufferBindingType = wgpu::BufferBindingType::Uniform;
const READ: wgpu::BufferBindingType = wgpu::BufferBindingType::Storage { read_only: true };
const WRITE: wgpu::BufferBindingType = wgpu::BufferBindingType::Storage { read_only: false };

impl GpuCompute {
    /// Compute kernels on `backend`'s device and queue (timestamps when the backend has them).
    pub fn new(backend: &WgpuBackend) -> Result<GpuCompute, ComputeError> {
        GpuCompute::from_device_with_sources(
            backend.device().clone(),
            backend.queue().clone(),
            backend.limits().clone(),
            backend.has_timestamps(),
            backend.shaders(),
            GENERATE_WGSL,
            BRUSH_WGSL,
        )
    }

    /// On any device, through wgpu's WGSL path; `timestamps` only where the device was created
    /// with `TIMESTAMP_QUERY`.
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        limits: wgpu::Limits,
        timestamps: bool,
    ) -> Result<GpuCompute, ComputeError> {
        GpuCompute::from_device_with_sources(
            device,
            queue,
            limits,
            timestamps,
            &ShaderFactory::wgsl(),
            GENERATE_WGSL,
            BRUSH_WGSL,
        )
    }

    /// [`GpuCompute::new`] with other kernel texts (same bindings and entry points): for experiments
    /// such as measuring what the contraction barrier changes on a device.
    pub fn with_sources(
        backend: &WgpuBackend,
        generate_wgsl: &str,
        brush_wgsl: &str,
    ) -> Result<GpuCompute, ComputeError> {
        GpuCompute::from_device_with_sources(
            backend.device().clone(),
            backend.queue().clone(),
            backend.limits().clone(),
            backend.has_timestamps(),
            backend.shaders(),
            generate_wgsl,
            brush_wgsl,
        )
    }

    fn from_device_with_sources(
        device: wgpu::Device,
        queue: wgpu::Queue,
        limits: wgpu::Limits,
        timestamps: bool,
        shaders: &ShaderFactory,
        generate_wgsl: &str,
        brush_wgsl: &str,
    ) -> Result<GpuCompute, ComputeError> {
        let generate_wgsl = &generate_source(generate_wgsl);
        let brush_wgsl = &brush_source(brush_wgsl);
        for (name, text) in [
            ("generate.wgsl", generate_wgsl.as_str()),
            ("brush.wgsl", brush_wgsl.as_str()),
        ] {
            validate_wgsl(name, text).map_err(|log| BackendError::Build {
                kernel: name.into(),
                log,
            })?;
        }
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let make =
            |label: &str, text: &str, entry: &str, entries: &[wgpu::BindGroupLayoutEntry]| {
                let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                    label: Some(label),
                    entries,
                });
                let pipeline_layout =
                    device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                        label: Some(label),
                        bind_group_layouts: &[Some(&layout)],
                        immediate_size: 0,
                    });
                let bindings: Vec<u32> = entries.iter().map(|e| e.binding).collect();
                let pipeline = shaders
                    .compute_pipeline(&device, label, text, &pipeline_layout, &bindings, entry)
                    .map_err(|log| BackendError::Build {
                        kernel: label.into(),
                        log,
                    })?;
                Ok::<_, BackendError>((layout, pipeline))
            };
        let (gen_layout, gen_pipeline) = make(
            "generate_chunk",
            generate_wgsl,
            GENERATE_ENTRY,
            &[
                layout_entry(0, UNIFORM, std::mem::size_of::<GenUniform>() as u64),
                layout_entry(1, READ, 16),
                layout_entry(2, WRITE, 4),
            ],
        )?;
        let (brush_layout, brush_pipeline) = make(
            "brush",
            brush_wgsl,
            BRUSH_ENTRY,
            &[
                layout_entry(0, UNIFORM, std::mem::size_of::<BrushUniform>() as u64),
                layout_entry(1, READ, 16),
                layout_entry(2, READ, 4),
                layout_entry(3, WRITE, 4),
            ],
        )?;
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(BackendError::Build {
                kernel: "generate_chunk/brush".into(),
                log: e.to_string(),
            }
            .into());
        }
        let timer = timestamps.then(|| Timer::new(&device, &queue, "compute"));
        Ok(GpuCompute {
            device,
            queue,
            limits,
            gen_layout,
            gen_pipeline,
            brush_layout,
            brush_pipeline,
            timer,
        })
    }

    /// Whether calls report `gpu_ms`.
    pub fn has_timestamps(&self) -> bool {
        self.timer.is_some()
    }

    /// The generator's bind group layout (uniform, origins, output words).
    pub fn gen_layout(&self) -> &wgpu::BindGroupLayout {
        &self.gen_layout
    }

    pub fn gen_pipeline(&self) -> &wgpu::ComputePipeline {
        &self.gen_pipeline
    }

    /// The brush kernel's bind group layout (uniform, points, input, output) and pipeline.
    pub fn brush_layout(&self) -> &wgpu::BindGroupLayout {
        &self.brush_layout
    }

    pub fn brush_pipeline(&self) -> &wgpu::ComputePipeline {
        &self.brush_pipeline
    }

    fn max_binding(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    fn buffer(&self, label: &str, bytes: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (bytes.len() as u64).max(16).next_multiple_of(4),
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&buffer, 0, bytes);
        buffer
    }

    /// Runs one pass of `pipeline` with `bind_group` over `groups`, copies `output` back and returns
    /// its bytes and the kernel time.
    fn run(
        &self,
        what: &str,
        pipeline: &wgpu::ComputePipeline,
        bind_group: &wgpu::BindGroup,
        groups: [u32; 3],
        output: &wgpu::Buffer,
        out_bytes: u64,
    ) -> Result<(Vec<u8>, Option<f64>), BackendError> {
        let max = self.limits.max_compute_workgroups_per_dimension;
        if groups.iter().any(|&g| g > max) {
            return Err(device_error(format!(
                "{what}: {groups:?} workgroups, more than {max} per dimension"
            )));
        }
        let scopes = push_error_scopes(&self.device);
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("compute readback"),
            size: out_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(what) });
        {
            let timestamp_writes = self.timer.as_ref().map(|t| t.writes());
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(what),
                timestamp_writes,
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            if groups.iter().all(|&g| g > 0) {
                pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
            }
        }
        if let Some(t) = &self.timer {
            t.resolve(&mut encoder);
        }
        encoder.copy_buffer_to_buffer(output, 0, &readback, 0, out_bytes);
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        let map = |buffer: &wgpu::Buffer, name: &'static str| {
            let tx = tx.clone();
            buffer.map_async(wgpu::MapMode::Read, .., move |r| {
                let _ = tx.send(r.map_err(|e| format!("mapping {name}: {e}")));
            });
        };
        map(&readback, "compute output");
        if let Some(t) = &self.timer {
            map(&t.readback, "timestamps");
        }
        drop(tx);
        scopes.pop(what)?;
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| device_error(format!("waiting for the GPU: {e}")))?;
        for r in rx.try_iter() {
            r.map_err(device_error)?;
        }
        let mapped_error = |e: wgpu::MapRangeError| device_error(format!("reading back: {e}"));
        let bytes = readback
            .get_mapped_range(..)
            .map_err(mapped_error)?
            .to_vec();
        readback.unmap();
        let gpu_ms = match &self.timer {
            None => None,
            Some(t) => t.read_mapped().map_err(mapped_error)?,
        };
        Ok((bytes, gpu_ms))
    }
}

impl ComputeDevice for GpuCompute {
    /// Generates the packed samples of one chunk per entry of `origins` (world sample of the chunk's
    /// sample (0, 0, 0)): sample `(x, y, z)` is `quantize(density(params, seed, origin + (x, y, z)))`
    /// for `0 ≤ x, y, z ≤ desc.chunk_size`, packed at `desc.precision`. Large batches are split into
    /// several dispatches by the device's buffer and workgroup limits.
    fn generate_samples(
        &self,
        desc: &WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        origins: &[[i32; 3]],
    ) -> Result<GeneratedSamples, ComputeError> {
        params.validate()?;
        if !(2..=256).contains(&desc.chunk_size) {
            return Err(WorldError::ChunkSize(desc.chunk_size).into());
        }
        let wpc = GenUniform::new(params, seed, desc, 0).words_per_chunk as u64;
        let chunk_bytes = wpc * 4;
        if chunk_bytes > self.max_binding() {
            return Err(ComputeError::Invalid(format!(
                "one chunk needs {chunk_bytes} bytes, more than this device binds ({})",
                self.max_binding()
            )));
        }
        let per_dispatch = (self.max_binding() / chunk_bytes)
            .min(self.limits.max_compute_workgroups_per_dimension as u64)
            .max(1) as usize;
        let groups = wpc.div_ceil(GENERATE_GROUP as u64) as u32;
        let gx = groups.min(self.limits.max_compute_workgroups_per_dimension);
        let gy = groups.div_ceil(gx.max(1));
        let mut words = Vec::with_capacity(wpc as usize * origins.len());
        let mut total_ms = 0.0;
        let mut timed = true;
        let mut dispatches = 0;
        for batch in origins.chunks(per_dispatch) {
            let uniform = GenUniform::new(params, seed, desc, batch.len() as u32);
            // `w`: the chunk's slot in the output buffer.
            let o: Vec<[i32; 4]> = batch
                .iter()
                .enumerate()
                .map(|(k, p)| [p[0], p[1], p[2], k as i32])
                .collect();
            let out_bytes = chunk_bytes * batch.len() as u64;
            let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
            let ubuf = self.buffer(
                "generate params",
                bytemuck::bytes_of(&uniform),
                wgpu::BufferUsages::UNIFORM,
            );
            let obuf = self.buffer(
                "chunk origins",
                bytemuck::cast_slice(&o),
                wgpu::BufferUsages::STORAGE,
            );
            // Poisoned (every byte 0xFF), so a word the kernel never wrote cannot pass as a result.
            let out = self.buffer(
                "generated samples",
                &vec![0xFF; out_bytes as usize],
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            );
            pop_scope(scope, "generate buffers (out of memory)")?;
            let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("generate_chunk"),
                layout: &self.gen_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: ubuf.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: obuf.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: out.as_entire_binding(),
                    },
                ],
            });
            let (bytes, ms) = self.run(
                "generate_chunk",
                &self.gen_pipeline,
                &bind_group,
                [gx, gy, batch.len() as u32],
                &out,
                out_bytes,
            )?;
            words.extend_from_slice(&bytemuck::pod_collect_to_vec::<u8, u32>(&bytes));
            match ms {
                Some(m) => total_ms += m,
                None => timed = false,
            }
            dispatches += 1;
        }
        Ok(GeneratedSamples {
            words_per_chunk: wpc as usize,
            words,
            gpu_ms: (timed && dispatches > 0).then_some(total_ms),
            dispatches,
        })
    }

    /// The brush kernel on a checked box of `count` samples (`ComputeDevice::brush`).
    fn brush_kernel(
        &self,
        u: &BrushUniform,
        points: &[[f32; 4]],
        input: &[f32],
        count: usize,
    ) -> Result<BrushOutput, ComputeError> {
        let [dx, dy, dz, _] = u.box_dims;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let ubuf = self.buffer(
            "brush uniform",
            bytemuck::bytes_of(u),
            wgpu::BufferUsages::UNIFORM,
        );
        let pbuf = self.buffer(
            "brush points",
            bytemuck::cast_slice(points),
            wgpu::BufferUsages::STORAGE,
        );
        let ibuf = self.buffer(
            "brush input",
            bytemuck::cast_slice(input),
            wgpu::BufferUsages::STORAGE,
        );
        let out = self.buffer(
            "brush output",
            &vec![0xFF; count * 4],
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        );
        pop_scope(scope, "brush buffers (out of memory)")?;
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("brush"),
            layout: &self.brush_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: ubuf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: pbuf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: ibuf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: out.as_entire_binding(),
                },
            ],
        });
        let groups = [
            dx.div_ceil(BRUSH_GROUP),
            dy.div_ceil(BRUSH_GROUP),
            dz.div_ceil(BRUSH_GROUP),
        ];
        let (bytes, gpu_ms) = self.run(
            "brush",
            &self.brush_pipeline,
            &bind_group,
            groups,
            &out,
            count as u64 * 4,
        )?;
        Ok(BrushOutput {
            samples: bytemuck::pod_collect_to_vec(&bytes),
            gpu_ms,
        })
    }

    fn max_buffer_words(&self) -> u64 {
        self.max_binding() / 4
    }
}
