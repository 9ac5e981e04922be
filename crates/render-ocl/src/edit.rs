//! Brush strokes on the device, OpenCL side (`Backend::device_stroke`, `take_undo`,
//! `device_restore`, `edit_gpu_ms`). The recipe is `terrain_core::resident::plan_stroke` /
//! `plan_box`, shared with the wgpu backend (`render_wgpu::resident`); this module only enqueues
//! what the plan lists, on the backend's in-order profiling queue.
//!
//! Design:
//! - A stroke is one run of commands with nothing read back in between: `fill_absent` over the
//!   gathered box (the stroke's box grown by one sample per side), `gather_box` per sample page
//!   over every job, the brush kernel (input: the gathered values, output: the box's new
//!   densities), `scatter_box` per page over the written jobs with `plan.scatter`, then
//!   `occupancy_words` + `chunk_box` once per written job with its own cell box (`job.occ`,
//!   classify on, so a chunk the stroke made uniform is classified as such), and finally a
//!   non-blocking read of the gathered values into host memory for undo. The queue is flushed and
//!   the call returns: the stroke's cost on the host is the enqueueing.
//! - Undo values stay pending per ticket (at most [`MAX_PENDING_UNDO`]; the oldest is dropped,
//!   after waiting for its read, when a stroke would exceed that). `take_undo` waits for the read
//!   if it has not arrived and hands the values over (each ticket once); `edit_gpu_ms` never waits:
//!   it is the sum of the stroke's kernel events' profiling intervals once its read has completed,
//!   `None` before, and `None` for a ticket already taken (as on wgpu).
//!   `bytes_read_back` counts the undo values when their read is enqueued (it runs whether or not
//!   they are taken).
//! - `device_restore` uploads the values (at buffer creation, so nothing waits for the queue),
//!   enqueues `scatter_box` with `plan.restore` (the values' box is the gathered box, the written
//!   box the stroke's) and the occupancy passes of the written jobs, flushes and returns.
//! - Per-edit buffers (parameters, jobs, flags, values) are kept in a list of commands in flight
//!   and dropped once the edit's last event has completed (OpenCL would keep released buffers
//!   alive for queued commands anyway; this does not rely on it).
//!
//! Contract: after a stroke the device world holds exactly what `edit::apply_stroke` makes of the
//! host world (samples in every chunk that holds them, occupancy bits, boxes; kinds where the
//! samples became all equal), and a restore with the values `take_undo` returned puts the replaced
//! samples back. A stroke whose gathered box is larger than one buffer this device allocates is
//! refused with `BackendError::Invalid` before anything is enqueued.
//!
//! Safety of the non-blocking read: the host destination (`PendingUndo::values`) is owned by the
//! pending entry, never resized while the read is in flight, and freed only after waiting for the
//! read's event ([`Drop`]).

use std::collections::BTreeMap;

use ocl::flags::MemFlags;
use ocl::{Buffer, Event, OclPrm};

use terrain_core::backend::{BackendError, DeviceEdit};
use terrain_core::config::KernelConfig;
use terrain_core::layout::{EditParams, FrameUniform, QueryIn};
use terrain_core::packed::PackedWorld;
use terrain_core::query::QueryBatch;
use terrain_core::resident::{occ_flags, DeviceUndo, DeviceWorld, EditPlan, StrokePlan};
use terrain_core::world::WorldDesc;

use crate::backend::{dev_err, OclBackend};
use crate::compute::{box_len, event_ms, OccBuffers, OclCompute};

/// Undo read-backs kept pending at most (as the wgpu backend).
pub const MAX_PENDING_UNDO: usize = 256;

/// A device edit's undo values on their way back, and its kernels' events.
#[derive(Debug)]
struct PendingUndo {
    /// Host destination of the non-blocking read (the gathered box, x fastest).
    values: Vec<f32>,
    read: Event,
    kernels: Vec<Event>,
}

impl Drop for PendingUndo {
    fn drop(&mut self) {
        // The device may still be writing `values`: it must outlive the read.
        let _ = self.read.wait_for();
    }
}

/// Buffers of an edit whose commands may still run, and the edit's last event.
#[derive(Debug)]
struct InFlight {
    done: Event,
    _buffers: Vec<ocl::core::Mem>,
}

/// The device edits' bookkeeping on an [`OclBackend`].
#[derive(Debug, Default)]
pub(crate) struct EditState {
    next_ticket: u64,
    pending: BTreeMap<u64, PendingUndo>,
    in_flight: Vec<InFlight>,
}

impl EditState {
    /// Drops the buffers of edits that have completed.
    fn prune(&mut self) {
        self.in_flight
            .retain(|f| !f.done.is_complete().unwrap_or(false));
    }
}

/// Keeps buffers alive (their `cl_mem` retained) until an edit has completed.
#[derive(Default)]
struct Keep(Vec<ocl::core::Mem>);

impl Keep {
    fn add<T: OclPrm>(&mut self, b: &Buffer<T>) {
        self.0.push(b.as_core().clone());
    }
}

/// A read-only buffer initialised from `data` at creation (no queue command, so nothing waits for
/// the queue's earlier work); one default element when `data` is empty.
fn input<T: OclPrm>(b: &OclBackend, data: &[T], what: &str) -> Result<Buffer<T>, BackendError> {
    let one = [T::default()];
    let data = if data.is_empty() { &one[..] } else { data };
    Buffer::<T>::builder()
        .queue(b.queue.clone())
        .flags(MemFlags::new().read_only())
        .len(data.len())
        .copy_host_slice(data)
        .build()
        .map_err(|e| dev_err(&format!("allocating {what}"), e))
}

/// A read-write buffer initialised from `data` at creation (no queue command): a kernel's scratch
/// that must start from given values.
fn initialised(b: &OclBackend, data: &[u32], what: &str) -> Result<Buffer<u32>, BackendError> {
    Buffer::<u32>::builder()
        .queue(b.queue.clone())
        .flags(MemFlags::new().read_write())
        .len(data.len().max(1))
        .copy_host_slice(data)
        .build()
        .map_err(|e| dev_err(&format!("allocating {what}"), e))
}

/// A read-write buffer of `len` elements (at least one), uninitialised.
fn scratch<T: OclPrm>(b: &OclBackend, len: usize, what: &str) -> Result<Buffer<T>, BackendError> {
    Buffer::<T>::builder()
        .queue(b.queue.clone())
        .flags(MemFlags::new().read_write())
        .len(len.max(1))
        .build()
        .map_err(|e| dev_err(&format!("allocating {what} ({} elements)", len.max(1)), e))
}

fn params_words(p: &EditParams, job_count: usize) -> Vec<u32> {
    let mut p = *p;
    p.job_count = job_count as u32;
    bytemuck::cast_slice(std::slice::from_ref(&p)).to_vec()
}

impl OclBackend {
    fn edit_compute(&mut self) -> Result<(), BackendError> {
        self.ensure_compute()?;
        self.edit.prune();
        Ok(())
    }

    /// Enqueues `scatter_box` of `values` (the `params.src` box) into the written jobs of `plan`,
    /// page by page, then the occupancy and box passes of each written job. Returns the events.
    fn enqueue_scatter_plan(
        &self,
        compute: &OclCompute,
        plan: &EditPlan,
        params: &EditParams,
        values: &Buffer<f32>,
        keep: &mut Keep,
    ) -> Result<Vec<Event>, BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let mut events = Vec::new();
        for (page, jobs) in plan.pages(true) {
            let words = jobs
                .iter()
                .filter_map(|j| terrain_core::reference::edit::scatter_range(params, *j))
                .map(|(a, b)| (b - a + 1) as usize)
                .max()
                .unwrap_or(0);
            if words == 0 {
                continue;
            }
            let pbuf = input(self, &params_words(params, jobs.len()), "edit params")?;
            let flat: Vec<i32> = jobs.iter().flatten().copied().collect();
            let jbuf = input(self, &flat, "edit jobs")?;
            events.push(compute.enqueue_scatter(
                &pbuf,
                &jbuf,
                w.samples.page(page),
                values,
                words,
                jobs.len(),
            )?);
            keep.add(&pbuf);
            keep.add(&jbuf);
        }
        for j in plan.jobs.iter().filter(|j| j.written) {
            let mut occ = j.occ;
            occ.job_count = 1;
            let pbuf = input(
                self,
                bytemuck::cast_slice(std::slice::from_ref(&occ)),
                "occupancy params",
            )?;
            let jbuf = input(self, &j.occ_job, "occupancy job")?;
            let flags = initialised(self, &occ_flags(1), "occupancy flags")?;
            let bufs = OccBuffers {
                params: &pbuf,
                jobs: &jbuf,
                samples: w.samples.page(j.page),
                occupancy: &w.occupancy,
                flags: &flags,
                records: &w.records,
            };
            events.extend(compute.enqueue_occupancy(&bufs, &occ, 1)?);
            keep.add(&pbuf);
            keep.add(&jbuf);
            keep.add(&flags);
        }
        Ok(events)
    }
}

/// The device half of the resident edits and queries (`terrain_core::resident::DeviceWorld`: the
/// checks and plans are written once there).
impl DeviceWorld for OclBackend {
    fn name(&self) -> &'static str {
        "opencl"
    }

    fn held(&self) -> Option<(&WorldDesc, &PackedWorld)> {
        self.world.as_ref().map(|w| (&w.desc, &w.packed))
    }

    fn max_box_words(&self) -> u64 {
        self.device_page_words() as u64
    }

    /// Fill, gather, brush, scatter, occupancy and boxes enqueued back to back, the replaced
    /// values read without blocking; nothing waited for.
    fn run_stroke(&mut self, sp: &StrokePlan) -> Result<DeviceEdit, BackendError> {
        let plan = &sp.plan;
        let gwords = box_len(plan.gather.region_dims) as usize;
        let b = sp.brush.box_dims();
        let bwords = box_len([b[0], b[1], b[2], 0]) as usize;
        self.edit_compute()?;
        let compute = self.compute.as_ref().expect("built above");
        let w = self.world.as_ref().expect("checked above");
        let mut keep = Keep::default();
        let mut kernels = Vec::new();
        let gathered = scratch::<f32>(self, gwords, "the gathered values")?;
        let output = scratch::<f32>(self, bwords, "the brush output")?;
        keep.add(&gathered);
        keep.add(&output);
        // Fill and gather.
        let gp = input(self, &params_words(&plan.gather, 0), "edit params")?;
        kernels.push(compute.enqueue_fill(&gp, &gathered, gwords)?);
        keep.add(&gp);
        for (page, jobs) in plan.pages(false) {
            let pbuf = input(self, &params_words(&plan.gather, jobs.len()), "edit params")?;
            let flat: Vec<i32> = jobs.iter().flatten().copied().collect();
            let jbuf = input(self, &flat, "edit jobs")?;
            kernels.push(compute.enqueue_gather(
                &pbuf,
                &jbuf,
                w.samples.page(page),
                &gathered,
                gwords,
                jobs.len(),
            )?);
            keep.add(&pbuf);
            keep.add(&jbuf);
        }
        // The brush.
        let mut u = sp.brush.uniform;
        (u.zero, u._pad1) = (0, 0);
        let ubuf = input(
            self,
            bytemuck::cast_slice::<_, u32>(std::slice::from_ref(&u)),
            "brush uniform",
        )?;
        let pc = (u.point_count as usize).min(sp.brush.points.len());
        let pbuf = input(
            self,
            bytemuck::cast_slice::<[f32; 4], f32>(&sp.brush.points[..pc]),
            "brush points",
        )?;
        kernels.push(compute.enqueue_brush(&ubuf, &pbuf, &gathered, &output, b)?);
        keep.add(&ubuf);
        keep.add(&pbuf);
        // Scatter, occupancy, boxes.
        kernels.extend(self.enqueue_scatter_plan(
            compute,
            plan,
            &plan.scatter,
            &output,
            &mut keep,
        )?);
        // The undo values, without blocking.
        let mut values = vec![0f32; gwords];
        let mut read = Event::empty();
        // SAFETY: non-blocking read into `values`' heap memory, which the pending entry made below
        // owns and frees only after waiting for `read` (`PendingUndo::drop`); it is never resized
        // while the read is in flight. The read lies inside `gathered` (gwords floats).
        unsafe {
            gathered
                .read(&mut values)
                .queue(&self.queue)
                .block(false)
                .enew(&mut read)
                .enq()
        }
        .map_err(|e| dev_err("reading back the undo values", e))?;
        self.queue
            .flush()
            .map_err(|e| dev_err("flushing the stroke", e))?;
        self.edit.in_flight.push(InFlight {
            done: read.clone(),
            _buffers: keep.0,
        });
        self.read_back += gwords as u64 * 4;
        self.edit.next_ticket += 1;
        let ticket = self.edit.next_ticket;
        self.edit.pending.insert(
            ticket,
            PendingUndo {
                values,
                read,
                kernels,
            },
        );
        // Bounded: the oldest pending values go first (their Drop waits for the read).
        while self.edit.pending.len() > MAX_PENDING_UNDO {
            self.edit.pending.pop_first();
        }
        Ok(DeviceEdit {
            touched: plan.touched(),
            undo: DeviceUndo {
                lo: sp.brush.box_lo(),
                dims: b,
                ticket,
            },
        })
    }

    /// `Backend::take_undo`: waits for the read-back if needed; each ticket once.
    fn take_undo(&mut self, ticket: u64) -> Result<Vec<f32>, BackendError> {
        let Some(mut p) = self.edit.pending.remove(&ticket) else {
            return Err(BackendError::Invalid(format!(
                "no undo values for edit {ticket}"
            )));
        };
        p.read
            .wait_for()
            .map_err(|e| dev_err("waiting for the undo values", e))?;
        self.edit.prune();
        Ok(std::mem::take(&mut p.values))
    }

    /// `Backend::edit_gpu_ms`: the stroke's summed kernel time once its read-back has completed
    /// (never waits).
    fn edit_gpu_ms(&mut self, ticket: u64) -> Option<f64> {
        let p = self.edit.pending.get(&ticket)?;
        if !p.read.is_complete().unwrap_or(false) {
            return None;
        }
        if std::env::var("ISOTERRA_EDIT_PROFILE").is_ok_and(|v| v == "1") {
            let ms: Vec<String> = p
                .kernels
                .iter()
                .map(|e| event_ms(e).map_or("?".into(), |m| format!("{m:.4}")))
                .collect();
            log::info!(
                "stroke {ticket} kernels ms (fill, gather per page, brush, scatter per page, then \
                 occupancy_words, box_words, chunk_box per written chunk): {}",
                ms.join(" ")
            );
        }
        p.kernels.iter().map(event_ms).sum()
    }

    /// `Backend::device_restore`: `values` (the box grown by one, as `take_undo` returned them)
    /// scattered back into the box `lo..lo + dims`, then occupancy and boxes; nothing waited for.
    fn run_restore(&mut self, plan: &EditPlan, values: &[f32]) -> Result<(), BackendError> {
        self.edit_compute()?;
        let compute = self.compute.as_ref().expect("built above");
        let mut keep = Keep::default();
        let vbuf = input(self, values, "undo values")?;
        keep.add(&vbuf);
        let events = self.enqueue_scatter_plan(compute, plan, &plan.restore, &vbuf, &mut keep)?;
        self.queue
            .flush()
            .map_err(|e| dev_err("flushing the restore", e))?;
        if let Some(done) = events.last() {
            self.edit.in_flight.push(InFlight {
                done: done.clone(),
                _buffers: keep.0,
            });
        }
        Ok(())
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
