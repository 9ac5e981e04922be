//! The world model: a sparse map of chunks, each `n³` voxels = `(n+1)³` samples, one chunk high.
//!
//! Design choices and contract:
//! - Samples are stored **packed at the world's storage precision** in u32 words, exactly as the
//!   kernels read them (`Precision`): uploads are plain copies and the CPU reference decodes the same
//!   words. Sample `(x, y, z)` of a chunk has index `x + s·(y + s·z)`, `s = n + 1`; f16/u16 put sample
//!   `2k` in the low half of word `k`, u8 puts sample `4k + j` in byte `j`.
//! - Neighbours **share** their border samples; every write goes to every chunk that holds the sample,
//!   so shared faces stay equal by construction.
//! - A chunk whose samples are all exactly equal is *uniform* (`CHUNK_AIR` / `CHUNK_SOLID`) and stores
//!   no samples and no occupancy; the traversal skips it. It is re-expanded on the first edit.
//! - Chunks live in a `BTreeMap` by chunk coordinate: nothing assumes one dense W×D block, so sparse
//!   and streamed worlds fit the same interface.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::config::Precision;
use crate::generator::GeneratorParams;
use crate::layout::{CHUNK_AIR, CHUNK_DENSE, CHUNK_SOLID};
use crate::occupancy::{self, Occupancy};
use crate::reference::generate::density_run;

/// The smallest rectangle holding `coords`: its lowest chunk and the chunk past its highest
/// (`None` for no chunk).
pub fn bounding_rect(
    coords: impl IntoIterator<Item = ChunkCoord>,
) -> Option<(ChunkCoord, ChunkCoord)> {
    let mut it = coords.into_iter();
    let first = it.next()?;
    let (mut lo, mut hi) = (first, first);
    for c in it {
        lo.x = lo.x.min(c.x);
        lo.z = lo.z.min(c.z);
        hi.x = hi.x.max(c.x);
        hi.z = hi.z.max(c.z);
    }
    Some((
        lo,
        ChunkCoord {
            x: hi.x.saturating_add(1),
            z: hi.z.saturating_add(1),
        },
    ))
}

/// The `w × d` chunks from `origin`, z outer, x inner.
pub fn rect_coords(origin: ChunkCoord, [w, d]: [u32; 2]) -> Vec<ChunkCoord> {
    (0..d as i32)
        .flat_map(|z| {
            (0..w as i32).map(move |x| ChunkCoord {
                x: origin.x + x,
                z: origin.z + z,
            })
        })
        .collect()
}

/// Chunk coordinate in the x/z chunk grid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ChunkCoord {
    pub x: i32,
    pub z: i32,
}

pub use crate::codec::{decode, encode, load_sample, quantize, store_sample, words_for};

/// One chunk's data.
#[derive(Clone, Debug, PartialEq)]
pub enum ChunkData {
    /// Packed samples and their occupancy.
    Dense {
        samples: Vec<u32>,
        occupancy: Occupancy,
    },
    /// Every sample equals `value` (stored quantised); no surface inside.
    Uniform { value: f32 },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Chunk {
    pub coord: ChunkCoord,
    pub data: ChunkData,
}

impl Chunk {
    /// The first difference between `self` (what was expected) and `other`, in words for a
    /// message (`None`: equal in every field — coordinate, representation, samples bit for bit,
    /// occupancy words, tight box and layer bookkeeping). For tests and tools that compare a
    /// device's chunks with the host's.
    pub fn difference(&self, other: &Chunk) -> Option<String> {
        if self == other {
            return None;
        }
        let what = if self.coord != other.coord {
            format!("coordinate {:?} vs {:?}", self.coord, other.coord)
        } else {
            match (&self.data, &other.data) {
                (
                    ChunkData::Dense {
                        samples: s1,
                        occupancy: o1,
                    },
                    ChunkData::Dense {
                        samples: s2,
                        occupancy: o2,
                    },
                ) => {
                    if s1.len() != s2.len() {
                        format!("{} vs {} sample words", s1.len(), s2.len())
                    } else if let Some(i) = s1.iter().zip(s2).position(|(x, y)| x != y) {
                        format!("sample word {i}: {:#x} vs {:#x}", s1[i], s2[i])
                    } else if let Some(i) = o1.words.iter().zip(&o2.words).position(|(x, y)| x != y)
                    {
                        format!(
                            "occupancy word {i}: {:#x} vs {:#x}",
                            o1.words[i], o2.words[i]
                        )
                    } else if (o1.y_min, o1.y_max) != (o2.y_min, o2.y_max) {
                        format!(
                            "box {}..{} vs {}..{}",
                            o1.y_min, o1.y_max, o2.y_min, o2.y_max
                        )
                    } else {
                        "occupancy bookkeeping (word count or layer counts)".to_string()
                    }
                }
                (ChunkData::Uniform { value: a }, ChunkData::Uniform { value: b }) => {
                    format!(
                        "uniform value {a} vs {b} (bits {:#x} vs {:#x})",
                        a.to_bits(),
                        b.to_bits()
                    )
                }
                (ChunkData::Dense { .. }, ChunkData::Uniform { value }) => {
                    format!("dense vs uniform {value}")
                }
                (ChunkData::Uniform { value }, ChunkData::Dense { .. }) => {
                    format!("uniform {value} vs dense")
                }
            }
        };
        Some(format!(
            "chunk ({}, {}): {what}",
            self.coord.x, self.coord.z
        ))
    }

    /// `Err(WorldError::NotFinite)` naming the first NaN or infinite sample. Only f32 and f16
    /// storage can hold one (u16/u8 encode every input as a finite value).
    pub fn check_finite(&self, desc: &WorldDesc) -> Result<(), WorldError> {
        let bad = |i: usize, value: f32| {
            let s = desc.chunk_size as usize + 1;
            let sample = [(i % s) as u32, (i / s % s) as u32, (i / (s * s)) as u32];
            let (x, z) = (self.coord.x, self.coord.z);
            Err(WorldError::NotFinite {
                x,
                z,
                sample,
                value,
            })
        };
        match (&self.data, desc.precision) {
            (ChunkData::Uniform { value }, _) if !value.is_finite() => bad(0, *value),
            (ChunkData::Dense { samples, .. }, Precision::F32) => {
                match samples.iter().position(|w| w & 0x7F80_0000 == 0x7F80_0000) {
                    Some(i) => bad(i, f32::from_bits(samples[i])),
                    None => Ok(()),
                }
            }
            (ChunkData::Dense { samples, .. }, Precision::F16) => {
                let mut halves = samples.iter().flat_map(|w| [w & 0xFFFF, w >> 16]);
                match halves.position(|h| h & 0x7C00 == 0x7C00) {
                    Some(i) => bad(i, load_sample(Precision::F16, samples, i)),
                    None => Ok(()),
                }
            }
            _ => Ok(()),
        }
    }

    /// `CHUNK_DENSE`, `CHUNK_AIR` or `CHUNK_SOLID` for this chunk at `iso`.
    pub fn kind(&self, iso: f32) -> u32 {
        match &self.data {
            ChunkData::Dense { .. } => CHUNK_DENSE,
            ChunkData::Uniform { value } if *value >= iso => CHUNK_SOLID,
            ChunkData::Uniform { .. } => CHUNK_AIR,
        }
    }
}

/// World-wide settings fixed when the world is made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldDesc {
    /// Voxels per chunk edge (n).
    pub chunk_size: u32,
    pub precision: Precision,
    pub iso: f32,
}

/// A world that is not valid to make, with the reason.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WorldError {
    #[error("chunk size {0} outside 2..=256")]
    ChunkSize(u32),
    #[error("iso value {0} is not finite")]
    Iso(f32),
    #[error("world of {0}×{1} chunks: each side must be 1..=4096")]
    Extent(u32, u32),
    #[error(transparent)]
    Params(#[from] crate::generator::ParamError),
    #[error("chunk ({x}, {z}): sample {sample:?} is {value}; densities must be finite")]
    NotFinite {
        x: i32,
        z: i32,
        /// Chunk-local sample `(x, y, z)`; `[0, 0, 0]` for a uniform chunk.
        sample: [u32; 3],
        value: f32,
    },
}

/// What scene framing and picking read of a world: its settings, its chunk rectangle and its
/// samples. A host [`World`] is one; so is a device-resident world's description
/// ([`crate::resident::GenSpec`]: the generator's samples, computed on demand) and the viewer's
/// document (host copies where it has them, the generator elsewhere).
pub trait Field {
    fn desc(&self) -> WorldDesc;
    /// `(lowest chunk, one past the highest)` in x and z.
    fn chunk_bounds(&self) -> Option<(ChunkCoord, ChunkCoord)>;
    /// The stored (decoded) density at world sample `p`, `None` outside the world.
    fn sample(&self, p: [i32; 3]) -> Option<f32>;
}

impl Field for World {
    fn desc(&self) -> WorldDesc {
        self.desc
    }
    fn chunk_bounds(&self) -> Option<(ChunkCoord, ChunkCoord)> {
        World::chunk_bounds(self)
    }
    fn sample(&self, p: [i32; 3]) -> Option<f32> {
        World::sample(self, p)
    }
}

#[derive(Clone, Debug)]
pub struct World {
    pub desc: WorldDesc,
    chunks: BTreeMap<ChunkCoord, Chunk>,
    /// A value no other world state has had: drawn anew from a process-wide counter by every
    /// change of the chunks (a clone shares it until either changes), so a cache of what it read
    /// from a world can tell whether it still holds ([`World::stamp`]).
    stamp: u64,
}

/// A fresh [`World::stamp`].
fn next_stamp() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

impl World {
    /// Equal stamps of two worlds mean equal chunks (the same world unchanged, or clones of it
    /// unchanged since); `desc`, a public field, is not covered.
    pub fn stamp(&self) -> u64 {
        self.stamp
    }

    pub fn new(desc: WorldDesc) -> Result<World, WorldError> {
        if !(2..=256).contains(&desc.chunk_size) {
            return Err(WorldError::ChunkSize(desc.chunk_size));
        }
        if !desc.iso.is_finite() {
            return Err(WorldError::Iso(desc.iso));
        }
        Ok(World {
            desc,
            chunks: BTreeMap::new(),
            stamp: next_stamp(),
        })
    }

    /// Generates `w × d` chunks starting at chunk `origin` (rayon over chunks).
    pub fn generate(
        desc: WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        origin: ChunkCoord,
        w: u32,
        d: u32,
    ) -> Result<World, WorldError> {
        World::generate_with_progress(desc, params, seed, origin, w, d, &AtomicUsize::new(0))
    }

    /// [`World::generate`], counting finished chunks in `progress` (for progress bars).
    pub fn generate_with_progress(
        desc: WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        origin: ChunkCoord,
        w: u32,
        d: u32,
        progress: &AtomicUsize,
    ) -> Result<World, WorldError> {
        if !(1..=4096).contains(&w) || !(1..=4096).contains(&d) {
            return Err(WorldError::Extent(w, d));
        }
        params.validate()?;
        let mut world = World::new(desc)?;
        let coords = rect_coords(origin, [w, d]);
        let chunks: Vec<Chunk> = coords
            .par_iter()
            .map(|&c| {
                let chunk = generate_chunk(&desc, params, seed, c);
                progress.fetch_add(1, Ordering::Relaxed);
                chunk
            })
            .collect();
        for c in chunks {
            world.chunks.insert(c.coord, c);
        }
        Ok(world)
    }

    pub fn chunk_size(&self) -> u32 {
        self.desc.chunk_size
    }
    pub fn samples_per_edge(&self) -> usize {
        self.desc.chunk_size as usize + 1
    }
    pub fn chunk(&self, c: ChunkCoord) -> Option<&Chunk> {
        self.chunks.get(&c)
    }
    pub fn chunks(&self) -> impl Iterator<Item = &Chunk> {
        self.chunks.values()
    }
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }
    /// Inserts (or replaces) a chunk. Panics on a NaN or infinite density, which must never reach
    /// a kernel; use [`World::try_insert_chunk`] for data from outside the program.
    pub fn insert_chunk(&mut self, c: Chunk) {
        if let Err(e) = self.try_insert_chunk(c) {
            panic!("World::insert_chunk: {e}");
        }
    }

    /// Removes the chunk at `c` (a host copy that went stale), returning it.
    pub fn remove_chunk(&mut self, c: ChunkCoord) -> Option<Chunk> {
        self.stamp = next_stamp();
        self.chunks.remove(&c)
    }

    /// Inserts (or replaces) a chunk after checking that every density is finite.
    pub fn try_insert_chunk(&mut self, c: Chunk) -> Result<(), WorldError> {
        c.check_finite(&self.desc)?;
        self.stamp = next_stamp();
        self.chunks.insert(c.coord, c);
        Ok(())
    }

    /// Inclusive-exclusive bounding rectangle of resident chunk coordinates: (min, max).
    pub fn chunk_bounds(&self) -> Option<(ChunkCoord, ChunkCoord)> {
        bounding_rect(self.chunks.keys().copied())
    }

    /// The stored (decoded) density at world sample `p`, or `None` outside resident chunks.
    pub fn sample(&self, p: [i32; 3]) -> Option<f32> {
        let n = self.desc.chunk_size as i32;
        if p[1] < 0 || p[1] > n {
            return None;
        }
        // A sample on a chunk face belongs to both neighbours; take whichever is resident.
        let owners = |v: i32| {
            let c = v.div_euclid(n);
            if v.rem_euclid(n) == 0 {
                [c, c - 1]
            } else {
                [c, c]
            }
        };
        let (chunk, c) = owners(p[0])
            .into_iter()
            .flat_map(|x| owners(p[2]).into_iter().map(move |z| ChunkCoord { x, z }))
            .find_map(|c| self.chunks.get(&c).map(|ch| (ch, c)))?;
        let l = [p[0] - c.x * n, p[1], p[2] - c.z * n];
        Some(match &chunk.data {
            ChunkData::Uniform { value } => *value,
            ChunkData::Dense { samples, .. } => {
                load_sample(self.desc.precision, samples, self.sample_index(l))
            }
        })
    }

    fn sample_index(&self, l: [i32; 3]) -> usize {
        let s = self.samples_per_edge();
        l[0] as usize + s * (l[1] as usize + s * l[2] as usize)
    }

    /// Applies `f(world_sample, old) -> new` to every sample in the inclusive world box `lo..=hi`,
    /// in every chunk that holds it (shared borders stay equal), re-expanding uniform chunks and
    /// recomputing occupancy and tight boxes of the touched sub-boxes only. Returns the chunks touched.
    /// Panics if `f` returns a NaN or infinite density (it would reach the kernels).
    pub fn modify_box(
        &mut self,
        lo: [i32; 3],
        hi: [i32; 3],
        mut f: impl FnMut([i32; 3], f32) -> f32,
    ) -> Vec<ChunkCoord> {
        self.stamp = next_stamp();
        let n = self.desc.chunk_size as i32;
        let lo = [lo[0], lo[1].max(0), lo[2]];
        let hi = [hi[0], hi[1].min(n), hi[2]];
        if lo.iter().zip(&hi).any(|(a, b)| a > b) {
            return Vec::new();
        }
        let p = self.desc.precision;
        let iso = self.desc.iso;
        let s = self.samples_per_edge();
        // Chunks whose sample range [c·n, c·n + n] meets the box.
        let cx = (lo[0] - 1).div_euclid(n)..=hi[0].div_euclid(n);
        let cz: Vec<i32> = ((lo[2] - 1).div_euclid(n)..=hi[2].div_euclid(n)).collect();
        let mut touched = Vec::new();
        for x in cx {
            for &z in &cz {
                let c = ChunkCoord { x, z };
                let Some(chunk) = self.chunks.get_mut(&c) else {
                    continue;
                };
                let o = [x * n, 0, z * n];
                let a = [lo[0].max(o[0]), lo[1], lo[2].max(o[2])];
                let b = [hi[0].min(o[0] + n), hi[1], hi[2].min(o[2] + n)];
                if (0..3).any(|i| a[i] > b[i]) {
                    continue;
                }
                if let ChunkData::Uniform { value } = chunk.data {
                    let mut samples = vec![0u32; words_for(p, s * s * s)];
                    for i in 0..s * s * s {
                        store_sample(p, &mut samples, i, value);
                    }
                    let occupancy = Occupancy::compute(p, &samples, n as u32, iso);
                    chunk.data = ChunkData::Dense { samples, occupancy };
                }
                let ChunkData::Dense { samples, occupancy } = &mut chunk.data else {
                    unreachable!()
                };
                for wz in a[2]..=b[2] {
                    for wy in a[1]..=b[1] {
                        for wx in a[0]..=b[0] {
                            let l = [wx - o[0], wy, wz - o[2]];
                            let i = l[0] as usize + s * (l[1] as usize + s * l[2] as usize);
                            let old = load_sample(p, samples, i);
                            let new = f([wx, wy, wz], old);
                            assert!(
                                new.is_finite(),
                                "World::modify_box: new density {new} at {:?}; densities must be finite",
                                [wx, wy, wz]
                            );
                            store_sample(p, samples, i, new);
                        }
                    }
                }
                // Cells touching a changed sample: sample range a..=b → cells a-1..=b.
                let cl = [
                    (a[0] - o[0] - 1).max(0),
                    (a[1] - 1).max(0),
                    (a[2] - o[2] - 1).max(0),
                ];
                let ch = [
                    (b[0] - o[0]).min(n - 1),
                    b[1].min(n - 1),
                    (b[2] - o[2]).min(n - 1),
                ];
                occupancy.recompute_box(
                    p,
                    samples,
                    iso,
                    [cl[0] as u32, cl[1] as u32, cl[2] as u32],
                    [ch[0] as u32, ch[1] as u32, ch[2] as u32],
                );
                touched.push(c);
            }
        }
        touched
    }

    /// Recomputes every chunk's occupancy for a new iso value (uniform chunks may become dense-free
    /// or change kind; their value is kept).
    pub fn set_iso(&mut self, iso: f32) -> Result<(), WorldError> {
        if !iso.is_finite() {
            return Err(WorldError::Iso(iso));
        }
        self.desc.iso = iso;
        self.stamp = next_stamp();
        let p = self.desc.precision;
        let n = self.desc.chunk_size;
        self.chunks.par_iter_mut().for_each(|(_, c)| {
            if let ChunkData::Dense { samples, occupancy } = &mut c.data {
                *occupancy = Occupancy::compute(p, samples, n, iso);
            }
        });
        Ok(())
    }

    /// Bytes of sample and occupancy storage (what the GPU holds too).
    pub fn storage_bytes(&self) -> (usize, usize) {
        let mut s = 0;
        let mut o = 0;
        for c in self.chunks.values() {
            if let ChunkData::Dense { samples, occupancy } = &c.data {
                s += samples.len() * 4;
                o += occupancy.words.len() * 4;
            }
        }
        (s, o)
    }
}

/// Generates one chunk: samples from world coordinates only, uniform elision, occupancy.
pub fn generate_chunk(
    desc: &WorldDesc,
    params: &GeneratorParams,
    seed: u64,
    c: ChunkCoord,
) -> Chunk {
    let n = desc.chunk_size as i32;
    let s = n as usize + 1;
    let p = desc.precision;
    let mut samples = vec![0u32; words_for(p, s * s * s)];
    let mut first = None;
    let mut uniform = true;
    let mut row = vec![[0i32; 3]; s];
    let mut dens = vec![0.0f32; s];
    for z in 0..s {
        for y in 0..s {
            for (x, w) in row.iter_mut().enumerate() {
                *w = [c.x * n + x as i32, y as i32, c.z * n + z as i32];
            }
            density_run(params, seed, &row, &mut dens);
            for (x, d) in dens.iter().enumerate() {
                let v = quantize(p, *d);
                match first {
                    None => first = Some(v),
                    Some(f) if f != v => uniform = false,
                    _ => {}
                }
                store_sample(p, &mut samples, x + s * (y + s * z), v);
            }
        }
    }
    chunk_from_samples(desc, c, samples, uniform.then(|| first.unwrap_or(0.0)))
}

/// Wraps packed samples into a chunk, eliding them if `uniform` holds the common value.
pub fn chunk_from_samples(
    desc: &WorldDesc,
    c: ChunkCoord,
    samples: Vec<u32>,
    uniform: Option<f32>,
) -> Chunk {
    let data = match uniform {
        Some(value) => ChunkData::Uniform { value },
        None => {
            let occupancy =
                occupancy::Occupancy::compute(desc.precision, &samples, desc.chunk_size, desc.iso);
            ChunkData::Dense { samples, occupancy }
        }
    };
    Chunk { coord: c, data }
}

/// A world of `cw × cd` chunks of `n` voxels whose density is `0.5 + 0.25·sdf` (clamped to [0, 1]),
/// `sdf` positive inside the solid.
pub fn sdf_world(cw: i32, cd: i32, n: u32, sdf: impl Fn(glam::DVec3) -> f64) -> World {
    use crate::config::Precision;
    let desc = WorldDesc {
        chunk_size: n,
        precision: Precision::F32,
        iso: 0.5,
    };
    let mut w = World::new(desc).unwrap();
    let s = n as usize + 1;
    let ni = n as i32;
    for cz in 0..cd {
        for cx in 0..cw {
            let mut samples = vec![0u32; words_for(Precision::F32, s * s * s)];
            for z in 0..s {
                for y in 0..s {
                    for x in 0..s {
                        let p = glam::DVec3::new(
                            (cx * ni + x as i32) as f64,
                            y as f64,
                            (cz * ni + z as i32) as f64,
                        );
                        let v = (0.5 + 0.25 * sdf(p)).clamp(0.0, 1.0) as f32;
                        store_sample(Precision::F32, &mut samples, x + s * (y + s * z), v);
                    }
                }
            }
            w.insert_chunk(chunk_from_samples(
                &desc,
                ChunkCoord { x: cx, z: cz },
                samples,
                None,
            ));
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_difference_names_the_first_differing_field() {
        let desc = WorldDesc {
            chunk_size: 8,
            precision: Precision::F32,
            iso: 0.5,
        };
        let params = GeneratorParams::for_height(8);
        let a = generate_chunk(&desc, &params, 3, ChunkCoord { x: 0, z: 0 });
        assert_eq!(a.difference(&a.clone()), None);
        let mut b = a.clone();
        if let ChunkData::Dense { samples, .. } = &mut b.data {
            samples[17] ^= 1;
        } else {
            panic!("the test chunk is dense");
        }
        assert!(a.difference(&b).unwrap().contains("sample word 17"));
        let mut c = a.clone();
        c.coord.z = 1;
        assert!(a.difference(&c).unwrap().contains("coordinate"));
        let u = Chunk {
            coord: a.coord,
            data: ChunkData::Uniform { value: 0.0 },
        };
        assert!(a.difference(&u).unwrap().contains("dense vs uniform"));
    }

    #[test]
    fn packing_round_trips_every_precision() {
        for p in Precision::ALL {
            let mut w = vec![0u32; words_for(p, 9)];
            let vals = [0.0, 1.0, 0.5, 0.25, 0.7, 0.123, 0.999, 0.001, 0.5];
            for (i, v) in vals.iter().enumerate() {
                store_sample(p, &mut w, i, *v);
            }
            for (i, v) in vals.iter().enumerate() {
                let got = load_sample(p, &w, i);
                assert_eq!(got, quantize(p, *v), "{p:?} {i}");
                let tol = match p {
                    Precision::F32 => 0.0,
                    Precision::F16 => 5e-4,
                    Precision::U16 => 1e-5,
                    Precision::U8 => 2.1e-3,
                };
                assert!((got - v).abs() <= tol, "{p:?} {v} {got}");
            }
        }
    }
}
