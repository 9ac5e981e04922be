//! Traversal: ray–box slabs, the 2D chunk-grid DDA (front-to-back over chunks), and the
//! Amanatides–Woo voxel DDA inside a chunk with occupancy bits and tight boxes.
//!
//! Design: a ray walks the chunk grid in x/z with its own DDA, so chunks are visited strictly
//! front-to-back *per ray* and the first hit is the nearest (the thesis' per-chunk launches with a
//! "coloured" bit relied on sorted chunk centres, which can misorder overlapping chunks). Primary,
//! shadow and reflected rays share this one function. Frustum culling (`camera.rs`) is host-side:
//! primary rays never enter a chunk outside the frustum, so it decides residency and statistics.
//!
//! Numerics: coordinates are relative to `FrameUniform::frame_origin`, and each chunk re-bases the
//! ray to chunk-local coordinates from integer differences, so precision does not depend on the
//! distance from the world origin. Zero direction components use finite sentinels (`BIG`), never
//! 1/0. Every loop is bounded: the chunk DDA by the grid size, the voxel DDA by `max_steps`.
//!
//! Twins: `shaders/wgsl/traverse.wgsl`, `shaders/cl/traverse.cl`.

use glam::Vec3;

use crate::layout::*;

use super::intersect::{cell_crosses, inside, intersect_cell};
use super::sample::{load_corners, load_corners_strided, load_sample, trilinear};
use super::SceneView;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Origin relative to the frame origin.
    pub o: Vec3,
    /// Unit direction.
    pub d: Vec3,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit (distance for a unit direction).
    pub t: f32,
    /// Grid slot and record index of the chunk.
    pub slot: u32,
    pub rec: u32,
    /// Cell within the chunk.
    pub cell: [u32; 3],
    /// Hit point in chunk-local coordinates.
    pub local: Vec3,
    /// Axis of the cell face the ray entered through (cube-mode normals).
    pub face_axis: u32,
    /// The hit is on the world's border, where the ray enters the world box inside the solid
    /// ([`border_hit`]): its normal is the box face's, `face_axis` says which.
    pub cut: bool,
}

/// The ray's reciprocal direction as the DDA uses it: `1/d` per axis, 0 where |d| < `DIR_EPS`.
/// Computed once per traced ray and handed to every chunk (the divisions are the dearest part of a
/// short ray's setup, and correctly rounded ones on the GPUs dearer still).
#[inline]
pub fn ray_inv(d: Vec3) -> Vec3 {
    let mut inv = Vec3::ZERO;
    for i in 0..3 {
        inv[i] = if d[i].abs() < DIR_EPS {
            0.0
        } else {
            1.0 / d[i]
        };
    }
    inv
}

/// Slab test of `o + t·d` against `[lo, hi]`: returns `(t_enter, t_exit, entry_axis)`; empty when
/// `t_enter > t_exit`. Axes with |d| < `DIR_EPS` either contain the origin (no constraint) or miss.
pub fn ray_box_entry(o: Vec3, d: Vec3, lo: Vec3, hi: Vec3) -> (f32, f32, u32) {
    ray_box_entry_inv(o, d, ray_inv(d), lo, hi)
}

/// [`ray_box_entry`] with the ray's [`ray_inv`].
pub fn ray_box_entry_inv(o: Vec3, d: Vec3, inv: Vec3, lo: Vec3, hi: Vec3) -> (f32, f32, u32) {
    let mut t0 = -BIG;
    let mut t1 = BIG;
    let mut axis = 0u32;
    for i in 0..3 {
        if d[i].abs() < DIR_EPS {
            if o[i] < lo[i] || o[i] > hi[i] {
                return (BIG, -BIG, 0);
            }
        } else {
            let ta = (lo[i] - o[i]) * inv[i];
            let tb = (hi[i] - o[i]) * inv[i];
            let near = ta.min(tb);
            let far = ta.max(tb);
            if near > t0 {
                t0 = near;
                axis = i as u32;
            }
            t1 = t1.min(far);
        }
    }
    (t0, t1, axis)
}

/// Per-axis DDA constants from a direction component and its [`ray_inv`] component: step
/// direction, |1/d| (or `BIG`), and 1/d (or 0).
#[inline]
pub fn dda_setup(d: f32, inv: f32) -> (i32, f32, f32) {
    if d.abs() < DIR_EPS {
        (0, BIG, 0.0)
    } else {
        (if d > 0.0 { 1 } else { -1 }, inv.abs(), inv)
    }
}

/// Ray parameter where the ray leaves cell coordinate `c` (cell size `size`, cells based at `base`)
/// along one axis: `BIG` for a zero component.
#[inline]
pub fn dda_first_boundary(o: f32, inv: f32, step: i32, c: i32, size: f32, base: f32) -> f32 {
    if step == 0 {
        BIG
    } else {
        let edge = base + (c + if step > 0 { 1 } else { 0 }) as f32 * size;
        (edge - o) * inv
    }
}

/// Index of the smallest of three (ties: x before y before z).
#[inline]
pub fn dda_step_axis(t: Vec3) -> usize {
    if t.x <= t.y && t.x <= t.z {
        0
    } else if t.y <= t.z {
        1
    } else {
        2
    }
}

/// Whether brick `b` of chunk `rec` holds a set occupancy bit, and its two words (the 64 bits of its
/// `4³` cells, layout `occupancy.rs`).
#[inline]
pub fn brick_words(view: &SceneView, rec: &ChunkRecord, n: u32, b: [u32; 3]) -> [u32; 2] {
    if rec.storage == crate::layout::STORAGE_SPARSE {
        // A sparse brick's two words sit just before its samples (layout: `sparse.rs`).
        let w = (super::sample::brick_base(view, rec, n, b) - OCC_BRICK_WORDS) as usize;
        let page = view.pages[rec.sample_page as usize];
        return [page[w], page[w + 1]];
    }
    let nb = crate::occupancy::bricks_per_edge(n);
    let w = rec.occ_offset + OCC_BRICK_WORDS * (b[0] + nb * (b[1] + nb * b[2]));
    [view.occupancy[w as usize], view.occupancy[w as usize + 1]]
}

/// Bit of cell `c` in its brick's words.
#[inline]
pub fn brick_bit(words: [u32; 2], c: [u32; 3]) -> bool {
    let j = (c[0] & 3) + 4 * (c[1] & 3) + 16 * (c[2] & 3);
    (words[(j >> 5) as usize] >> (j & 31)) & 1 == 1
}

/// The walk enters cell `cell` (of level `level`, [`chunk_level`]), whose occupancy bit is clear (a
/// cell of an empty brick included):
/// the cell lies wholly on one side. Coming from a tested cell (`prev_tested`), the side is read from
/// the cell's first sample; a change against `prev_side` is a crossing on the shared face, a hit at
/// `t_in`. Otherwise the side carries over (clear cells connected by faces are on one side).
#[allow(clippy::too_many_arguments)]
pub fn face_crossing(
    f: &FrameUniform,
    view: &SceneView,
    rec: &ChunkRecord,
    cell: [i32; 3],
    level: u32,
    t_in: f32,
    prev_side: &mut i32,
    prev_tested: bool,
) -> Option<f32> {
    if !prev_tested || *prev_side < 0 {
        return None;
    }
    // The cell's first corner: sample `s·cell` of a level-`level` cell (`s = 1 << level`).
    let c = [0, 1, 2].map(|a| (cell[a] as u32) << level);
    let b = [c[0] >> 2, c[1] >> 2, c[2] >> 2];
    let side = inside(load_sample(view, rec, f.chunk_size, f.precision, b, c) - f.iso) as i32;
    let crossed = side != *prev_side;
    *prev_side = side;
    crossed.then_some(t_in)
}

/// Chunk `rec`'s sample (0, 0, 0) relative to the frame origin, from integer differences (exact
/// while they fit 24 bits): the chunk-local origin of a ray is `ray.o - chunk_base(f, rec)`.
#[inline]
pub fn chunk_base(f: &FrameUniform, rec: &ChunkRecord) -> Vec3 {
    Vec3::new(
        (rec.origin_x - f.frame_origin[0]) as f32,
        (-f.frame_origin[1]) as f32,
        (rec.origin_z - f.frame_origin[2]) as f32,
    )
}

/// The level chunk `rec` is walked at in this frame (far view, `FLAG_LOD`): 0 (cells of one
/// voxel), 1 (cells of 2³ voxels) or 2 (cells of 4³ voxels, one occupancy brick each), by the
/// distance from the camera to the chunk's square in x/z: level 1 beyond `lod_distance`, level 2
/// beyond twice that. A level cell's corners are the samples at its corners (point sampling of
/// the same samples: nothing is stored per level, an edit is in every level at once), and its
/// occupancy is the OR of its voxel cells' bits ([`level_bit`]), so a clear level cell has all
/// its samples on one side, as a clear voxel cell does. A level needs `n` divisible by `1 << level`.
/// Every ray of the frame sees the same level for a chunk (it depends on the camera alone), so
/// secondary rays walk the surface the primary rays hit.
pub fn chunk_level(f: &FrameUniform, rec: &ChunkRecord) -> u32 {
    if f.flags & FLAG_LOD == 0 || f.lod_distance <= 0.0 {
        return 0;
    }
    let n = f.chunk_size;
    let nf = n as f32;
    let base = chunk_base(f, rec);
    let dx = (base.x - f.cam_pos[0])
        .max(f.cam_pos[0] - (base.x + nf))
        .max(0.0);
    let dz = (base.z - f.cam_pos[2])
        .max(f.cam_pos[2] - (base.z + nf))
        .max(0.0);
    let d2 = dx * dx + dz * dz;
    let l1 = f.lod_distance;
    let l2 = l1 * 2.0;
    if d2 > l2 * l2 && n.is_multiple_of(4) {
        2
    } else if d2 > l1 * l1 && n.is_multiple_of(2) {
        1
    } else {
        0
    }
}

/// Whether level cell `c` (level `level`, [`chunk_level`]) may hold surface, from the two words of
/// its brick: the OR of the bits of its `s³` voxel cells (`s = 1 << level`; they lie in one brick).
#[inline]
pub fn level_bit(words: [u32; 2], c: [u32; 3], level: u32) -> bool {
    match level {
        0 => brick_bit(words, c),
        // The 2³ voxel cells of a level-1 cell: brick bits `x + 4y + 16z` at x, y, z in
        // `{2(c & 1), 2(c & 1) + 1}`, all in word `c.z & 1`: the mask 0x00330033 shifted there.
        1 => {
            words[(c[2] & 1) as usize] & (0x0033_0033u32 << (2 * (c[0] & 1) + 8 * (c[1] & 1))) != 0
        }
        _ => words[0] | words[1] != 0,
    }
}

/// The 8 corners of level cell `c`: the samples `s·(c + k)`, `k ∈ {0, 1}³` (corner order of
/// [`load_corners`], which is level 0), all in the brick of sample `s·c`.
#[inline]
pub fn load_level_corners(
    view: &SceneView,
    rec: &ChunkRecord,
    n: u32,
    precision: u32,
    c: [u32; 3],
    level: u32,
) -> [f32; 8] {
    let v = [c[0] << level, c[1] << level, c[2] << level];
    load_corners_strided(view, rec, n, precision, v, 1 << level)
}

/// The voxel cell of level cell `c` (level `level`) that holds chunk-local point `local` (voxels):
/// a hit's `cell` at level > 0.
#[inline]
pub fn level_cell(local: Vec3, c: [u32; 3], level: u32) -> [u32; 3] {
    [0, 1, 2].map(|a| {
        (local[a].floor().max(0.0) as u32).clamp(c[a] << level, (c[a] << level) + (1 << level) - 1)
    })
}

/// Walks chunk `rec` from `t_lo` to `t_hi` at level `level` ([`chunk_level`]); returns the first hit
/// (or, with `any_hit`, the first cell whose segment crosses the iso value, with `t` its entry
/// parameter and no root refinement).
///
/// Two levels (thesis extension 1, made hierarchical): with `FLAG_OCCUPANCY | FLAG_BRICKS` the walk
/// steps over whole `4³` bricks whose two occupancy words are zero, and walks cells only inside
/// bricks with a set bit, testing their bits from the two words it already holds. Every cell and
/// every brick boundary is computed directly from integer coordinates (`dda_first_boundary`), never
/// accumulated, so the two levels agree on where a cell starts and ends. A skipped brick contains no
/// set bit, hence no surface (`occupancy.rs`), so skipping cannot change a hit. One step is one
/// cell visit or one brick skip; all of them count against `max_steps`.
///
/// At level `L > 0` the same walk runs in level coordinates (the ray scaled by `2^-L`, exact, so
/// `t` is the voxel walk's): cells of `2^L` voxels ([`load_level_corners`], [`level_bit`]), bricks
/// of `4 / 2^L` level cells; the hit's `local` and `cell` are in voxels, as at level 0.
#[allow(clippy::too_many_arguments)]
pub fn trace_chunk(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    inv: Vec3,
    slot: u32,
    rec_index: u32,
    level: u32,
    t_lo: f32,
    t_hi: f32,
    any_hit: bool,
    steps: &mut u32,
) -> Option<Hit> {
    let rec = &view.records[rec_index as usize];
    let n = f.chunk_size;
    let (y_lo, y_hi) = if f.flags & FLAG_TIGHT_BOX != 0 {
        (rec.y_min, rec.y_max)
    } else {
        (0, n)
    };
    if y_lo >= y_hi {
        return None;
    }
    // Level coordinates: cells of `s` voxels, `nl` of them per edge, bricks of `bl` cells; the
    // tight box widened to whole level cells.
    let s = (1u32 << level) as f32;
    let sinv = 1.0 / s;
    let nl = n >> level;
    let bl = 4 >> level;
    let bshift = 2 - level;
    let (y_lo, y_hi) = (y_lo >> level, (y_hi + (1 << level) - 1) >> level);
    let base = chunk_base(f, rec);
    let o = (ray.o - base) * sinv;
    let d = ray.d * sinv;
    let inv = inv * s;
    let nf = nl as f32;
    let (ta, tb, entry_axis) = ray_box_entry_inv(
        o,
        d,
        inv,
        Vec3::new(0.0, y_lo as f32, 0.0),
        Vec3::new(nf, y_hi as f32, nf),
    );
    let ta = ta.max(t_lo);
    let tb = tb.min(t_hi);
    if ta > tb {
        return None;
    }
    let p = o + d * ta;
    let lo = [0i32, y_lo as i32, 0];
    let hi = [nl as i32 - 1, y_hi as i32 - 1, nl as i32 - 1];
    let mut cell = [0i32; 3];
    let mut step = [0i32; 3];
    let mut t_next = Vec3::ZERO;
    for i in 0..3 {
        cell[i] = (p[i].floor() as i32).clamp(lo[i], hi[i]);
        step[i] = dda_setup(d[i], inv[i]).0;
        t_next[i] = dda_first_boundary(o[i], inv[i], step[i], cell[i], 1.0, 0.0);
    }
    let mut brick = [cell[0] >> bshift, cell[1] >> bshift, cell[2] >> bshift];
    let mut face_axis = entry_axis;
    let mut t_in = ta;
    let cube = f.flags & FLAG_CUBE != 0;
    let use_bits = f.flags & FLAG_OCCUPANCY != 0;
    let use_bricks = use_bits && f.flags & FLAG_BRICKS != 0;
    // The hit at `t` in cell `c` (level coordinates): position and cell in voxels (the voxel
    // cell of the level cell that holds the position).
    let hit_at = |t: f32, c: [u32; 3], face_axis: u32| {
        let local = (o + d * t) * s;
        Some(Hit {
            t,
            slot,
            rec: rec_index,
            cell: if level == 0 {
                c
            } else {
                level_cell(local, c, level)
            },
            local,
            face_axis,
            cut: false,
        })
    };
    // The current brick's words, loaded when the walk enters it (`fresh`).
    let mut words = [u32::MAX; 2];
    let mut fresh = true;
    // Inside (1) or outside (0) where the walk is (`-1`: not known yet, at the chunk's first
    // cell), and whether a tested cell put it there. A crossing that rounds onto the shared face of
    // two cells (the end of one evaluates outside, the start of the next inside) is a hit at the
    // face: neither cell's own test sees it. A cell with a clear bit (and an empty brick) lies
    // wholly on one side, the side of any of its samples, and so do the clear cells connected to it.
    let mut prev_side = -1i32;
    let mut prev_tested = false;
    loop {
        if *steps >= f.max_steps {
            return None;
        }
        *steps += 1;
        if fresh && use_bits {
            let b = [brick[0] as u32, brick[1] as u32, brick[2] as u32];
            words = brick_words(view, rec, n, b);
        }
        fresh = false;
        if use_bricks && words[0] | words[1] == 0 {
            if let Some(t) =
                face_crossing(f, view, rec, cell, level, t_in, &mut prev_side, prev_tested)
            {
                return hit_at(
                    t,
                    [cell[0] as u32, cell[1] as u32, cell[2] as u32],
                    face_axis,
                );
            }
            prev_tested = false;
            // Skip the empty brick: leave it through its nearest face, enter the next one.
            let mut bt = Vec3::ZERO;
            for i in 0..3 {
                bt[i] = dda_first_boundary(o[i], inv[i], step[i], brick[i], bl as f32, 0.0);
            }
            let a = dda_step_axis(bt);
            if bt[a] >= tb {
                return None;
            }
            brick[a] += step[a];
            if brick[a] < lo[a] >> bshift || brick[a] > hi[a] >> bshift {
                return None;
            }
            t_in = bt[a];
            face_axis = a as u32;
            let q = o + d * t_in;
            for i in 0..3 {
                let c_lo = (brick[i] * bl).max(lo[i]);
                let c_hi = (brick[i] * bl + bl - 1).min(hi[i]);
                cell[i] = if i == a {
                    if step[i] > 0 {
                        c_lo
                    } else {
                        c_hi
                    }
                } else {
                    (q[i].floor() as i32).clamp(c_lo, c_hi)
                };
                t_next[i] = dda_first_boundary(o[i], inv[i], step[i], cell[i], 1.0, 0.0);
            }
            fresh = true;
            continue;
        }
        let t_out = t_next.x.min(t_next.y).min(t_next.z).min(tb).max(t_in);
        let c = [cell[0] as u32, cell[1] as u32, cell[2] as u32];
        if use_bits && !level_bit(words, c, level) {
            if !cube {
                if let Some(t) =
                    face_crossing(f, view, rec, cell, level, t_in, &mut prev_side, prev_tested)
                {
                    return hit_at(t, c, face_axis);
                }
            }
            prev_tested = false;
        } else {
            let corners = load_level_corners(view, rec, n, f.precision, c, level);
            let cf = Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32);
            let hit_t = if cube {
                let mut hi_v = corners[0];
                for v in &corners[1..] {
                    hi_v = hi_v.max(*v);
                }
                (hi_v >= f.iso).then_some(t_in)
            } else {
                let qa = o + d * t_in - cf;
                let qb = o + d * t_out - cf;
                let side = inside(trilinear(&corners, qa) - f.iso) as i32;
                let at_face = prev_side >= 0 && side != prev_side;
                // No hit: the cell ends on the side it starts (no change found in it).
                prev_side = side;
                prev_tested = true;
                if at_face {
                    Some(t_in)
                } else if any_hit {
                    cell_crosses(f.method, &corners, qa, qb, f.iso).then_some(t_in)
                } else {
                    intersect_cell(f.method, f.neubauer_iters, &corners, qa, qb, f.iso)
                        .map(|s| t_in + (t_out - t_in) * s)
                }
            };
            if let Some(t) = hit_t {
                return hit_at(t, c, face_axis);
            }
        }
        if t_out >= tb {
            return None;
        }
        let a = dda_step_axis(t_next);
        cell[a] += step[a];
        if cell[a] < lo[a] || cell[a] > hi[a] {
            return None;
        }
        t_in = t_next[a];
        t_next[a] = dda_first_boundary(o[a], inv[a], step[a], cell[a], 1.0, 0.0);
        face_axis = a as u32;
        if cell[a] >> bshift != brick[a] {
            brick[a] = cell[a] >> bshift;
            fresh = true;
        }
    }
}

/// The box of the chunk grid relative to the frame origin: (lo, hi).
pub fn world_box(f: &FrameUniform) -> (Vec3, Vec3) {
    let n = f.chunk_size as i32;
    let lo = Vec3::new(
        (f.grid[0] * n - f.frame_origin[0]) as f32,
        (-f.frame_origin[1]) as f32,
        (f.grid[1] * n - f.frame_origin[2]) as f32,
    );
    (
        lo,
        lo + Vec3::new((f.grid[2] * n) as f32, n as f32, (f.grid[3] * n) as f32),
    )
}

/// The world's border as a clean cut. What lies outside the world box is air, so a ray that enters
/// the box from outside (`t_box`, on face `axis`, at or after `t_min`) at a point where the field
/// is solid hits the box face there, like the cut side of a diorama. Without it such a ray would
/// start its walk inside the solid and report only where it leaves it again (ragged slivers and
/// sky seen through the terrain's side). `(cx, cz)` is the chunk column the entry point is in.
/// Cube mode calls the entry cell solid when its largest corner exceeds iso; smooth mode evaluates
/// the trilinear field at the entry point. Strictly above iso: a field exactly at iso on the face
/// is left to the walk (which treats it as the surface). Air and solid chunks are what their kind
/// says.
pub fn border_hit(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    t_box: f32,
    axis: u32,
    cx: i32,
    cz: i32,
) -> Option<Hit> {
    let slot = (cz * f.grid[2] + cx) as u32;
    let r = view.grid[slot as usize];
    if r == NO_CHUNK {
        return None;
    }
    let rec = &view.records[r as usize];
    let n = f.chunk_size;
    let nf = n as f32;
    let base = chunk_base(f, rec);
    // The entry point, held inside the chunk against rounding.
    let local = (ray.o + ray.d * t_box - base).clamp(Vec3::ZERO, Vec3::splat(nf));
    let mut c = [0u32; 3];
    for i in 0..3 {
        c[i] = (local[i].floor() as i32).clamp(0, n as i32 - 1) as u32;
    }
    let solid = match rec.kind {
        CHUNK_SOLID => true,
        CHUNK_DENSE => {
            let corners = load_corners(view, rec, n, f.precision, c);
            if f.flags & FLAG_CUBE != 0 {
                let mut hi_v = corners[0];
                for v in &corners[1..] {
                    hi_v = hi_v.max(*v);
                }
                hi_v > f.iso
            } else {
                let cf = Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32);
                trilinear(&corners, local - cf) - f.iso > 0.0
            }
        }
        _ => false,
    };
    solid.then_some(Hit {
        t: t_box,
        slot,
        rec: r,
        cell: c,
        local,
        face_axis: axis,
        cut: true,
    })
}

/// The seam between chunks of two levels ([`chunk_level`]): where the ray enters chunk `r` (level
/// `level`) through its side, between `t_lo` and `t_hi`, at a point inside the solid of that
/// level's field, the face is hit there (a skirt: the level it came from ended in air). The
/// hit's normal is the field's gradient, as for any hit. Cube mode tests the entry cell like the
/// walk does (its largest corner).
#[allow(clippy::too_many_arguments)]
pub fn seam_hit(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    inv: Vec3,
    slot: u32,
    r: u32,
    level: u32,
    t_lo: f32,
    t_hi: f32,
) -> Option<Hit> {
    let rec = &view.records[r as usize];
    let n = f.chunk_size;
    let nf = n as f32;
    let base = chunk_base(f, rec);
    let o = ray.o - base;
    let (ta, tb, axis) = ray_box_entry_inv(o, ray.d, inv, Vec3::ZERO, Vec3::splat(nf));
    // Only an entry through a side face, inside the segment (a ray starting in the chunk or
    // entering from above or below crosses no seam).
    if axis == 1 || ta < t_lo || ta > tb || ta > t_hi {
        return None;
    }
    let local = (o + ray.d * ta).clamp(Vec3::ZERO, Vec3::splat(nf));
    let nl = n >> level;
    let c = [0, 1, 2].map(|a| {
        ((local[a] / (1u32 << level) as f32).floor() as i32).clamp(0, nl as i32 - 1) as u32
    });
    let corners = load_level_corners(view, rec, n, f.precision, c, level);
    let solid = if f.flags & FLAG_CUBE != 0 {
        let mut hi_v = corners[0];
        for v in &corners[1..] {
            hi_v = hi_v.max(*v);
        }
        hi_v >= f.iso
    } else {
        let s = (1u32 << level) as f32;
        let cf = Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32);
        inside(trilinear(&corners, local * (1.0 / s) - cf) - f.iso)
    };
    solid.then(|| Hit {
        t: ta,
        slot,
        rec: r,
        cell: level_cell(local, c, level),
        local,
        face_axis: axis,
        cut: false,
    })
}

/// Traces a ray through the world from `t_min` to `t_max`: the chunk-grid DDA, then each dense
/// chunk's bricks and voxels. Returns the first hit (any-hit: the first crossing cell, see
/// [`trace_chunk`]) and adds the steps taken to `steps`.
pub fn trace_world(
    f: &FrameUniform,
    view: &SceneView,
    ray: &Ray,
    t_min: f32,
    t_max: f32,
    any_hit: bool,
    steps: &mut u32,
) -> Option<Hit> {
    let nf = f.chunk_size as f32;
    let (gw, gd) = (f.grid[2], f.grid[3]);
    let (lo, hi) = world_box(f);
    let inv = ray_inv(ray.d);
    let (t_box, t1, axis) = ray_box_entry_inv(ray.o, ray.d, inv, lo, hi);
    let t0 = t_box.max(t_min);
    let t1 = t1.min(t_max);
    if t0 > t1 {
        return None;
    }
    let p = ray.o + ray.d * t0;
    let mut cx = (((p.x - lo.x) / nf).floor() as i32).clamp(0, gw - 1);
    let mut cz = (((p.z - lo.z) / nf).floor() as i32).clamp(0, gd - 1);
    if t_box >= t_min {
        if let Some(h) = border_hit(f, view, ray, t_box, axis, cx, cz) {
            return Some(h);
        }
    }
    let (sx, dtx, invx) = dda_setup(ray.d.x, inv.x);
    let (sz, dtz, invz) = dda_setup(ray.d.z, inv.z);
    let mut tnx = dda_first_boundary(ray.o.x, invx, sx, cx, nf, lo.x);
    let mut tnz = dda_first_boundary(ray.o.z, invz, sz, cz, nf, lo.z);
    let dtx = dtx * nf;
    let dtz = dtz * nf;
    // The level of the last dense chunk walked (`-1`: none, or air since).
    let mut prev_level = -1i32;
    // A ray crosses at most gw + gd chunk columns.
    for _ in 0..(gw + gd) {
        let tc1 = tnx.min(tnz).min(t1);
        let slot = (cz * gw + cx) as u32;
        let r = view.grid[slot as usize];
        if r != NO_CHUNK && view.records[r as usize].kind == CHUNK_DENSE {
            let level = chunk_level(f, &view.records[r as usize]);
            // Where the walk crosses into a chunk of another level, the fields of the two levels
            // differ on the shared face: entering solid from air there is a hit on the face (a
            // skirt), so no ray sees through the seam.
            if prev_level >= 0 && prev_level != level as i32 {
                if let Some(h) = seam_hit(f, view, ray, inv, slot, r, level, t0, t1) {
                    return Some(h);
                }
            }
            prev_level = level as i32;
            // Clip to the chunk's own box, not to [tc, tc1]: the two are computed from different
            // bases, and a sliver between them must not lose a hit. Chunks do not overlap, so the
            // order of visits alone keeps the first hit the nearest.
            if let Some(h) = trace_chunk(f, view, ray, inv, slot, r, level, t0, t1, any_hit, steps)
            {
                return Some(h);
            }
        } else {
            // Air, solid and missing chunks have no field of their own to differ from.
            prev_level = -1;
        }
        if tc1 >= t1 {
            break;
        }
        if tnx <= tnz {
            cx += sx;
            tnx += dtx;
        } else {
            cz += sz;
            tnz += dtz;
        }
        if cx < 0 || cx >= gw || cz < 0 || cz >= gd {
            break;
        }
    }
    None
}
