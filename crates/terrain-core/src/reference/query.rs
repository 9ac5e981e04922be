//! Batched queries: N rays or sphere casts per dispatch against the resident world, for particles
//! and physics (issue 16). One invocation answers one [`QueryIn`] with one [`QueryOut`].
//!
//! Rays (`QUERY_RAY_FIRST`, `QUERY_RAY_ANY`) are the renderer's own rays: [`trace_world`] from
//! `t = 0` to `dir.w` with the frame's method, flags and step bound, and the renderer's
//! [`surface_normal`] at the hit. An any-hit ray reports the entry parameter of the first crossing
//! cell, as shadow rays do.
//!
//! Sphere casts (`QUERY_SPHERE`) move a sphere of radius `r` (clamped to
//! `[QUERY_MIN_RADIUS, QUERY_MAX_RADIUS]`) from `c0` by the displacement `disp`. The **overlap test**
//! [`sphere_overlaps`] is this module's definition of "the sphere touches solid": the trilinear field
//! (the renderer's `density_at`, `inside(g) = g >= 0`) is solid at one of
//! - the centre,
//! - the 26 points `c + r·u` for the unit directions `u` of `{-1, 0, 1}³ \ 0`,
//! - the 6 points `c ± (r/2)·e_axis`,
//! - every integer sample point within distance `r` of `c`, by its stored sample ([`sample_solid`];
//!   at most `2·QUERY_MAX_RADIUS + 1` per axis, every loop bounded);
//!
//! where the world outside its box and missing chunks are air (the border cut of `border_hit`), and
//! with `FLAG_OCCUPANCY` a cell with a clear occupancy bit is the side of its first corner (the
//! traversal's own convention; it saves seven of eight decodes in empty space).
//! The cast marches `c(s) = c0 + disp·s` in at most `QUERY_MAX_MARCH` steps of at most `r/2`,
//! stops at the first overlapping position, and bisects between the last free and the first
//! overlapping fraction until they are at most `QUERY_TOLERANCE` voxels apart along the motion
//! (1/64 voxel; at most `QUERY_BISECT_STEPS` steps): the contact's tolerance.
//!
//! **Conservative by construction**: `QueryOut::pos` is always a position on which
//! [`sphere_overlaps`] was evaluated and found free (or the start, reported `QUERY_STARTED_INSIDE`,
//! where the sphere does not move), computed by the same [`sphere_point`] — so a consumer that moves
//! the sphere to `pos` never leaves it overlapping by this test. `t` is that position's fraction;
//! it is below 1 without a contact only when the displacement needed more than `QUERY_MAX_MARCH`
//! steps (the cast is cut short, never stretched). **Tolerance** of the test itself: solid thinner
//! than the probe spacing (up to `0.77·r` between neighbouring shell points — 45° apart —, `r/2`
//! between march positions) can slip between the probes; any sample point of value ≥ iso inside
//! the sphere is always seen. The property tests (`tests/query.rs` of terrain-core and of the
//! cross-backend crate `tests/`, for wgpu and OpenCL) check the result against an independent f64 field: no ball centre ends in solid or
//! passes through it along its step.
//! The contact normal is the renderer's `density_gradient` at the surface point the solid shell
//! probes point to (`-∇/|∇|`), else their mean direction, else against the motion.
//!
//! Cross-backend: every operation is an IEEE `+ - * /` or `sqrt` in the same order in the three
//! twins (products rounded before sums: `exact()` in WGSL, `FP_CONTRACT OFF` in OpenCL). `sqrt` and
//! `/` may differ by ULPs on some devices (Vulkan allows 2.5 ULP division); positions of sphere casts
//! depend on them only through the march step count and the contact normal, rays as the renderer's
//! do. The tests state which outputs they compare exactly and which with a tolerance.
//!
//! Twins: `shaders/wgsl/query.wgsl` (`@compute fn query`), `shaders/cl/query.cl`
//! (`__kernel void query`). Deviation: the kernels read the count from `QueryParams`.

use glam::Vec3;
use rayon::prelude::*;

use crate::layout::*;

use super::intersect::inside;
use super::raygen::v3;
use super::sample::{density_at, load_sample, occupancy_bit};
use super::shade::{density_gradient, surface_normal};
use super::traverse::{brick_words, chunk_base, trace_world, world_box, Ray};
use super::SceneView;

/// The record of the chunk that holds frame-relative point `p`, or `NO_CHUNK` outside the world
/// box (a point on a face between two columns belongs to the higher one; on the box's far faces to
/// the last column).
pub fn point_record(f: &FrameUniform, view: &SceneView, p: Vec3) -> u32 {
    let nf = f.chunk_size as f32;
    let (lo, hi) = world_box(f);
    if p.x < lo.x || p.y < lo.y || p.z < lo.z || p.x > hi.x || p.y > hi.y || p.z > hi.z {
        return NO_CHUNK;
    }
    let cx = (((p.x - lo.x) / nf).floor() as i32).clamp(0, f.grid[2] - 1);
    let cz = (((p.z - lo.z) / nf).floor() as i32).clamp(0, f.grid[3] - 1);
    view.grid[(cz * f.grid[2] + cx) as usize]
}

/// Whether the field is solid at frame-relative point `p`: air outside the world and in missing or
/// air chunks, solid in solid chunks, `inside(density − iso)` in dense ones. With `FLAG_OCCUPANCY`
/// a cell whose occupancy bit is clear (all 8 corners strictly on one side of iso) is the side of
/// its first corner, as the traversal treats it: one decode instead of eight.
pub fn point_solid(f: &FrameUniform, view: &SceneView, p: Vec3) -> bool {
    point_solid_in(f, view, point_record(f, view, p), p)
}

/// [`point_solid`] with `p`'s record `r` (`point_record`) already known.
pub fn point_solid_in(f: &FrameUniform, view: &SceneView, r: u32, p: Vec3) -> bool {
    if r == NO_CHUNK {
        return false;
    }
    let rec = &view.records[r as usize];
    match rec.kind {
        CHUNK_SOLID => true,
        CHUNK_DENSE => {
            let n = f.chunk_size;
            let local = p - chunk_base(f, rec);
            if f.flags & FLAG_OCCUPANCY != 0 {
                // The cell `density_at` interpolates in; a clear bit: the side of its first corner.
                let q = local.clamp(Vec3::ZERO, Vec3::splat(n as f32));
                let c = [
                    (q.x.floor() as u32).min(n - 1),
                    (q.y.floor() as u32).min(n - 1),
                    (q.z.floor() as u32).min(n - 1),
                ];
                if !occupancy_bit(view, rec, n, c) {
                    let b = [c[0] >> 2, c[1] >> 2, c[2] >> 2];
                    return inside(load_sample(view, rec, n, f.precision, b, c) - f.iso);
                }
            }
            inside(density_at(view, rec, n, f.precision, local) - f.iso)
        }
        _ => false,
    }
}

/// Whether the stored sample at the integer frame-relative point `q` is solid (`inside(sample −
/// iso)`; air outside the world and in missing or air chunks): one decode, where [`point_solid`]
/// interpolates eight.
pub fn sample_solid(f: &FrameUniform, view: &SceneView, q: Vec3) -> bool {
    sample_solid_in(f, view, point_record(f, view, q), q)
}

/// [`sample_solid`] with `q`'s record `r` (`point_record`) already known.
pub fn sample_solid_in(f: &FrameUniform, view: &SceneView, r: u32, q: Vec3) -> bool {
    if r == NO_CHUNK {
        return false;
    }
    let rec = &view.records[r as usize];
    match rec.kind {
        CHUNK_SOLID => true,
        CHUNK_DENSE => {
            let n = f.chunk_size as i32;
            let l = q - chunk_base(f, rec);
            let x = (l.x as i32).clamp(0, n) as u32;
            let y = (l.y as i32).clamp(0, n) as u32;
            let z = (l.z as i32).clamp(0, n) as u32;
            // From a brick holding the vertex (in sparse storage an empty brick's constant has
            // the vertex's side: the brick lies wholly on it).
            let nb = (f.chunk_size + 3) >> 2;
            let b = [
                (x >> 2).min(nb - 1),
                (y >> 2).min(nb - 1),
                (z >> 2).min(nb - 1),
            ];
            let v = load_sample(view, rec, f.chunk_size, f.precision, b, [x, y, z]);
            inside(v - f.iso)
        }
        _ => false,
    }
}

/// Probe direction `k` (`0..27`, 13 is the centre and unused): the unit vector along
/// `(k % 3 − 1, k / 3 % 3 − 1, k / 9 − 1)`, and how many of its components are non-zero.
pub fn probe_dir(k: u32) -> (Vec3, u32) {
    let i = (k % 3) as i32 - 1;
    let j = ((k / 3) % 3) as i32 - 1;
    let l = (k / 9) as i32 - 1;
    let m = (i.abs() + j.abs() + l.abs()) as u32;
    let inv = if m == 3 {
        QUERY_INV_SQRT3
    } else if m == 2 {
        QUERY_INV_SQRT2
    } else {
        1.0
    };
    (Vec3::new(i as f32, j as f32, l as f32) * inv, m)
}

/// The sphere's box of cells in chunk `rec`'s local cell coordinates, widened by one cell on each
/// side (against the rounding of the probe points): `(lo, hi)`, floats (possibly outside the chunk).
pub fn sphere_cells(f: &FrameUniform, rec: &ChunkRecord, c: Vec3, r: f32) -> (Vec3, Vec3) {
    let l = c - chunk_base(f, rec);
    let lo = (l - Vec3::splat(r)).floor() - Vec3::ONE;
    let hi = (l + Vec3::splat(r)).floor() + Vec3::ONE;
    (lo, hi)
}

/// The dense chunk that holds every point the overlap test of a sphere of radius `r` at `c` reads
/// (its widened box of cells, [`sphere_cells`], lies inside the chunk, so `point_record` gives this
/// chunk for every probe and lattice point), with that box; `ri` is `NO_CHUNK` where there is none.
/// The test then looks the record up once instead of once a point: the same answers, two divisions
/// and a grid read less per point; and [`sphere_in_empty_air`] takes the box from here.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SphereChunk {
    /// The chunk's record index, or `NO_CHUNK`.
    pub ri: u32,
    /// The widened box of cells in the chunk's local cell coordinates, inclusive (zero without a
    /// chunk).
    pub lo: [u32; 3],
    pub hi: [u32; 3],
}

/// [`SphereChunk`] of a sphere of radius `r` at `c`.
pub fn sphere_chunk(f: &FrameUniform, view: &SceneView, c: Vec3, r: f32) -> SphereChunk {
    let none = SphereChunk {
        ri: NO_CHUNK,
        lo: [0; 3],
        hi: [0; 3],
    };
    let ri = point_record(f, view, c);
    if ri == NO_CHUNK {
        return none;
    }
    let rec = &view.records[ri as usize];
    if rec.kind != CHUNK_DENSE {
        return none;
    }
    let (lo, hi) = sphere_cells(f, rec, c, r);
    let last = (f.chunk_size - 1) as f32;
    if lo.x < 0.0 || lo.y < 0.0 || lo.z < 0.0 || hi.x > last || hi.y > last || hi.z > last {
        return none;
    }
    SphereChunk {
        ri,
        lo: [lo.x as u32, lo.y as u32, lo.z as u32],
        hi: [hi.x as u32, hi.y as u32, hi.z as u32],
    }
}

/// The record of point `p`: `known` where the caller knows it ([`sphere_chunk`]), else looked up.
#[inline]
pub fn record_or(f: &FrameUniform, view: &SceneView, known: u32, p: Vec3) -> u32 {
    if known != NO_CHUNK {
        known
    } else {
        point_record(f, view, p)
    }
}

/// Whether every point [`sphere_overlaps`] can read for a sphere of radius `r` at `c` lies in empty
/// air, known from the occupancy bricks alone: with `FLAG_OCCUPANCY`, the sphere's box of cells
/// widened by one cell (against the rounding of the probe points) lies inside one dense chunk, every
/// 4³ brick over it has both occupancy words clear, and the first corner of its first cell is air.
/// Then the test's answer is `false` without evaluating it: a clear cell has all eight corners on one
/// side, neighbouring cells share corners, so every cell of the box — and every probe and lattice
/// point, which `point_solid` reads as its cell's first-corner side and `sample_solid` as a corner of
/// a box cell — is on that corner's side. The fast path of the march through free air (most
/// positions of most casts); bounded by `(2 QUERY_MAX_RADIUS + 3) / 4 + 2` bricks per axis.
/// `s` is the sphere's [`sphere_chunk`].
pub fn sphere_in_empty_air(f: &FrameUniform, view: &SceneView, s: &SphereChunk) -> bool {
    if f.flags & FLAG_OCCUPANCY == 0 || s.ri == NO_CHUNK {
        return false;
    }
    let rec = &view.records[s.ri as usize];
    let n = f.chunk_size;
    let (lo, hi) = (s.lo, s.hi);
    let span = (2 * QUERY_MAX_RADIUS as u32).div_ceil(4) + 2;
    for bz in 0..span {
        let z = (lo[2] >> 2) + bz;
        if z > hi[2] >> 2 {
            break;
        }
        for by in 0..span {
            let y = (lo[1] >> 2) + by;
            if y > hi[1] >> 2 {
                break;
            }
            for bx in 0..span {
                let x = (lo[0] >> 2) + bx;
                if x > hi[0] >> 2 {
                    break;
                }
                if brick_words(view, rec, n, [x, y, z]) != [0, 0] {
                    return false;
                }
            }
        }
    }
    let b = [lo[0] >> 2, lo[1] >> 2, lo[2] >> 2];
    !inside(load_sample(view, rec, n, f.precision, b, lo) - f.iso)
}

/// The overlap test of a sphere of radius `r` centred at `c` (module doc).
pub fn sphere_overlaps(f: &FrameUniform, view: &SceneView, c: Vec3, r: f32) -> bool {
    let s = sphere_chunk(f, view, c, r);
    if sphere_in_empty_air(f, view, &s) {
        return false;
    }
    let known = s.ri;
    let solid = |p: Vec3| point_solid_in(f, view, record_or(f, view, known, p), p);
    if solid(c) {
        return true;
    }
    for k in 0..27u32 {
        if k == 13 {
            continue;
        }
        let (u, m) = probe_dir(k);
        if solid(c + u * r) {
            return true;
        }
        if m == 1 && solid(c + u * (r * 0.5)) {
            return true;
        }
    }
    let lo = (c - Vec3::splat(r)).floor();
    let hi = (c + Vec3::splat(r)).floor();
    let r2 = r * r;
    let span = 2 * QUERY_MAX_RADIUS as u32 + 1;
    for z in 0..span {
        let qz = lo.z + z as f32;
        if qz > hi.z {
            break;
        }
        for y in 0..span {
            let qy = lo.y + y as f32;
            if qy > hi.y {
                break;
            }
            for x in 0..span {
                let qx = lo.x + x as f32;
                if qx > hi.x {
                    break;
                }
                let q = Vec3::new(qx, qy, qz);
                let e = q - c;
                if e.dot(e) <= r2 && sample_solid_in(f, view, record_or(f, view, known, q), q) {
                    return true;
                }
            }
        }
    }
    false
}

/// The centre of a sphere cast at fraction `s` of its displacement.
#[inline]
pub fn sphere_point(c0: Vec3, disp: Vec3, s: f32) -> Vec3 {
    c0 + disp * s
}

/// The contact normal of a sphere at `c` that overlaps solid (module doc), pointing away from it;
/// `disp` is the motion (the fallback direction). The shell probes are the overlap test's own, so
/// the record of the sphere's [`sphere_chunk`] serves them all where there is one (`record_or`).
pub fn contact_normal(f: &FrameUniform, view: &SceneView, c: Vec3, r: f32, disp: Vec3) -> Vec3 {
    let known = sphere_chunk(f, view, c, r).ri;
    let mut sum = Vec3::ZERO;
    for k in 0..27u32 {
        if k == 13 {
            continue;
        }
        let (u, _) = probe_dir(k);
        let p = c + u * r;
        if point_solid_in(f, view, record_or(f, view, known, p), p) {
            sum += u;
        }
    }
    let len2 = sum.dot(sum);
    if len2 < 1.0e-12 {
        let m2 = disp.dot(disp);
        if m2 < 1.0e-12 {
            return Vec3::Y;
        }
        return -disp * (1.0 / m2.sqrt());
    }
    let dir = sum * (1.0 / len2.sqrt());
    let p = c + dir * r;
    let ri = point_record(f, view, p);
    if ri != NO_CHUNK {
        let rec = &view.records[ri as usize];
        if rec.kind == CHUNK_DENSE {
            let l = p - chunk_base(f, rec);
            let g = density_gradient(f, view, rec, l, cell_of(f, l));
            let g2 = g.dot(g);
            if g2 >= 1.0e-24 {
                return -g * (1.0 / g2.sqrt());
            }
        }
    }
    -dir
}

/// The cell of chunk-local point `l` (clamped into the chunk).
pub fn cell_of(f: &FrameUniform, l: Vec3) -> [u32; 3] {
    let nf = f.chunk_size as f32;
    let c = |x: f32| (x.clamp(0.0, nf).floor() as u32).min(f.chunk_size - 1);
    [c(l.x), c(l.y), c(l.z)]
}

fn out_at(pos: Vec3) -> QueryOut {
    QueryOut {
        pos: [pos.x, pos.y, pos.z, 0.0],
        normal: [0.0; 4],
        t: 0.0,
        hit: QUERY_MISS,
        steps: 0,
        slot: NO_HIT,
        voxel: NO_HIT,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    }
}

fn v4(v: Vec3) -> [f32; 4] {
    [v.x, v.y, v.z, 0.0]
}

/// A sphere cast (module doc): the start test, the march and the bisection as one loop of one
/// overlap test an iteration (a phase machine: `k == 0` the start, then march position `k` while
/// no contact is known, then bisection step `b`), and the contact normal once after it. The tests
/// and their order are those of "test the start; march until a contact; bisect", so are the
/// answers; in the kernels every lane of a warp runs its next test together whatever its phase,
/// and the test and the normal are each written once.
pub fn sphere_cast(f: &FrameUniform, view: &SceneView, q: &QueryIn) -> QueryOut {
    let c0 = v3(q.origin);
    let r = q.origin[3].clamp(QUERY_MIN_RADIUS, QUERY_MAX_RADIUS);
    let disp = v3(q.dir);
    let mut out = out_at(c0);
    let len = disp.dot(disp).sqrt();
    let h = r * 0.5;
    let need = (len / h).ceil().min((QUERY_MAX_MARCH + 1) as f32);
    let n = (need as u32).min(QUERY_MAX_MARCH);
    let cut = need > QUERY_MAX_MARCH as f32;
    let s_step = if n == 0 {
        0.0
    } else if cut {
        h / len
    } else {
        1.0 / n as f32
    };
    // `lo`: the last fraction found free; `hi`: the first found overlapping (< 0: none).
    let mut lo = if n == 0 { 1.0 } else { 0.0 };
    let mut lo_pos = c0;
    let mut hi = -1.0f32;
    let mut started_inside = false;
    // `k`: the march position tested next (0: the start); `b`: bisection steps done.
    let (mut k, mut b) = (0u32, 0u32);
    for _ in 0..1 + QUERY_MAX_MARCH + QUERY_BISECT_STEPS {
        let s = if k == 0 {
            0.0
        } else if hi < 0.0 {
            if k == n && !cut {
                1.0
            } else {
                k as f32 * s_step
            }
        } else {
            (lo + hi) * 0.5
        };
        let p = if k == 0 {
            c0
        } else {
            sphere_point(c0, disp, s)
        };
        out.steps += 1;
        let overlaps = sphere_overlaps(f, view, p, r);
        if k == 0 {
            if overlaps {
                started_inside = true;
                break;
            }
            if n == 0 {
                break;
            }
            k = 1;
        } else if hi < 0.0 {
            if overlaps {
                hi = s;
                // Without bisection steps, or with the step within the tolerance, the contact is
                // this march position.
                if QUERY_BISECT_STEPS == 0 || (hi - lo) * len <= QUERY_TOLERANCE {
                    break;
                }
            } else {
                lo = s;
                lo_pos = p;
                if k == n {
                    break;
                }
                k += 1;
            }
        } else {
            if overlaps {
                hi = s;
            } else {
                lo = s;
                lo_pos = p;
            }
            b += 1;
            if b == QUERY_BISECT_STEPS || (hi - lo) * len <= QUERY_TOLERANCE {
                break;
            }
        }
    }
    if started_inside || hi >= 0.0 {
        let contact = if started_inside {
            c0
        } else {
            sphere_point(c0, disp, hi)
        };
        out.normal = v4(contact_normal(f, view, contact, r, disp));
    }
    if started_inside {
        out.hit = QUERY_STARTED_INSIDE;
    } else {
        if hi >= 0.0 {
            out.hit = QUERY_HIT;
        }
        out.t = lo;
        out.pos = v4(lo_pos);
    }
    out
}

/// A first-hit or any-hit ray (module doc).
pub fn ray_query(f: &FrameUniform, view: &SceneView, q: &QueryIn) -> QueryOut {
    let ray = Ray {
        o: v3(q.origin),
        d: v3(q.dir),
    };
    let mut steps = 0u32;
    let hit = trace_world(
        f,
        view,
        &ray,
        0.0,
        q.dir[3],
        q.kind == QUERY_RAY_ANY,
        &mut steps,
    );
    let mut out = out_at(Vec3::ZERO);
    out.t = MISS_DISTANCE;
    if let Some(h) = hit {
        let n = f.chunk_size;
        out.pos = v4(ray.o + ray.d * h.t);
        out.normal = v4(surface_normal(f, view, &h, ray.d));
        out.t = h.t;
        out.hit = QUERY_HIT;
        out.slot = h.slot;
        out.voxel = h.cell[0] + n * (h.cell[1] + n * h.cell[2]);
    }
    out.steps = steps;
    out
}

/// One invocation of the `query` kernel.
pub fn query_one(f: &FrameUniform, view: &SceneView, q: &QueryIn) -> QueryOut {
    if q.kind == QUERY_SPHERE {
        sphere_cast(f, view, q)
    } else {
        ray_query(f, view, q)
    }
}

/// The dispatch: every query, in order (rayon over queries).
pub fn query_batch(f: &FrameUniform, view: &SceneView, queries: &[QueryIn]) -> Vec<QueryOut> {
    queries.par_iter().map(|q| query_one(f, view, q)).collect()
}
