//! The world on the device, wgpu side: generation into the sample pages (`generate.wgsl`), occupancy
//! and chunk boxes (`occupancy.wgsl`), host copies of chunks on request, and chunk writes. The recipe
//! (layout, batches, parameters) is `terrain_core::resident`, shared with the OpenCL backend; this
//! module only records its dispatches.
//!
//! Contract: after [`WgpuBackend::generate_resident`] the device holds exactly what
//! `World::generate` + `upload_world` would have put there (samples, occupancy bits, kinds, boxes),
//! and nothing was read back. Every wgpu error inside a call is caught by an error scope.

use terrain_core::backend::{BackendError, DeviceEdit};
use terrain_core::config::KernelConfig;
use terrain_core::layout::{
    ChunkRecord, EditParams, FrameUniform, GenUniform, OccParams, QueryIn, BOX_GROUP, OCC_GROUP,
};
use terrain_core::packed::PackedWorld;
use terrain_core::query::QueryBatch;
use terrain_core::resident::{
    chunk_from_device, plan_generation, record_for, split_groups, DeviceUndo, DeviceWorld,
    EditPlan, GenPlan, GenSpec, PageBatch, StrokePlan,
};
use terrain_core::stream::{GenParams, StreamDevice, StreamUpdate};
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, WorldDesc};

// `chunk_box` in occupancy.wgsl is `@workgroup_size(256)`.
const _: () = assert!(BOX_GROUP == 256);

/// An undo read-back's values and the stroke's device time.
type UndoWords = (Vec<u32>, Option<f64>);

use crate::backend::{device_error, pop_scope, push_error_scopes, WgpuBackend};
use crate::compute::{module_pipelines, GpuCompute, GENERATE_GROUP};
use crate::shaders::occupancy_source;

/// The occupancy pipelines and the generator, on the backend's device.
pub(crate) struct ResidentKernels {
    compute: GpuCompute,
    occ_layout: wgpu::BindGroupLayout,
    occ_pipeline: wgpu::ComputePipeline,
    slices_pipeline: wgpu::ComputePipeline,
    box_pipeline: wgpu::ComputePipeline,
}

use crate::compute::layout_entry as entry;

impl ResidentKernels {
    fn new(b: &WgpuBackend) -> Result<ResidentKernels, BackendError> {
        let compute = GpuCompute::new(b).map_err(|e| match e {
            crate::ComputeError::Backend(e) => e,
            other => device_error(other.to_string()),
        })?;
        let read = wgpu::BufferBindingType::Storage { read_only: true };
        let write = wgpu::BufferBindingType::Storage { read_only: false };
        let (occ_layout, [occ_pipeline, slices_pipeline, box_pipeline]) = module_pipelines(
            b,
            "occupancy.wgsl",
            &occupancy_source(),
            &[
                entry(
                    0,
                    wgpu::BufferBindingType::Uniform,
                    std::mem::size_of::<OccParams>() as u64,
                ),
                entry(1, read, 16),
                entry(2, read, 4),
                entry(3, write, 4),
                entry(4, write, 4),
                entry(5, write, std::mem::size_of::<ChunkRecord>() as u64),
            ],
            ["occupancy_words", "box_words", "chunk_box"],
        )?;
        Ok(ResidentKernels {
            compute,
            occ_layout,
            occ_pipeline,
            slices_pipeline,
            box_pipeline,
        })
    }
}

impl WgpuBackend {
    fn resident_kernels(&mut self) -> Result<(), BackendError> {
        if self.resident.is_none() {
            self.resident = Some(ResidentKernels::new(self)?);
        }
        Ok(())
    }

    pub(crate) fn init_buffer(
        &self,
        label: &str,
        bytes: &[u8],
        usage: wgpu::BufferUsages,
    ) -> wgpu::Buffer {
        let buffer = self.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (bytes.len() as u64).max(16).next_multiple_of(4),
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue().write_buffer(&buffer, 0, bytes);
        buffer
    }

    /// Records the occupancy and box passes of `jobs` (one sample page) into `encoder`.
    pub(crate) fn encode_occupancy(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        occ: &OccParams,
        page: usize,
        jobs: &[[u32; 4]],
        timestamps: (Option<u32>, Option<u32>),
    ) -> Result<(), BackendError> {
        let k = self.resident.as_ref().expect("resident kernels made");
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let max = self.limits().max_compute_workgroups_per_dimension;
        if jobs.len() as u32 > max {
            return Err(BackendError::Invalid(format!(
                "{} occupancy jobs in one dispatch, more than {max}",
                jobs.len()
            )));
        }
        let mut p = *occ;
        p.job_count = jobs.len() as u32;
        let ubuf = self.init_buffer(
            "occupancy params",
            bytemuck::bytes_of(&p),
            wgpu::BufferUsages::UNIFORM,
        );
        let jbuf = self.init_buffer(
            "occupancy jobs",
            bytemuck::cast_slice(jobs),
            wgpu::BufferUsages::STORAGE,
        );
        let flags = self.init_buffer(
            "occupancy flags",
            bytemuck::cast_slice(&terrain_core::resident::occ_flags(jobs.len())),
            wgpu::BufferUsages::STORAGE,
        );
        let bind = self.device().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("occupancy"),
            layout: &k.occ_layout,
            entries: &[
                (0, &ubuf),
                (1, &jbuf),
                (2, &w.pages[page]),
                (3, &w.occupancy),
                (4, &flags),
                (5, &w.records),
            ]
            .map(|(binding, b)| wgpu::BindGroupEntry {
                binding,
                resource: b.as_entire_binding(),
            }),
        });
        let groups = terrain_core::resident::split_groups(
            terrain_core::reference::occupancy::box_brick_count(&p),
            jobs.len() as u32,
            max,
        );
        let timer = self.timer.as_ref();
        let passes = [
            ("occupancy_words", &k.occ_pipeline, groups),
            (
                "box_words",
                &k.slices_pipeline,
                [
                    terrain_core::resident::box_slices(p.occ_words),
                    jobs.len() as u32,
                    1,
                ],
            ),
            (
                "chunk_box",
                &k.box_pipeline,
                [(jobs.len() as u32).div_ceil(OCC_GROUP), 1, 1],
            ),
        ];
        let last = passes.len() - 1;
        for (i, (label, pipeline, dims)) in passes.into_iter().enumerate() {
            let timestamp_writes = timer.and_then(|t| {
                let b = if i == 0 { timestamps.0 } else { None };
                let e = if i == last { timestamps.1 } else { None };
                t.writes_at(b, e)
            });
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(label),
                timestamp_writes,
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &bind, &[]);
            if dims.iter().all(|&d| d > 0) {
                pass.dispatch_workgroups(dims[0], dims[1], dims[2]);
            }
        }
        Ok(())
    }

    /// Plans `spec` and allocates its resident layout (every chunk empty until generated); the
    /// records and grid written are the upload's bytes (`UploadStats::last_bytes`, as OpenCL's).
    /// With `reuse`, buffers of the old world of the same sizes are kept (`allocate_world_as`):
    /// for a generation that writes everything before anything is drawn, not the progressive one,
    /// whose frames show the world while it grows.
    fn allocate_generation(
        &mut self,
        spec: &GenSpec,
        reuse: bool,
    ) -> Result<GenPlan, BackendError> {
        let max_groups = self.limits().max_compute_workgroups_per_dimension;
        let plan: GenPlan = plan_generation(spec, self.max_page_words(), max_groups)?;
        self.resident_kernels()?;
        let records = plan.packed.records.clone();
        self.stats.last_bytes =
            self.allocate_world_as(spec.desc, plan.packed.clone(), &records, reuse)?;
        Ok(plan)
    }

    /// Records generate, occupancy and box passes of `batches` into `encoder`; with `timed`, the
    /// timer brackets them all.
    fn encode_generation(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        (gen0, occ0): (&GenUniform, &OccParams),
        batches: &[PageBatch],
        timed: bool,
    ) -> Result<(), BackendError> {
        let max_groups = self.limits().max_compute_workgroups_per_dimension;
        let k = self.resident.as_ref().expect("made above");
        let w = self.world.as_ref().expect("allocated");
        let last = batches.len().saturating_sub(1);
        for (bi, batch) in batches.iter().enumerate() {
            let mut gen = *gen0;
            gen.chunk_count = batch.origins.len() as u32;
            let ubuf = self.init_buffer(
                "generate params",
                bytemuck::bytes_of(&gen),
                wgpu::BufferUsages::UNIFORM,
            );
            let obuf = self.init_buffer(
                "chunk origins",
                bytemuck::cast_slice(&batch.origins),
                wgpu::BufferUsages::STORAGE,
            );
            let bind = self.device().create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("generate_chunk"),
                layout: k.compute.gen_layout(),
                entries: &[(0, &ubuf), (1, &obuf), (2, &w.pages[batch.page])].map(
                    |(binding, b)| wgpu::BindGroupEntry {
                        binding,
                        resource: b.as_entire_binding(),
                    },
                ),
            });
            let groups = split_groups(
                gen.words_per_chunk.div_ceil(GENERATE_GROUP),
                batch.origins.len() as u32,
                max_groups,
            );
            {
                let timestamp_writes = self
                    .timer
                    .as_ref()
                    .filter(|_| timed && bi == 0)
                    .and_then(|t| t.writes_at(Some(0), None));
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("generate_chunk"),
                    timestamp_writes,
                });
                pass.set_pipeline(k.compute.gen_pipeline());
                pass.set_bind_group(0, &bind, &[]);
                pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
            }
            self.encode_occupancy(
                encoder,
                occ0,
                batch.page,
                &batch.jobs,
                (None, (timed && bi == last).then_some(1)),
            )?;
        }
        Ok(())
    }

    /// `Backend::generate_world` on the device: allocate the resident layout, then per sample page
    /// generate, occupancy and box passes, one submission, nothing read back but the timestamps.
    pub fn generate_resident(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
        let plan = self.allocate_generation(spec, true)?;
        let scopes = push_error_scopes(self.device());
        let mut encoder = self
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("generate world"),
            });
        let timed = self.timer.is_some();
        self.encode_generation(&mut encoder, (&plan.gen, &plan.occ), &plan.batches, timed)?;
        if let Some(t) = &self.timer {
            t.resolve(&mut encoder);
        }
        self.queue().submit([encoder.finish()]);
        scopes.pop("world generation")?;
        let ms = if timed {
            let t = self.timer.as_ref().expect("timed");
            let bytes = self.map_read(&t.readback)?;
            self.read_back += 16;
            let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes);
            t.ms(&ticks)
        } else {
            self.wait()?;
            None
        };
        self.stats.full_uploads += 1;
        Ok(ms)
    }

    /// `Backend::begin_generation`: the layout is allocated now, the chunks are made by
    /// `step_generation`, nearest to `near` first.
    pub fn begin_generation_resident(
        &mut self,
        spec: &GenSpec,
        near: [f64; 2],
    ) -> Result<(), BackendError> {
        let plan = self.allocate_generation(spec, false)?;
        let total = plan.packed.records.len();
        let queue: std::collections::VecDeque<PageBatch> = plan.nearest_first(near, 4).into();
        self.generation = Some(Generation {
            plan,
            queue,
            done: 0,
            total,
        });
        self.stats.full_uploads += 1;
        Ok(())
    }

    /// `Backend::step_generation`: submits the next batches (up to `max_chunks` chunks).
    pub fn step_generation_resident(
        &mut self,
        max_chunks: usize,
    ) -> Result<(usize, usize), BackendError> {
        let Some(mut g) = self.generation.take() else {
            let n = self.world.as_ref().map_or(0, |w| w.packed.records.len());
            return Ok((n, n));
        };
        let mut batches = Vec::new();
        let mut chunks = 0;
        while let Some(b) = g.queue.front() {
            if chunks > 0 && chunks + b.origins.len() > max_chunks.max(1) {
                break;
            }
            chunks += b.origins.len();
            batches.push(g.queue.pop_front().expect("front exists"));
        }
        let scope = self
            .device()
            .push_error_scope(wgpu::ErrorFilter::Validation);
        let mut encoder = self
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("generate chunks"),
            });
        self.encode_generation(&mut encoder, (&g.plan.gen, &g.plan.occ), &batches, false)?;
        self.queue().submit([encoder.finish()]);
        pop_scope(scope, "world generation")?;
        g.done += chunks;
        let r = (g.done, g.total);
        if !g.queue.is_empty() {
            self.generation = Some(g);
        }
        Ok(r)
    }

    /// Host copies of resident chunks: record, samples and occupancy words copied into one
    /// read-back buffer, one wait.
    pub fn fetch_resident(&mut self, coords: &[ChunkCoord]) -> Result<Vec<Chunk>, BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let desc = w.desc;
        let wpc = terrain_core::resident::sample_words(&desc) as u64;
        let occ = terrain_core::resident::occ_words(desc.chunk_size) as u64;
        let rec = std::mem::size_of::<ChunkRecord>() as u64;
        let per = rec + (wpc + occ) * 4;
        let found: Vec<(ChunkCoord, usize)> = coords
            .iter()
            .filter_map(|c| w.packed.record_of(*c).map(|i| (*c, i)))
            .collect();
        if found.is_empty() {
            return Ok(Vec::new());
        }
        let total = per * found.len() as u64;
        let max = self.limits().max_buffer_size;
        // Large requests go in pieces that fit one buffer.
        let per_batch = (max / per).max(1) as usize;
        let mut out = Vec::with_capacity(found.len());
        for batch in found.chunks(per_batch) {
            let scope = self
                .device()
                .push_error_scope(wgpu::ErrorFilter::Validation);
            let size = per * batch.len() as u64;
            let readback = self.device().create_buffer(&wgpu::BufferDescriptor {
                label: Some("chunk fetch"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut encoder =
                self.device()
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("chunk fetch"),
                    });
            for (k, (_, i)) in batch.iter().enumerate() {
                let r = &w.packed.records[*i];
                let base = per * k as u64;
                encoder.copy_buffer_to_buffer(&w.records, *i as u64 * rec, &readback, base, rec);
                encoder.copy_buffer_to_buffer(
                    &w.pages[r.sample_page as usize],
                    r.sample_offset as u64 * 4,
                    &readback,
                    base + rec,
                    wpc * 4,
                );
                encoder.copy_buffer_to_buffer(
                    &w.occupancy,
                    r.occ_offset as u64 * 4,
                    &readback,
                    base + rec + wpc * 4,
                    occ * 4,
                );
            }
            self.queue().submit([encoder.finish()]);
            pop_scope(scope, "chunk fetch")?;
            let bytes = self.map_read(&readback)?;
            for (k, (c, _)) in batch.iter().enumerate() {
                let b = &bytes[(per * k as u64) as usize..(per * (k as u64 + 1)) as usize];
                let record: ChunkRecord = bytemuck::pod_read_unaligned(&b[..rec as usize]);
                let samples: Vec<u32> =
                    bytemuck::pod_collect_to_vec(&b[rec as usize..(rec + wpc * 4) as usize]);
                let occupancy: Vec<u32> =
                    bytemuck::pod_collect_to_vec(&b[(rec + wpc * 4) as usize..]);
                out.push(chunk_from_device(&desc, *c, &record, samples, occupancy));
            }
        }
        self.read_back += total;
        Ok(out)
    }

    /// Writes host chunks into their resident slots (record, samples, occupancy).
    pub fn write_resident(&mut self, chunks: &[&Chunk]) -> Result<(), BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let slots = terrain_core::resident::check_chunks(&w.desc, &w.packed, chunks)?;
        let scope = self
            .device()
            .push_error_scope(wgpu::ErrorFilter::Validation);
        let mut bytes = 0u64;
        let rec = std::mem::size_of::<ChunkRecord>() as u64;
        for (c, i) in chunks.iter().zip(slots) {
            let slot = &w.packed.records[i];
            let r = record_for(c, slot, w.desc.iso);
            self.queue()
                .write_buffer(&w.records, i as u64 * rec, bytemuck::bytes_of(&r));
            bytes += rec;
            let s = terrain_core::resident::slot_words(&w.desc, c);
            let s: &[u8] = bytemuck::cast_slice(&s);
            self.queue().write_buffer(
                &w.pages[slot.sample_page as usize],
                slot.sample_offset as u64 * 4,
                s,
            );
            bytes += s.len() as u64;
            if let ChunkData::Dense { occupancy, .. } = &c.data {
                let o: &[u8] = bytemuck::cast_slice(&occupancy.words);
                self.queue()
                    .write_buffer(&w.occupancy, slot.occ_offset as u64 * 4, o);
                bytes += o.len() as u64;
            }
        }
        pop_scope(scope, "chunk write")?;
        self.stats.last_bytes = bytes;
        Ok(())
    }
}

/// A generation in progress (`begin_generation`): its plan and the batches still to make.
pub(crate) struct Generation {
    plan: GenPlan,
    queue: std::collections::VecDeque<PageBatch>,
    done: usize,
    total: usize,
}

/// The resident-edit pipelines (`edit.wgsl`, composed after the generator).
pub(crate) struct EditKernels {
    layout: wgpu::BindGroupLayout,
    fill: wgpu::ComputePipeline,
    gather: wgpu::ComputePipeline,
    scatter: wgpu::ComputePipeline,
    /// Generator uniform with `zero` = 0 (`exact()`'s operand in `encode`).
    zero_params: wgpu::Buffer,
}

/// A device edit's undo values on their way back: the read-back buffer and its state.
pub(crate) struct PendingUndo {
    buffer: wgpu::Buffer,
    words: usize,
    state: std::sync::Arc<std::sync::atomic::AtomicU8>,
    timed: bool,
    period_ns: f64,
}

const UNDO_MAPPING: u8 = 1;
const UNDO_READY: u8 = 2;
const UNDO_FAILED: u8 = 3;

impl EditKernels {
    fn new(b: &WgpuBackend) -> Result<EditKernels, BackendError> {
        let read = wgpu::BufferBindingType::Storage { read_only: true };
        let write = wgpu::BufferBindingType::Storage { read_only: false };
        let uniform = wgpu::BufferBindingType::Uniform;
        let (layout, [fill, gather, scatter]) = module_pipelines(
            b,
            "edit.wgsl",
            &crate::compute::edit_source(),
            &[
                entry(
                    0,
                    uniform,
                    std::mem::size_of::<crate::compute::GenUniform>() as u64,
                ),
                entry(3, uniform, std::mem::size_of::<EditParams>() as u64),
                entry(4, read, 16),
                entry(5, write, 4),
                entry(6, write, 4),
            ],
            ["fill_absent", "gather_box", "scatter_box"],
        )?;
        let zero_params = b.init_buffer(
            "edit generator params (zero)",
            bytemuck::bytes_of(&crate::compute::GenUniform::default()),
            wgpu::BufferUsages::UNIFORM,
        );
        Ok(EditKernels {
            layout,
            fill,
            gather,
            scatter,
            zero_params,
        })
    }
}

impl WgpuBackend {
    fn edit_kernels(&mut self) -> Result<(), BackendError> {
        self.resident_kernels()?;
        if self.edit.is_none() {
            self.edit = Some(EditKernels::new(self)?);
        }
        Ok(())
    }

    /// Records one edit kernel pass over `jobs` of sample page `page` with `values` bound.
    #[allow(clippy::too_many_arguments)]
    fn encode_edit_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        which: &str,
        params: &EditParams,
        page: usize,
        jobs: &[[i32; 4]],
        values: &wgpu::Buffer,
        elements: u32,
    ) -> Result<(), BackendError> {
        let k = self.edit.as_ref().expect("edit kernels made");
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let mut p = *params;
        p.job_count = jobs.len() as u32;
        let ubuf = self.init_buffer(
            "edit params",
            bytemuck::bytes_of(&p),
            wgpu::BufferUsages::UNIFORM,
        );
        let jbuf = self.init_buffer(
            "edit jobs",
            bytemuck::cast_slice(jobs),
            wgpu::BufferUsages::STORAGE,
        );
        let bind = self.device().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(which),
            layout: &k.layout,
            entries: &[
                (0, &k.zero_params),
                (3, &ubuf),
                (4, &jbuf),
                (5, &w.pages[page]),
                (6, values),
            ]
            .map(|(binding, b)| wgpu::BindGroupEntry {
                binding,
                resource: b.as_entire_binding(),
            }),
        });
        let max = self.limits().max_compute_workgroups_per_dimension;
        let groups = terrain_core::resident::split_groups(
            elements.div_ceil(terrain_core::layout::EDIT_GROUP),
            jobs.len().max(1) as u32,
            max,
        );
        if groups[1] > max || groups[2] > max {
            return Err(BackendError::Invalid(format!(
                "{which}: {groups:?} workgroups, more than {max} per dimension"
            )));
        }
        let pipeline = match which {
            "fill_absent" => &k.fill,
            "gather_box" => &k.gather,
            _ => &k.scatter,
        };
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(which),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &bind, &[]);
        if groups.iter().all(|&g| g > 0) {
            pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        }
        Ok(())
    }

    /// Scatter of `values` (the `params.src` box) into the written chunks, then their occupancy
    /// and boxes.
    fn encode_scatter(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        plan: &EditPlan,
        params: &EditParams,
        values: &wgpu::Buffer,
    ) -> Result<(), BackendError> {
        for (page, jobs) in plan.pages(true) {
            self.encode_edit_pass(
                encoder,
                "scatter_box",
                params,
                page,
                &jobs,
                values,
                params.job_words,
            )?;
        }
        for j in plan.jobs.iter().filter(|j| j.written) {
            self.encode_occupancy(encoder, &j.occ, j.page, &[j.occ_job], (None, None))?;
        }
        Ok(())
    }

    fn queue_undo_readback(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        gathered: &wgpu::Buffer,
        words: usize,
        timed: bool,
    ) -> (u64, wgpu::Buffer) {
        let bytes = words as u64 * 4;
        let buffer = self.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("undo readback"),
            size: bytes + 16,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        encoder.copy_buffer_to_buffer(gathered, 0, &buffer, 0, bytes);
        if let (true, Some(t)) = (timed, &self.timer) {
            t.resolve_to(encoder, &buffer, bytes);
        }
        self.next_ticket += 1;
        (self.next_ticket, buffer)
    }

    /// Waits for an undo read-back if needed and returns its words (values, then 4 timestamp words).
    fn undo_words(&mut self, ticket: u64, take: bool) -> Result<Option<UndoWords>, BackendError> {
        let Some(p) = self.pending_undo.get(&ticket) else {
            return Ok(None);
        };
        if p.state.load(std::sync::atomic::Ordering::Acquire) == UNDO_MAPPING {
            if !take {
                let _ = self.device().poll(wgpu::PollType::Poll);
                if p.state.load(std::sync::atomic::Ordering::Acquire) == UNDO_MAPPING {
                    return Ok(None);
                }
            } else {
                self.wait()?;
            }
        }
        let p = self.pending_undo.get(&ticket).expect("present");
        if p.state.load(std::sync::atomic::Ordering::Acquire) != UNDO_READY {
            self.pending_undo.remove(&ticket);
            return Err(device_error("the undo read-back failed"));
        }
        let words: Vec<u32> = {
            let view = p
                .buffer
                .get_mapped_range(..)
                .map_err(|e| device_error(format!("reading the undo values: {e}")))?;
            bytemuck::pod_collect_to_vec(&view)
        };
        let ms = if p.timed {
            let t: Vec<u64> =
                bytemuck::pod_collect_to_vec(bytemuck::cast_slice::<u32, u8>(&words[p.words..]));
            crate::backend::ticks_ms(&t, p.period_ns)
        } else {
            None
        };
        if take {
            let p = self.pending_undo.remove(&ticket).expect("present");
            p.buffer.unmap();
            self.read_back += (p.words * 4 + 16) as u64;
            Ok(Some((words[..p.words].to_vec(), ms)))
        } else {
            Ok(Some((Vec::new(), ms)))
        }
    }
}

/// The device half of the resident edits and queries (`terrain_core::resident::DeviceWorld`: the
/// checks and plans are written once there).
impl DeviceWorld for WgpuBackend {
    fn name(&self) -> &'static str {
        "wgpu"
    }

    fn held(&self) -> Option<(&WorldDesc, &PackedWorld)> {
        self.world.as_ref().map(|w| (&w.desc, &w.packed))
    }

    fn max_box_words(&self) -> u64 {
        self.max_page_words() as u64
    }

    /// One submission (fill, gather, brush, scatter, occupancy, boxes); the replaced values and
    /// the timestamps are mapped without waiting.
    fn run_stroke(&mut self, sp: &StrokePlan) -> Result<DeviceEdit, BackendError> {
        self.edit_kernels()?;
        let plan = &sp.plan;
        let g = plan.gather.region_dims;
        let gwords = (g[0] * g[1] * g[2]) as usize;
        let b = sp.brush.box_dims();
        let bwords = (b[0] * b[1] * b[2]) as usize;
        let scopes = push_error_scopes(self.device());
        let gathered = self.world_buffer("stroke gathered", gwords as u64 * 4);
        let output = self.world_buffer("stroke output", bwords as u64 * 4);
        let mut u = sp.brush.uniform;
        (u.zero, u._pad1) = (0, 0);
        let k = self.resident.as_ref().expect("made");
        let ubuf = self.init_buffer(
            "brush uniform",
            bytemuck::bytes_of(&u),
            wgpu::BufferUsages::UNIFORM,
        );
        let pbuf = self.init_buffer(
            "brush points",
            bytemuck::cast_slice(&sp.brush.points),
            wgpu::BufferUsages::STORAGE,
        );
        let brush_bind = self.device().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("brush"),
            layout: k.compute.brush_layout(),
            entries: &[(0, &ubuf), (1, &pbuf), (2, &gathered), (3, &output)].map(|(binding, b)| {
                wgpu::BindGroupEntry {
                    binding,
                    resource: b.as_entire_binding(),
                }
            }),
        });
        let mut encoder = self
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("device stroke"),
            });
        let timed = self.timer.is_some();
        if let Some(t) = &self.timer {
            // The stroke's device time: first to last pass.
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("stroke start"),
                timestamp_writes: t.writes_at(Some(0), None),
            });
        }
        // The page of the first job serves the fill pass (it reads no page).
        let first_page = plan.jobs.first().map_or(0, |j| j.page);
        self.encode_edit_pass(
            &mut encoder,
            "fill_absent",
            &plan.gather,
            first_page,
            &[[0; 4]],
            &gathered,
            gwords as u32,
        )?;
        for (page, jobs) in plan.pages(false) {
            self.encode_edit_pass(
                &mut encoder,
                "gather_box",
                &plan.gather,
                page,
                &jobs,
                &gathered,
                gwords as u32,
            )?;
        }
        {
            let k = self.resident.as_ref().expect("made");
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("brush"),
                timestamp_writes: None,
            });
            pass.set_pipeline(k.compute.brush_pipeline());
            pass.set_bind_group(0, &brush_bind, &[]);
            let gb = crate::compute::BRUSH_GROUP;
            pass.dispatch_workgroups(b[0].div_ceil(gb), b[1].div_ceil(gb), b[2].div_ceil(gb));
        }
        self.encode_scatter(&mut encoder, plan, &plan.scatter, &output)?;
        if let Some(t) = &self.timer {
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("stroke end"),
                timestamp_writes: t.writes_at(None, Some(1)),
            });
        }
        let (ticket, readback) = self.queue_undo_readback(&mut encoder, &gathered, gwords, timed);
        self.queue().submit([encoder.finish()]);
        scopes.pop("device stroke")?;
        let state = std::sync::Arc::new(std::sync::atomic::AtomicU8::new(UNDO_MAPPING));
        let st = state.clone();
        readback.map_async(wgpu::MapMode::Read, .., move |r| {
            st.store(
                if r.is_ok() { UNDO_READY } else { UNDO_FAILED },
                std::sync::atomic::Ordering::Release,
            );
        });
        let period_ns = self.timer.as_ref().map_or(1.0, |t| t.period_ns);
        self.pending_undo.insert(
            ticket,
            PendingUndo {
                buffer: readback,
                words: gwords,
                state,
                timed,
                period_ns,
            },
        );
        // Bounded: an undo history keeps at most this many tickets pending.
        while self.pending_undo.len() > 256 {
            let oldest = *self.pending_undo.keys().min().expect("not empty");
            self.pending_undo.remove(&oldest);
        }
        let _ = self.device().poll(wgpu::PollType::Poll);
        self.stats.partial_uploads += 1;
        self.stats.last_bytes = 0;
        Ok(DeviceEdit {
            touched: plan.touched(),
            undo: DeviceUndo {
                lo: sp.brush.box_lo(),
                dims: b,
                ticket,
            },
        })
    }

    fn take_undo(&mut self, ticket: u64) -> Result<Vec<f32>, BackendError> {
        match self.undo_words(ticket, true)? {
            Some((w, _)) => Ok(bytemuck::cast_slice(&w).to_vec()),
            None => Err(BackendError::Invalid(format!(
                "no undo values for edit {ticket}"
            ))),
        }
    }

    fn edit_gpu_ms(&mut self, ticket: u64) -> Option<f64> {
        self.undo_words(ticket, false)
            .ok()
            .flatten()
            .and_then(|(_, ms)| ms)
    }

    fn run_restore(&mut self, plan: &EditPlan, values: &[f32]) -> Result<(), BackendError> {
        self.edit_kernels()?;
        let scope = self
            .device()
            .push_error_scope(wgpu::ErrorFilter::Validation);
        let buf = self.init_buffer(
            "undo values",
            bytemuck::cast_slice(values),
            wgpu::BufferUsages::STORAGE,
        );
        let mut encoder = self
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("device restore"),
            });
        self.encode_scatter(&mut encoder, plan, &plan.restore, &buf)?;
        self.queue().submit([encoder.finish()]);
        pop_scope(scope, "device restore")
    }

    fn run_query(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
        queries: &[QueryIn],
    ) -> Result<QueryBatch, BackendError> {
        self.run_query_batch(frame, kernel, queries)
    }
}

/// The device half of streaming (`terrain_core::stream::StreamDevice`: the pool layout and the
/// layout updates are computed there).
impl StreamDevice for WgpuBackend {
    fn pool_page_words(&self) -> usize {
        self.max_page_words()
    }

    fn allocate_pool(&mut self, desc: WorldDesc, packed: PackedWorld) -> Result<(), BackendError> {
        self.resident_kernels()?;
        let records = packed.records.clone();
        self.stats.last_bytes = self.allocate_world(desc, packed, &records)?;
        self.stats.full_uploads += 1;
        Ok(())
    }

    fn held_mut(&mut self) -> Option<(WorldDesc, &mut PackedWorld)> {
        self.world.as_mut().map(|w| (w.desc, &mut w.packed))
    }

    /// The changed records and the grid written, then the generated
    /// slots' generate, occupancy and box passes in one submission, then the restored chunks.
    fn write_stream(
        &mut self,
        changed: &[u32],
        gen: Option<GenParams>,
        up: &StreamUpdate,
    ) -> Result<(), BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let rec = std::mem::size_of::<ChunkRecord>() as u64;
        let mut bytes = 0u64;
        for s in changed {
            let r = &w.packed.records[*s as usize];
            self.queue()
                .write_buffer(&w.records, *s as u64 * rec, bytemuck::bytes_of(r));
            bytes += rec;
        }
        self.queue()
            .write_buffer(&w.grid, 0, bytemuck::cast_slice(&w.packed.grid));
        bytes += w.packed.grid.len() as u64 * 4;
        if let Some((gen, occ)) = gen {
            let max_groups = self.limits().max_compute_workgroups_per_dimension;
            let batches = terrain_core::stream::slot_batches(
                &w.desc,
                &w.packed,
                &up.generate,
                max_groups as usize,
            );
            let scope = self
                .device()
                .push_error_scope(wgpu::ErrorFilter::Validation);
            let mut encoder =
                self.device()
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("stream chunks"),
                    });
            self.encode_generation(&mut encoder, (&gen, &occ), &batches, false)?;
            self.queue().submit([encoder.finish()]);
            pop_scope(scope, "stream generation")?;
        }
        let restore: Vec<&Chunk> = up.restore.iter().collect();
        if !restore.is_empty() {
            self.write_resident(&restore)?;
            bytes += self.stats.last_bytes;
        }
        self.stats.last_bytes = bytes;
        Ok(())
    }
}
