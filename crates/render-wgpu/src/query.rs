//! Batched ray and sphere queries on the resident world (`Backend::query`): `shaders/wgsl/query.wgsl`,
//! twin of `terrain_core::reference::query`.
//!
//! Design: the query module is the render kernel's files plus `query.wgsl` ([`shaders::query_source_paged`]),
//! one pipeline per (variant, world variant: paging and sparse storage), on a bind group layout of its own: the render
//! kernel's world bindings 0–15 and the query buffers 17–19 (binding 16, the render output, is not
//! used by the `query` entry point and not bound). The queries are uploaded, the results buffer is
//! poisoned (`QUERY_POISON`), one dispatch of `ceil(n / QUERY_GROUP)` workgroups answers them, and
//! only the `n` results are read back. The frame uniform is a buffer of its own, so queries between
//! frames never disturb the renderer's. Kernel time from timestamp queries when the adapter has
//! them. Every wgpu error is caught with an error scope.

use std::collections::HashMap;
use std::num::NonZeroU64;
use terrain_core::packed::WorldVariant;

use terrain_core::backend::BackendError;
use terrain_core::layout::{FrameUniform, QueryIn, QueryOut, QueryParams, QUERY_GROUP};
use terrain_core::packed::MAX_SAMPLE_PAGES;
use terrain_core::query::{QueryBatch, QueryKinds, QUERY_POISON};
use terrain_core::KernelConfig;

use crate::backend::{device_error, push_error_scopes, Timer, WgpuBackend};
use crate::shaders;

const QUERY_BYTES: u64 = std::mem::size_of::<QueryIn>() as u64;
const RESULT_BYTES: u64 = std::mem::size_of::<QueryOut>() as u64;

/// Query buffers sized for `capacity` queries.
struct QueryBuffers {
    capacity: usize,
    input: wgpu::Buffer,
    output: wgpu::Buffer,
    readback: wgpu::Buffer,
}

pub(crate) struct QueryState {
    layout: wgpu::BindGroupLayout,
    /// The entries of `layout`.
    bindings: Vec<u32>,
    pipeline_layout: wgpu::PipelineLayout,
    pipelines: HashMap<(KernelConfig, WorldVariant, QueryKinds), wgpu::ComputePipeline>,
    uniform: wgpu::Buffer,
    params: wgpu::Buffer,
    buffers: Option<QueryBuffers>,
    timer: Option<Timer>,
}

fn entry(binding: u32, ty: wgpu::BufferBindingType, min: u64) -> wgpu::BindGroupLayoutEntry {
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

impl QueryState {
    fn new(b: &WgpuBackend) -> QueryState {
        let device = b.device();
        let read = wgpu::BufferBindingType::Storage { read_only: true };
        let mut entries = vec![
            entry(
                shaders::BINDING_FRAME,
                wgpu::BufferBindingType::Uniform,
                std::mem::size_of::<FrameUniform>() as u64,
            ),
            entry(shaders::BINDING_RECORDS, read, 0),
            entry(shaders::BINDING_GRID, read, 0),
            entry(shaders::BINDING_OCCUPANCY, read, 0),
        ];
        for p in 0..MAX_SAMPLE_PAGES as u32 {
            entries.push(entry(shaders::BINDING_PAGE0 + p, read, 0));
        }
        entries.push(entry(shaders::BINDING_QUERIES, read, QUERY_BYTES));
        entries.push(entry(
            shaders::BINDING_QUERY_RESULTS,
            wgpu::BufferBindingType::Storage { read_only: false },
            RESULT_BYTES,
        ));
        entries.push(entry(
            shaders::BINDING_QUERY_PARAMS,
            wgpu::BufferBindingType::Uniform,
            std::mem::size_of::<QueryParams>() as u64,
        ));
        let bindings = entries.iter().map(|e| e.binding).collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("query"),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("query"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let uniform = |label: &str, size: usize| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        QueryState {
            layout,
            bindings,
            pipeline_layout,
            pipelines: HashMap::new(),
            uniform: uniform("query frame", std::mem::size_of::<FrameUniform>()),
            params: uniform("query params", std::mem::size_of::<QueryParams>()),
            buffers: None,
            timer: b
                .has_timestamps()
                .then(|| Timer::new(device, b.queue(), "query")),
        }
    }
}

impl WgpuBackend {
    /// Compiles (or finds) the query pipeline of `kernel` for the uploaded world's paging and a
    /// batch of `kinds`.
    pub fn prepare_query(
        &mut self,
        kernel: KernelConfig,
        kinds: QueryKinds,
    ) -> Result<(), BackendError> {
        if self.query.is_none() {
            self.query = Some(QueryState::new(self));
        }
        let multi = self.world_variant();
        let state = self.query.as_ref().expect("made above");
        if state.pipelines.contains_key(&(kernel, multi, kinds)) {
            return Ok(());
        }
        let label = format!("query-{}{}{}", kernel.label(), multi.label(), kinds.label());
        let composed = shaders::query_source_paged(&kernel, multi, kinds)
            .map_err(crate::backend::build_error)?;
        let pipeline = self.build_pipeline(
            &label,
            composed.text,
            &state.pipeline_layout,
            &state.bindings,
            shaders::QUERY_ENTRY_POINT,
        )?;
        self.query
            .as_mut()
            .expect("made above")
            .pipelines
            .insert((kernel, multi, kinds), pipeline);
        Ok(())
    }

    /// `Backend::query` (see the module doc) of a checked, non-empty batch
    /// (`terrain_core::resident::device_query` checks it).
    pub(crate) fn run_query_batch(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
        queries: &[QueryIn],
    ) -> Result<QueryBatch, BackendError> {
        let n = queries.len();
        let groups = (n as u32).div_ceil(QUERY_GROUP);
        let limits = self.limits().clone();
        if groups > limits.max_compute_workgroups_per_dimension {
            return Err(device_error(format!(
                "{n} queries need {groups} workgroups, more than {} per dimension",
                limits.max_compute_workgroups_per_dimension
            )));
        }
        let max_binding = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let capacity = n.next_power_of_two();
        let bytes = capacity as u64 * RESULT_BYTES.max(QUERY_BYTES);
        let capacity = if bytes > max_binding { n } else { capacity };
        if n as u64 * RESULT_BYTES.max(QUERY_BYTES) > max_binding {
            return Err(device_error(format!(
                "{n} queries need {} bytes, more than this device binds ({max_binding})",
                n as u64 * RESULT_BYTES
            )));
        }
        let kinds = QueryKinds::of(queries);
        self.prepare_query(kernel, kinds)?;
        let multi = self.world_variant();
        let device = self.device().clone();
        let queue = self.queue().clone();
        let scopes = push_error_scopes(&device);
        let state = self.query.as_mut().expect("prepared");
        if state.buffers.as_ref().is_none_or(|b| b.capacity < n) {
            let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage,
                    mapped_at_creation: false,
                })
            };
            use wgpu::BufferUsages as U;
            state.buffers = Some(QueryBuffers {
                capacity,
                input: buffer(
                    "queries",
                    capacity as u64 * QUERY_BYTES,
                    U::STORAGE | U::COPY_DST,
                ),
                output: buffer(
                    "query results",
                    capacity as u64 * RESULT_BYTES,
                    U::STORAGE | U::COPY_SRC | U::COPY_DST,
                ),
                readback: buffer(
                    "query results readback",
                    capacity as u64 * RESULT_BYTES,
                    U::MAP_READ | U::COPY_DST,
                ),
            });
        }
        let state = self.query.as_ref().expect("prepared");
        let bufs = state.buffers.as_ref().expect("made above");
        let world = self.world.as_ref().expect("checked above");
        let mut entries = vec![
            wgpu::BindGroupEntry {
                binding: shaders::BINDING_FRAME,
                resource: wgpu::Buffer::as_entire_binding(&state.uniform),
            },
            wgpu::BindGroupEntry {
                binding: shaders::BINDING_RECORDS,
                resource: wgpu::Buffer::as_entire_binding(&world.records),
            },
            wgpu::BindGroupEntry {
                binding: shaders::BINDING_GRID,
                resource: wgpu::Buffer::as_entire_binding(&world.grid),
            },
            wgpu::BindGroupEntry {
                binding: shaders::BINDING_OCCUPANCY,
                resource: wgpu::Buffer::as_entire_binding(&world.occupancy),
            },
        ];
        for p in 0..MAX_SAMPLE_PAGES {
            entries.push(wgpu::BindGroupEntry {
                binding: shaders::BINDING_PAGE0 + p as u32,
                resource: wgpu::Buffer::as_entire_binding(
                    world.pages.get(p).unwrap_or(&self.dummy_page),
                ),
            });
        }
        entries.push(wgpu::BindGroupEntry {
            binding: shaders::BINDING_QUERIES,
            resource: wgpu::Buffer::as_entire_binding(&bufs.input),
        });
        entries.push(wgpu::BindGroupEntry {
            binding: shaders::BINDING_QUERY_RESULTS,
            resource: wgpu::Buffer::as_entire_binding(&bufs.output),
        });
        entries.push(wgpu::BindGroupEntry {
            binding: shaders::BINDING_QUERY_PARAMS,
            resource: wgpu::Buffer::as_entire_binding(&state.params),
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("query"),
            layout: &state.layout,
            entries: &entries,
        });
        let out_bytes = n as u64 * RESULT_BYTES;
        queue.write_buffer(&state.uniform, 0, bytemuck::bytes_of(frame));
        queue.write_buffer(
            &state.params,
            0,
            bytemuck::bytes_of(&QueryParams {
                count: n as u32,
                ..Default::default()
            }),
        );
        queue.write_buffer(&bufs.input, 0, bytemuck::cast_slice(queries));
        // Poisoned, so a result the kernel never wrote cannot pass.
        let poison = vec![QUERY_POISON; out_bytes as usize / 4];
        queue.write_buffer(&bufs.output, 0, bytemuck::cast_slice(&poison));
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("query"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("query"),
                timestamp_writes: state.timer.as_ref().map(|t| t.writes()),
            });
            pass.set_pipeline(&state.pipelines[&(kernel, multi, kinds)]);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(groups, 1, 1);
        }
        if let Some(t) = &state.timer {
            t.resolve(&mut encoder);
        }
        encoder.copy_buffer_to_buffer(&bufs.output, 0, &bufs.readback, 0, out_bytes);
        queue.submit([encoder.finish()]);
        scopes.pop("query dispatch")?;
        let (tx, rx) = std::sync::mpsc::channel();
        let map = |buffer: &wgpu::Buffer, size: u64, what: &'static str| {
            let tx = tx.clone();
            buffer.map_async(wgpu::MapMode::Read, 0..size, move |r| {
                let _ = tx.send(r.map_err(|e| format!("mapping {what}: {e}")));
            });
        };
        map(&bufs.readback, out_bytes, "query results");
        if let Some(t) = &state.timer {
            map(&t.readback, 16, "query timestamps");
        }
        drop(tx);
        self.wait()?;
        for r in rx.try_iter() {
            r.map_err(device_error)?;
        }
        let mapped = |e: wgpu::MapRangeError| device_error(format!("reading back: {e}"));
        let results: Vec<QueryOut> = bytemuck::pod_collect_to_vec(
            &bufs
                .readback
                .get_mapped_range(0..out_bytes)
                .map_err(mapped)?,
        );
        bufs.readback.unmap();
        let gpu_ms = match &state.timer {
            None => None,
            Some(t) => t.read_mapped().map_err(mapped)?,
        };
        self.read_back += out_bytes;
        Ok(QueryBatch { results, gpu_ms })
    }
}
