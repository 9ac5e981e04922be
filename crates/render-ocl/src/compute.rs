//! GPU compute kernels beside the renderer: chunk generation (`generate_chunk` in
//! `shaders/cl/generate.cl`, twin of `terrain_core::reference::generate` and of the sample packing of
//! `terrain_core::world`), occupancy bits and chunk boxes (`occupancy_words`, `chunk_box` in
//! `shaders/cl/occupancy.cl`, twin of `terrain_core::reference::occupancy`), the brush (`brush` in
//! `shaders/cl/brush.cl`, twin of `terrain_core::reference::brush`) and the resident-edit kernels
//! (`fill_absent`, `gather_box`, `scatter_box` in `shaders/cl/edit.cl`, twin of
//! `terrain_core::reference::edit`), and the sparse packing kernels (`pack_table`, `pack_bricks` in
//! `shaders/cl/pack.cl`, twin of `terrain_core::reference::pack`; host in `crate::pack`).
//!
//! Design: [`OclCompute`] shares the renderer's context and profiling queue ([`OclCompute::new`]
//! takes an [`OclBackend`]) and builds its own program from [`COMPUTE_SOURCES`] with
//! `-D GENERATE_KERNELS=1` (the render program, [`crate::source::SOURCES`], is unchanged: it compiles
//! only the hashes of generate.cl). Buffers are made per call (one-shot jobs: generating a world,
//! applying a stroke). GPU time is the kernel event's profiling interval (start → end). The
//! generation and occupancy dispatches are also enqueued without any read-back by the backend's own
//! `OclCompute` when it makes a world on the device (`crate::resident`); the occupancy kernels run
//! on their own only through [`OclCompute::occupancy`] (one chunk, for tests and tools). Likewise the
//! edit kernels and the brush are enqueued back to back, with nothing read back in between, by the
//! backend's device strokes (`crate::edit`); [`OclCompute::gather`] and [`OclCompute::scatter`] run
//! the edit kernels on one host-supplied sample page (for tests and tools).
//!
//! Contract: [`OclCompute::generate_chunks`] returns exactly the chunks `world::generate_chunk`
//! returns, [`OclCompute::occupancy`] exactly what `reference::occupancy::run_occupancy` returns,
//! [`OclCompute::brush`] exactly the samples `reference::brush::run_brush` returns, and
//! [`OclCompute::gather`] / [`OclCompute::scatter`] exactly what `reference::edit::gather_box` /
//! `scatter_box` make of every job, bit for bit:
//! the same float operations in the same order, no contraction (`FP_CONTRACT OFF`, no
//! `-cl-mad-enable` or fast-math options), constants from their f32 bit patterns.

use ocl::core::{
    CommandQueueInfo, CommandQueueInfoResult, KernelWorkGroupInfo, KernelWorkGroupInfoResult,
    ProfilingInfo,
};
use ocl::flags::{CommandQueueProperties, MemFlags};
use ocl::{Buffer, Device, Event, Kernel, OclPrm, Queue};

use terrain_core::backend::BackendError;
use terrain_core::generator::GeneratorParams;
use terrain_core::layout::BrushUniform;
use terrain_core::layout::{ChunkRecord, EditParams, OccParams, BOX_GROUP, EDIT_GROUP, OCC_GROUP};
use terrain_core::world::{words_for, WorldDesc, WorldError};
use terrain_core::Precision;

use crate::backend::OclBackend;
use crate::source::{check_defines, concat_sources, SourceFile};

macro_rules! cl_file {
    ($name:literal) => {
        SourceFile {
            path: concat!("shaders/cl/", $name),
            text: include_str!(concat!("../../../shaders/cl/", $name)),
        }
    };
}

/// The compute program's sources in concatenation order: the shared constants and structs
/// (`PRECISION_*`, `OccParams`, `ChunkRecord`), vec3.h (`dot3`, `clamp_f32`, `f32_to_u32`), the
/// generator, the occupancy kernels (they decode with generate.cl's `decode`), the brush, the edit
/// kernels (they use generate.cl's `encode` / `per_word` and occupancy.cl's `load_sample`), the
/// packing kernels (the same two helpers).
pub const COMPUTE_SOURCES: [SourceFile; 7] = [
    cl_file!("shared.h"),
    cl_file!("vec3.h"),
    cl_file!("generate.cl"),
    cl_file!("occupancy.cl"),
    cl_file!("brush.cl"),
    cl_file!("edit.cl"),
    cl_file!("pack.cl"),
];

/// The define that compiles generate.cl's generation code (it defaults to 0 in the render program).
pub const COMPUTE_DEFINES: &str = "-D GENERATE_KERNELS=1";
/// Kernel names.
pub const GENERATE_KERNEL: &str = "generate_chunk";
pub const OCCUPANCY_KERNEL: &str = "occupancy_words";
pub const SLICES_KERNEL: &str = "box_words";
pub const BOX_KERNEL: &str = "chunk_box";
pub const BRUSH_KERNEL: &str = "brush";
pub const FILL_KERNEL: &str = "fill_absent";
pub const GATHER_KERNEL: &str = "gather_box";
pub const SCATTER_KERNEL: &str = "scatter_box";
pub const PACK_TABLE_KERNEL: &str = "pack_table";
pub const PACK_BRICKS_KERNEL: &str = "pack_bricks";

/// The compute program's complete source.
pub fn compute_source() -> String {
    concat_sources(&COMPUTE_SOURCES)
}

/// f32 constants the kernels spell as bit patterns, with the Rust expression they stand for (a test
/// checks each against Rust and against the source text).
pub fn kernel_constants() -> [(&'static str, u32, f32); 6] {
    [
        ("INV_CAVE_PROFILE_BITS", 0x4164_9249, 1.0f32 / 0.07f32),
        ("INV_65535_BITS", 0x3780_0080, 1.0f32 / 65535.0),
        ("INV_255_BITS", 0x3b80_8081, 1.0f32 / 255.0),
        (
            "BRUSH_ABSENT",
            0xff61_b1e6,
            terrain_core::reference::brush::BRUSH_ABSENT,
        ),
        ("INV_27", 0x3d17_b426, 1.0f32 / 27.0),
        (
            "EDIT_ABSENT_BITS",
            0xff61_b1e6,
            terrain_core::reference::brush::BRUSH_ABSENT,
        ),
    ]
}

pub use terrain_core::compute::{
    uniform_value, BrushOutput, ComputeDevice, ComputeError, GenOctave, GenUniform,
    GeneratedChunks, GeneratedSamples,
};

pub(crate) fn dev(what: &str, e: impl std::fmt::Display) -> BackendError {
    BackendError::Device {
        backend: "ocl",
        message: format!("{what}: {e}"),
    }
}

/// The buffers of one occupancy dispatch ([`OclCompute::enqueue_occupancy`]).
pub(crate) struct OccBuffers<'a> {
    pub params: &'a Buffer<u32>,
    pub jobs: &'a Buffer<u32>,
    pub samples: &'a Buffer<u32>,
    pub occupancy: &'a Buffer<u32>,
    pub flags: &'a Buffer<u32>,
    pub records: &'a Buffer<u32>,
}

/// What [`OclCompute::occupancy`] returns: the chunk's new occupancy words and the record fields
/// `chunk_box` wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyOutput {
    pub words: Vec<u32>,
    pub kind: u32,
    pub y_min: u32,
    pub y_max: u32,
    /// Both kernels' device time, if the queue profiles.
    pub gpu_ms: Option<f64>,
}

/// `CL_KERNEL_WORK_GROUP_SIZE` of `kernel` on `device` (0 if the driver does not say).
pub(crate) fn kernel_group_size(kernel: &Kernel, device: Device) -> usize {
    match ocl::core::get_kernel_work_group_info(
        kernel.as_core(),
        device,
        KernelWorkGroupInfo::WorkGroupSize,
    ) {
        Ok(KernelWorkGroupInfoResult::WorkGroupSize(s)) => s,
        _ => 0,
    }
}

/// The compute kernels on an OpenCL device.
pub struct OclCompute {
    pub(crate) queue: Queue,
    max_alloc_words: usize,
    pub(crate) generate: Kernel,
    pub(crate) occupancy: Kernel,
    pub(crate) box_words: Kernel,
    pub(crate) chunk_box: Kernel,
    brush: Kernel,
    fill: Kernel,
    gather: Kernel,
    scatter: Kernel,
    pub(crate) pack_table: Kernel,
    pub(crate) pack_bricks: Kernel,
}

impl std::fmt::Debug for OclCompute {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OclCompute")
            .field("max_alloc_words", &self.max_alloc_words)
            .finish_non_exhaustive()
    }
}

/// Milliseconds between an event's start and end, if the queue profiles.
pub(crate) fn event_ms(event: &Event) -> Option<f64> {
    let ns = |info| event.profiling_info(info).ok().and_then(|r| r.time().ok());
    match (ns(ProfilingInfo::Start), ns(ProfilingInfo::End)) {
        (Some(s), Some(e)) if e >= s => Some((e - s) as f64 * 1e-6),
        _ => None,
    }
}

impl OclCompute {
    /// Builds the compute program on `backend`'s device (options: the backend's base options plus
    /// [`COMPUTE_DEFINES`]) and shares its context and profiling queue.
    pub fn new(backend: &OclBackend) -> Result<OclCompute, ComputeError> {
        check_defines(&COMPUTE_SOURCES).map_err(|errs| BackendError::Build {
            kernel: "compute".into(),
            log: errs
                .iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("\n"),
        })?;
        // A/B knob (measurement): `ISOTERRA_OCL_COMPUTE_REGS`, the compute program's own register
        // cap, `0` for none (the render kernel's cap by default; it costs generation nothing).
        let cap = crate::backend::env_register_cap("ISOTERRA_OCL_COMPUTE_REGS");
        let options = format!(
            "{} {COMPUTE_DEFINES}",
            backend.base_build_options_capped(cap)
        );
        let program = backend.build_program("compute", &compute_source(), &options)?;
        let queue = backend.queue().clone();
        let generate = Kernel::builder()
            .program(&program)
            .name(GENERATE_KERNEL)
            .queue(queue.clone())
            .arg(None::<&Buffer<u32>>)
            .arg(None::<&Buffer<i32>>)
            .arg(None::<&Buffer<u32>>)
            .build()
            .map_err(|e| dev("creating kernel generate_chunk", e))?;
        let buffers = |name: &str, count: usize| {
            let mut b = Kernel::builder();
            b.program(&program).name(name).queue(queue.clone());
            for _ in 0..count {
                b.arg(None::<&Buffer<u32>>);
            }
            b.build()
                .map_err(|e| dev(&format!("creating kernel {name}"), e))
        };
        // (params, jobs, samples, occupancy, flags), (params, jobs, occupancy, flags) and
        // (params, jobs, samples, flags, records).
        let occupancy = buffers(OCCUPANCY_KERNEL, 5)?;
        let box_words = buffers(SLICES_KERNEL, 4)?;
        let chunk_box = buffers(BOX_KERNEL, 5)?;
        let brush = Kernel::builder()
            .program(&program)
            .name(BRUSH_KERNEL)
            .queue(queue.clone())
            .arg(None::<&Buffer<u32>>)
            .arg(None::<&Buffer<f32>>)
            .arg(None::<&Buffer<f32>>)
            .arg(None::<&Buffer<f32>>)
            .build()
            .map_err(|e| dev("creating kernel brush", e))?;
        let fill = Kernel::builder()
            .program(&program)
            .name(FILL_KERNEL)
            .queue(queue.clone())
            .arg(None::<&Buffer<u32>>)
            .arg(None::<&Buffer<f32>>)
            .build()
            .map_err(|e| dev("creating kernel fill_absent", e))?;
        // (params, jobs, page, values) for both.
        let edit = |name: &str| {
            Kernel::builder()
                .program(&program)
                .name(name)
                .queue(queue.clone())
                .arg(None::<&Buffer<u32>>)
                .arg(None::<&Buffer<i32>>)
                .arg(None::<&Buffer<u32>>)
                .arg(None::<&Buffer<f32>>)
                .build()
                .map_err(|e| dev(&format!("creating kernel {name}"), e))
        };
        let gather = edit(GATHER_KERNEL)?;
        let scatter = edit(SCATTER_KERNEL)?;
        // (params, jobs, samples, occupancy, records, scratch) and (params, jobs, samples,
        // scratch, destination page).
        let pack_table = buffers(PACK_TABLE_KERNEL, 6)?;
        let pack_bricks = buffers(PACK_BRICKS_KERNEL, 6)?;
        Ok(OclCompute {
            queue,
            max_alloc_words: backend.device_page_words(),
            generate,
            occupancy,
            box_words,
            chunk_box,
            brush,
            fill,
            gather,
            scatter,
            pack_table,
            pack_bricks,
        })
    }

    /// Whether calls report `gpu_ms` (the queue profiles; `OclBackend` always creates it so).
    pub fn has_timestamps(&self) -> bool {
        matches!(
            self.queue.info(CommandQueueInfo::Properties),
            Ok(CommandQueueInfoResult::Properties(p))
                if p.contains(CommandQueueProperties::PROFILING_ENABLE)
        )
    }

    fn buffer<T: OclPrm>(
        &self,
        what: &str,
        data: &[T],
        flags: MemFlags,
    ) -> Result<Buffer<T>, BackendError> {
        let one = [T::default()];
        let data = if data.is_empty() { &one[..] } else { data };
        Buffer::<T>::builder()
            .queue(self.queue.clone())
            .flags(flags)
            .len(data.len())
            .copy_host_slice(data)
            .build()
            .map_err(|e| dev(&format!("allocating {what}"), e))
    }

    fn output<T: OclPrm>(
        &self,
        what: &str,
        len: usize,
        poison: T,
    ) -> Result<Buffer<T>, BackendError> {
        let b = Buffer::<T>::builder()
            .queue(self.queue.clone())
            .flags(MemFlags::new().write_only())
            .len(len.max(1))
            .build()
            .map_err(|e| dev(&format!("allocating {what}"), e))?;
        // Poisoned, so a value the kernel never wrote cannot pass as a result.
        b.cmd()
            .fill(poison, None)
            .enq()
            .map_err(|e| dev(&format!("poisoning {what}"), e))?;
        Ok(b)
    }

    /// Enqueues `generate_chunk` over `chunks` origins (`origins[k].w`: the chunk's slot in `out`,
    /// whose words start at `w * words_per_chunk`). `params` must hold a [`GenUniform`] whose
    /// `chunk_count` is `chunks`, `origins` 4 ints per chunk, and `out` room for every slot named.
    pub(crate) fn enqueue_generate(
        &self,
        params: &Buffer<u32>,
        origins: &Buffer<i32>,
        out: &Buffer<u32>,
        words_per_chunk: usize,
        chunks: usize,
    ) -> Result<Event, BackendError> {
        let k = &self.generate;
        k.set_arg(0, params).map_err(|e| dev("argument 0", e))?;
        k.set_arg(1, origins).map_err(|e| dev("argument 1", e))?;
        k.set_arg(2, out).map_err(|e| dev("argument 2", e))?;
        let mut event = Event::empty();
        let cmd = k
            .cmd()
            .global_work_size([words_per_chunk.next_multiple_of(64), chunks])
            .enew(&mut event);
        // SAFETY: the arguments are live buffers of the sizes the kernel indexes (the caller's
        // contract above): the uniform (48 words), 4 ints per chunk, `words_per_chunk` words per slot.
        unsafe { cmd.enq() }.map_err(|e| dev("enqueueing generate_chunk", e))?;
        Ok(event)
    }

    /// Enqueues `occupancy_words`, `box_words`, then `chunk_box`, over the `job_count` jobs of
    /// `b.jobs` (4 words each: record, sample word offset, occupancy word offset, 0). `b.params`
    /// must hold `occ` with `job_count` = `job_count`, `b.flags` the scratch `terrain_core::resident::occ_flags(job_count)`, and the
    /// offsets of every job must lie inside `b.samples`, `b.occupancy` and `b.records`. Returns the
    /// three kernels' events.
    pub(crate) fn enqueue_occupancy(
        &self,
        b: &OccBuffers<'_>,
        occ: &OccParams,
        job_count: usize,
    ) -> Result<[Event; 3], BackendError> {
        let occ_words = occ.occ_words;
        // occupancy_words: one work-group of OCC_GROUP per brick that meets the cell box.
        let bricks = terrain_core::reference::occupancy::box_brick_count(occ);
        let set = |k: &Kernel, name: &str, args: &[&Buffer<u32>]| {
            for (i, a) in args.iter().enumerate() {
                k.set_arg(i as u32, *a)
                    .map_err(|e| dev(&format!("{name} argument {i}"), e))?;
            }
            Ok::<(), BackendError>(())
        };
        set(
            &self.occupancy,
            OCCUPANCY_KERNEL,
            &[b.params, b.jobs, b.samples, b.occupancy, b.flags],
        )?;
        set(
            &self.box_words,
            SLICES_KERNEL,
            &[b.params, b.jobs, b.occupancy, b.flags],
        )?;
        set(
            &self.chunk_box,
            BOX_KERNEL,
            &[b.params, b.jobs, b.samples, b.flags, b.records],
        )?;
        let group = OCC_GROUP as usize;
        let mut words_event = Event::empty();
        let cmd = self
            .occupancy
            .cmd()
            .global_work_size([(bricks as usize).max(1) * group, job_count])
            .local_work_size([group, 1])
            .enew(&mut words_event);
        // SAFETY: the caller's contract above: every index the kernel forms (job < job_count, the
        // words of the cell box's bricks, below occ_words, at the job's offsets) lies inside the
        // buffers; work-groups of OCC_GROUP (the kernel's reqd_work_group_size).
        unsafe { cmd.enq() }.map_err(|e| dev("enqueueing occupancy_words", e))?;
        let mut slices_event = Event::empty();
        let box_group = BOX_GROUP as usize;
        let slices = terrain_core::resident::box_slices(occ_words) as usize;
        let cmd = self
            .box_words
            .cmd()
            .global_work_size([slices * box_group, job_count])
            .local_work_size([box_group, 1])
            .enew(&mut slices_event);
        // SAFETY: as above; work-groups of BOX_GROUP (the kernel's reqd_work_group_size), words
        // past `occ_words` are not read, the scratch holds OCC_FLAG_WORDS words per job.
        unsafe { cmd.enq() }.map_err(|e| dev("enqueueing box_words", e))?;
        let mut box_event = Event::empty();
        let cmd = self
            .chunk_box
            .cmd()
            .global_work_size(job_count)
            .enew(&mut box_event);
        // SAFETY: as above; one work-item per job.
        unsafe { cmd.enq() }.map_err(|e| dev("enqueueing chunk_box", e))?;
        Ok([words_event, slices_event, box_event])
    }

    /// One chunk through `occupancy_words` and `chunk_box` (for tests and tools; the world on the
    /// device uses the same dispatches): `samples` are the chunk's packed samples, `occupancy` its
    /// current words (bits outside `params.cell_lo..=cell_hi` are kept). Returns the new words and
    /// the record fields the kernels wrote, as `reference::occupancy::run_occupancy` does.
    pub fn occupancy(
        &self,
        params: &OccParams,
        samples: &[u32],
        occupancy: &[u32],
    ) -> Result<OccupancyOutput, ComputeError> {
        let n = params.chunk_size;
        if !(2..=256).contains(&n) {
            return Err(WorldError::ChunkSize(n).into());
        }
        let prec = Precision::ALL
            .into_iter()
            .find(|p| p.code() == params.prec)
            .ok_or_else(|| ComputeError::Invalid(format!("precision code {}", params.prec)))?;
        let want = words_for(prec, (n as usize + 1).pow(3));
        let occ_words = terrain_core::resident::occ_words(n);
        if samples.len() != want || occupancy.len() != occ_words as usize {
            return Err(ComputeError::Invalid(format!(
                "{} sample words and {} occupancy words; a {n}-chunk at {prec:?} has {want} and {occ_words}",
                samples.len(),
                occupancy.len()
            )));
        }
        let mut p = *params;
        p.job_count = 1;
        p.occ_words = occ_words;
        let ro = MemFlags::new().read_only();
        let rw = MemFlags::new().read_write();
        let pbuf = self.buffer(
            "occupancy params",
            bytemuck::cast_slice(std::slice::from_ref(&p)),
            ro,
        )?;
        let jbuf = self.buffer("occupancy jobs", &[0u32, 0, 0, 0], ro)?;
        let sbuf = self.buffer("samples", samples, ro)?;
        let obuf = self.buffer("occupancy", occupancy, rw)?;
        let fbuf = self.buffer("occupancy flags", &terrain_core::resident::occ_flags(1), rw)?;
        // Poisoned, so a record field the kernel never wrote cannot pass.
        const RECORD_WORDS: usize = std::mem::size_of::<ChunkRecord>() / 4;
        let rbuf = self.buffer("chunk record", &[0xFFFF_FFFFu32; RECORD_WORDS], rw)?;
        let bufs = OccBuffers {
            params: &pbuf,
            jobs: &jbuf,
            samples: &sbuf,
            occupancy: &obuf,
            flags: &fbuf,
            records: &rbuf,
        };
        let events = self.enqueue_occupancy(&bufs, &p, 1)?;
        let mut words = vec![0u32; occupancy.len()];
        obuf.read(&mut words)
            .enq()
            .map_err(|e| dev("reading back occupancy", e))?;
        let mut rec = [0u32; RECORD_WORDS];
        rbuf.read(&mut rec[..])
            .enq()
            .map_err(|e| dev("reading back the record", e))?;
        let r: ChunkRecord = bytemuck::cast(rec);
        let gpu_ms = events.iter().map(event_ms).sum::<Option<f64>>();
        Ok(OccupancyOutput {
            words,
            kind: r.kind,
            y_min: r.y_min,
            y_max: r.y_max,
            gpu_ms,
        })
    }
}

/// What [`OclCompute::gather`] returns: the gathered box (`region_dims`, x fastest), decoded,
/// `BRUSH_ABSENT` where no job's chunk holds a sample.
#[derive(Clone, Debug, PartialEq)]
pub struct GatherOutput {
    pub values: Vec<f32>,
    /// Both kernels' device time, if the queue profiles.
    pub gpu_ms: Option<f64>,
}

/// What [`OclCompute::scatter`] returns: the whole sample page after the scatter.
#[derive(Clone, Debug, PartialEq)]
pub struct ScatterOutput {
    pub words: Vec<u32>,
    pub gpu_ms: Option<f64>,
}

/// The precision of a `PRECISION_*` code.
pub(crate) fn precision_of(code: u32) -> Option<Precision> {
    Precision::ALL.into_iter().find(|p| p.code() == code)
}

/// Elements of a box of `dims` (u64, so that no product overflows).
pub(crate) fn box_len(dims: [u32; 4]) -> u64 {
    dims[0] as u64 * dims[1] as u64 * dims[2] as u64
}

/// The global size of an edit kernel: `items` padded to `EDIT_GROUP` (at least one group) × `jobs`
/// (at least 1; the kernels return for a job index ≥ `job_count`).
fn edit_global(items: usize, jobs: usize) -> [usize; 2] {
    let g = EDIT_GROUP as usize;
    [items.max(1).next_multiple_of(g), jobs.max(1)]
}

impl OclCompute {
    /// Sets `args` on `k`, enqueues it over `global` (work-groups of `EDIT_GROUP` × 1 where the
    /// kernel allows them) and returns its event.
    ///
    /// # Safety
    /// Every index the kernel forms for this global size must lie inside the buffers.
    unsafe fn enqueue_edit(
        &self,
        k: &Kernel,
        name: &str,
        set: impl FnOnce(&Kernel) -> ocl::Result<()>,
        global: [usize; 2],
    ) -> Result<Event, BackendError> {
        set(k).map_err(|e| dev(&format!("{name} arguments"), e))?;
        let mut event = Event::empty();
        let cmd = k.cmd().global_work_size(global).enew(&mut event);
        let group = EDIT_GROUP as usize;
        let cmd = if kernel_group_size(k, self.queue.device()) >= group {
            cmd.local_work_size([group, 1])
        } else {
            cmd
        };
        // SAFETY: the caller's contract.
        unsafe { cmd.enq() }.map_err(|e| dev(&format!("enqueueing {name}"), e))?;
        Ok(event)
    }

    /// Enqueues `fill_absent` over the `region_dims` box of the [`EditParams`] in `params`;
    /// `values` must hold at least that many floats.
    pub(crate) fn enqueue_fill(
        &self,
        params: &Buffer<u32>,
        values: &Buffer<f32>,
        elements: usize,
    ) -> Result<Event, BackendError> {
        // SAFETY: work-item g writes values[g] only for g < region elements ≤ values.len()
        // (the caller's contract).
        unsafe {
            self.enqueue_edit(
                &self.fill,
                FILL_KERNEL,
                |k| {
                    k.set_arg(0, params)?;
                    k.set_arg(1, values)
                },
                edit_global(elements, 1),
            )
        }
    }

    /// Enqueues `gather_box` over `elements` (the region's element count) × `job_count` jobs.
    /// `params` must hold an [`EditParams`] whose `job_count` is `job_count`, `jobs` 4 ints per job
    /// whose sample word offset starts a whole chunk slot inside `page`, and `values` room for the
    /// region.
    pub(crate) fn enqueue_gather(
        &self,
        params: &Buffer<u32>,
        jobs: &Buffer<i32>,
        page: &Buffer<u32>,
        values: &Buffer<f32>,
        elements: usize,
        job_count: usize,
    ) -> Result<Event, BackendError> {
        // SAFETY: the caller's contract above: reads stay inside each job's slot (local sample
        // index ≤ (n + 1)³ - 1), writes inside the region.
        unsafe {
            self.enqueue_edit(
                &self.gather,
                GATHER_KERNEL,
                |k| {
                    k.set_arg(0, params)?;
                    k.set_arg(1, jobs)?;
                    k.set_arg(2, page)?;
                    k.set_arg(3, values)
                },
                edit_global(elements, job_count),
            )
        }
    }

    /// Enqueues `scatter_box` over `words` (at least the largest `scatter_range` of the jobs) ×
    /// `job_count` jobs. Contract as [`OclCompute::enqueue_gather`], with `values` holding the
    /// `src_dims` box.
    pub(crate) fn enqueue_scatter(
        &self,
        params: &Buffer<u32>,
        jobs: &Buffer<i32>,
        page: &Buffer<u32>,
        values: &Buffer<f32>,
        words: usize,
        job_count: usize,
    ) -> Result<Event, BackendError> {
        // SAFETY: the caller's contract above: each work-item rewrites one word of its job's
        // scatter range (inside the slot) and reads `values` inside the src box.
        unsafe {
            self.enqueue_edit(
                &self.scatter,
                SCATTER_KERNEL,
                |k| {
                    k.set_arg(0, params)?;
                    k.set_arg(1, jobs)?;
                    k.set_arg(2, page)?;
                    k.set_arg(3, values)
                },
                edit_global(words, job_count),
            )
        }
    }

    /// Enqueues `brush` over the box `dims`. `uniform` must hold a [`BrushUniform`] with these
    /// dims and a valid `point_count`, `points` that many points (4 floats each), `input` the
    /// `(dims + 2)³` snapshot and `out` room for the box.
    pub(crate) fn enqueue_brush(
        &self,
        uniform: &Buffer<u32>,
        points: &Buffer<f32>,
        input: &Buffer<f32>,
        out: &Buffer<f32>,
        dims: [u32; 3],
    ) -> Result<Event, BackendError> {
        let k = &self.brush;
        k.set_arg(0, uniform).map_err(|e| dev("argument 0", e))?;
        k.set_arg(1, points).map_err(|e| dev("argument 1", e))?;
        k.set_arg(2, input).map_err(|e| dev("argument 2", e))?;
        k.set_arg(3, out).map_err(|e| dev("argument 3", e))?;
        let g = |d: u32| (d as usize).max(1).next_multiple_of(4);
        let mut event = Event::empty();
        let cmd = k
            .cmd()
            .global_work_size([g(dims[0]), g(dims[1]), g(dims[2])])
            .enew(&mut event);
        // SAFETY: the caller's contract above (uniform 20 words, `point_count` points of 4 floats,
        // the (dims + 2)³ snapshot, dims output); items outside the box return.
        unsafe { cmd.enq() }.map_err(|e| dev("enqueueing brush", e))?;
        Ok(event)
    }

    /// Checks an edit dispatch over one page of `page_words` words: a valid chunk size and
    /// precision, every job's slot inside the page, boxes this device allocates. Returns the words
    /// of one slot.
    fn check_edit(
        &self,
        params: &EditParams,
        jobs: &[[i32; 4]],
        page_words: usize,
    ) -> Result<usize, ComputeError> {
        let n = params.chunk_size;
        if !(2..=256).contains(&n) {
            return Err(WorldError::ChunkSize(n).into());
        }
        let prec = precision_of(params.prec)
            .ok_or_else(|| ComputeError::Invalid(format!("precision code {}", params.prec)))?;
        let slot = words_for(prec, (n as usize + 1).pow(3));
        for j in jobs {
            if j[1] < 0 || j[1] as usize + slot > page_words {
                return Err(ComputeError::Invalid(format!(
                    "job {j:?}: a {slot}-word slot at word {} is not inside the {page_words}-word page",
                    j[1]
                )));
            }
        }
        for (what, dims) in [("region", params.region_dims), ("src", params.src_dims)] {
            if box_len(dims) > self.max_alloc_words as u64 {
                return Err(ComputeError::Invalid(format!(
                    "the {what} box {dims:?} is larger than this device allocates"
                )));
            }
        }
        Ok(slot)
    }

    /// `fill_absent`, then `gather_box` over `jobs` (one sample page, `page`), on the device: the
    /// region box of `params` as `reference::edit` gathers it (every job's `gather_box` over every
    /// element, the last job that holds an element writing it; jobs agree on shared samples).
    pub fn gather(
        &self,
        params: &EditParams,
        jobs: &[[i32; 4]],
        page: &[u32],
    ) -> Result<GatherOutput, ComputeError> {
        self.check_edit(params, jobs, page.len())?;
        let count = box_len(params.region_dims) as usize;
        if count == 0 {
            return Ok(GatherOutput {
                values: Vec::new(),
                gpu_ms: None,
            });
        }
        let mut p = *params;
        p.job_count = jobs.len() as u32;
        let ro = MemFlags::new().read_only();
        let pbuf = self.buffer(
            "edit params",
            bytemuck::cast_slice(std::slice::from_ref(&p)),
            ro,
        )?;
        let flat: Vec<i32> = jobs.iter().flatten().copied().collect();
        let jbuf = self.buffer("edit jobs", &flat, ro)?;
        let page_buf = self.buffer("sample page", page, ro)?;
        // Poisoned with a NaN pattern no decode produces, so an element fill_absent missed fails.
        let values = self.output("gathered values", count, f32::from_bits(0x7FC0_DEAD))?;
        let fill = self.enqueue_fill(&pbuf, &values, count)?;
        let gather = self.enqueue_gather(&pbuf, &jbuf, &page_buf, &values, count, jobs.len())?;
        let mut out = vec![0f32; count];
        values
            .read(&mut out)
            .enq()
            .map_err(|e| dev("reading back the gathered values", e))?;
        Ok(GatherOutput {
            values: out,
            gpu_ms: [fill, gather].iter().map(event_ms).sum(),
        })
    }

    /// `scatter_box` of `values` (the `src` box of `params`) over `jobs` of one sample page
    /// `page`, on the device: the page with every word of every job's `scatter_range` replaced by
    /// `reference::edit::scatter_box`'s word (words outside the ranges unchanged).
    pub fn scatter(
        &self,
        params: &EditParams,
        jobs: &[[i32; 4]],
        page: &[u32],
        values: &[f32],
    ) -> Result<ScatterOutput, ComputeError> {
        self.check_edit(params, jobs, page.len())?;
        if values.len() as u64 != box_len(params.src_dims) {
            return Err(ComputeError::Invalid(format!(
                "{} values for a {:?} src box",
                values.len(),
                params.src_dims
            )));
        }
        let mut p = *params;
        p.job_count = jobs.len() as u32;
        let words = jobs
            .iter()
            .filter_map(|j| terrain_core::reference::edit::scatter_range(&p, *j))
            .map(|(a, b)| (b - a + 1) as usize)
            .max()
            .unwrap_or(0);
        if words == 0 || page.is_empty() {
            return Ok(ScatterOutput {
                words: page.to_vec(),
                gpu_ms: None,
            });
        }
        let ro = MemFlags::new().read_only();
        let pbuf = self.buffer(
            "edit params",
            bytemuck::cast_slice(std::slice::from_ref(&p)),
            ro,
        )?;
        let flat: Vec<i32> = jobs.iter().flatten().copied().collect();
        let jbuf = self.buffer("edit jobs", &flat, ro)?;
        let page_buf = self.buffer("sample page", page, MemFlags::new().read_write())?;
        let vbuf = self.buffer("scatter values", values, ro)?;
        let event = self.enqueue_scatter(&pbuf, &jbuf, &page_buf, &vbuf, words, jobs.len())?;
        let mut out = vec![0u32; page.len()];
        page_buf
            .read(&mut out)
            .enq()
            .map_err(|e| dev("reading back the sample page", e))?;
        Ok(ScatterOutput {
            words: out,
            gpu_ms: event_ms(&event),
        })
    }
}

impl ComputeDevice for OclCompute {
    /// Generates the packed samples of one chunk per entry of `origins` (world sample of the chunk's
    /// sample (0, 0, 0)): sample `(x, y, z)` is `quantize(density(params, seed, origin + (x, y, z)))`
    /// for `0 ≤ x, y, z ≤ desc.chunk_size`, packed at `desc.precision`. One dispatch per batch that
    /// fits the device's largest allocation.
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
        let wpc = GenUniform::new(params, seed, desc, 0).words_per_chunk as usize;
        if wpc > self.max_alloc_words {
            return Err(ComputeError::Invalid(format!(
                "one chunk needs {wpc} words, more than this device allocates ({})",
                self.max_alloc_words
            )));
        }
        let per_dispatch = (self.max_alloc_words / wpc).clamp(1, u32::MAX as usize);
        let mut words = Vec::with_capacity(wpc * origins.len());
        let mut total_ms = 0.0;
        let mut timed = true;
        let mut dispatches = 0;
        for batch in origins.chunks(per_dispatch) {
            let uniform = GenUniform::new(params, seed, desc, batch.len() as u32);
            // `w`: the chunk's slot in the output buffer.
            let o: Vec<i32> = batch
                .iter()
                .enumerate()
                .flat_map(|(k, p)| [p[0], p[1], p[2], k as i32])
                .collect();
            let ubuf = self.buffer(
                "generate params",
                bytemuck::cast_slice::<GenUniform, u32>(std::slice::from_ref(&uniform)),
                MemFlags::new().read_only(),
            )?;
            let obuf = self.buffer("chunk origins", &o, MemFlags::new().read_only())?;
            let out = self.output("generated samples", wpc * batch.len(), 0xFFFF_FFFFu32)?;
            let event = self.enqueue_generate(&ubuf, &obuf, &out, wpc, batch.len())?;
            let mut raw = vec![0u32; wpc * batch.len()];
            out.read(&mut raw)
                .enq()
                .map_err(|e| dev("reading back generated samples", e))?;
            match event_ms(&event) {
                Some(m) => total_ms += m,
                None => timed = false,
            }
            words.extend_from_slice(&raw);
            dispatches += 1;
        }
        Ok(GeneratedSamples {
            words_per_chunk: wpc,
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
        let ubuf = self.buffer(
            "brush uniform",
            bytemuck::cast_slice::<BrushUniform, u32>(std::slice::from_ref(u)),
            MemFlags::new().read_only(),
        )?;
        let pbuf = self.buffer(
            "brush points",
            bytemuck::cast_slice::<[f32; 4], f32>(points),
            MemFlags::new().read_only(),
        )?;
        let ibuf = self.buffer("brush input", input, MemFlags::new().read_only())?;
        let out = self.output("brush output", count, f32::from_bits(0xFFFF_FFFF))?;
        let event = self.enqueue_brush(&ubuf, &pbuf, &ibuf, &out, [dx, dy, dz])?;
        let mut samples = vec![0f32; count];
        out.read(&mut samples)
            .enq()
            .map_err(|e| dev("reading back the brush output", e))?;
        Ok(BrushOutput {
            samples,
            gpu_ms: event_ms(&event),
        })
    }

    fn max_buffer_words(&self) -> u64 {
        self.max_alloc_words as u64
    }
}
