// Traversal: ray-box slabs, the 2D chunk-grid DDA, and the voxel DDA with occupancy bits and tight boxes.
//
// Twin of crates/terrain-core/src/reference/traverse.rs (read its module doc for the design). Every
// loop is bounded as there: the chunk DDA by the grid size (gw + gd), the voxel DDA by `max_steps`.
// Deviations: `Option<Hit>` is `Hit.found`; tuples are small structs (`BoxSpan`, `DdaAxis`); the step
// counter is a function pointer; `face_axis` and cell indices are u32/vec3 as in the reference.

struct Ray {
    // Origin relative to the frame origin.
    o: vec3<f32>,
    // Unit direction.
    d: vec3<f32>,
}

struct Hit {
    found: bool,
    // Ray parameter of the hit (distance for a unit direction).
    t: f32,
    // Grid slot and record index of the chunk.
    slot: u32,
    rec: u32,
    // Cell within the chunk.
    cell: vec3<u32>,
    // Hit point in chunk-local coordinates.
    local: vec3<f32>,
    // Axis of the cell face the ray entered through (cube-mode normals).
    face_axis: u32,
}

fn no_hit() -> Hit {
    return Hit(false, 0.0f, NO_HIT, NO_HIT, vec3<u32>(0u), vec3<f32>(0.0f), 0u);
}

// `(t_enter, t_exit, entry_axis)` of `ray_box_entry`.
struct BoxSpan {
    t0: f32,
    t1: f32,
    axis: u32,
}

// Slab test of `o + t d` against `[lo, hi]`; empty when `t0 > t1`. Axes with |d| < DIR_EPS either
// contain the origin (no constraint) or miss.
fn ray_box_entry(o: vec3<f32>, d: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> BoxSpan {
    var t0 = -BIG;
    var t1 = BIG;
    var axis = 0u;
    for (var i = 0u; i < 3u; i++) {
        if (abs(d[i]) < DIR_EPS) {
            if (o[i] < lo[i] || o[i] > hi[i]) {
                return BoxSpan(BIG, -BIG, 0u);
            }
        } else {
            let inv = 1.0f / d[i];
            let ta = (lo[i] - o[i]) * inv;
            let tb = (hi[i] - o[i]) * inv;
            let near = min(ta, tb);
            let far = max(ta, tb);
            if (near > t0) {
                t0 = near;
                axis = i;
            }
            t1 = min(t1, far);
        }
    }
    return BoxSpan(t0, t1, axis);
}

// Per-axis DDA constants of `dda_setup`: step direction, |1/d| (or BIG), and 1/d (or 0).
struct DdaAxis {
    step_dir: i32,
    delta: f32,
    inv: f32,
}

fn dda_setup(d: f32) -> DdaAxis {
    if (abs(d) < DIR_EPS) {
        return DdaAxis(0i, BIG, 0.0f);
    }
    let inv = 1.0f / d;
    return DdaAxis(select(-1i, 1i, d > 0.0f), abs(inv), inv);
}

// Ray parameter where the ray leaves cell coordinate `c` (cell size `size`, cells based at `base`)
// along one axis: BIG for a zero component.
fn dda_first_boundary(o: f32, inv: f32, step_dir: i32, c: i32, size: f32, base: f32) -> f32 {
    if (step_dir == 0i) {
        return BIG;
    }
    let edge = base + f32(c + select(0i, 1i, step_dir > 0i)) * size;
    return (edge - o) * inv;
}

// Index of the smallest of three (ties: x before y before z).
fn dda_step_axis(t: vec3<f32>) -> u32 {
    if (t.x <= t.y && t.x <= t.z) {
        return 0u;
    } else if (t.y <= t.z) {
        return 1u;
    }
    return 2u;
}

// Walks the voxels of chunk `rec_index` from `t_lo` to `t_hi`; returns the first hit.
fn trace_chunk(ray: Ray, slot: u32, rec_index: u32, t_lo: f32, t_hi: f32, steps: ptr<function, u32>) -> Hit {
    let rec = records[rec_index];
    let n = frame.chunk_size;
    let nf = f32(n);
    var y_lo = 0u;
    var y_hi = n;
#ifdef FEAT_TIGHT_BOX
    if ((frame.flags & FLAG_TIGHT_BOX) != 0u) {
        y_lo = rec.y_min;
        y_hi = rec.y_max;
    }
#endif
    if (y_lo >= y_hi) {
        return no_hit();
    }
    // Chunk-local origin from integer differences (exact while they fit 24 bits).
    let base = vec3<f32>(
        f32(rec.origin_x - frame.frame_origin.x),
        f32(-frame.frame_origin.y),
        f32(rec.origin_z - frame.frame_origin.z),
    );
    let o = ray.o - base;
    let d = ray.d;
    let span = ray_box_entry(o, d, vec3<f32>(0.0f, f32(y_lo), 0.0f), vec3<f32>(nf, f32(y_hi), nf));
    let ta = max(span.t0, t_lo);
    let tb = min(span.t1, t_hi);
    if (ta > tb) {
        return no_hit();
    }
    let p = o + d * ta;
    let lo = vec3<i32>(0i, i32(y_lo), 0i);
    let hi = vec3<i32>(i32(n) - 1i, i32(y_hi) - 1i, i32(n) - 1i);
    var cell = vec3<i32>(0i);
    var step_dir = vec3<i32>(0i);
    var t_delta = vec3<f32>(0.0f);
    var t_next = vec3<f32>(0.0f);
    for (var i = 0u; i < 3u; i++) {
        cell[i] = clamp(i32(floor(p[i])), lo[i], hi[i]);
        let axis = dda_setup(d[i]);
        step_dir[i] = axis.step_dir;
        t_delta[i] = axis.delta;
        t_next[i] = dda_first_boundary(o[i], axis.inv, axis.step_dir, cell[i], 1.0f, 0.0f);
    }
    var face_axis = span.axis;
    var t_in = ta;
#ifdef FEAT_CUBE
    let cube = (frame.flags & FLAG_CUBE) != 0u;
#endif
#ifdef FEAT_OCCUPANCY
    let use_bits = (frame.flags & FLAG_OCCUPANCY) != 0u;
#endif
    loop {
        if (*steps >= frame.max_steps) {
            return no_hit();
        }
        *steps += 1u;
        let t_out = min(min(min(t_next.x, t_next.y), t_next.z), tb);
        let c = vec3<u32>(cell);
        // `!use_bits || occupancy_bit(..)`, short-circuit as in the reference.
        var probe = true;
#ifdef FEAT_OCCUPANCY
        if (use_bits) {
            probe = occupancy_bit(rec, n, c);
        }
#endif
        if (probe) {
            let corners = load_corners(rec, n, frame.precision_, c);
            let cf = vec3<f32>(c);
#ifdef FEAT_CUBE
            if (cube) {
                var hi_v = corners[0];
                for (var k = 1u; k < 8u; k++) {
                    hi_v = max(hi_v, corners[k]);
                }
                if (hi_v >= frame.iso) {
                    return Hit(true, t_in, slot, rec_index, c, o + d * t_in, face_axis);
                }
            } else {
#endif
                let qa = o + d * t_in - cf;
                let qb = o + d * t_out - cf;
                let root = intersect_cell(frame.method, frame.neubauer_iters, corners, qa, qb, frame.iso);
                if (root.found) {
                    let t = t_in + (t_out - t_in) * root.s;
                    return Hit(true, t, slot, rec_index, c, o + d * t, face_axis);
                }
#ifdef FEAT_CUBE
            }
#endif
        }
        if (t_out >= tb) {
            return no_hit();
        }
        let a = dda_step_axis(t_next);
        cell[a] += step_dir[a];
        if (cell[a] < lo[a] || cell[a] > hi[a]) {
            return no_hit();
        }
        t_in = t_next[a];
        t_next[a] += t_delta[a];
        face_axis = a;
    }
    // Unreachable (the loop only returns); naga wants a return at the end.
    return no_hit();
}

// The box of the chunk grid relative to the frame origin: (lo, hi).
struct WorldBox {
    lo: vec3<f32>,
    hi: vec3<f32>,
}

fn world_box() -> WorldBox {
    let n = i32(frame.chunk_size);
    let lo = vec3<f32>(
        f32(frame.grid.x * n - frame.frame_origin.x),
        f32(-frame.frame_origin.y),
        f32(frame.grid.y * n - frame.frame_origin.z),
    );
    return WorldBox(lo, lo + vec3<f32>(f32(frame.grid.z * n), f32(n), f32(frame.grid.w * n)));
}

// Traces a ray through the world from `t_min` to `t_max`: the chunk-grid DDA, then each dense chunk's
// voxels. Returns the first hit and adds the voxel steps taken to `*steps`.
fn trace_world(ray: Ray, t_min: f32, t_max: f32, steps: ptr<function, u32>) -> Hit {
    let nf = f32(frame.chunk_size);
    let gw = frame.grid.z;
    let gd = frame.grid.w;
    let wb = world_box();
    let lo = wb.lo;
    let hi = wb.hi;
    let span = ray_box_entry(ray.o, ray.d, lo, hi);
    let t0 = max(span.t0, t_min);
    let t1 = min(span.t1, t_max);
    if (t0 > t1) {
        return no_hit();
    }
    let p = ray.o + ray.d * t0;
    var cx = clamp(i32(floor((p.x - lo.x) / nf)), 0i, gw - 1i);
    var cz = clamp(i32(floor((p.z - lo.z) / nf)), 0i, gd - 1i);
    let ax = dda_setup(ray.d.x);
    let az = dda_setup(ray.d.z);
    var tnx = dda_first_boundary(ray.o.x, ax.inv, ax.step_dir, cx, nf, lo.x);
    var tnz = dda_first_boundary(ray.o.z, az.inv, az.step_dir, cz, nf, lo.z);
    let dtx = ax.delta * nf;
    let dtz = az.delta * nf;
    // A ray crosses at most gw + gd chunk columns.
    for (var i = 0i; i < gw + gd; i++) {
        let tc1 = min(min(tnx, tnz), t1);
        let slot = u32(cz * gw + cx);
        let r = grid[slot];
        if (r != NO_CHUNK && records[r].kind == CHUNK_DENSE) {
            // Clipped to the chunk's own box, not to [tc, tc1] (see the reference).
            let h = trace_chunk(ray, slot, r, t0, t1, steps);
            if (h.found) {
                return h;
            }
        }
        if (tc1 >= t1) {
            break;
        }
        if (tnx <= tnz) {
            cx += ax.step_dir;
            tnx += dtx;
        } else {
            cz += az.step_dir;
            tnz += dtz;
        }
        if (cx < 0i || cx >= gw || cz < 0i || cz >= gd) {
            break;
        }
    }
    return no_hit();
}
