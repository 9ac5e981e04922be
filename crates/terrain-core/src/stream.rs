//! Streamed worlds without edges: chunks are made on the device ahead of the camera, within a
//! per-update budget, into a bounded pool of resident slots, and the least recently seen are
//! reused when the pool is full.
//!
//! # The window and the pool
//! The kernels see a square **window** of `2r + 1` chunks a side centred on the camera's chunk: the
//! chunk grid of the frame (`FrameUniform.grid`) and of the backend's layout. Each window cell holds
//! the record (slot) of its chunk or `NO_CHUNK` while the chunk is not made yet; records outside the
//! window are never reached. The **pool** has a fixed number of slots (allocated once by
//! [`Backend::stream_begin`]: device memory is flat from the first frame). A slot keeps its chunk
//! after the chunk leaves the window, so flying back over it costs nothing until the slot is needed;
//! then the slot seen least recently (`last_seen`, the update counter) is reused.
//!
//! # Order and budget
//! Each [`Streamer::update`] makes at most `budget` chunks: those of the window that are missing,
//! the ones in the view frustum first, nearest first within each group (ties by coordinate, so the
//! order is deterministic). A chunk made by the device from the seed is bit-identical whenever it is
//! made again (the generator is a pure function of seed and coordinate).
//!
//! # Edits
//! The caller reports edited chunks ([`Streamer::mark_edited`]). When an edited chunk leaves the
//! window (while the backend's grid still holds it), its host copy is fetched and kept in the
//! streamer's [`ChunkStore`] (memory, or a world file); a chunk that comes back is written from
//! there instead of being generated. Nothing edited is lost to eviction.
//!
//! # A pool too small for the window
//! The window is shrunk to the largest radius whose `(2r + 1)²` chunks fit the pool (at least one
//! chunk): the view distance degrades visibly and is reported ([`StreamStats::radius`]); there is
//! no panic and no access outside the pool. A pool of zero slots is refused.

use std::collections::HashMap;

use crate::backend::{Backend, BackendError};
use crate::camera::{visible_chunks, Camera};
use crate::generator::GeneratorParams;
use crate::layout::{ChunkRecord, GenUniform, OccParams, CHUNK_AIR, CHUNK_DENSE, NO_CHUNK};
use crate::packed::{PackError, PackedWorld, MAX_SAMPLE_PAGES};
use crate::resident::{occ_params, occ_words, sample_words, PageBatch};
use crate::world::{
    generate_chunk, quantize, rect_coords, Chunk, ChunkCoord, ChunkData, Field, WorldDesc,
    WorldError,
};

/// Largest window radius (chunks): a window of 257 × 257 chunks.
pub const MAX_RADIUS: u32 = 128;

/// What a streamed world is made from: its settings, generator and seed.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamSource {
    pub desc: WorldDesc,
    pub params: GeneratorParams,
    pub seed: u64,
}

impl StreamSource {
    /// `Err` for what a generated world rejects (chunk size, iso, generator parameters).
    pub fn validate(&self) -> Result<(), String> {
        crate::world::World::new(self.desc).map_err(|e: WorldError| e.to_string())?;
        self.params.validate().map_err(|e| e.to_string())
    }

    /// The chunk the generator makes at `c` (what the device makes, bit for bit).
    pub fn chunk(&self, c: ChunkCoord) -> Chunk {
        generate_chunk(&self.desc, &self.params, self.seed, c)
    }
}

/// Where edited chunks live while they are not resident.
pub trait ChunkStore {
    fn save(&mut self, chunk: &Chunk) -> Result<(), String>;
    fn load(&mut self, c: ChunkCoord) -> Result<Option<Chunk>, String>;
    /// Every chunk held (for a final save).
    fn coords(&self) -> Vec<ChunkCoord>;
}

/// A [`ChunkStore`] in memory.
#[derive(Clone, Debug, Default)]
pub struct MemoryStore {
    pub chunks: HashMap<ChunkCoord, Chunk>,
}

impl ChunkStore for MemoryStore {
    fn save(&mut self, chunk: &Chunk) -> Result<(), String> {
        self.chunks.insert(chunk.coord, chunk.clone());
        Ok(())
    }
    fn load(&mut self, c: ChunkCoord) -> Result<Option<Chunk>, String> {
        Ok(self.chunks.get(&c).cloned())
    }
    fn coords(&self) -> Vec<ChunkCoord> {
        let mut v: Vec<ChunkCoord> = self.chunks.keys().copied().collect();
        v.sort();
        v
    }
}

/// Streaming settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamConfig {
    /// Window radius in chunks (window side `2r + 1`).
    pub radius: u32,
    /// Resident slots (at least the window's `(2r + 1)²` for the full view distance).
    pub pool: usize,
    /// Chunks made per update, at most.
    pub budget: usize,
}

impl StreamConfig {
    /// A pool of the window plus one ring of spare slots.
    pub fn with_radius(radius: u32, budget: usize) -> StreamConfig {
        let side = 2 * radius as usize + 3;
        StreamConfig {
            radius,
            pool: side * side,
            budget,
        }
    }

    pub fn validate(&self) -> Result<(), BackendError> {
        if self.radius > MAX_RADIUS {
            return Err(BackendError::Invalid(format!(
                "stream radius {} is more than {MAX_RADIUS} chunks",
                self.radius
            )));
        }
        if self.pool == 0 || self.pool > (2 * MAX_RADIUS as usize + 3).pow(2) {
            return Err(BackendError::Invalid(format!(
                "a stream pool of {} slots (1 to {} allowed)",
                self.pool,
                (2 * MAX_RADIUS as usize + 3).pow(2)
            )));
        }
        if self.budget == 0 {
            return Err(BackendError::Invalid(
                "a stream budget of 0 chunks per update makes nothing".into(),
            ));
        }
        Ok(())
    }
}

/// The largest radius ≤ `radius` whose window fits `slots` slots.
pub fn fitting_radius(radius: u32, slots: usize) -> u32 {
    let mut r = radius;
    while r > 0 && (2 * r as usize + 1).pow(2) > slots {
        r -= 1;
    }
    r
}

/// One update for a backend: the new window grid, slots given a new chunk, and how each is filled.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamUpdate {
    pub grid_origin: ChunkCoord,
    pub grid_dims: [u32; 2],
    /// `grid[z * w + x]`: slot or `NO_CHUNK`.
    pub grid: Vec<u32>,
    /// `(slot, chunk)`: the slot's record is rewritten (origin, empty box) for its new chunk.
    pub assign: Vec<(u32, ChunkCoord)>,
    /// Slots (all in `assign`) the device generates from the source.
    pub generate: Vec<u32>,
    /// Host chunks (all in `assign`) written into their slots: edited chunks coming back.
    pub restore: Vec<Chunk>,
}

/// What an update did, and the pool's state after it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StreamStats {
    pub update: u64,
    /// The window radius in use (less than asked when the pool is too small).
    pub radius: u32,
    pub generated: usize,
    pub restored: usize,
    /// Slots that held a chunk and were given another.
    pub evicted: usize,
    /// Edited chunks fetched and stored as they left the window.
    pub saved: usize,
    /// Slots holding a chunk.
    pub resident: usize,
    pub pool: usize,
    /// Window cells still without their chunk after this update.
    pub missing: usize,
}

#[derive(Clone, Copy, Debug, Default)]
struct Slot {
    coord: Option<ChunkCoord>,
    last_seen: u64,
    edited: bool,
}

/// The host half of streaming (one for every backend): decides what each slot holds.
pub struct Streamer {
    source: StreamSource,
    cfg: StreamConfig,
    radius: u32,
    slots: Vec<Slot>,
    slot_of: HashMap<ChunkCoord, u32>,
    store: Box<dyn ChunkStore>,
    window: (ChunkCoord, [u32; 2]),
    update: u64,
    last: StreamStats,
}

impl std::fmt::Debug for Streamer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Streamer")
            .field("cfg", &self.cfg)
            .field("radius", &self.radius)
            .field("last", &self.last)
            .finish()
    }
}

impl Streamer {
    /// Allocates the pool on `be` and returns the streamer (nothing resident yet).
    pub fn begin(
        be: &mut dyn Backend,
        source: StreamSource,
        cfg: StreamConfig,
        store: Box<dyn ChunkStore>,
    ) -> Result<Streamer, BackendError> {
        cfg.validate()?;
        source.validate().map_err(BackendError::Invalid)?;
        let want = fitting_radius(cfg.radius, cfg.pool);
        let side = 2 * want + 1;
        let slots = be.stream_begin(&source, cfg.pool, [side, side])?;
        if slots == 0 {
            return Err(BackendError::Invalid(
                "the device has room for no stream slot".into(),
            ));
        }
        let radius = fitting_radius(want, slots);
        if radius < cfg.radius {
            log::warn!(
                "stream: a pool of {slots} slots holds a window of radius {radius}, not {} \
                 (view distance reduced)",
                cfg.radius
            );
        }
        Ok(Streamer {
            source,
            cfg,
            radius,
            slots: vec![Slot::default(); slots],
            slot_of: HashMap::new(),
            store,
            window: (ChunkCoord { x: 0, z: 0 }, [2 * radius + 1; 2]),
            update: 0,
            last: StreamStats {
                radius,
                pool: slots,
                ..Default::default()
            },
        })
    }

    pub fn source(&self) -> &StreamSource {
        &self.source
    }
    pub fn config(&self) -> StreamConfig {
        self.cfg
    }
    pub fn radius(&self) -> u32 {
        self.radius
    }
    pub fn stats(&self) -> StreamStats {
        self.last
    }
    /// The window as `(origin, dims)`.
    pub fn window(&self) -> (ChunkCoord, [u32; 2]) {
        self.window
    }
    /// Chunks resident now, by slot (`None`: free).
    pub fn slot_coords(&self) -> Vec<Option<ChunkCoord>> {
        self.slots.iter().map(|s| s.coord).collect()
    }
    /// The window's resident chunks (z, then x).
    pub fn resident_in_window(&self) -> Vec<ChunkCoord> {
        let (o, dims) = self.window;
        let mut v = rect_coords(o, dims);
        v.retain(|c| self.is_resident(*c));
        v
    }

    /// Whether `c` is resident.
    pub fn is_resident(&self, c: ChunkCoord) -> bool {
        self.slot_of.contains_key(&c)
    }

    /// Records that the chunks in `coords` were changed on the device (an edit): they are fetched
    /// and stored before their slots are reused.
    pub fn mark_edited(&mut self, coords: &[ChunkCoord]) {
        for c in coords {
            if let Some(&s) = self.slot_of.get(c) {
                self.slots[s as usize].edited = true;
            }
        }
    }

    /// Fetches and stores every edited resident chunk (e.g. before quitting); returns how many.
    pub fn save_all(&mut self, be: &mut dyn Backend) -> Result<usize, BackendError> {
        let coords: Vec<ChunkCoord> = self
            .slots
            .iter()
            .filter(|s| s.edited)
            .filter_map(|s| s.coord)
            .filter(|c| self.in_window(*c))
            .collect();
        self.save(be, &coords)
    }

    /// Moves every stored chunk into `store` and keeps edits there from now on.
    pub fn replace_store(&mut self, mut store: Box<dyn ChunkStore>) -> Result<(), BackendError> {
        for c in self.store.coords() {
            if let Some(chunk) = self.store.load(c).map_err(BackendError::Invalid)? {
                store.save(&chunk).map_err(BackendError::Invalid)?;
            }
        }
        self.store = store;
        Ok(())
    }

    /// Chunks in the store (edited chunks kept off the device or saved).
    pub fn stored_count(&self) -> usize {
        self.store.coords().len()
    }

    /// Ends the stream: stores every edited resident chunk and hands back the store (a restart
    /// begins a new stream with it).
    pub fn finish(mut self, be: &mut dyn Backend) -> Result<Box<dyn ChunkStore>, BackendError> {
        self.save_all(be)?;
        Ok(self.store)
    }

    fn save(&mut self, be: &mut dyn Backend, coords: &[ChunkCoord]) -> Result<usize, BackendError> {
        if coords.is_empty() {
            return Ok(0);
        }
        let chunks = be.fetch_chunks(coords)?;
        if chunks.len() != coords.len() {
            return Err(BackendError::Invalid(format!(
                "stream: {} of {} edited chunks could not be fetched",
                coords.len() - chunks.len(),
                coords.len()
            )));
        }
        for c in &chunks {
            self.store.save(c).map_err(BackendError::Invalid)?;
            if let Some(&s) = self.slot_of.get(&c.coord) {
                self.slots[s as usize].edited = false;
            }
        }
        Ok(chunks.len())
    }

    fn in_window(&self, c: ChunkCoord) -> bool {
        let (o, [w, d]) = self.window;
        (c.x - o.x) >= 0 && (c.x - o.x) < w as i32 && (c.z - o.z) >= 0 && (c.z - o.z) < d as i32
    }

    /// The window around `cam`: `2r + 1` chunks a side, centred on the camera's chunk.
    pub fn window_for(&self, cam: &Camera) -> (ChunkCoord, [u32; 2]) {
        let n = self.source.desc.chunk_size as f64;
        let r = self.radius as i32;
        let cx = (cam.position[0] / n).floor().clamp(-1.0e9, 1.0e9) as i32;
        let cz = (cam.position[2] / n).floor().clamp(-1.0e9, 1.0e9) as i32;
        (
            ChunkCoord {
                x: cx.saturating_sub(r),
                z: cz.saturating_sub(r),
            },
            [2 * self.radius + 1; 2],
        )
    }

    /// Moves the window to `cam`, makes up to `budget` missing chunks (in the frustum of an image
    /// of `aspect`, nearest first) and hands the result to `be`.
    pub fn update(
        &mut self,
        be: &mut dyn Backend,
        cam: &Camera,
        aspect: f64,
    ) -> Result<StreamStats, BackendError> {
        self.update += 1;
        let now = self.update;
        let (origin, dims) = self.window_for(cam);
        let n = self.source.desc.chunk_size;
        if !cam.position.iter().all(|v| v.is_finite()) {
            return Err(BackendError::Invalid(
                "stream: camera position is not finite".into(),
            ));
        }
        let lim = (i32::MAX / n as i32 / 2) as i64;
        if (origin.x as i64).abs() > lim || (origin.z as i64).abs() > lim {
            return Err(BackendError::Invalid(format!(
                "stream: the camera is beyond the ±{} chunks the kernels address",
                lim
            )));
        }
        let old = self.window;
        // Edited chunks leaving the window are fetched while the backend's grid still has them;
        // if storing fails, the update fails with the window where it was (nothing is evicted,
        // the next update tries again).
        let leaving: Vec<ChunkCoord> = self
            .slots
            .iter()
            .filter(|s| s.edited)
            .filter_map(|s| s.coord)
            .filter(|c| !in_rect((origin, dims), *c) && in_rect(old, *c))
            .collect();
        let saved = self.save(be, &leaving)?;
        self.window = (origin, dims);
        let cells = rect_coords(origin, dims);
        for c in &cells {
            if let Some(&s) = self.slot_of.get(c) {
                self.slots[s as usize].last_seen = now;
            }
        }
        let missing: Vec<ChunkCoord> = cells
            .iter()
            .copied()
            .filter(|c| !self.slot_of.contains_key(c))
            .collect();
        let ordered = self.order(cam, aspect, &missing);
        let mut up = StreamUpdate {
            grid_origin: origin,
            grid_dims: dims,
            ..Default::default()
        };
        let mut stats = StreamStats {
            update: now,
            radius: self.radius,
            saved,
            pool: self.slots.len(),
            ..Default::default()
        };
        for c in ordered.into_iter().take(self.cfg.budget) {
            let Some(s) = self.free_slot(now) else {
                break;
            };
            let slot = &mut self.slots[s as usize];
            if let Some(old) = slot.coord.take() {
                debug_assert!(!slot.edited, "an edited chunk left the window unsaved");
                self.slot_of.remove(&old);
                stats.evicted += 1;
            }
            *slot = Slot {
                coord: Some(c),
                last_seen: now,
                edited: false,
            };
            self.slot_of.insert(c, s);
            up.assign.push((s, c));
            match self.store.load(c).map_err(BackendError::Invalid)? {
                Some(chunk) => {
                    up.restore.push(chunk);
                    stats.restored += 1;
                }
                None => {
                    up.generate.push(s);
                    stats.generated += 1;
                }
            }
        }
        up.grid = cells
            .iter()
            .map(|c| self.slot_of.get(c).copied().unwrap_or(NO_CHUNK))
            .collect();
        stats.missing = up.grid.iter().filter(|&&g| g == NO_CHUNK).count();
        stats.resident = self.slot_of.len();
        // A window that neither moved nor gained a chunk leaves the device as it is (nothing is
        // uploaded on such a frame).
        if !up.assign.is_empty() || old != (origin, dims) {
            be.stream_apply(&self.source, &up)?;
        }
        self.last = stats;
        Ok(stats)
    }

    /// Missing chunks in the order they are made: in the frustum first, then nearest.
    fn order(&self, cam: &Camera, aspect: f64, missing: &[ChunkCoord]) -> Vec<ChunkCoord> {
        let n = self.source.desc.chunk_size;
        let seen = visible_chunks(&cam.frustum(aspect), missing.iter().copied(), n, n);
        let mut out: Vec<ChunkCoord> = seen.iter().map(|v| v.coord).collect();
        let in_view: std::collections::HashSet<ChunkCoord> = out.iter().copied().collect();
        let nf = n as f64;
        let mut rest: Vec<(f64, ChunkCoord)> = missing
            .iter()
            .filter(|c| !in_view.contains(c))
            .map(|c| {
                let dx = (c.x as f64 + 0.5) * nf - cam.position[0];
                let dz = (c.z as f64 + 0.5) * nf - cam.position[2];
                (dx * dx + dz * dz, *c)
            })
            .collect();
        rest.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.extend(rest.into_iter().map(|(_, c)| c));
        out
    }

    /// A free slot, else the one outside the window seen least recently (ties: lowest slot).
    fn free_slot(&self, now: u64) -> Option<u32> {
        if let Some(i) = self.slots.iter().position(|s| s.coord.is_none()) {
            return Some(i as u32);
        }
        self.slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.last_seen < now && !s.edited)
            .filter(|(_, s)| s.coord.is_some_and(|c| !self.in_window(c)))
            .min_by_key(|(i, s)| (s.last_seen, *i))
            .map(|(i, _)| i as u32)
    }
}

fn in_rect((o, [w, d]): (ChunkCoord, [u32; 2]), c: ChunkCoord) -> bool {
    (c.x - o.x) >= 0 && (c.x - o.x) < w as i32 && (c.z - o.z) >= 0 && (c.z - o.z) < d as i32
}

impl Field for Streamer {
    fn desc(&self) -> WorldDesc {
        self.source.desc
    }
    /// The window (what the frame's grid covers).
    fn chunk_bounds(&self) -> Option<(ChunkCoord, ChunkCoord)> {
        let (o, [w, d]) = self.window;
        Some((
            o,
            ChunkCoord {
                x: o.x + w as i32,
                z: o.z + d as i32,
            },
        ))
    }
    /// The generator's sample (edits are not seen: for framing and the water level only).
    fn sample(&self, p: [i32; 3]) -> Option<f32> {
        let n = self.source.desc.chunk_size as i32;
        let (lo, hi) = self.chunk_bounds()?;
        let inside = (0..=n).contains(&p[1])
            && p[0] >= lo.x * n
            && p[0] <= hi.x * n
            && p[2] >= lo.z * n
            && p[2] <= hi.z * n;
        inside.then(|| {
            quantize(
                self.source.desc.precision,
                crate::reference::generate::density(&self.source.params, self.source.seed, p),
            )
        })
    }
}

// ---- what the device backends share ----

/// The device layout of a pool of `slots` slots and a `window` grid (every cell `NO_CHUNK`): the
/// slots fill the pages in order, as many as `max_page_words`-word pages hold (at most
/// `MAX_SAMPLE_PAGES` pages), but at most `slots`.
pub fn pool_layout(
    desc: &WorldDesc,
    slots: usize,
    window: [u32; 2],
    max_page_words: usize,
) -> Result<PackedWorld, PackError> {
    let (words, per_page) = crate::resident::slot_capacity(desc, max_page_words)?;
    let slots = slots.min(per_page * MAX_SAMPLE_PAGES);
    if slots == 0 {
        return Err(PackError::Empty);
    }
    let occ = occ_words(desc.chunk_size) as usize;
    let mut page_words = vec![0usize; slots.div_ceil(per_page)];
    let records: Vec<ChunkRecord> = (0..slots)
        .map(|i| {
            page_words[i / per_page] += words;
            ChunkRecord {
                occ_offset: (i * occ) as u32,
                sample_page: (i / per_page) as u32,
                sample_offset: ((i % per_page) * words) as u32,
                kind: CHUNK_AIR,
                ..Default::default()
            }
        })
        .collect();
    Ok(PackedWorld {
        grid_origin: ChunkCoord { x: 0, z: 0 },
        grid_dims: window,
        grid: vec![NO_CHUNK; (window[0] * window[1]) as usize],
        coords: vec![UNASSIGNED; slots],
        records,
        occupancy_words: slots * occ,
        page_words,
        sparse: Vec::new(),
        sparse_stats: Default::default(),
    })
}

/// The CPU's stream layout: `world`'s chunks one page each (`PagePolicy::PerChunk`), the grid the
/// `window` at `origin` (chunks of the world outside it are not reached).
pub fn window_layout(
    world: &crate::world::World,
    origin: ChunkCoord,
    window: [u32; 2],
) -> Result<PackedWorld, PackError> {
    let mut packed = if world.chunk_count() == 0 {
        PackedWorld {
            grid_origin: origin,
            grid_dims: window,
            grid: Vec::new(),
            records: Vec::new(),
            coords: Vec::new(),
            occupancy_words: 0,
            page_words: Vec::new(),
            sparse: Vec::new(),
            sparse_stats: Default::default(),
        }
    } else {
        PackedWorld::layout(world, crate::packed::PagePolicy::PerChunk)?
    };
    packed.grid_origin = origin;
    packed.grid_dims = window;
    packed.grid = vec![NO_CHUNK; (window[0] * window[1]) as usize];
    for (i, c) in packed.coords.iter().enumerate() {
        if in_rect((origin, window), *c) {
            let (x, z) = ((c.x - origin.x) as u32, (c.z - origin.z) as u32);
            packed.grid[(z * window[0] + x) as usize] = i as u32;
        }
    }
    Ok(packed)
}

/// The coordinate of a slot that holds no chunk (outside every grid the kernels address).
pub const UNASSIGNED: ChunkCoord = ChunkCoord {
    x: i32::MIN,
    z: i32::MIN,
};

/// Applies `up`'s grid and assignments to the host copy of the pool layout; returns the slots
/// whose records changed (to write to the device), each record dense with an empty box until its
/// chunk is made.
pub fn apply_to_layout(
    desc: &WorldDesc,
    packed: &mut PackedWorld,
    up: &StreamUpdate,
) -> Result<Vec<u32>, BackendError> {
    for c in &up.restore {
        check_restore(desc, c)?;
    }
    let slots = packed.records.len();
    if up.grid_dims != packed.grid_dims || up.grid.len() != packed.grid.len() {
        return Err(BackendError::Invalid(format!(
            "stream: a {}×{} window for a pool laid out for {}×{}",
            up.grid_dims[0], up.grid_dims[1], packed.grid_dims[0], packed.grid_dims[1]
        )));
    }
    if let Some(g) = up
        .grid
        .iter()
        .find(|&&g| g != NO_CHUNK && g as usize >= slots)
    {
        return Err(BackendError::Invalid(format!(
            "stream: grid names slot {g} of a pool of {slots}"
        )));
    }
    let n = desc.chunk_size as i32;
    let mut changed = Vec::with_capacity(up.assign.len());
    for &(s, c) in &up.assign {
        let r = packed.records.get_mut(s as usize).ok_or_else(|| {
            BackendError::Invalid(format!("stream: slot {s} of a pool of {slots}"))
        })?;
        r.origin_x = c.x * n;
        r.origin_z = c.z * n;
        r.kind = CHUNK_DENSE;
        r.y_min = 0;
        r.y_max = 0;
        packed.coords[s as usize] = c;
        changed.push(s);
    }
    for c in &up.restore {
        if !up.assign.iter().any(|(_, a)| *a == c.coord) {
            return Err(BackendError::Invalid(format!(
                "stream: chunk ({}, {}) restored into no slot",
                c.coord.x, c.coord.z
            )));
        }
    }
    packed.grid_origin = up.grid_origin;
    packed.grid.copy_from_slice(&up.grid);
    Ok(changed)
}

/// The generator's and the occupancy pass's parameters of a stream's chunks.
pub type GenParams = (GenUniform, OccParams);

/// The device half of streaming for a GPU backend: [`crate::Backend`]'s `stream_begin` and
/// `stream_apply` are provided on top of it ([`device_begin`], [`device_apply`]: the pool layout and
/// the layout update, written once); an implementation allocates and writes what they computed.
pub trait StreamDevice {
    /// The most words one sample page may hold on this device (the pool is paged by it).
    fn pool_page_words(&self) -> usize;
    /// Allocates the pool `packed` ([`pool_layout`]: every slot dense, the grid empty) with its
    /// records and grid, and builds what generating into it needs.
    fn allocate_pool(&mut self, desc: WorldDesc, packed: PackedWorld) -> Result<(), BackendError>;
    /// The held world's description and layout, the layout mutable (an update re-points records
    /// and the grid).
    fn held_mut(&mut self) -> Option<(WorldDesc, &mut PackedWorld)>;
    /// Writes the records `changed` and the grid of the held layout, runs the generation of
    /// `up.generate`'s slots with `gen`, and writes `up.restore`'s chunks; nothing waited for.
    fn write_stream(
        &mut self,
        changed: &[u32],
        gen: Option<GenParams>,
        up: &StreamUpdate,
    ) -> Result<(), BackendError>;
}

/// `Backend::stream_begin` of a GPU backend: the pool laid out for this device and allocated
/// once; returns its slots.
pub fn device_begin(
    d: &mut dyn StreamDevice,
    source: &StreamSource,
    slots: usize,
    window: [u32; 2],
) -> Result<usize, BackendError> {
    let packed = pool_layout(&source.desc, slots, window, d.pool_page_words())?;
    let n = packed.records.len();
    d.allocate_pool(source.desc, packed)?;
    Ok(n)
}

/// `Backend::stream_apply` of a GPU backend: the update applied to the held layout
/// ([`prepare_apply`]), then written to the device.
pub fn device_apply(
    d: &mut dyn StreamDevice,
    source: &StreamSource,
    up: &StreamUpdate,
) -> Result<(), BackendError> {
    let (desc, packed) = d.held_mut().ok_or(BackendError::NoWorld)?;
    let (changed, gen) = prepare_apply(&desc, packed, source, up)?;
    d.write_stream(&changed, gen, up)
}

/// What a device backend does first in `stream_apply`: checks that `up` is for this world and
/// applies it to the host layout (nothing on the device changes on an error). Returns the slots
/// whose records to write and, when `up` generates chunks, the generator's and the occupancy
/// pass's parameters.
pub fn prepare_apply(
    desc: &WorldDesc,
    packed: &mut PackedWorld,
    source: &StreamSource,
    up: &StreamUpdate,
) -> Result<(Vec<u32>, Option<GenParams>), BackendError> {
    if *desc != source.desc {
        return Err(BackendError::Invalid(
            "stream: the update is for another world".into(),
        ));
    }
    let changed = apply_to_layout(desc, packed, up)?;
    let n = desc.chunk_size;
    let params = (!up.generate.is_empty()).then(|| {
        (
            GenUniform::new(&source.params, source.seed, desc, 0),
            occ_params(desc, [0; 3], [n - 1; 3], 0, true),
        )
    });
    Ok((changed, params))
}

/// The generation batches of `slots` (grouped by page, at most `max_chunks` per batch), as
/// `plan_generation` makes them for a whole world.
pub fn slot_batches(
    desc: &WorldDesc,
    packed: &PackedWorld,
    slots: &[u32],
    max_chunks: usize,
) -> Vec<PageBatch> {
    let words = sample_words(desc) as u32;
    let mut sorted: Vec<u32> = slots.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut out: Vec<PageBatch> = Vec::new();
    for s in sorted {
        let r = &packed.records[s as usize];
        let page = r.sample_page as usize;
        match out.last_mut() {
            Some(b) if b.page == page && b.origins.len() < max_chunks.max(1) => {}
            _ => out.push(PageBatch {
                page,
                origins: Vec::new(),
                jobs: Vec::new(),
            }),
        }
        let b = out.last_mut().expect("pushed");
        b.origins
            .push([r.origin_x, 0, r.origin_z, (r.sample_offset / words) as i32]);
        b.jobs.push([s, r.sample_offset, r.occ_offset, 0]);
    }
    out
}

/// Whether `chunk` is what a stream slot may hold (this world's settings, finite samples).
pub fn check_restore(desc: &WorldDesc, chunk: &Chunk) -> Result<(), BackendError> {
    chunk
        .check_finite(desc)
        .map_err(|e| BackendError::Invalid(e.to_string()))?;
    if let ChunkData::Dense { samples, .. } = &chunk.data {
        if samples.len() != sample_words(desc) {
            return Err(BackendError::Invalid(format!(
                "stream: chunk ({}, {}) has {} sample words, this world {}",
                chunk.coord.x,
                chunk.coord.z,
                samples.len(),
                sample_words(desc)
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::CpuBackend;
    use crate::config::Precision;

    fn source() -> StreamSource {
        StreamSource {
            desc: WorldDesc {
                chunk_size: 8,
                precision: Precision::U8,
                iso: 0.5,
            },
            params: GeneratorParams::for_height(8),
            seed: 3,
        }
    }

    #[test]
    fn radius_fits_the_pool() {
        assert_eq!(fitting_radius(4, 81), 4);
        assert_eq!(fitting_radius(4, 80), 3);
        assert_eq!(fitting_radius(4, 8), 0);
        assert_eq!(fitting_radius(0, 1), 0);
    }

    #[test]
    fn frustum_first_then_nearest_within_the_budget() {
        let mut be = CpuBackend::new();
        let cfg = StreamConfig {
            radius: 3,
            pool: 64,
            budget: 5,
        };
        let mut st =
            Streamer::begin(&mut be, source(), cfg, Box::new(MemoryStore::default())).unwrap();
        // Looking along +z from the centre of chunk (0, 0).
        let cam = Camera {
            position: [4.0, 12.0, 4.0],
            yaw_deg: 0.0,
            pitch_deg: -10.0,
            fov_y_deg: 40.0,
        };
        let s = st.update(&mut be, &cam, 1.0).unwrap();
        assert_eq!((s.generated, s.missing), (5, 49 - 5));
        let made: Vec<ChunkCoord> = st.slot_coords().into_iter().flatten().collect();
        let seen: Vec<ChunkCoord> = visible_chunks(&cam.frustum(1.0), made.iter().copied(), 8, 8)
            .iter()
            .map(|v| v.coord)
            .collect();
        assert_eq!(seen.len(), 5, "made {made:?}, in view {seen:?}");
        assert!(made.iter().all(|c| c.z >= 0), "{made:?}");
        // Every further update makes at most the budget, until the window is full.
        let mut updates = 1;
        while st.update(&mut be, &cam, 1.0).unwrap().missing > 0 {
            updates += 1;
            assert!(updates < 20);
        }
        assert_eq!(
            updates + 1,
            49usize.div_ceil(5),
            "the budget of 5 per update fills 49 in 10"
        );
    }

    #[test]
    fn least_recently_seen_slot_is_reused() {
        let mut be = CpuBackend::new();
        let cfg = StreamConfig {
            radius: 0,
            pool: 3,
            budget: 1,
        };
        let mut st =
            Streamer::begin(&mut be, source(), cfg, Box::new(MemoryStore::default())).unwrap();
        let at = |x: f64| Camera {
            position: [x * 8.0 + 4.0, 12.0, 4.0],
            yaw_deg: 0.0,
            pitch_deg: -10.0,
            fov_y_deg: 40.0,
        };
        for x in [0.0, 1.0, 2.0, 0.0, 3.0] {
            st.update(&mut be, &at(x), 1.0).unwrap();
        }
        // (1, 0) was seen least recently: its slot went to (3, 0).
        let held: Vec<ChunkCoord> = st.slot_coords().into_iter().flatten().collect();
        assert!(!held.contains(&ChunkCoord { x: 1, z: 0 }), "{held:?}");
        for c in [0, 2, 3] {
            assert!(held.contains(&ChunkCoord { x: c, z: 0 }), "{held:?}");
        }
    }
}
