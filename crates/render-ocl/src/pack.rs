//! Making a world sparsely on the device, OpenCL side: the device half
//! (`terrain_core::sparse::PackDevice`) of `terrain_core::sparse::device_generate_sparse`, with the
//! kernels `pack_table` and `pack_bricks` of `shaders/cl/pack.cl` (twin of
//! `terrain_core::reference::pack`). The recipe (strips, placement, jobs) is terrain-core's; this
//! module only enqueues what it lists.
//!
//! Design: the scratch world is the backend's own world, made by `generate_world` strip by strip
//! (`pack_generate`); the scratch tables of the last `pack_tables` and the destination pages (made
//! as `pack_copy` first names them) live in a [`PackState`] beside it. Only the chunks' headers are
//! read back (`PACK_HEADER_WORDS` words a job, one small non-blocking read per job and one wait).
//! `pack_install` cuts the destination pages to the layout's sizes (a buffer-to-buffer copy where a
//! page was made larger) and makes them the world; the regions carry their bricks' occupancy bits,
//! so the world's occupancy buffer holds nothing, and its records say it is sparse
//! (`WorldVariant::of`: the renderer's `SPARSE` variant, the refusals of fetches and edits).
//!
//! Contract: after `device_generate_sparse` the device holds exactly what
//! `upload_world_as(&spec.generate_host()?, Storage::Sparse)` puts there (records, grid, occupancy,
//! pages), so `render` gives the same pictures (tests/pack.rs).

use ocl::{Buffer, Event};

use terrain_core::backend::BackendError;
use terrain_core::layout::PACK_HEADER_WORDS;
use terrain_core::layout::{PackParams, PACK_BRICKS_GROUP, PACK_GROUP};
use terrain_core::packed::{PackedWorld, MAX_SAMPLE_PAGES};
use terrain_core::resident::GenSpec;
use terrain_core::sparse::PackDevice;
use terrain_core::world::WorldDesc;

use crate::backend::{dev_err, DeviceWorld, OclBackend, SampleStorage, UploadStats};
use crate::compute::{kernel_group_size, OclCompute, PACK_BRICKS_KERNEL, PACK_TABLE_KERNEL};
use crate::resident::read_many;

/// A packing in progress (between `pack_begin` and `pack_install`).
#[derive(Debug)]
pub(crate) struct PackState {
    /// The tables and headers of the last `pack_tables` (`scratch_words` a job).
    scratch: Option<Buffer<u32>>,
    /// The destination's pages, made as `pack_copy` names them.
    pages: Vec<Option<Buffer<u32>>>,
    /// The upload statistics before the packing (each strip's generation counts as an upload).
    stats: UploadStats,
}

impl PackState {
    /// Bytes of the buffers held.
    pub(crate) fn device_bytes(&self) -> u64 {
        let words = |b: &Buffer<u32>| b.len() as u64 * 4;
        self.scratch.as_ref().map_or(0, words) + self.pages.iter().flatten().map(words).sum::<u64>()
    }
}

fn params_words(p: &PackParams) -> &[u32] {
    bytemuck::cast_slice(std::slice::from_ref(p))
}

impl OclCompute {
    /// Enqueues `pack_table` over `job_count` jobs (one work-group of `PACK_GROUP` each); `args`
    /// are (params, jobs, samples, occupancy, records, scratch). `params` must hold a
    /// [`PackParams`] whose `job_count` is `job_count`, `jobs` 4 words per job whose sample,
    /// occupancy and record indices lie inside `samples`, `occupancy` and `records`, and `scratch`
    /// room for `scratch_words` words at every job's scratch offset.
    pub(crate) fn enqueue_pack_table(
        &self,
        args: [&Buffer<u32>; 6],
        job_count: usize,
    ) -> Result<Event, BackendError> {
        let k = &self.pack_table;
        for (i, b) in args.iter().enumerate() {
            k.set_arg(i as u32, *b)
                .map_err(|e| dev_err(&format!("{PACK_TABLE_KERNEL} argument {i}"), e))?;
        }
        let group = PACK_GROUP as usize;
        let mut event = Event::empty();
        let cmd = k
            .cmd()
            .global_work_size(job_count.max(1) * group)
            .local_work_size(group)
            .enew(&mut event);
        // SAFETY: the caller's contract above; one work-group per job (the kernel's
        // reqd_work_group_size is PACK_GROUP), groups past `job_count` write nothing.
        unsafe { cmd.enq() }.map_err(|e| dev_err("enqueueing pack_table", e))?;
        Ok(event)
    }

    /// Enqueues `pack_bricks` over `brick_space` (padded to `PACK_BRICKS_GROUP`) × `job_count`
    /// jobs; `args` are (params, jobs, samples, occupancy, scratch, destination page). Contract as
    /// [`OclCompute::enqueue_pack_table`], with the scratch holding every job's table and header
    /// and the destination room for every job's region at its destination offset.
    pub(crate) fn enqueue_pack_bricks(
        &self,
        args: [&Buffer<u32>; 6],
        brick_space: usize,
        job_count: usize,
    ) -> Result<Event, BackendError> {
        let k = &self.pack_bricks;
        for (i, b) in args.iter().enumerate() {
            k.set_arg(i as u32, *b)
                .map_err(|e| dev_err(&format!("{PACK_BRICKS_KERNEL} argument {i}"), e))?;
        }
        let group = PACK_BRICKS_GROUP as usize;
        let mut event = Event::empty();
        let cmd = k
            .cmd()
            .global_work_size([brick_space.max(1).next_multiple_of(group), job_count.max(1)])
            .enew(&mut event);
        // Work-groups of PACK_BRICKS_GROUP where the kernel allows them (it uses global ids only).
        let cmd = if kernel_group_size(k, self.queue.device()) >= group {
            cmd.local_work_size([group, 1])
        } else {
            cmd
        };
        // SAFETY: the caller's contract above; work-items past `brick_space` or `job_count` return.
        unsafe { cmd.enq() }.map_err(|e| dev_err("enqueueing pack_bricks", e))?;
        Ok(event)
    }
}

impl OclBackend {
    fn pack_state(&mut self) -> Result<&mut PackState, BackendError> {
        self.pack
            .as_mut()
            .ok_or_else(|| BackendError::Invalid("no packing in progress (pack_begin)".into()))
    }

    /// The words of the world on the device, read back (for tests and tools: every buffer of the
    /// world, whole): records, grid, occupancy and each used sample page.
    pub fn read_world(&mut self) -> Result<WorldWords, BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let read = |b: &Buffer<u32>, what: &str| {
            let mut v = vec![0u32; b.len()];
            b.read(&mut v)
                .enq()
                .map_err(|e| dev_err(&format!("reading back {what}"), e))?;
            Ok::<_, BackendError>(v)
        };
        let out = WorldWords {
            records: read(&w.records, "records")?,
            grid: read(&w.grid, "grid")?,
            occupancy: read(&w.occupancy, "occupancy")?,
            pages: (0..w.packed.page_words.len())
                .map(|p| read(w.samples.page(p), "a sample page"))
                .collect::<Result<_, _>>()?,
        };
        self.read_back += out.words() as u64 * 4;
        Ok(out)
    }
}

/// Every buffer of a world on the device ([`OclBackend::read_world`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorldWords {
    pub records: Vec<u32>,
    pub grid: Vec<u32>,
    pub occupancy: Vec<u32>,
    pub pages: Vec<Vec<u32>>,
}

impl WorldWords {
    pub fn words(&self) -> usize {
        self.records.len()
            + self.grid.len()
            + self.occupancy.len()
            + self.pages.iter().map(Vec::len).sum::<usize>()
    }
}

impl PackDevice for OclBackend {
    fn pack_page_words(&self) -> usize {
        self.max_page_words()
    }

    fn pack_generate(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
        self.generate_resident(spec)
    }

    fn pack_tables(
        &mut self,
        params: &PackParams,
        page: usize,
        jobs: &[[u32; 4]],
    ) -> Result<Vec<u32>, BackendError> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        self.pack_state()?;
        let sw = terrain_core::reference::pack::scratch_words(params) as usize;
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        if page >= w.packed.page_words.len() {
            return Err(BackendError::Invalid(format!(
                "scratch page {page} of a {}-page world",
                w.packed.page_words.len()
            )));
        }
        let total = (params.bricks_per_edge as usize).pow(3);
        let scratch_len = jobs.iter().map(|j| j[3] as usize + sw).max().unwrap_or(0);
        let mut p = *params;
        p.job_count = jobs.len() as u32;
        let pbuf = self.buffer_with(params_words(&p), "pack params")?;
        let flat: Vec<u32> = jobs.iter().flatten().copied().collect();
        let jbuf = self.buffer_with(&flat, "pack jobs")?;
        let scratch = self.buffer(scratch_len, "pack scratch")?;
        let compute = self.compute.as_ref().ok_or(BackendError::NoWorld)?;
        // Not timed: `DevicePack` reports the generation's device time only.
        let _table = compute.enqueue_pack_table(
            [
                &pbuf,
                &jbuf,
                w.samples.page(page),
                &w.occupancy,
                &w.records,
                &scratch,
            ],
            jobs.len(),
        )?;
        let hw = PACK_HEADER_WORDS as usize;
        let mut headers = vec![0u32; hw * jobs.len()];
        // The jobs' scratch areas are equally spaced (`device_generate_sparse` places job i at
        // i · scratch_words), so their headers are the rows of one strided rectangle: one read
        // instead of one a job (a thousand small reads cost ~25 µs each on the H100).
        let stride = jobs
            .get(1)
            .and_then(|j| (j[3] as usize).checked_sub(jobs[0][3] as usize))
            .unwrap_or(0);
        let strided = jobs.len() > 1
            && stride >= hw
            && jobs
                .iter()
                .enumerate()
                .all(|(i, j)| j[3] as usize == jobs[0][3] as usize + i * stride);
        if strided {
            let rows = jobs.len();
            // SAFETY: blocking read into `headers` (rows × hw words); every row lies inside
            // `scratch` (its job's scratch area, `scratch_len` above).
            unsafe {
                scratch
                    .read(&mut headers[..])
                    .queue(&self.queue)
                    .rect(
                        [jobs[0][3] as usize + total, 0, 0],
                        [0, 0, 0],
                        [hw, rows, 1],
                        stride * 4,
                        stride * 4 * rows,
                        hw * 4,
                        hw * 4 * rows,
                    )
                    .block(true)
                    .enq()
            }
            .map_err(|e| crate::backend::dev_err("reading back pack headers", e))?;
        } else {
            let mut reads: Vec<(&Buffer<u32>, usize, &mut [u32])> = jobs
                .iter()
                .zip(headers.chunks_mut(hw))
                .map(|(j, dst)| (&scratch, j[3] as usize + total, dst))
                .collect();
            read_many(&self.queue, &mut reads)?;
        }
        self.read_back += headers.len() as u64 * 4;
        self.pack_state()?.scratch = Some(scratch);
        Ok(headers)
    }

    fn pack_begin(&mut self) -> Result<(), BackendError> {
        self.pack = Some(PackState {
            scratch: None,
            pages: Vec::new(),
            stats: self.stats,
        });
        Ok(())
    }

    fn pack_copy(
        &mut self,
        params: &PackParams,
        src: usize,
        dst: usize,
        jobs: &[[u32; 4]],
    ) -> Result<(), BackendError> {
        if dst >= MAX_SAMPLE_PAGES {
            return Err(BackendError::Invalid(format!(
                "destination page {dst} (at most {MAX_SAMPLE_PAGES} pages)"
            )));
        }
        let page_words = self.pack_page_words();
        let state = self
            .pack
            .as_ref()
            .ok_or_else(|| BackendError::Invalid("no packing in progress (pack_begin)".into()))?;
        if state.pages.get(dst).is_none_or(Option::is_none) {
            let page = self.buffer(page_words, &format!("packed sample page {dst}"))?;
            let state = self.pack_state()?;
            if state.pages.len() <= dst {
                state.pages.resize_with(dst + 1, || None);
            }
            state.pages[dst] = Some(page);
        }
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        if src >= w.packed.page_words.len() {
            return Err(BackendError::Invalid(format!(
                "scratch page {src} of a {}-page world",
                w.packed.page_words.len()
            )));
        }
        let state = self.pack.as_ref().expect("checked above");
        let dst_page = state.pages[dst].as_ref().expect("made above");
        if !jobs.is_empty() {
            let scratch = state
                .scratch
                .as_ref()
                .ok_or_else(|| BackendError::Invalid("pack_copy before pack_tables".into()))?;
            let mut p = *params;
            p.job_count = jobs.len() as u32;
            let pbuf = self.buffer_with(params_words(&p), "pack params")?;
            let flat: Vec<u32> = jobs.iter().flatten().copied().collect();
            let jbuf = self.buffer_with(&flat, "pack jobs")?;
            let compute = self.compute.as_ref().ok_or(BackendError::NoWorld)?;
            // The jobs' regions must lie inside the page: their ends are not known here (the
            // host placed them from the headers), so check the starts against the page at least.
            if let Some(j) = jobs.iter().find(|j| j[2] as usize >= dst_page.len()) {
                return Err(BackendError::Invalid(format!(
                    "job {j:?}: destination offset outside the {}-word page",
                    dst_page.len()
                )));
            }
            let _bricks = compute.enqueue_pack_bricks(
                [
                    &pbuf,
                    &jbuf,
                    w.samples.page(src),
                    &w.occupancy,
                    scratch,
                    dst_page,
                ],
                p.brick_space as usize,
                jobs.len(),
            )?;
        }
        Ok(())
    }

    fn pack_install(&mut self, desc: WorldDesc, packed: PackedWorld) -> Result<(), BackendError> {
        let state = self
            .pack
            .take()
            .ok_or_else(|| BackendError::Invalid("no packing in progress (pack_begin)".into()))?;
        // The scratch world goes first, so that its memory is free for the exact-size copies.
        self.world = None;
        let cut = |b: &OclBackend, buf: Buffer<u32>, words: usize, what: &str| {
            let words = words.max(1);
            if buf.len() == words {
                return Ok(buf);
            }
            let exact = b.buffer(words, what)?;
            buf.cmd()
                .copy(&exact, Some(0), Some(words.min(buf.len())))
                .enq()
                .map_err(|e| dev_err(&format!("cutting {what}"), e))?;
            Ok::<_, BackendError>(exact)
        };
        if packed.occupancy_words != 0 {
            return Err(BackendError::Invalid(format!(
                "pack_install: {} occupancy words (a sparse layout's bits are in its regions)",
                packed.occupancy_words
            )));
        }
        // Bound by the kernels, never read for a sparse chunk.
        let occupancy = self.buffer(0, "packed occupancy")?;
        Self::fill(&occupancy, 0, occupancy.len(), 0, "packed occupancy")?;
        let mut made = state.pages.into_iter();
        let mut pages = Vec::with_capacity(MAX_SAMPLE_PAGES);
        for p in 0..MAX_SAMPLE_PAGES {
            let words = packed.page_words.get(p).copied();
            let page = match (made.next().flatten(), words) {
                (Some(b), Some(words)) => cut(self, b, words, &format!("sample page {p}"))?,
                (None, Some(words)) if words > 0 => {
                    return Err(BackendError::Invalid(format!(
                        "page {p} of the layout ({words} words) was never packed"
                    )))
                }
                _ => self.buffer(0, &format!("sample page {p}"))?,
            };
            pages.push(page);
        }
        let records = self.buffer_with(bytemuck::cast_slice(&packed.records), "chunk records")?;
        let grid = self.buffer_with(&packed.grid, "chunk grid")?;
        let host_words = records.len() + grid.len();
        self.queue
            .finish()
            .map_err(|e| dev_err("packing the world", e))?;
        self.world = Some(DeviceWorld {
            packed,
            desc,
            records,
            grid,
            occupancy,
            samples: SampleStorage::Buffers(pages),
        });
        self.last_pack = None;
        self.stats = state.stats;
        self.stats.full_uploads += 1;
        self.stats.last_bytes = host_words as u64 * 4;
        Ok(())
    }
}
