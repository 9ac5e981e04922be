//! The world on the device, OpenCL side: allocation in the resident layout, generation into the
//! sample pages (`generate_chunk`), occupancy bits and chunk boxes (`occupancy_words`, `chunk_box`
//! in `shaders/cl/occupancy.cl`), host copies of chunks on request, and chunk writes. The recipe
//! (layout, batches, parameters) is `terrain_core::resident`, shared with the wgpu backend
//! (`render_wgpu::resident`); this module only enqueues what it lists.
//!
//! Contract: after [`OclBackend::generate_resident`] the device holds exactly what
//! `World::generate` + `upload_world` would have put there (samples, occupancy bits, kinds, boxes),
//! and nothing was read back (the device time comes from event profiling). A call that fails
//! validation (a bad spec, a chunk outside the world, a non-finite or mis-sized chunk) changes
//! nothing on the device.
//!
//! Uniform chunks: their slot is filled on the device with the packed uniform value (no transfer),
//! and their occupancy with zeros, so a slot always holds valid samples of its chunk; a fetched
//! uniform chunk reads back one sample word. The value is therefore stored at the world's precision
//! (what generation produces anyway).

use ocl::flags::MemFlags;
use ocl::Buffer;

use terrain_core::backend::BackendError;
use terrain_core::layout::{ChunkRecord, CHUNK_DENSE};
use terrain_core::layout::{GenUniform, OccParams};
use terrain_core::packed::{PackedWorld, MAX_SAMPLE_PAGES};
use terrain_core::resident::{
    chunk_from_device, occ_words, plan_generation, record_for, sample_words, GenPlan, GenSpec,
    PageBatch,
};
use terrain_core::stream::{GenParams, StreamDevice, StreamUpdate};
use terrain_core::world::{encode, Chunk, ChunkCoord, ChunkData, WorldDesc};
use terrain_core::Precision;

use crate::backend::{dev_err, DeviceWorld, OclBackend, SampleStorage};
use crate::compute::{event_ms, OccBuffers};

/// Words of one `ChunkRecord`.
const RECORD_WORDS: usize = std::mem::size_of::<ChunkRecord>() / 4;

/// The packed word of samples that all hold `value` (every lane of the word).
fn uniform_word(p: Precision, value: f32) -> u32 {
    let e = encode(p, value);
    match p {
        Precision::F32 => e,
        Precision::F16 | Precision::U16 => e | (e << 16),
        Precision::U8 => e * 0x0101_0101,
    }
}

/// Non-blocking reads of `(buffer, word offset, destination)` on `queue`, then one wait for all.
pub(crate) fn read_many(
    queue: &ocl::Queue,
    reads: &mut [(&Buffer<u32>, usize, &mut [u32])],
) -> Result<(), BackendError> {
    let mut failed = None;
    for (buf, offset, dst) in reads.iter_mut() {
        if dst.is_empty() {
            continue;
        }
        // SAFETY: non-blocking read into `dst`, which `reads` borrows mutably until this function
        // returns; it returns only after `queue.finish()`, when the device is done writing it.
        let r = unsafe {
            buf.read(&mut **dst)
                .queue(queue)
                .offset(*offset)
                .block(false)
                .enq()
        };
        if let Err(e) = r {
            failed = Some(e);
            break;
        }
    }
    let finished = queue.finish();
    if let Some(e) = failed {
        return Err(dev_err("reading back chunks", e));
    }
    finished.map_err(|e| dev_err("waiting for chunk reads", e))
}

impl OclBackend {
    /// Allocates the buffers of `packed` (records written from `records`, grid written, occupancy
    /// zeroed, samples uninitialised) and makes them the world, dropping the previous one first so
    /// that its memory is free. Returns the words written from the host.
    pub(crate) fn allocate_world(
        &mut self,
        desc: WorldDesc,
        packed: PackedWorld,
        records: &[ChunkRecord],
    ) -> Result<usize, BackendError> {
        self.world = None;
        let rec: &[u32] = bytemuck::cast_slice(records);
        let records_buf = self.buffer_with(rec, "chunk records")?;
        let grid = self.buffer_with(&packed.grid, "chunk grid")?;
        let occupancy = self.buffer(packed.occupancy_words, "occupancy")?;
        // Zero: the padding bits past a chunk's last cell stay 0, as on the host (the occupancy
        // kernel keeps bits it does not recompute).
        Self::fill(&occupancy, 0, occupancy.len(), 0, "occupancy")?;
        let mut pages = Vec::with_capacity(MAX_SAMPLE_PAGES);
        for p in 0..MAX_SAMPLE_PAGES {
            let len = packed.page_words.get(p).copied().unwrap_or(0);
            pages.push(self.buffer(len, &format!("sample page {p}"))?);
        }
        let words = rec.len() + packed.grid.len();
        self.world = Some(DeviceWorld {
            packed,
            desc,
            records: records_buf,
            grid,
            occupancy,
            samples: SampleStorage::Buffers(pages),
        });
        Ok(words)
    }

    /// Writes chunk `c`'s samples and occupancy into resident slot `i` (not its record). Returns
    /// the words written from the host.
    pub(crate) fn write_slot(&self, i: usize, c: &Chunk) -> Result<usize, BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let r = &w.packed.records[i];
        let page = w.samples.page(r.sample_page as usize);
        match &c.data {
            ChunkData::Dense { samples, occupancy } => {
                Self::write(page, r.sample_offset as usize, samples, "samples")?;
                Self::write(
                    &w.occupancy,
                    r.occ_offset as usize,
                    &occupancy.words,
                    "occupancy",
                )?;
                Ok(samples.len() + occupancy.words.len())
            }
            ChunkData::Uniform { value } => {
                Self::fill(
                    page,
                    r.sample_offset as usize,
                    sample_words(&w.desc),
                    uniform_word(w.desc.precision, *value),
                    "a uniform chunk's samples",
                )?;
                Self::fill(
                    &w.occupancy,
                    r.occ_offset as usize,
                    occ_words(w.desc.chunk_size) as usize,
                    0,
                    "a uniform chunk's occupancy",
                )?;
                Ok(0)
            }
        }
    }

    /// Enqueues `generate_chunk`, `occupancy_words` and `chunk_box` for `batches` (not waited
    /// for). Returns the per-batch buffers (the caller may drop them at once: OpenCL frees a
    /// released buffer only after the commands using it finish) and the kernels' events.
    #[allow(clippy::type_complexity)]
    fn enqueue_generation(
        &self,
        gen0: &GenUniform,
        occ0: &OccParams,
        batches: &[PageBatch],
    ) -> Result<
        (
            Vec<(
                Buffer<u32>,
                Buffer<i32>,
                Buffer<u32>,
                Buffer<u32>,
                Buffer<u32>,
            )>,
            Vec<ocl::Event>,
        ),
        BackendError,
    > {
        let compute = self.compute.as_ref().ok_or(BackendError::NoWorld)?;
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let wpc = gen0.words_per_chunk as usize;
        // Per-batch buffers live until the final wait (the kernels read them).
        let mut keep = Vec::with_capacity(batches.len());
        let mut events = Vec::with_capacity(batches.len() * 3);
        for batch in batches {
            let mut gen = *gen0;
            gen.chunk_count = batch.origins.len() as u32;
            let ubuf = self.buffer_with(
                bytemuck::cast_slice(std::slice::from_ref(&gen)),
                "generate params",
            )?;
            let origins: Vec<i32> = batch.origins.iter().flatten().copied().collect();
            let obuf = Buffer::<i32>::builder()
                .queue(self.queue.clone())
                .flags(MemFlags::new().read_only())
                .len(origins.len())
                .copy_host_slice(&origins)
                .build()
                .map_err(|e| dev_err("allocating chunk origins", e))?;
            let page = w.samples.page(batch.page);
            events.push(compute.enqueue_generate(&ubuf, &obuf, page, wpc, batch.origins.len())?);
            let mut occ = *occ0;
            occ.job_count = batch.jobs.len() as u32;
            let pbuf = self.buffer_with(
                bytemuck::cast_slice(std::slice::from_ref(&occ)),
                "occupancy params",
            )?;
            let jobs: Vec<u32> = batch.jobs.iter().flatten().copied().collect();
            let jbuf = self.buffer_with(&jobs, "occupancy jobs")?;
            let flags = self.buffer_with(
                &terrain_core::resident::occ_flags(batch.jobs.len()),
                "occupancy flags",
            )?;
            let bufs = OccBuffers {
                params: &pbuf,
                jobs: &jbuf,
                samples: page,
                occupancy: &w.occupancy,
                flags: &flags,
                records: &w.records,
            };
            events.extend(compute.enqueue_occupancy(&bufs, &occ, batch.jobs.len())?);
            keep.push((ubuf, obuf, pbuf, jbuf, flags));
        }
        Ok((keep, events))
    }

    /// `Backend::generate_world` on the device: the plan is validated before anything changes;
    /// then the resident buffers are allocated and, per sample page, `generate_chunk`,
    /// `occupancy_words` and `chunk_box` are enqueued; one wait at the end. Returns the summed
    /// kernel time (event profiling), if every kernel was timed.
    pub fn generate_resident(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
        // OpenCL has no per-dimension limit on work-group counts: every page is one dispatch.
        let plan: GenPlan = plan_generation(spec, self.max_page_words(), u32::MAX)?;
        self.ensure_compute()?;
        let records = plan.packed.records.clone();
        let words = self.allocate_world(spec.desc, plan.packed.clone(), &records)?;
        let (keep, events) = self.enqueue_generation(&plan.gen, &plan.occ, &plan.batches)?;
        self.queue
            .finish()
            .map_err(|e| dev_err("generating the world", e))?;
        drop(keep);
        let ms: Option<f64> = events.iter().map(event_ms).sum();
        // Per batch: generate_chunk, then the three occupancy kernels (`enqueue_occupancy`).
        let mut split = [0.0f64; 4];
        for (i, e) in events.iter().enumerate() {
            split[i % 4] += event_ms(e).unwrap_or(0.0);
        }
        log::debug!(
            "render-ocl: generation kernels {:.1} ms: generate_chunk {:.1}, occupancy_words {:.1}, box_words {:.1}, chunk_box {:.1}",
            split.iter().sum::<f64>(),
            split[0],
            split[1],
            split[2],
            split[3]
        );
        self.stats.full_uploads += 1;
        self.stats.last_bytes = words as u64 * 4;
        Ok(ms)
    }

    /// Host copies of resident chunks: their records first, then the samples and occupancy of the
    /// dense ones and the first sample word of the uniform ones, each batch with non-blocking reads
    /// and one wait. Chunks that are not resident are left out.
    pub fn fetch_resident(&mut self, coords: &[ChunkCoord]) -> Result<Vec<Chunk>, BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let desc = w.desc;
        let found: Vec<(ChunkCoord, usize)> = coords
            .iter()
            .filter_map(|c| w.packed.record_of(*c).map(|i| (*c, i)))
            .collect();
        if found.is_empty() {
            return Ok(Vec::new());
        }
        let mut recs = vec![0u32; RECORD_WORDS * found.len()];
        {
            let mut reads: Vec<(&Buffer<u32>, usize, &mut [u32])> = found
                .iter()
                .zip(recs.chunks_mut(RECORD_WORDS))
                .map(|((_, i), dst)| (&w.records, i * RECORD_WORDS, dst))
                .collect();
            read_many(&self.queue, &mut reads)?;
        }
        let records: Vec<ChunkRecord> = recs
            .chunks(RECORD_WORDS)
            .map(|r| bytemuck::pod_read_unaligned(bytemuck::cast_slice(r)))
            .collect();
        let wpc = sample_words(&desc);
        let occ = occ_words(desc.chunk_size) as usize;
        let mut data: Vec<(Vec<u32>, Vec<u32>)> = records
            .iter()
            .map(|r| {
                if r.kind == CHUNK_DENSE {
                    (vec![0; wpc], vec![0; occ])
                } else {
                    (vec![0; 1], Vec::new())
                }
            })
            .collect();
        let bytes: usize = recs.len() * 4
            + data
                .iter()
                .map(|(s, o)| (s.len() + o.len()) * 4)
                .sum::<usize>();
        {
            let mut reads: Vec<(&Buffer<u32>, usize, &mut [u32])> = Vec::new();
            for ((_, i), (s, o)) in found.iter().zip(data.iter_mut()) {
                // The placement comes from the layout, not from the device's record.
                let slot = &w.packed.records[*i];
                reads.push((
                    w.samples.page(slot.sample_page as usize),
                    slot.sample_offset as usize,
                    &mut s[..],
                ));
                reads.push((&w.occupancy, slot.occ_offset as usize, &mut o[..]));
            }
            read_many(&self.queue, &mut reads)?;
        }
        self.read_back += bytes as u64;
        Ok(found
            .iter()
            .zip(records.iter().zip(data))
            .map(|((c, _), (r, (s, o)))| chunk_from_device(&desc, *c, r, s, o))
            .collect())
    }

    /// Writes host chunks into their resident slots (record, samples, occupancy). Every chunk is
    /// checked first (inside the world, finite, this world's chunk size and precision), so a
    /// refused call writes nothing.
    pub fn write_resident(&mut self, chunks: &[&Chunk]) -> Result<(), BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let slots = terrain_core::resident::check_chunks(&w.desc, &w.packed, chunks)?;
        let mut words = 0;
        for (c, i) in chunks.iter().zip(slots) {
            let w = self.world.as_ref().expect("checked above");
            let r = record_for(c, &w.packed.records[i], w.desc.iso);
            Self::write(
                &w.records,
                i * RECORD_WORDS,
                bytemuck::cast_slice(std::slice::from_ref(&r)),
                "a chunk record",
            )?;
            words += RECORD_WORDS + self.write_slot(i, c)?;
        }
        self.stats.last_bytes = words as u64 * 4;
        Ok(())
    }
}

/// The device half of streaming (`terrain_core::stream::StreamDevice`: the pool layout and the
/// layout updates are computed there).
impl StreamDevice for OclBackend {
    fn pool_page_words(&self) -> usize {
        self.max_page_words()
    }

    fn allocate_pool(&mut self, desc: WorldDesc, packed: PackedWorld) -> Result<(), BackendError> {
        self.ensure_compute()?;
        let records = packed.records.clone();
        let words = self.allocate_world(desc, packed, &records)?;
        self.stats.full_uploads += 1;
        self.stats.last_bytes = words as u64 * 4;
        Ok(())
    }

    fn held_mut(&mut self) -> Option<(WorldDesc, &mut PackedWorld)> {
        self.world.as_mut().map(|w| (w.desc, &mut w.packed))
    }

    /// The changed records and the grid written, the generated slots'
    /// kernels enqueued, then the restored chunks written; nothing waited for.
    fn write_stream(
        &mut self,
        changed: &[u32],
        gen: Option<GenParams>,
        up: &StreamUpdate,
    ) -> Result<(), BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let mut words = 0;
        for s in changed {
            let r = &w.packed.records[*s as usize];
            Self::write(
                &w.records,
                *s as usize * RECORD_WORDS,
                bytemuck::cast_slice(std::slice::from_ref(r)),
                "a stream record",
            )?;
            words += RECORD_WORDS;
        }
        Self::write(&w.grid, 0, &w.packed.grid, "the stream grid")?;
        words += w.packed.grid.len();
        if let Some((gen, occ)) = gen {
            let batches =
                terrain_core::stream::slot_batches(&w.desc, &w.packed, &up.generate, usize::MAX);
            // Dropping the batch buffers is safe before the kernels finish (OpenCL's release).
            let _ = self.enqueue_generation(&gen, &occ, &batches)?;
        }
        let mut bytes = words as u64 * 4;
        let restore: Vec<&Chunk> = up.restore.iter().collect();
        if !restore.is_empty() {
            self.write_resident(&restore)?;
            bytes += self.stats.last_bytes;
        }
        self.stats.last_bytes = bytes;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use terrain_core::world::load_sample;

    #[test]
    fn uniform_words_decode_to_the_value_in_every_lane() {
        for p in Precision::ALL {
            for v in [0.0f32, 1.0, 0.25, 0.7] {
                let word = [uniform_word(p, v)];
                let lanes = 32 / (words_per_sample_bits(p));
                let want = load_sample(p, &[encode(p, v)], 0);
                for i in 0..lanes {
                    assert_eq!(load_sample(p, &word, i), want, "{p:?} {v} lane {i}");
                }
            }
        }
    }

    fn words_per_sample_bits(p: Precision) -> usize {
        match p {
            Precision::F32 => 32,
            Precision::F16 | Precision::U16 => 16,
            Precision::U8 => 8,
        }
    }
}
