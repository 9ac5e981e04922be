//! Packing dense resident chunks into sparse regions on the device: `pack_table` (one workgroup
//! of `PACK_GROUP` invocations per chunk: the brick table and the chunk's header), then
//! `pack_bricks` (one invocation per word of the chunk's brick space: the table, the constant
//! bricks and the stored bricks, written into the destination page).
//!
//! Twins: `shaders/wgsl/pack.wgsl`, `shaders/cl/pack.cl` (same function names); the host recipe is
//! `crate::sparse::device_generate_sparse`. The contract is [`crate::sparse::pack`]: the region a
//! chunk's dense samples and occupancy words pack into is that function's, word for word (table
//! entries, constant bricks, stored bricks in table order), so a world packed on the device renders
//! what the host-packed world renders (tests in `sparse.rs` and the GPU twins').
//!
//! Jobs (`vec4<u32>`): `pack_table`'s are `(record, sample word offset, occupancy word offset,
//! scratch word offset)`; the scratch holds the chunk's table (`nb³` words, entries relative to the
//! region's start) followed by its header (`PACK_HEADER_WORDS`: `PACK_H_*`). `pack_bricks`'s are
//! `(sample word offset, scratch word offset, destination word offset, 0)`.
//!
//! Deviations: the GPU `pack_table` scans the invocations' stored-brick counts in workgroup memory
//! and takes the first air and solid brick with workgroup atomic minima (order-independent), the
//! reference runs the invocations one after the other; `load_sample` reads the bound page.

use super::precision;
use crate::codec::{load_sample, words_for};
use crate::layout::{
    ChunkRecord, PackParams, OCC_BRICK_WORDS, PACK_GROUP, PACK_HEADER_WORDS, PACK_H_AIR_BITS,
    PACK_H_FLAGS, PACK_H_KIND, PACK_H_SOLID_BITS, PACK_H_STORED, PACK_H_WORDS, PACK_H_Y_MAX,
    PACK_H_Y_MIN, SPARSE_BRICK, SPARSE_BRICK_SAMPLES,
};

// The GPU twins scan the workgroup's counts in log2(PACK_GROUP) = 8 rounds.
const _: () = assert!(PACK_GROUP == 1 << 8);

/// The parameters of packing chunks of `desc` (`job_count` jobs).
pub fn pack_params(desc: &crate::world::WorldDesc, job_count: u32) -> PackParams {
    let nb = crate::occupancy::bricks_per_edge(desc.chunk_size);
    let bw = words_for(desc.precision, SPARSE_BRICK_SAMPLES as usize) as u32;
    PackParams {
        chunk_size: desc.chunk_size,
        prec: desc.precision.code(),
        iso: desc.iso,
        job_count,
        bricks_per_edge: nb,
        brick_words: bw,
        brick_space: nb * nb * nb * (bw + OCC_BRICK_WORDS),
        _pad0: 0,
    }
}

/// Scratch words per job: the table and the header.
pub fn scratch_words(p: &PackParams) -> u32 {
    p.bricks_per_edge.pow(3) + PACK_HEADER_WORDS
}

/// The stored bits of sample `i` of the chunk at `base` (`sparse.rs` `raw`, on the bound page).
fn raw_bits(p: &PackParams, samples: &[u32], base: u32, i: u32) -> u32 {
    crate::sparse::raw(precision(p.prec), &samples[base as usize..], i as usize)
}

/// Dense sample index of vertex `4·b + l` (clamped to the chunk's last sample).
fn brick_vertex(p: &PackParams, b: u32, l: [u32; 3]) -> u32 {
    let nb = p.bricks_per_edge;
    let n = p.chunk_size;
    let s = n + 1;
    let bc = [b % nb, b / nb % nb, b / (nb * nb)];
    let v = |a: usize| (bc[a] * SPARSE_BRICK + l[a]).min(n);
    v(0) + s * (v(1) + s * v(2))
}

/// Whether brick `b`'s occupancy words (at `occ_base`) are all clear.
fn brick_empty(occupancy: &[u32], occ_base: u32, b: u32) -> bool {
    (0..OCC_BRICK_WORDS).all(|k| occupancy[(occ_base + b * OCC_BRICK_WORDS + k) as usize] == 0)
}

/// What invocation `lid` of `pack_table` finds in its bricks before the workgroup combines: its
/// stored-brick count and its first air and solid brick (`u32::MAX`: none).
fn table_counts(
    p: &PackParams,
    samples: &[u32],
    occupancy: &[u32],
    job: [u32; 4],
    lid: u32,
) -> (u32, u32, u32) {
    let total = p.bricks_per_edge.pow(3);
    let per = total.div_ceil(PACK_GROUP);
    let prec = precision(p.prec);
    let (mut stored, mut air, mut solid) = (0, u32::MAX, u32::MAX);
    for b in lid * per..((lid + 1) * per).min(total) {
        if !brick_empty(occupancy, job[2], b) {
            stored += 1;
            continue;
        }
        let i = brick_vertex(p, b, [0; 3]);
        let v = load_sample(prec, &samples[job[1] as usize..], i as usize);
        if v >= p.iso {
            solid = solid.min(b);
        } else {
            air = air.min(b);
        }
    }
    (stored, air, solid)
}

/// One workgroup of `pack_table` on job `job`: writes the chunk's table and header into `scratch`
/// (at `job[3]`). `records` is read for the chunk's kind and box (`chunk_box` wrote them).
pub fn pack_table(
    p: &PackParams,
    samples: &[u32],
    occupancy: &[u32],
    records: &[ChunkRecord],
    job: [u32; 4],
    scratch: &mut [u32],
) {
    let total = p.bricks_per_edge.pow(3);
    let per = total.div_ceil(PACK_GROUP);
    // A brick's block: its occupancy words, then its samples (layout: `sparse.rs`).
    let bk = p.brick_words + OCC_BRICK_WORDS;
    // Phase 1 (every invocation), then the workgroup's exclusive scan and minima.
    let counts: Vec<(u32, u32, u32)> = (0..PACK_GROUP)
        .map(|lid| table_counts(p, samples, occupancy, job, lid))
        .collect();
    let mut prefix = vec![0u32; PACK_GROUP as usize];
    let mut run = 0;
    for (lid, c) in counts.iter().enumerate() {
        prefix[lid] = run;
        run += c.0;
    }
    let stored = run;
    let first_air = counts.iter().map(|c| c.1).min().unwrap_or(u32::MAX);
    let first_solid = counts.iter().map(|c| c.2).min().unwrap_or(u32::MAX);
    let has_air = (first_air != u32::MAX) as u32;
    let has_solid = (first_solid != u32::MAX) as u32;
    let air_at = total + OCC_BRICK_WORDS;
    let solid_at = total + has_air * bk + OCC_BRICK_WORDS;
    let base = total + (has_air + has_solid) * bk;
    // Phase 2 (every invocation): its bricks' entries.
    let prec = precision(p.prec);
    let t0 = job[3] as usize;
    for lid in 0..PACK_GROUP {
        let mut k = prefix[lid as usize];
        for b in lid * per..((lid + 1) * per).min(total) {
            let entry = if brick_empty(occupancy, job[2], b) {
                let i = brick_vertex(p, b, [0; 3]);
                let v = load_sample(prec, &samples[job[1] as usize..], i as usize);
                if v >= p.iso {
                    solid_at
                } else {
                    air_at
                }
            } else {
                k += 1;
                base + (k - 1) * bk + OCC_BRICK_WORDS
            };
            scratch[t0 + b as usize] = entry;
        }
    }
    // Invocation 0: the header.
    let r = &records[job[0] as usize];
    let h = t0 + total as usize;
    let first = |b: u32| {
        if b == u32::MAX {
            0
        } else {
            raw_bits(p, samples, job[1], brick_vertex(p, b, [0; 3]))
        }
    };
    scratch[h + PACK_H_WORDS as usize] = base + stored * bk;
    scratch[h + PACK_H_STORED as usize] = stored;
    scratch[h + PACK_H_KIND as usize] = r.kind;
    scratch[h + PACK_H_Y_MIN as usize] = r.y_min;
    scratch[h + PACK_H_Y_MAX as usize] = r.y_max;
    scratch[h + PACK_H_FLAGS as usize] = has_air | (has_solid << 1);
    scratch[h + PACK_H_AIR_BITS as usize] = first(first_air);
    scratch[h + PACK_H_SOLID_BITS as usize] = first(first_solid);
}

/// Word `i` of a stored brick whose samples are `bits(k)` (`k` in `0..125`, packed as
/// `sparse.rs` `put_raw` packs them).
fn brick_word(p: &PackParams, i: u32, bits: impl Fn(u32) -> u32) -> u32 {
    let per_word = match p.prec {
        crate::layout::PRECISION_F32 => 1,
        crate::layout::PRECISION_U8 => 4,
        _ => 2,
    };
    let width = 32 / per_word;
    let mut word = 0u32;
    for j in 0..per_word {
        let k = i * per_word + j;
        if k < SPARSE_BRICK_SAMPLES {
            word |= bits(k) << (j * width);
        }
    }
    word
}

/// Invocation `t` (`0..brick_space`) of `pack_bricks` on job `job`: copies table word `t`, writes
/// word `t` of the constant bricks' blocks, and word `t % block` of brick `t / block`'s block if
/// that brick is stored (its occupancy words from `occupancy` at `job[3]`, then its samples), into
/// `dst` at `job[2]` (`block` = `OCC_BRICK_WORDS + brick_words`).
pub fn pack_bricks(
    p: &PackParams,
    samples: &[u32],
    occupancy: &[u32],
    scratch: &[u32],
    job: [u32; 4],
    t: u32,
    dst: &mut [u32],
) {
    if t >= p.brick_space {
        return;
    }
    let total = p.bricks_per_edge.pow(3);
    let bk = p.brick_words + OCC_BRICK_WORDS;
    let s0 = job[1] as usize;
    let d0 = job[2] as usize;
    let h = s0 + total as usize;
    let flags = scratch[h + PACK_H_FLAGS as usize];
    let has_air = flags & 1;
    let has_solid = (flags >> 1) & 1;
    if t < total {
        dst[d0 + t as usize] = scratch[s0 + t as usize];
    }
    if t < 2 * bk {
        let c = t / bk;
        let i = t % bk;
        if (flags >> c) & 1 == 1 {
            // A constant brick has no set bit.
            let at = total + c * has_air * bk + i;
            let word = if i < OCC_BRICK_WORDS {
                0
            } else {
                let bits = scratch[h + (PACK_H_AIR_BITS + c) as usize];
                brick_word(p, i - OCC_BRICK_WORDS, |_| bits)
            };
            dst[d0 + at as usize] = word;
        }
    }
    let b = t / bk;
    let entry = scratch[s0 + b as usize];
    let base = total + (has_air + has_solid) * bk;
    if entry >= base {
        // `entry` points at the samples, the block starts `OCC_BRICK_WORDS` before.
        let i = t % bk;
        let word = if i < OCC_BRICK_WORDS {
            occupancy[(job[3] + b * OCC_BRICK_WORDS + i) as usize]
        } else {
            let e = SPARSE_BRICK + 1;
            brick_word(p, i - OCC_BRICK_WORDS, |k| {
                let v = brick_vertex(p, b, [k % e, k / e % e, k / (e * e)]);
                raw_bits(p, samples, job[0], v)
            })
        };
        dst[d0 + (entry - OCC_BRICK_WORDS + i) as usize] = word;
    }
}
