//! Edits of the world on the device: `fill_absent` and `gather_box` read the samples a stroke needs
//! from the resident chunk slots (decoded; [`BRUSH_ABSENT`] where no chunk holds one), the brush
//! kernel (`reference::brush`) computes the new densities, and `scatter_box` writes them, encoded at
//! the world's precision, into every chunk slot that holds each sample — one invocation per packed
//! word, so no two invocations share a word. Occupancy and boxes follow (`reference::occupancy`).
//!
//! Twins: `shaders/wgsl/edit.wgsl`, `shaders/cl/edit.cl` (same function names). A job is
//! `(record, sample word offset of the slot, chunk origin x, chunk origin z)`; one dispatch covers
//! the jobs of one sample page. The contract is `edit::apply_stroke` on a host world: the same
//! stored samples in every chunk (host recipe: `resident::plan_stroke`).
//!
//! Deviations: a face sample held by several chunks is gathered by each of them (the same value,
//! so the GPU's unordered writes agree); here the last job wins, as there.

use super::precision;
use crate::layout::EditParams;
use crate::reference::brush::BRUSH_ABSENT;
use crate::world::{encode, load_sample};

/// `(x, y, z)` of linear index `i` in a box of `dims` (x fastest).
fn unflatten(i: u32, dims: [u32; 4]) -> [i32; 3] {
    [
        (i % dims[0]) as i32,
        ((i / dims[0]) % dims[1]) as i32,
        (i / (dims[0] * dims[1])) as i32,
    ]
}

/// `fill_absent`: element `g` of the gathered box before any chunk wrote it.
pub fn fill_absent() -> f32 {
    BRUSH_ABSENT
}

/// `gather_box`: the value chunk `job` contributes to element `g` of the region (`None`: the
/// sample is not in this chunk). `slot` is the chunk's packed samples.
pub fn gather_box(p: &EditParams, job: [i32; 4], slot: &[u32], g: u32) -> Option<f32> {
    let total = p.region_dims[0] * p.region_dims[1] * p.region_dims[2];
    if g >= total {
        return None;
    }
    let n = p.chunk_size as i32;
    let r = unflatten(g, p.region_dims);
    let l = [
        p.region_lo[0] + r[0] - job[2],
        p.region_lo[1] + r[1],
        p.region_lo[2] + r[2] - job[3],
    ];
    if l.iter().any(|&v| v < 0 || v > n) {
        return None;
    }
    let s = (n + 1) as usize;
    let i = l[0] as usize + s * (l[1] as usize + s * l[2] as usize);
    Some(load_sample(precision(p.prec), slot, i))
}

/// The chunk-local sample box `(lo, hi)` (inclusive) of the region inside chunk `job`, if any.
pub fn local_box(p: &EditParams, job: [i32; 4]) -> Option<([i32; 3], [i32; 3])> {
    let n = p.chunk_size as i32;
    let o = [job[2], 0, job[3]];
    let mut lo = [0; 3];
    let mut hi = [0; 3];
    for a in 0..3 {
        lo[a] = (p.region_lo[a] - o[a]).max(0);
        hi[a] = (p.region_lo[a] + p.region_dims[a] as i32 - 1 - o[a]).min(n);
        if lo[a] > hi[a] {
            return None;
        }
    }
    Some((lo, hi))
}

/// Words per sample for a precision code.
pub fn per_word(prec: u32) -> u32 {
    precision(prec).per_word() as u32
}

/// The inclusive word range `scatter_box` rewrites in chunk `job` (every word holding a sample of
/// the local box lies in it).
pub fn scatter_range(p: &EditParams, job: [i32; 4]) -> Option<(u32, u32)> {
    let (lo, hi) = local_box(p, job)?;
    let s = p.chunk_size as i32 + 1;
    let per = per_word(p.prec) as i32;
    let first = lo[0] + s * (lo[1] + s * lo[2]);
    let last = hi[0] + s * (hi[1] + s * hi[2]);
    Some(((first / per) as u32, (last / per) as u32))
}

/// `scatter_box`: word `w` of chunk `job` (its current value `old`) with every sample inside the
/// region replaced by `values` (the `src` box), encoded; samples whose value is [`BRUSH_ABSENT`]
/// are kept. `None` when the word lies outside the job's range.
pub fn scatter_box(p: &EditParams, job: [i32; 4], values: &[f32], w: u32, old: u32) -> Option<u32> {
    let (first, last) = scatter_range(p, job)?;
    if w < first || w > last {
        return None;
    }
    let (lo, hi) = local_box(p, job)?;
    let n = p.chunk_size as i32;
    let s = n + 1;
    let total = (s * s * s) as u32;
    let per = per_word(p.prec);
    let bits = 32 / per;
    let mask = if bits == 32 {
        u32::MAX
    } else {
        (1u32 << bits) - 1
    };
    let prec = precision(p.prec);
    let mut word = old;
    for j in 0..per {
        let i = w * per + j;
        if i >= total {
            break;
        }
        let l = [
            (i % s as u32) as i32,
            ((i / s as u32) % s as u32) as i32,
            (i / (s * s) as u32) as i32,
        ];
        if (0..3).any(|a| l[a] < lo[a] || l[a] > hi[a]) {
            continue;
        }
        let q = [
            job[2] + l[0] - p.src_lo[0],
            l[1] - p.src_lo[1],
            job[3] + l[2] - p.src_lo[2],
        ];
        if (0..3).any(|a| q[a] < 0 || q[a] >= p.src_dims[a] as i32) {
            continue;
        }
        let v = values[q[0] as usize
            + p.src_dims[0] as usize * (q[1] as usize + p.src_dims[1] as usize * q[2] as usize)];
        if v.to_bits() == BRUSH_ABSENT.to_bits() {
            continue;
        }
        let e = encode(prec, v) & mask;
        let sh = j * bits;
        word = (word & !(mask << sh)) | (e << sh);
    }
    Some(word)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edit::gather;
    use crate::generator::GeneratorParams;
    use crate::world::{store_sample, ChunkCoord, ChunkData, World, WorldDesc};
    use crate::Precision;

    fn params(lo: [i32; 3], dims: [u32; 3], prec: Precision, n: u32) -> EditParams {
        EditParams {
            region_lo: [lo[0], lo[1], lo[2], 0],
            region_dims: [dims[0], dims[1], dims[2], 0],
            src_lo: [lo[0], lo[1], lo[2], 0],
            src_dims: [dims[0], dims[1], dims[2], 0],
            chunk_size: n,
            prec: prec.code(),
            job_count: 1,
            job_words: 0,
        }
    }

    #[test]
    fn gather_and_scatter_match_the_host_world() {
        for prec in Precision::ALL {
            let n = 8;
            let desc = WorldDesc {
                chunk_size: n,
                precision: prec,
                iso: 0.5,
            };
            let gen = GeneratorParams::for_height(n);
            let mut world =
                World::generate(desc, &gen, 4, ChunkCoord { x: 0, z: 0 }, 2, 2).unwrap();
            // A box across the four chunks' shared corner, poking out of the world on one side.
            let lo = [5, 2, -2];
            let hi = [11, 6, 9];
            let dims = [7u32, 5, 12];
            let p = params(lo, dims, prec, n);
            let jobs: Vec<([i32; 4], ChunkCoord)> = world
                .chunks()
                .map(|c| ([0, 0, c.coord.x * n as i32, c.coord.z * n as i32], c.coord))
                .collect();
            let dense = |w: &World, c: ChunkCoord| match &w.chunk(c).unwrap().data {
                ChunkData::Dense { samples, .. } => samples.clone(),
                ChunkData::Uniform { value } => {
                    let mut s = vec![0u32; crate::world::words_for(prec, (n as usize + 1).pow(3))];
                    for i in 0..(n as usize + 1).pow(3) {
                        store_sample(prec, &mut s, i, *value);
                    }
                    s
                }
            };
            let total = dims.iter().product::<u32>();
            let mut got = vec![fill_absent(); total as usize];
            for (job, c) in &jobs {
                let slot = dense(&world, *c);
                for g in 0..total {
                    if let Some(v) = gather_box(&p, *job, &slot, g) {
                        got[g as usize] = v;
                    }
                }
            }
            let want = gather(&world, lo, hi);
            assert_eq!(
                got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{prec:?} gather"
            );
            // Scatter new values; the host's modify_box is the truth.
            let values: Vec<f32> = (0..total).map(|i| (i % 97) as f32 / 96.0).collect();
            let mut slots: Vec<Vec<u32>> = jobs.iter().map(|(_, c)| dense(&world, *c)).collect();
            for ((job, _), slot) in jobs.iter().zip(slots.iter_mut()) {
                if let Some((a, b)) = scatter_range(&p, *job) {
                    for w in a..=b {
                        let old = slot[w as usize];
                        slot[w as usize] = scatter_box(&p, *job, &values, w, old).unwrap();
                    }
                }
            }
            world.modify_box(lo, hi, |q, _| {
                let r = [q[0] - lo[0], q[1] - lo[1], q[2] - lo[2]];
                values[(r[0] + dims[0] as i32 * (r[1] + dims[1] as i32 * r[2])) as usize]
            });
            for ((_, c), slot) in jobs.iter().zip(&slots) {
                assert_eq!(*slot, dense(&world, *c), "{prec:?} scatter into {c:?}");
            }
        }
    }
}
