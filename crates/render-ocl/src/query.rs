//! Batched ray and sphere queries on the resident world (`Backend::query`): `shaders/cl/query.cl`,
//! twin of `terrain_core::reference::query`.
//!
//! Design: one program per (variant, world variant: paging and sparse storage), the render program's sources plus
//! `query.cl` (`source::query_source`) with the variant's build options; one NDRange of
//! `ceil(n / QUERY_GROUP) · QUERY_GROUP` work-items over the world buffers, the uploaded queries
//! and a poisoned result buffer (`QUERY_POISON`); only the `n` results are read back. The frame
//! uniform is a buffer of its own. Kernel time from the event's profiling interval.

use std::collections::HashMap;
use terrain_core::packed::WorldVariant;

use ocl::flags::MemFlags;
use ocl::{Buffer, Event, Kernel};

use terrain_core::backend::BackendError;
use terrain_core::config::KernelConfig;
use terrain_core::layout::{FrameUniform, QueryIn, QueryOut, QUERY_GROUP};
use terrain_core::packed::MAX_SAMPLE_PAGES;
use terrain_core::query::{QueryBatch, QueryKinds, QUERY_POISON};

use crate::backend::{dev_err, OclBackend};
use crate::compute::{event_ms, kernel_group_size};
use crate::source::{query_source, QUERY_KERNEL, QUERY_SOURCE, SOURCES};

const QUERY_WORDS: usize = std::mem::size_of::<QueryIn>() / 4;
const RESULT_WORDS: usize = std::mem::size_of::<QueryOut>() / 4;

/// The query kernels and their buffers (`capacity` queries).
#[derive(Debug, Default)]
pub(crate) struct QueryState {
    kernels: HashMap<(KernelConfig, WorldVariant, QueryKinds), Kernel>,
    frame: Option<Buffer<u32>>,
    buffers: Option<(usize, Buffer<u32>, Buffer<u32>)>,
}

impl OclBackend {
    /// Builds (once) the query program of `config` for the uploaded world's paging and a batch
    /// of `kinds`.
    pub fn prepare_query(
        &mut self,
        config: KernelConfig,
        kinds: QueryKinds,
    ) -> Result<(), BackendError> {
        let multi = self.world_variant();
        if self.query.kernels.contains_key(&(config, multi, kinds)) {
            return Ok(());
        }
        let label = format!(
            "{QUERY_KERNEL}[{}{}{}]",
            config.label(),
            multi.label(),
            kinds.label()
        );
        let mut files = SOURCES.to_vec();
        files.push(QUERY_SOURCE);
        // A/B knob (measurement): `ISOTERRA_OCL_QUERY_REGS`, the query program's own register cap,
        // `0` for none (the render kernel's by default).
        let cap = crate::backend::env_register_cap("ISOTERRA_OCL_QUERY_REGS");
        let mut options = self.variant_build_options_capped(&config, false, multi, cap);
        if let Some(d) = kinds.define() {
            options += &format!(" -D{d}=1");
        }
        let kernel = self.build_kernel(
            &label,
            &files,
            &query_source(),
            &options,
            QUERY_KERNEL,
            6 + MAX_SAMPLE_PAGES,
            1,
        )?;
        self.query.kernels.insert((config, multi, kinds), kernel);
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
        let kinds = QueryKinds::of(queries);
        self.prepare_query(kernel, kinds)?;
        if self.query.frame.is_none() {
            let words = std::mem::size_of::<FrameUniform>() / 4;
            self.query.frame = Some(self.buffer(words, "the query frame uniform")?);
        }
        if self.query.buffers.as_ref().is_none_or(|b| b.0 < n) {
            let capacity = n.next_power_of_two();
            let input = self.buffer(capacity * QUERY_WORDS, "the queries")?;
            let output = Buffer::<u32>::builder()
                .queue(self.queue.clone())
                .flags(MemFlags::new().read_write())
                .len(capacity * RESULT_WORDS)
                .build()
                .map_err(|e| dev_err("allocating the query results", e))?;
            self.query.buffers = Some((capacity, input, output));
        }
        let frame_buf = self.query.frame.as_ref().expect("made above");
        let (_, input, output) = self.query.buffers.as_ref().expect("made above");
        Self::write_frame(frame_buf, frame)?;
        Self::write(input, 0, bytemuck::cast_slice(queries), "the queries")?;
        // Poisoned, so a result the kernel never wrote cannot pass.
        Self::fill(
            output,
            0,
            n * RESULT_WORDS,
            QUERY_POISON,
            "the query results (poison)",
        )?;
        let world = self.world.as_ref().expect("checked above");
        let k = &self.query.kernels[&(kernel, self.world_variant(), kinds)];
        let set = |i: u32, b: &Buffer<u32>| {
            k.set_arg(i, b)
                .map_err(|e| dev_err(&format!("query kernel argument {i}"), e))
        };
        set(0, frame_buf)?;
        set(1, &world.records)?;
        set(2, &world.grid)?;
        set(3, &world.occupancy)?;
        for p in 0..MAX_SAMPLE_PAGES {
            set(4 + p as u32, world.samples.page(p))?;
        }
        let base = 4 + MAX_SAMPLE_PAGES as u32;
        set(base, input)?;
        set(base + 1, output)?;
        k.set_arg(base + 2, n as u32)
            .map_err(|e| dev_err("query kernel argument count", e))?;
        let group = QUERY_GROUP as usize;
        let mut event = Event::empty();
        let cmd = k
            .cmd()
            .global_work_size(n.div_ceil(group) * group)
            .enew(&mut event);
        let cmd = if kernel_group_size(k, self.device) >= group {
            cmd.local_work_size(group)
        } else {
            cmd
        };
        // SAFETY: every argument is set above to a live buffer of the size the kernel indexes: the
        // frame was checked against the uploaded world (`check_query_frame`), the query buffers hold
        // at least `n` entries and the kernel returns for work-items `>= count = n`.
        unsafe { cmd.enq() }.map_err(|e| dev_err("enqueueing the query kernel", e))?;
        let mut raw = vec![0u32; n * RESULT_WORDS];
        output
            .read(&mut raw)
            .enq()
            .map_err(|e| dev_err("reading back the query results", e))?;
        self.read_back += raw.len() as u64 * 4;
        Ok(QueryBatch {
            results: bytemuck::cast_slice(&raw).to_vec(),
            gpu_ms: event_ms(&event),
        })
    }
}
