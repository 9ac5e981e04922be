//! The world on the device: the layout every GPU backend keeps it in, and the host recipe of making
//! it there — written once for both backends, which only run the dispatches it lists.
//!
//! Design choices and contract:
//! - **Resident layout.** Every chunk of the world rectangle owns a full dense slot (samples and
//!   occupancy) whatever its kind, so generation writes straight into the page buffers, an edit that
//!   turns a uniform chunk dense needs no re-layout, and `write_chunks` can replace any chunk in
//!   place. Records are in chunk-coordinate order (as `World::chunks`), slots in record order, pooled
//!   into at most `MAX_SAMPLE_PAGES` pages as `PagePolicy::Pooled` does; occupancy slot `i` starts
//!   at word `i * occ_words`.
//! - **Generation on the device** ([`GenPlan`]): per sample page, `generate_chunk` writes every
//!   chunk of that page (the origin's `w` is the chunk's slot in the page), `occupancy_words` computes
//!   its bits and the "some sample differs" flag, and `chunk_box` reduces the tight box and writes
//!   kind and box into the record. Nothing is read back; the result equals `World::generate` bit for
//!   bit (samples, bits, boxes and kinds; the tests hold both backends to it).
//! - **Host copies are fetched** ([`chunk_from_device`]) only when something needs them (a save, an
//!   edit on the host, the CPU backend), and only for the chunks asked for.

use crate::compute::GenUniform;
use crate::edit::{BrushDispatch, Stroke, StrokeError};
use crate::error::BackendError;
use crate::generator::GeneratorParams;
use crate::layout::{ChunkRecord, EditParams, OccParams, CHUNK_DENSE, NO_CHUNK};
use crate::occupancy::Occupancy;
use crate::packed::{PackError, PackedWorld, MAX_SAMPLE_PAGES};
use crate::reference::generate::density;
use crate::world::{
    load_sample, quantize, words_for, Chunk, ChunkCoord, ChunkData, Field, World, WorldDesc,
    WorldError,
};

/// A generated world as the device makes it: settings, generator, seed and chunk rectangle.
#[derive(Clone, Debug, PartialEq)]
pub struct GenSpec {
    pub desc: WorldDesc,
    pub params: GeneratorParams,
    pub seed: u64,
    /// Lowest chunk of the rectangle and its size in chunks.
    pub origin: ChunkCoord,
    pub extent: [u32; 2],
}

impl GenSpec {
    /// The world this spec describes, generated on the host (`World::generate`): the oracle of
    /// every device generation.
    pub fn generate_host(&self) -> Result<World, WorldError> {
        World::generate(
            self.desc,
            &self.params,
            self.seed,
            self.origin,
            self.extent[0],
            self.extent[1],
        )
    }

    /// The `overview` preset on this spec's world (size, precision, origin): tests and tools frame
    /// a device world with it (`scene.frame(field, w, h)`).
    pub fn overview_scene(&self) -> crate::scene::Scene {
        let mut scene = crate::scene::Scene::preset("overview").expect("the overview preset");
        scene.set_world_size(self.extent, self.desc.chunk_size);
        scene.world.precision = self.desc.precision;
        scene.world.origin = [self.origin.x, self.origin.z];
        scene
    }

    /// `Err` for what `World::generate` rejects: chunk size, iso, extent, generator parameters.
    pub fn validate(&self) -> Result<(), WorldError> {
        World::new(self.desc)?;
        let [w, d] = self.extent;
        if !(1..=4096).contains(&w) || !(1..=4096).contains(&d) {
            return Err(WorldError::Extent(w, d));
        }
        self.params.validate()?;
        Ok(())
    }

    /// Every chunk of the rectangle, in record order (x, then z, as `World::chunks`).
    pub fn coords(&self) -> Vec<ChunkCoord> {
        let [w, d] = self.extent;
        let mut v = Vec::with_capacity(w as usize * d as usize);
        for x in 0..w as i32 {
            for z in 0..d as i32 {
                v.push(ChunkCoord {
                    x: self.origin.x + x,
                    z: self.origin.z + z,
                });
            }
        }
        v
    }

    pub fn contains(&self, c: ChunkCoord) -> bool {
        let (x, z) = (
            c.x as i64 - self.origin.x as i64,
            c.z as i64 - self.origin.z as i64,
        );
        (0..self.extent[0] as i64).contains(&x) && (0..self.extent[1] as i64).contains(&z)
    }

    /// The chunk `world::generate_chunk` makes at `c`.
    pub fn chunk(&self, c: ChunkCoord) -> Chunk {
        crate::world::generate_chunk(&self.desc, &self.params, self.seed, c)
    }
}

impl Field for GenSpec {
    fn desc(&self) -> WorldDesc {
        self.desc
    }
    fn chunk_bounds(&self) -> Option<(ChunkCoord, ChunkCoord)> {
        Some((
            self.origin,
            ChunkCoord {
                x: self.origin.x + self.extent[0] as i32,
                z: self.origin.z + self.extent[1] as i32,
            },
        ))
    }
    fn sample(&self, p: [i32; 3]) -> Option<f32> {
        let n = self.desc.chunk_size as i32;
        let (lo, hi) = self.chunk_bounds()?;
        let inside = p[1] >= 0
            && p[1] <= n
            && p[0] >= lo.x * n
            && p[0] <= hi.x * n
            && p[2] >= lo.z * n
            && p[2] <= hi.z * n;
        inside.then(|| quantize(self.desc.precision, density(&self.params, self.seed, p)))
    }
}

/// Occupancy words per chunk of edge `n`.
pub fn occ_words(n: u32) -> u32 {
    Occupancy::words_for(n) as u32
}

/// The `flags` scratch of an occupancy dispatch of `jobs` jobs, as the kernels expect it before
/// they run: `OCC_FLAG_WORDS` words a job (differs 0, box low `0xFFFFFFFF`, box end 0, 0).
pub fn occ_flags(jobs: usize) -> Vec<u32> {
    [0u32, u32::MAX, 0, 0].repeat(jobs)
}

/// Workgroups of one `box_words` dispatch per job: `occ_words` words in slices of
/// `BOX_GROUP * BOX_ITEM_WORDS`.
pub fn box_slices(occ_words: u32) -> u32 {
    occ_words.div_ceil(crate::layout::BOX_GROUP * crate::layout::BOX_ITEM_WORDS)
}

/// Sample words per chunk slot.
pub fn sample_words(desc: &WorldDesc) -> usize {
    words_for(desc.precision, (desc.chunk_size as usize + 1).pow(3))
}

/// Sample words of one chunk slot and the slots one page of `max_page_words` words holds
/// (`Err` when not even one does).
pub fn slot_capacity(desc: &WorldDesc, max_page_words: usize) -> Result<(usize, usize), PackError> {
    let words = sample_words(desc);
    if words > max_page_words {
        return Err(PackError::ChunkTooLarge {
            chunk_words: words,
            max_page_words,
        });
    }
    Ok((words, max_page_words / words))
}

/// The resident layout of `coords` (sorted, distinct): every chunk a dense slot, kinds `CHUNK_DENSE`
/// and boxes empty until the device (or [`record_for`]) fills them in.
pub fn resident_layout(
    desc: &WorldDesc,
    coords: &[ChunkCoord],
    max_page_words: usize,
) -> Result<PackedWorld, PackError> {
    let (lo, end) = crate::world::bounding_rect(coords.iter().copied()).ok_or(PackError::Empty)?;
    let (gw, gd) = ((end.x - lo.x) as u32, (end.z - lo.z) as u32);
    let (words, per_page) = slot_capacity(desc, max_page_words)?;
    let pages_needed = coords.len().div_ceil(per_page);
    if pages_needed > MAX_SAMPLE_PAGES {
        return Err(PackError::OutOfPages {
            needed_bytes: coords.len() * words * 4,
            page_bytes: max_page_words * 4,
        });
    }
    let occ = occ_words(desc.chunk_size) as usize;
    let n = desc.chunk_size as i32;
    let mut grid = vec![NO_CHUNK; (gw * gd) as usize];
    let mut records = Vec::with_capacity(coords.len());
    let mut page_words = vec![0usize; pages_needed];
    for (i, c) in coords.iter().enumerate() {
        let page = i / per_page;
        records.push(ChunkRecord {
            origin_x: c.x * n,
            origin_z: c.z * n,
            y_min: 0,
            y_max: 0,
            occ_offset: (i * occ) as u32,
            sample_page: page as u32,
            sample_offset: ((i % per_page) * words) as u32,
            kind: CHUNK_DENSE,
            ..Default::default()
        });
        page_words[page] += words;
        grid[((c.z - lo.z) as u32 * gw + (c.x - lo.x) as u32) as usize] = i as u32;
    }
    Ok(PackedWorld {
        grid_origin: lo,
        grid_dims: [gw, gd],
        grid,
        records,
        coords: coords.to_vec(),
        occupancy_words: coords.len() * occ,
        page_words,
        sparse: Vec::new(),
        sparse_stats: Default::default(),
    })
}

/// The record of a host chunk in its resident slot `slot` (kind and box from the chunk).
pub fn record_for(chunk: &Chunk, slot: &ChunkRecord, iso: f32) -> ChunkRecord {
    let mut r = *slot;
    r.kind = chunk.kind(iso);
    (r.y_min, r.y_max) = match &chunk.data {
        ChunkData::Dense { occupancy, .. } => (occupancy.y_min, occupancy.y_max),
        ChunkData::Uniform { .. } => (0, 0),
    };
    r
}

/// The sample words a chunk's resident slot holds: a dense chunk's samples, or a uniform chunk's
/// value in every sample (so that an edit on the device reads it like any other slot).
pub fn slot_words<'c>(desc: &WorldDesc, chunk: &'c Chunk) -> std::borrow::Cow<'c, [u32]> {
    match &chunk.data {
        ChunkData::Dense { samples, .. } => std::borrow::Cow::Borrowed(samples),
        ChunkData::Uniform { value } => {
            let count = (desc.chunk_size as usize + 1).pow(3);
            let mut w = vec![0u32; words_for(desc.precision, count)];
            for i in 0..count {
                crate::world::store_sample(desc.precision, &mut w, i, *value);
            }
            std::borrow::Cow::Owned(w)
        }
    }
}

/// The parameters of an occupancy job over cells `lo..=hi` of `job_count` chunks.
pub fn occ_params(
    desc: &WorldDesc,
    lo: [u32; 3],
    hi: [u32; 3],
    job_count: u32,
    classify: bool,
) -> OccParams {
    OccParams {
        cell_lo: [lo[0], lo[1], lo[2], 0],
        cell_hi: [hi[0], hi[1], hi[2], 0],
        chunk_size: desc.chunk_size,
        prec: desc.precision.code(),
        iso: desc.iso,
        job_count,
        occ_words: occ_words(desc.chunk_size),
        classify: classify as u32,
        _pad0: 0,
        _pad1: 0,
    }
}

/// The dispatches of one sample page.
#[derive(Clone, Debug, PartialEq)]
pub struct PageBatch {
    pub page: usize,
    /// `generate_chunk`'s origins: world sample of the chunk's sample (0, 0, 0), `w` = slot in
    /// the page (the word offset is `w * words_per_chunk`).
    pub origins: Vec<[i32; 4]>,
    /// `occupancy_words` / `chunk_box` jobs: `(record, sample word offset, occupancy word offset, 0)`.
    pub jobs: Vec<[u32; 4]>,
}

/// Everything a backend dispatches to make a world on the device.
#[derive(Clone, Debug)]
pub struct GenPlan {
    pub packed: PackedWorld,
    pub gen: GenUniform,
    pub occ: OccParams,
    pub batches: Vec<PageBatch>,
}

impl GenPlan {
    /// Workgroups of `generate_chunk` for one batch (x, y cover the words; z the chunks), within
    /// `max_groups` per dimension.
    pub fn generate_groups(&self, batch: &PageBatch, group: u32, max_groups: u32) -> [u32; 3] {
        split_groups(
            self.gen.words_per_chunk.div_ceil(group),
            batch.origins.len() as u32,
            max_groups,
        )
    }
    /// Workgroups of `occupancy_words` for one batch.
    pub fn occupancy_groups(&self, batch: &PageBatch, group: u32, max_groups: u32) -> [u32; 3] {
        split_groups(
            self.occ.occ_words.div_ceil(group),
            batch.jobs.len() as u32,
            max_groups,
        )
    }
}

impl GenPlan {
    /// The plan's chunks regrouped nearest to `near` (world voxels x, z) first, in batches of at
    /// most `max_chunks` chunks of one page: a viewer generates them a few at a time and shows the
    /// world growing around the camera (chunks not yet made are empty: kind dense, empty box, zero
    /// samples and bits, so every kernel variant skips them).
    pub fn nearest_first(&self, near: [f64; 2], max_chunks: usize) -> Vec<PageBatch> {
        let n = self.gen.edge.saturating_sub(1) as f64;
        let mut all: Vec<(f64, usize, [i32; 4], [u32; 4])> = self
            .batches
            .iter()
            .flat_map(|b| {
                b.origins.iter().zip(&b.jobs).map(move |(o, j)| {
                    let dx = o[0] as f64 + n * 0.5 - near[0];
                    let dz = o[2] as f64 + n * 0.5 - near[1];
                    (dx * dx + dz * dz, b.page, *o, *j)
                })
            })
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.3[0].cmp(&b.3[0])));
        let mut out: Vec<PageBatch> = Vec::new();
        for (_, page, o, j) in all {
            match out.last_mut() {
                Some(b) if b.page == page && b.origins.len() < max_chunks.max(1) => {
                    b.origins.push(o);
                    b.jobs.push(j);
                }
                _ => out.push(PageBatch {
                    page,
                    origins: vec![o],
                    jobs: vec![j],
                }),
            }
        }
        out
    }
}

/// `groups` workgroups per item split over x and y (x at most `max`), `items` in z.
pub fn split_groups(groups: u32, items: u32, max: u32) -> [u32; 3] {
    let gx = groups.clamp(1, max.max(1));
    [gx, groups.div_ceil(gx), items]
}

/// The plan for generating `spec` on a device whose sample pages hold `max_page_words` words and
/// whose dispatches have at most `max_groups` workgroups per dimension.
pub fn plan_generation(
    spec: &GenSpec,
    max_page_words: usize,
    max_groups: u32,
) -> Result<GenPlan, BackendError> {
    spec.validate()
        .map_err(|e| BackendError::Invalid(e.to_string()))?;
    let coords = spec.coords();
    let packed = resident_layout(&spec.desc, &coords, max_page_words)?;
    let mut batches: Vec<PageBatch> = Vec::new();
    for (i, (r, c)) in packed.records.iter().zip(&coords).enumerate() {
        let page = r.sample_page as usize;
        if batches.last().is_none_or(|b| b.page != page) {
            batches.push(PageBatch {
                page,
                origins: Vec::new(),
                jobs: Vec::new(),
            });
        }
        let b = batches.last_mut().expect("pushed");
        let slot = b.origins.len() as i32;
        b.origins.push([r.origin_x, 0, r.origin_z, slot]);
        b.jobs.push([i as u32, r.sample_offset, r.occ_offset, 0]);
        debug_assert_eq!(*c, packed.coords[i]);
    }
    if let Some(b) = batches.iter().find(|b| b.origins.len() as u32 > max_groups) {
        return Err(BackendError::Invalid(format!(
            "{} chunks in one sample page, more than {max_groups} workgroups per dimension",
            b.origins.len()
        )));
    }
    let n = spec.desc.chunk_size;
    Ok(GenPlan {
        gen: GenUniform::new(&spec.params, spec.seed, &spec.desc, 0),
        occ: occ_params(&spec.desc, [0; 3], [n - 1; 3], 0, true),
        packed,
        batches,
    })
}

/// One chunk an edit reaches: its record and page, the edit kernels' job, and the occupancy job
/// with the chunk-local cells whose bits the edit may change.
#[derive(Clone, Debug, PartialEq)]
pub struct EditJob {
    pub coord: ChunkCoord,
    pub record: usize,
    pub page: usize,
    /// `(record, sample word offset, origin x, origin z)` (`reference::edit`).
    pub job: [i32; 4],
    /// `(record, sample word offset, occupancy word offset, 0)` (`reference::occupancy`).
    pub occ_job: [u32; 4],
    /// Occupancy parameters of this chunk: the cells that touch a written sample, classify on.
    pub occ: OccParams,
    /// Whether the written box reaches into this chunk (else it is only read by the gather).
    pub written: bool,
}

/// The device work of writing the box `lo..lo + dims` (world samples): which chunks it reads (the
/// box grown by one sample: smoothing reads neighbours) and writes, and the kernels' parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct EditPlan {
    /// `gather_box` over the box grown by one (region = src = the gathered box).
    pub gather: EditParams,
    /// `scatter_box` of the brush output (region = src = the box).
    pub scatter: EditParams,
    /// `scatter_box` of the gathered values back into the box (undo).
    pub restore: EditParams,
    /// Every resident chunk the gathered box reaches, in record order.
    pub jobs: Vec<EditJob>,
}

impl EditPlan {
    /// The box's chunks that are written.
    pub fn touched(&self) -> Vec<ChunkCoord> {
        self.jobs
            .iter()
            .filter(|j| j.written)
            .map(|j| j.coord)
            .collect()
    }

    /// The edit jobs of each sample page: `(page, jobs)`, and for scatter only written chunks.
    pub fn pages(&self, written_only: bool) -> Vec<(usize, Vec<[i32; 4]>)> {
        let mut out: Vec<(usize, Vec<[i32; 4]>)> = Vec::new();
        for j in self.jobs.iter().filter(|j| j.written || !written_only) {
            match out.iter_mut().find(|(p, _)| *p == j.page) {
                Some((_, v)) => v.push(j.job),
                None => out.push((j.page, vec![j.job])),
            }
        }
        out
    }

    /// The largest scatter word range of a job (the scatter dispatch's extent).
    pub fn job_words(&self, p: &EditParams) -> u32 {
        self.jobs
            .iter()
            .filter_map(|j| crate::reference::edit::scatter_range(p, j.job))
            .map(|(a, b)| b - a + 1)
            .max()
            .unwrap_or(0)
    }
}

/// The plan for writing the world-sample box `lo..lo + dims` of the resident world `packed`.
pub fn plan_box(desc: &WorldDesc, packed: &PackedWorld, lo: [i32; 3], dims: [u32; 3]) -> EditPlan {
    let n = desc.chunk_size as i32;
    let g_lo = [lo[0] - 1, lo[1] - 1, lo[2] - 1];
    let g_dims = [dims[0] + 2, dims[1] + 2, dims[2] + 2];
    let params =
        |region_lo: [i32; 3], region_dims: [u32; 3], src_lo: [i32; 3], src_dims: [u32; 3]| {
            EditParams {
                region_lo: [region_lo[0], region_lo[1], region_lo[2], 0],
                region_dims: [region_dims[0], region_dims[1], region_dims[2], 0],
                src_lo: [src_lo[0], src_lo[1], src_lo[2], 0],
                src_dims: [src_dims[0], src_dims[1], src_dims[2], 0],
                chunk_size: desc.chunk_size,
                prec: desc.precision.code(),
                job_count: 0,
                job_words: 0,
            }
        };
    let gather = params(g_lo, g_dims, g_lo, g_dims);
    let mut scatter = params(lo, dims, lo, dims);
    let mut restore = params(lo, dims, g_lo, g_dims);
    let occ_n = occ_words(desc.chunk_size);
    let mut jobs = Vec::new();
    for (i, (r, c)) in packed.records.iter().zip(&packed.coords).enumerate() {
        // A streamed pool keeps chunks outside its window: only the grid's chunks are edited.
        if packed.record_of(*c) != Some(i) {
            continue;
        }
        let job = [i as i32, r.sample_offset as i32, r.origin_x, r.origin_z];
        if crate::reference::edit::local_box(&gather, job).is_none() {
            continue;
        }
        let written = crate::reference::edit::local_box(&scatter, job);
        // Cells with a corner in the written box: local samples lo - 1 ..= hi, as cells.
        let (clo, chi) = match written {
            Some((a, b)) => (
                [(a[0] - 1).max(0), (a[1] - 1).max(0), (a[2] - 1).max(0)],
                [b[0].min(n - 1), b[1].min(n - 1), b[2].min(n - 1)],
            ),
            None => ([0; 3], [0; 3]),
        };
        let mut occ = occ_params(
            desc,
            [clo[0] as u32, clo[1] as u32, clo[2] as u32],
            [chi[0] as u32, chi[1] as u32, chi[2] as u32],
            1,
            true,
        );
        occ.occ_words = occ_n;
        jobs.push(EditJob {
            coord: *c,
            record: i,
            page: r.sample_page as usize,
            job,
            occ_job: [i as u32, r.sample_offset, r.occ_offset, 0],
            occ,
            written: written.is_some(),
        });
    }
    let mut plan = EditPlan {
        gather,
        scatter,
        restore,
        jobs,
    };
    scatter.job_words = plan.job_words(&scatter);
    restore.job_words = plan.job_words(&restore);
    plan.scatter = scatter;
    plan.restore = restore;
    plan
}

/// A stroke's device work: the brush kernel's dispatch and the plan of its box.
#[derive(Clone, Debug, PartialEq)]
pub struct StrokePlan {
    pub brush: BrushDispatch,
    pub plan: EditPlan,
}

/// The device work of `stroke` on the resident world `packed` (`None`: the stroke misses it).
pub fn plan_stroke(
    desc: &WorldDesc,
    packed: &PackedWorld,
    stroke: &Stroke,
) -> Result<Option<StrokePlan>, StrokeError> {
    let lo = packed.grid_origin;
    let hi = ChunkCoord {
        x: lo.x + packed.grid_dims[0] as i32,
        z: lo.z + packed.grid_dims[1] as i32,
    };
    let Some(brush) = BrushDispatch::for_bounds(desc, (lo, hi), stroke)? else {
        return Ok(None);
    };
    let plan = plan_box(desc, packed, brush.box_lo(), brush.box_dims());
    Ok(Some(StrokePlan { brush, plan }))
}

/// A device edit's undo: the box it wrote and the values of the box grown by one it replaced
/// (read back off the frame's critical path by the backend; `values` empty until they arrive).
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceUndo {
    pub lo: [i32; 3],
    pub dims: [u32; 3],
    /// The backend's handle of the values' read-back.
    pub ticket: u64,
}

/// The record index of every chunk of `chunks` in the resident world `packed`, after checking each
/// (inside the world, finite, this world's chunk size and precision), so that a refused call
/// writes nothing. Both backends' `write_chunks` start with it.
pub fn check_chunks(
    desc: &WorldDesc,
    packed: &PackedWorld,
    chunks: &[&Chunk],
) -> Result<Vec<usize>, BackendError> {
    let mut slots = Vec::with_capacity(chunks.len());
    for c in chunks {
        let i = packed.record_of(c.coord).ok_or_else(|| {
            BackendError::Invalid(format!(
                "chunk ({}, {}) is not part of the world on the device",
                c.coord.x, c.coord.z
            ))
        })?;
        if let ChunkData::Dense { samples, occupancy } = &c.data {
            if samples.len() != sample_words(desc)
                || occupancy.words.len() != occ_words(desc.chunk_size) as usize
            {
                return Err(BackendError::Invalid(format!(
                    "chunk ({}, {}) does not have this world's chunk size or precision",
                    c.coord.x, c.coord.z
                )));
            }
        }
        c.check_finite(desc)
            .map_err(|e| BackendError::Invalid(e.to_string()))?;
        slots.push(i);
    }
    Ok(slots)
}

/// Checks undo values for the plan's gathered box (`take_undo`'s values): the right count, and
/// finite or [`crate::reference::brush::BRUSH_ABSENT`]. Both backends' `device_restore` start
/// with it.
pub fn check_undo_values(plan: &EditPlan, values: &[f32]) -> Result<(), BackendError> {
    let g = plan.gather.region_dims;
    if values.len() as u64 != g[0] as u64 * g[1] as u64 * g[2] as u64 {
        return Err(BackendError::Invalid(format!(
            "{} undo values for a {}x{}x{} box",
            values.len(),
            g[0],
            g[1],
            g[2]
        )));
    }
    let absent = crate::reference::brush::BRUSH_ABSENT.to_bits();
    if values
        .iter()
        .any(|v| !v.is_finite() && v.to_bits() != absent)
    {
        return Err(BackendError::Invalid("undo values must be finite".into()));
    }
    Ok(())
}

/// The word offset of pixel `(x, y)`'s distance in a display buffer of `w × h` (colours first),
/// or the error of a pixel outside the frame.
pub fn display_dist_word(w: u32, h: u32, x: u32, y: u32) -> Result<u64, BackendError> {
    if x >= w || y >= h {
        return Err(BackendError::Invalid(format!(
            "pixel ({x}, {y}) outside the {w}x{h} frame"
        )));
    }
    Ok(w as u64 * h as u64 + y as u64 * w as u64 + x as u64)
}

/// The host chunk of a resident slot from the words read back: `samples` (the slot's sample words;
/// for a uniform kind at least the first word) and `occupancy` (the slot's occupancy words).
pub fn chunk_from_device(
    desc: &WorldDesc,
    coord: ChunkCoord,
    record: &ChunkRecord,
    samples: Vec<u32>,
    occupancy: Vec<u32>,
) -> Chunk {
    let data = if record.kind == CHUNK_DENSE {
        ChunkData::Dense {
            samples,
            occupancy: Occupancy::from_words(desc.chunk_size, occupancy),
        }
    } else {
        ChunkData::Uniform {
            value: load_sample(desc.precision, &samples, 0),
        }
    };
    Chunk { coord, data }
}

/// A stroke applied on the device.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceEdit {
    /// Chunks whose samples the stroke's box reaches (written on the device).
    pub touched: Vec<ChunkCoord>,
    pub undo: DeviceUndo,
}

/// The device half of the resident world's edit and query paths. [`crate::Backend`]'s
/// `device_stroke`, `take_undo`, `device_restore`, `edit_gpu_ms` and `query` are provided on top
/// of it ([`device_stroke`], [`device_restore`], [`device_query`]: the checks and plans, written
/// once); a GPU backend implements only what its API forces — running the planned work — and
/// hands itself out through `Backend::device_world`.
pub trait DeviceWorld {
    /// The backend's name in errors.
    fn name(&self) -> &'static str;
    /// The world on the device: its description and layout (`None`: no world).
    fn held(&self) -> Option<(&WorldDesc, &PackedWorld)>;
    /// The most sample words one edit box (the gathered box) may hold on this device.
    fn max_box_words(&self) -> u64;
    /// Runs the planned stroke: gather, brush, scatter, occupancy and boxes, with the replaced
    /// values read back off the critical path for undo.
    fn run_stroke(&mut self, sp: &StrokePlan) -> Result<DeviceEdit, BackendError>;
    /// The values a stroke replaced ([`crate::Backend::take_undo`]).
    fn take_undo(&mut self, ticket: u64) -> Result<Vec<f32>, BackendError>;
    /// Device time of stroke `ticket`, once its read-back has arrived.
    fn edit_gpu_ms(&mut self, ticket: u64) -> Option<f64>;
    /// Scatters checked undo `values` back by `plan.restore` (some job writes), then occupancy and
    /// boxes; nothing waited for.
    fn run_restore(&mut self, plan: &EditPlan, values: &[f32]) -> Result<(), BackendError>;
    /// Answers a checked, non-empty batch of queries in one dispatch.
    fn run_query(
        &mut self,
        frame: &crate::layout::FrameUniform,
        kernel: crate::config::KernelConfig,
        queries: &[crate::layout::QueryIn],
    ) -> Result<crate::query::QueryBatch, BackendError>;
}

/// The held world, unless there is none or it is stored sparsely (the resident edit paths address
/// dense slots).
fn check_edit(d: &dyn DeviceWorld) -> Result<(&WorldDesc, &PackedWorld), BackendError> {
    let (desc, packed) = d.held().ok_or(BackendError::NoWorld)?;
    crate::error::refuse_sparse(d.name(), crate::packed::WorldVariant::of(packed))?;
    Ok((desc, packed))
}

/// `Err` unless the plan's gathered box fits one buffer of the device.
fn check_box(d: &dyn DeviceWorld, plan: &EditPlan) -> Result<(), BackendError> {
    let g = plan.gather.region_dims;
    let words = g[0] as u64 * g[1] as u64 * g[2] as u64;
    if words > d.max_box_words() {
        return Err(BackendError::Invalid(format!(
            "the edit's box ({}x{}x{} samples) is larger than one buffer this device binds ({} \
             words)",
            g[0],
            g[1],
            g[2],
            d.max_box_words()
        )));
    }
    Ok(())
}

/// `Backend::device_stroke` of a GPU backend: plan ([`plan_stroke`]), check, run.
pub fn device_stroke(
    d: &mut dyn DeviceWorld,
    stroke: &Stroke,
) -> Result<Option<DeviceEdit>, BackendError> {
    let (desc, packed) = check_edit(d)?;
    let Some(sp) =
        plan_stroke(desc, packed, stroke).map_err(|e| BackendError::Invalid(e.to_string()))?
    else {
        return Ok(None);
    };
    check_box(d, &sp.plan)?;
    d.run_stroke(&sp).map(Some)
}

/// `Backend::device_restore` of a GPU backend: `values` (the box grown by one, as `take_undo`
/// returned them) back into the box `lo..lo + dims`; returns the chunks written.
pub fn device_restore(
    d: &mut dyn DeviceWorld,
    lo: [i32; 3],
    dims: [u32; 3],
    values: &[f32],
) -> Result<Vec<ChunkCoord>, BackendError> {
    let (desc, packed) = check_edit(d)?;
    let plan = plan_box(desc, packed, lo, dims);
    check_box(d, &plan)?;
    check_undo_values(&plan, values)?;
    if !plan.jobs.iter().any(|j| j.written) {
        return Ok(Vec::new());
    }
    d.run_restore(&plan, values)?;
    Ok(plan.touched())
}

/// `Backend::query` of a GPU backend: the batch checked against the held world, an empty batch
/// answered without a dispatch.
pub fn device_query(
    d: &mut dyn DeviceWorld,
    frame: &crate::layout::FrameUniform,
    kernel: crate::config::KernelConfig,
    queries: &[crate::layout::QueryIn],
) -> Result<crate::query::QueryBatch, BackendError> {
    crate::query::check_query_batch(frame, kernel, queries, d.held())?;
    if queries.is_empty() {
        return Ok(crate::query::QueryBatch {
            results: Vec::new(),
            gpu_ms: None,
        });
    }
    d.run_query(frame, kernel, queries)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Precision;

    fn spec(n: u32, extent: [u32; 2]) -> GenSpec {
        GenSpec {
            desc: WorldDesc {
                chunk_size: n,
                precision: Precision::U16,
                iso: 0.5,
            },
            params: GeneratorParams::default(),
            seed: 11,
            origin: ChunkCoord { x: -2, z: 3 },
            extent,
        }
    }

    #[test]
    fn layout_pools_slots_and_orders_like_the_world() {
        let s = spec(8, [3, 2]);
        let world = World::generate(s.desc, &s.params, s.seed, s.origin, 3, 2).unwrap();
        let host: Vec<ChunkCoord> = world.chunks().map(|c| c.coord).collect();
        assert_eq!(host, s.coords());
        let words = sample_words(&s.desc);
        let p = resident_layout(&s.desc, &s.coords(), words * 4).unwrap();
        assert_eq!(p.page_words, vec![4 * words, 2 * words]);
        assert_eq!(p.records[5].sample_page, 1);
        assert_eq!(p.records[5].sample_offset as usize, words);
        assert_eq!(p.grid_dims, [3, 2]);
        for (i, c) in p.coords.iter().enumerate() {
            assert_eq!(p.record_of(*c), Some(i));
        }
        assert!(matches!(
            resident_layout(&s.desc, &s.coords(), words - 1),
            Err(PackError::ChunkTooLarge { .. })
        ));
        assert!(matches!(
            resident_layout(&s.desc, &[s.origin; 13], words),
            Err(PackError::OutOfPages { .. })
        ));
    }

    #[test]
    fn plan_covers_every_chunk_once() {
        let s = spec(8, [4, 5]);
        let words = sample_words(&s.desc);
        let plan = plan_generation(&s, words * 7, 65535).unwrap();
        let total: usize = plan.batches.iter().map(|b| b.origins.len()).sum();
        assert_eq!(total, 20);
        for b in &plan.batches {
            for (k, (o, j)) in b.origins.iter().zip(&b.jobs).enumerate() {
                assert_eq!(o[3] as usize, k);
                assert_eq!(j[1] as usize, k * words);
                let r = &plan.packed.records[j[0] as usize];
                assert_eq!((r.origin_x, r.origin_z), (o[0], o[2]));
                assert_eq!(r.sample_page as usize, b.page);
            }
        }
        let mut bad = s.clone();
        bad.extent = [0, 1];
        assert!(plan_generation(&bad, words * 7, 65535).is_err());
    }

    #[test]
    fn nearest_first_keeps_every_chunk_once() {
        let s = spec(8, [5, 4]);
        let words = sample_words(&s.desc);
        let plan = plan_generation(&s, words * 7, 65535).unwrap();
        let near = [
            s.origin.x as f64 * 8.0 + 20.0,
            s.origin.z as f64 * 8.0 + 4.0,
        ];
        let b = plan.nearest_first(near, 3);
        let mut seen: Vec<[u32; 4]> = b.iter().flat_map(|b| b.jobs.clone()).collect();
        assert_eq!(seen.len(), 20);
        assert!(b.iter().all(|b| b.origins.len() <= 3));
        let first = b[0].origins[0];
        assert!((first[0] as f64 + 4.0 - near[0]).abs() <= 4.0, "{first:?}");
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 20);
        for batch in &b {
            for (o, j) in batch.origins.iter().zip(&batch.jobs) {
                let r = &plan.packed.records[j[0] as usize];
                assert_eq!(
                    (r.origin_x, r.origin_z, r.sample_page as usize),
                    (o[0], o[2], batch.page)
                );
            }
        }
    }

    #[test]
    fn procedural_samples_match_generated_chunks() {
        let s = spec(8, [2, 2]);
        let world = World::generate(s.desc, &s.params, s.seed, s.origin, 2, 2).unwrap();
        for p in [[-16, 3, 24], [-9, 8, 31], [0, 0, 40], [-8, 5, 24]] {
            assert_eq!(Field::sample(&s, p), world.sample(p), "{p:?}");
        }
        assert_eq!(Field::sample(&s, [-17, 3, 24]), None);
    }
}
