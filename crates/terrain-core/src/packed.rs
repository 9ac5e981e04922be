//! The GPU-shaped view of a world: chunk records, the chunk grid, the occupancy buffer and sample
//! pages, exactly as the kernels bind them. The CPU reference renders from the same view.
//!
//! Paging: devices cap one storage binding (lavapipe: 128 MiB), so samples live in up to
//! [`MAX_SAMPLE_PAGES`] pages, each within the device's binding limit; a record names its page and
//! word offset. The CPU uses one page per chunk (no copy: pages borrow the world's chunk words).
//! The grid covers the bounding rectangle of resident chunks; absent cells hold `NO_CHUNK`, so sparse
//! and streamed worlds use the same layout.

use crate::layout::{ChunkRecord, CHUNK_DENSE, NO_CHUNK, STORAGE_SPARSE};
use crate::sparse::SparseStats;
use crate::world::{ChunkCoord, ChunkData, World};

/// How a dense chunk's samples are laid out in its page.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Storage {
    /// Every sample, in index order.
    #[default]
    Dense,
    /// A brick table and the bricks with surface only (`sparse.rs`).
    Sparse,
}

impl Storage {
    pub fn label(self) -> &'static str {
        match self {
            Storage::Dense => "dense",
            Storage::Sparse => "sparse",
        }
    }

    /// The storage whose [`Storage::label`] is `s`.
    pub fn parse(s: &str) -> Option<Storage> {
        [Storage::Dense, Storage::Sparse]
            .into_iter()
            .find(|st| st.label() == s)
    }
}

pub use crate::layout::MAX_SAMPLE_PAGES;

/// What the uploaded world adds to a render kernel's defines (a backend's choice, not a scene
/// feature): `MULTI_PAGE` when its samples span more than one page (a one-page kernel reads without
/// the page switch), `SPARSE` when some chunk is stored sparsely (the brick-table path), and what the
/// device adds: `CR_DIVIDE` where its `/` and `sqrt` are not correctly rounded (the kernel corrects
/// them itself, so it still equals its CPU twin bit for bit).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct WorldVariant {
    pub multi_page: bool,
    pub sparse: bool,
    pub cr_divide: bool,
}

impl WorldVariant {
    pub fn of(packed: &PackedWorld) -> WorldVariant {
        WorldVariant {
            multi_page: packed.page_words.len() > 1,
            // A host layout keeps its regions; a layout packed on the device only its records.
            sparse: packed.sparse.iter().any(Option::is_some)
                || packed
                    .records
                    .iter()
                    .any(|r| r.storage == crate::layout::STORAGE_SPARSE),
            cr_divide: false,
        }
    }

    /// This variant on a device whose `/` and `sqrt` are (`false`) or are not (`true`) IEEE.
    pub fn on_device(self, cr_divide: bool) -> WorldVariant {
        WorldVariant { cr_divide, ..self }
    }

    /// The defines (each set to 1).
    pub fn defines(self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.multi_page {
            v.push("MULTI_PAGE");
        }
        if self.sparse {
            v.push("SPARSE");
        }
        if self.cr_divide {
            v.push("CR_DIVIDE");
        }
        v
    }

    /// `", multi-page, sparse"` for kernel labels (empty for the plain variant).
    pub fn label(self) -> String {
        self.defines()
            .iter()
            .map(|d| format!(", {}", d.to_lowercase().replace('_', "-")))
            .collect()
    }
}

/// How sample words are distributed over pages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PagePolicy {
    /// One page per dense chunk (the CPU reference: pages are the chunks' own buffers).
    PerChunk,
    /// At most `MAX_SAMPLE_PAGES` pages of at most `max_page_words` words each.
    Pooled { max_page_words: usize },
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PackError {
    #[error("the world has no chunks")]
    Empty,
    #[error(
        "a chunk needs {chunk_words} words of samples but a device page holds at most {max_page_words}; \
         use a smaller chunk size or a narrower precision"
    )]
    ChunkTooLarge {
        chunk_words: usize,
        max_page_words: usize,
    },
    #[error(
        "the world's samples need {needed_bytes} bytes, more than {MAX_SAMPLE_PAGES} pages of \
         {page_bytes} bytes this device can bind; use fewer chunks, or precision f16/u16/u8"
    )]
    OutOfPages {
        needed_bytes: usize,
        page_bytes: usize,
    },
    #[error(
        "chunk ({x}, {z}) of {chunk_size} voxels lies outside the voxel coordinates the kernels \
         address (±{limit}); move the world's origin towards 0"
    )]
    OutOfRange {
        x: i32,
        z: i32,
        chunk_size: u32,
        limit: i64,
    },
    #[error("the chunk grid would be {width}×{depth} cells; the chunks are too far apart")]
    GridTooLarge { width: u64, depth: u64 },
}

/// Placement of the world's chunks in GPU buffers.
#[derive(Clone, Debug)]
pub struct PackedWorld {
    /// Grid origin in chunk coordinates and size in chunks.
    pub grid_origin: ChunkCoord,
    pub grid_dims: [u32; 2],
    /// `grid[z * w + x]` → record index or `NO_CHUNK`.
    pub grid: Vec<u32>,
    pub records: Vec<ChunkRecord>,
    /// Chunk coordinate of each record.
    pub coords: Vec<ChunkCoord>,
    /// Words of the occupancy buffer.
    pub occupancy_words: usize,
    /// Words in each sample page.
    pub page_words: Vec<usize>,
    /// Sparse storage: each record's region (table and bricks; `None` for uniform chunks), and
    /// what the regions hold. Empty for dense storage, whose pages are the chunks' own words.
    pub sparse: Vec<Option<Vec<u32>>>,
    pub sparse_stats: SparseStats,
}

impl PackedWorld {
    /// The dense layout (`Storage::Dense`).
    pub fn layout(world: &World, policy: PagePolicy) -> Result<PackedWorld, PackError> {
        Self::layout_storage(world, policy, Storage::Dense)
    }

    /// The layout of `world` with its dense chunks stored as `storage` says.
    pub fn layout_storage(
        world: &World,
        policy: PagePolicy,
        storage: Storage,
    ) -> Result<PackedWorld, PackError> {
        // Bounds in i64 (a chunk at i32::MAX has no i32 end), each chunk's voxels checked to fit
        // (scenes validate their origin up front; this keeps any other world from overflowing).
        let limit = crate::scene::MAX_VOXEL_COORD;
        let nv = world.chunk_size() as i64;
        let mut bounds: Option<([i64; 2], [i64; 2])> = None;
        for chunk in world.chunks() {
            let c = chunk.coord;
            let (x, z) = (c.x as i64, c.z as i64);
            if [x, z]
                .iter()
                .any(|&v| v * nv < -limit || (v + 1) * nv > limit)
            {
                return Err(PackError::OutOfRange {
                    x: c.x,
                    z: c.z,
                    chunk_size: world.chunk_size(),
                    limit,
                });
            }
            let b = bounds.get_or_insert(([x, z], [x + 1, z + 1]));
            b.0 = [b.0[0].min(x), b.0[1].min(z)];
            b.1 = [b.1[0].max(x + 1), b.1[1].max(z + 1)];
        }
        let (blo, bhi) = bounds.ok_or(PackError::Empty)?;
        let (gw64, gd64) = ((bhi[0] - blo[0]) as u64, (bhi[1] - blo[1]) as u64);
        if gw64 * gd64 > u32::MAX as u64 / 2 {
            return Err(PackError::GridTooLarge {
                width: gw64,
                depth: gd64,
            });
        }
        // In range: every bound fits i32 (|bound| ≤ limit / chunk size).
        let lo = ChunkCoord {
            x: blo[0] as i32,
            z: blo[1] as i32,
        };
        let (gw, gd) = (gw64 as u32, gd64 as u32);
        let mut grid = vec![NO_CHUNK; (gw * gd) as usize];
        let mut records = Vec::new();
        let mut coords = Vec::new();
        let mut occ = 0usize;
        let mut pages: Vec<usize> = Vec::new();
        // The regions of a sparse layout, packed in parallel, in chunk order (`None`: uniform).
        let regions: Vec<Option<(Vec<u32>, SparseStats)>> = if storage == Storage::Sparse {
            use rayon::prelude::*;
            let chunks: Vec<_> = world.chunks().collect();
            chunks
                .par_iter()
                .map(|c| match &c.data {
                    ChunkData::Dense { samples, occupancy } => {
                        Some(crate::sparse::pack(&world.desc, samples, occupancy))
                    }
                    ChunkData::Uniform { .. } => None,
                })
                .collect()
        } else {
            Vec::new()
        };
        let needed_bytes = match storage {
            Storage::Dense => world.storage_bytes().0,
            Storage::Sparse => regions.iter().flatten().map(|(r, _)| r.len() * 4).sum(),
        };
        let n = world.chunk_size() as i32;
        for (i, chunk) in world.chunks().enumerate() {
            let c = chunk.coord;
            let mut r = ChunkRecord {
                origin_x: c.x * n,
                origin_z: c.z * n,
                kind: chunk.kind(world.desc.iso),
                ..Default::default()
            };
            if let ChunkData::Dense { samples, occupancy } = &chunk.data {
                r.y_min = occupancy.y_min;
                r.y_max = occupancy.y_max;
                let words = match regions.get(i).and_then(Option::as_ref) {
                    // A sparse region holds its stored bricks' bits (layout: `sparse.rs`).
                    Some((region, _)) => {
                        r.storage = STORAGE_SPARSE;
                        region.len()
                    }
                    None => {
                        r.occ_offset = occ as u32;
                        occ += occupancy.words.len();
                        samples.len()
                    }
                };
                match policy {
                    PagePolicy::PerChunk => {
                        r.sample_page = pages.len() as u32;
                        r.sample_offset = 0;
                        pages.push(words);
                    }
                    PagePolicy::Pooled { max_page_words } => {
                        if words > max_page_words {
                            return Err(PackError::ChunkTooLarge {
                                chunk_words: words,
                                max_page_words,
                            });
                        }
                        if pages.last().is_none_or(|&p| p + words > max_page_words) {
                            if pages.len() == MAX_SAMPLE_PAGES {
                                return Err(PackError::OutOfPages {
                                    needed_bytes,
                                    page_bytes: max_page_words * 4,
                                });
                            }
                            pages.push(0);
                        }
                        let page = pages.len() - 1;
                        r.sample_page = page as u32;
                        r.sample_offset = pages[page] as u32;
                        pages[page] += words;
                    }
                }
            }
            debug_assert!(r.kind == CHUNK_DENSE || r.y_min == r.y_max);
            grid[((c.z - lo.z) as u32 * gw + (c.x - lo.x) as u32) as usize] = records.len() as u32;
            records.push(r);
            coords.push(c);
        }
        let mut sparse_stats = SparseStats::default();
        let sparse = regions
            .into_iter()
            .map(|r| {
                r.map(|(region, stats)| {
                    sparse_stats += stats;
                    region
                })
            })
            .collect();
        Ok(PackedWorld {
            grid_origin: lo,
            grid_dims: [gw, gd],
            grid,
            records,
            coords,
            occupancy_words: occ,
            page_words: pages,
            sparse,
            sparse_stats,
        })
    }

    /// The occupancy buffer (all records' bits at their offsets).
    pub fn occupancy(&self, world: &World) -> Vec<u32> {
        let mut out = vec![0u32; self.occupancy_words.max(1)];
        for (r, c) in self.records.iter().zip(&self.coords) {
            if r.storage == STORAGE_SPARSE {
                continue;
            }
            if let Some(ChunkData::Dense { occupancy, .. }) = world.chunk(*c).map(|c| &c.data) {
                let o = r.occ_offset as usize;
                out[o..o + occupancy.words.len()].copy_from_slice(&occupancy.words);
            }
        }
        out
    }

    /// `(record index, words)` of every dense chunk's stored samples (its sparse region in sparse
    /// storage).
    pub fn placements<'w>(
        &'w self,
        world: &'w World,
    ) -> impl Iterator<Item = (usize, &'w [u32])> + 'w {
        self.coords.iter().enumerate().filter_map(move |(i, c)| {
            if let Some(region) = self.sparse.get(i) {
                return region.as_deref().map(|r| (i, r));
            }
            match world.chunk(*c).map(|c| &c.data) {
                Some(ChunkData::Dense { samples, .. }) => Some((i, samples.as_slice())),
                _ => None,
            }
        })
    }

    /// One sample page's words (for uploading pooled pages in one piece).
    pub fn page(&self, world: &World, page: usize) -> Vec<u32> {
        let mut out = vec![0u32; self.page_words[page].max(1)];
        for (i, s) in self.placements(world) {
            let r = &self.records[i];
            if r.sample_page as usize == page {
                let o = r.sample_offset as usize;
                out[o..o + s.len()].copy_from_slice(s);
            }
        }
        out
    }

    /// The per-chunk pages of a `PerChunk` layout, borrowed from the world.
    /// Dense storage only (the pages borrow nothing of the layout); see [`PackedWorld::pages`].
    pub fn per_chunk_pages<'w>(&self, world: &'w World) -> Vec<&'w [u32]> {
        assert!(
            self.sparse.is_empty(),
            "sparse pages live in the layout: use `pages`"
        );
        let mut pages: Vec<&[u32]> = vec![&[]; self.page_words.len()];
        for (i, c) in self.coords.iter().enumerate() {
            if let Some(ChunkData::Dense { samples, .. }) = world.chunk(*c).map(|c| &c.data) {
                pages[self.records[i].sample_page as usize] = samples;
            }
        }
        pages
    }

    /// The per-chunk pages of a `PerChunk` layout in either storage, borrowed from the world
    /// (dense) or the layout (sparse regions).
    pub fn pages<'w>(&'w self, world: &'w World) -> Vec<&'w [u32]> {
        let mut pages: Vec<&[u32]> = vec![&[]; self.page_words.len()];
        for (i, s) in self.placements(world) {
            pages[self.records[i].sample_page as usize] = s;
        }
        pages
    }

    /// The record index of chunk `c`, if resident.
    pub fn record_of(&self, c: ChunkCoord) -> Option<usize> {
        let x = c.x - self.grid_origin.x;
        let z = c.z - self.grid_origin.z;
        if x < 0 || z < 0 || x >= self.grid_dims[0] as i32 || z >= self.grid_dims[1] as i32 {
            return None;
        }
        let r = self.grid[(z as u32 * self.grid_dims[0] + x as u32) as usize];
        (r != NO_CHUNK).then_some(r as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Precision;
    use crate::world::{Chunk, WorldDesc};

    #[test]
    fn storage_parses_its_labels_alone() {
        for st in [Storage::Dense, Storage::Sparse] {
            assert_eq!(Storage::parse(st.label()), Some(st));
        }
        assert_eq!(Storage::parse("Dense"), None);
        assert_eq!(Storage::parse(""), None);
    }

    fn world_with(coords: &[(i32, i32)]) -> World {
        let mut w = World::new(WorldDesc {
            chunk_size: 16,
            precision: Precision::F32,
            iso: 0.5,
        })
        .unwrap();
        for &(x, z) in coords {
            w.insert_chunk(Chunk {
                coord: ChunkCoord { x, z },
                data: ChunkData::Uniform { value: 0.0 },
            });
        }
        w
    }

    #[test]
    fn chunks_beyond_i32_voxels_are_refused_not_a_panic() {
        for coords in [
            vec![(i32::MAX, i32::MAX)],
            vec![(i32::MAX, 0), (i32::MAX - 1, 0)],
            vec![(i32::MIN, 0)],
            vec![(0, 0), (1 << 27, 0)],
        ] {
            let w = world_with(&coords);
            let r = PackedWorld::layout(&w, PagePolicy::PerChunk);
            assert!(
                matches!(r, Err(PackError::OutOfRange { .. })),
                "{coords:?}: {r:?}"
            );
        }
        let w = world_with(&[(-3, 2), (4, -1)]);
        let p = PackedWorld::layout(&w, PagePolicy::PerChunk).unwrap();
        assert_eq!(p.grid_origin, ChunkCoord { x: -3, z: -1 });
        assert_eq!(p.grid_dims, [8, 4]);
        assert_eq!(p.record_of(ChunkCoord { x: 4, z: -1 }), Some(1));
    }
}
