// Traversal: ray-box slabs, the 2D chunk-grid DDA, and the voxel DDA with occupancy bits and tight boxes.
//
// Twin of crates/terrain-core/src/reference/traverse.rs (read its module doc for the design). Every
// loop is bounded as there: the chunk DDA by the grid size (gw + gd), the voxel DDA by `max_steps`.
// Deviations: `Option<Hit>` is `Hit.found`; tuples are small structs (`BoxSpan`, `DdaAxis`); the step
// counter is a function pointer; `face_axis` and cell indices are u32/vec3 as in the reference; the
// brick walk's state exists only with FEAT_OCCUPANCY, brick skipping only with FEAT_BRICKS; the walk's
// per-axis state is read and written through `axis_f`/`axis_i`/`axis_mask`, never `v[a]`; the far view
// (`chunk_level`, `seam_hit`) exists only with FEAT_LOD (without it `chunk_level` is 0u and the walk
// is the level-0 walk), and trace_chunk's `hit_at` closure is `level_hit`.
// Products that feed a sum go through `exact`/`exact3` (sample.wgsl: FMA contraction).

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
    // On the world's cut border (`border_hit`): the normal is the box face's.
    cut: bool,
}

fn no_hit() -> Hit {
    return Hit(false, 0.0f, NO_HIT, NO_HIT, vec3<u32>(0u), vec3<f32>(0.0f), 0u, false);
}

// `(t_enter, t_exit, entry_axis)` of `ray_box_entry`.
struct BoxSpan {
    t0: f32,
    t1: f32,
    axis: u32,
}

// The ray's reciprocal direction as the DDA uses it: 1/d per axis, 0 where |d| < DIR_EPS; computed
// once per traced ray.
fn ray_inv(d: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        select(div_rn(1.0f, d.x), 0.0f, abs(d.x) < DIR_EPS),
        select(div_rn(1.0f, d.y), 0.0f, abs(d.y) < DIR_EPS),
        select(div_rn(1.0f, d.z), 0.0f, abs(d.z) < DIR_EPS),
    );
}

// Slab test of `o + t d` against `[lo, hi]`; empty when `t0 > t1`. Axes with |d| < DIR_EPS either
// contain the origin (no constraint) or miss.
fn ray_box_entry(o: vec3<f32>, d: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> BoxSpan {
    return ray_box_entry_inv(o, d, ray_inv(d), lo, hi);
}

// `ray_box_entry` with the ray's `ray_inv`.
fn ray_box_entry_inv(o: vec3<f32>, d: vec3<f32>, inv: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> BoxSpan {
    var t0 = -BIG;
    var t1 = BIG;
    var axis = 0u;
    for (var i = 0u; i < 3u; i++) {
        if (abs(d[i]) < DIR_EPS) {
            if (o[i] < lo[i] || o[i] > hi[i]) {
                return BoxSpan(BIG, -BIG, 0u);
            }
        } else {
            // `ta`, `tb` only feed min/max and comparisons.
            let ta = (lo[i] - o[i]) * inv[i];
            let tb = (hi[i] - o[i]) * inv[i];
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

fn dda_setup(d: f32, inv: f32) -> DdaAxis {
    if (abs(d) < DIR_EPS) {
        return DdaAxis(0i, BIG, 0.0f);
    }
    return DdaAxis(select(-1i, 1i, d > 0.0f), abs(inv), inv);
}

// Ray parameter where the ray leaves cell coordinate `c` (cell size `size`, cells based at `base`)
// along one axis: BIG for a zero component.
fn dda_first_boundary(o: f32, inv: f32, step_dir: i32, c: i32, size: f32, base: f32) -> f32 {
    if (step_dir == 0i) {
        return BIG;
    }
    let edge = base + exact(f32(c + select(0i, 1i, step_dir > 0i)) * size);
    // Boundaries become `t_in`, which feeds `t_out - t_in`, and the chunk DDA's `tnx += dtx`.
    return exact((edge - o) * inv);
}

// Component `a` of `v`, and the mask of component `a`: the walk's state is read and written through
// these instead of `v[a]` on a `var` (a dynamically indexed function-scope vector, which a driver may
// keep in local memory instead of registers; the OpenCL twin's `axis_i`/`axis_f`).
fn axis_f(v: vec3<f32>, a: u32) -> f32 {
    return select(select(v.z, v.y, a == 1u), v.x, a == 0u);
}

fn axis_i(v: vec3<i32>, a: u32) -> i32 {
    return select(select(v.z, v.y, a == 1u), v.x, a == 0u);
}

fn axis_mask(a: u32) -> vec3<bool> {
    return vec3<bool>(a == 0u, a == 1u, a == 2u);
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

#ifdef FEAT_OCCUPANCY
// The two occupancy words of brick `b` of chunk `rec` (the 64 bits of its 4^3 cells, layout
// occupancy.rs).
fn brick_words(rec: ChunkRecord, n: u32, b: vec3<u32>) -> vec2<u32> {
#ifdef SPARSE
    if (rec.storage == STORAGE_SPARSE) {
        // A sparse brick's two words sit just before its samples (layout: sparse.rs).
        let sw = brick_base(rec, n, b) - OCC_BRICK_WORDS;
        return vec2<u32>(page_word(rec.sample_page, sw), page_word(rec.sample_page, sw + 1u));
    }
#endif
    let nb = (n + 3u) / 4u;
    let w = rec.occ_offset + OCC_BRICK_WORDS * (b.x + nb * (b.y + nb * b.z)); // fma-safe: integer
    return vec2<u32>(occupancy[w], occupancy[w + 1u]);
}

// Bit of cell `c` in its brick's words.
fn brick_bit(words: vec2<u32>, c: vec3<u32>) -> bool {
    let j = (c.x & 3u) + 4u * (c.y & 3u) + 16u * (c.z & 3u); // fma-safe: integer
    return ((words[j >> 5u] >> (j & 31u)) & 1u) == 1u;
}

// Whether level cell `c` (level `level`, `chunk_level`) may hold surface, from the two words of its
// brick: the OR of the bits of its `s^3` voxel cells (`s = 1 << level`; they lie in one brick).
fn level_bit(words: vec2<u32>, c: vec3<u32>, level: u32) -> bool {
#ifdef FEAT_LOD
    if (level == 1u) {
        // The 2^3 voxel cells: bits x + 4y + 16z at x, y, z in {2(c & 1), 2(c & 1) + 1}, all in word
        // c.z & 1 (reference `level_bit`).
        let w = select(words.x, words.y, (c.z & 1u) != 0u);
        return (w & (0x00330033u << (2u * (c.x & 1u) + 8u * (c.y & 1u)))) != 0u; // fma-safe: integer
    }
    if (level >= 2u) {
        return (words.x | words.y) != 0u;
    }
#endif
    return brick_bit(words, c);
}
#endif

#ifdef FEAT_OCCUPANCY
// The walk enters cell `cell` (of level `level`, `chunk_level`), whose occupancy bit is clear (a cell
// of an empty brick included): the cell lies wholly on one side. Coming from a tested cell, the side
// is read from the cell's first sample; a change against `*prev_side` is a crossing on the shared
// face, a hit at the cell's entry (the reference returns its `t_in`, here a bool). Otherwise the side
// carries over.
fn face_crossing(rec: ChunkRecord, cell: vec3<i32>, level: u32, prev_side: ptr<function, i32>, prev_tested: bool) -> bool {
    if (!prev_tested || *prev_side < 0i) {
        return false;
    }
    // The cell's first corner: sample `s cell` of a level-`level` cell (`s = 1 << level`).
    let c = vec3<u32>(cell) << vec3<u32>(level);
    let v = load_sample(rec, frame.chunk_size, frame.precision_, c >> vec3<u32>(2u), c);
    let side = select(0i, 1i, inside(v - frame.iso));
    let crossed = side != *prev_side;
    *prev_side = side;
    return crossed;
}
#endif

// Chunk `rec`'s sample (0, 0, 0) relative to the frame origin, from integer differences (exact while
// they fit 24 bits; reference `chunk_base`).
fn chunk_base(rec: ChunkRecord) -> vec3<f32> {
    return vec3<f32>(
        f32(rec.origin_x - frame.frame_origin.x),
        f32(-frame.frame_origin.y),
        f32(rec.origin_z - frame.frame_origin.z),
    );
}

// The level chunk `rec` is walked at in this frame (far view, FLAG_LOD): 0 (cells of one voxel), 1
// (cells of 2^3 voxels) or 2 (cells of 4^3 voxels, one occupancy brick each), by the distance from the
// camera to the chunk's square in x/z: level 1 beyond `lod_distance`, level 2 beyond twice that (see
// the reference). Without FEAT_LOD always 0u, and the walk folds to the level-0 walk.
fn chunk_level(rec: ChunkRecord) -> u32 {
#ifdef FEAT_LOD
    if ((frame.flags & FLAG_LOD) == 0u || frame.lod_distance <= 0.0f) {
        return 0u;
    }
    let n = frame.chunk_size;
    let nf = f32(n);
    let base = chunk_base(rec);
    let dx = max(max(base.x - frame.cam_pos.x, frame.cam_pos.x - (base.x + nf)), 0.0f);
    let dz = max(max(base.z - frame.cam_pos.z, frame.cam_pos.z - (base.z + nf)), 0.0f);
    let d2 = exact(dx * dx) + exact(dz * dz);
    let l1 = frame.lod_distance;
    let l2 = l1 * 2.0f;
    if (d2 > l2 * l2 && n % 4u == 0u) {
        return 2u;
    } else if (d2 > l1 * l1 && n % 2u == 0u) {
        return 1u;
    }
#endif
    return 0u;
}

// The 8 corners of level cell `c`: the samples `s (c + k)`, `k` in {0, 1}^3 (corner order of
// `load_corners`, which is level 0), all in the brick of sample `s c`.
fn load_level_corners(rec: ChunkRecord, n: u32, prec: u32, c: vec3<u32>, level: u32) -> array<f32, 8> {
#ifdef FEAT_LOD
    return load_corners_strided(rec, n, prec, c << vec3<u32>(level), 1u << level);
#else
    return load_corners(rec, n, prec, c);
#endif
}

// The voxel cell of level cell `c` (level `level`) that holds chunk-local point `local` (a hit's
// `cell`, in voxels at every level; `c` itself at level 0).
fn level_cell(local: vec3<f32>, c: vec3<u32>, level: u32) -> vec3<u32> {
    let lo = c << vec3<u32>(level);
    return clamp(vec3<u32>(max(floor(local), vec3<f32>(0.0f))), lo, lo + vec3<u32>((1u << level) - 1u));
}

// trace_chunk's hit at `t` in level cell `c` (the reference's `hit_at`): `o`, `d` in level
// coordinates (the ray scaled by `1 / s`), position and cell in voxels.
fn level_hit(o: vec3<f32>, d: vec3<f32>, s: f32, level: u32, t: f32, slot: u32, rec_index: u32, c: vec3<u32>, face_axis: u32) -> Hit {
    let local = exact3((o + exact3(d * t)) * s);
    var cell = c;
    if (level != 0u) {
        cell = level_cell(local, c, level);
    }
    return Hit(true, t, slot, rec_index, cell, local, face_axis, false);
}

// Walks chunk `rec_index` from `t_lo` to `t_hi` at level `level` (`chunk_level`); returns the first
// hit (with `any_hit`, the first cell whose segment crosses the iso value, `t` its entry, no root
// refinement). Two levels as in the reference: empty 4^3 bricks are stepped over whole (FEAT_BRICKS),
// cells walked inside the others; boundaries computed directly from integer coordinates. At level
// `L > 0` the same walk runs in level coordinates (the ray scaled by `2^-L`, exact): cells of `2^L`
// voxels, bricks of `4 / 2^L` level cells; the hit's `local` and `cell` are in voxels.
fn trace_chunk(ray: Ray, rinv_ray: vec3<f32>, slot: u32, rec_index: u32, level: u32, t_lo: f32, t_hi: f32, any_hit: bool, steps: ptr<function, u32>) -> Hit {
    let rec = records[rec_index];
    let n = frame.chunk_size;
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
    // Level coordinates: cells of `s` voxels, `nl` of them per edge, bricks of `bl` cells; the tight
    // box widened to whole level cells. At level 0 every scaling is by 1.0 (exact).
    let s = f32(1u << level);
    let sinv = div_rn(1.0f, s);
    let nl = n >> level;
    let bl = 4i >> level;
    let bshift = 2u - level;
    y_lo = y_lo >> level;
    y_hi = (y_hi + (1u << level) - 1u) >> level;
    let base = chunk_base(rec);
    let o = exact3((ray.o - base) * sinv);
    let d = ray.d * sinv;
    let rinv = rinv_ray * s;
    let nf = f32(nl);
    let span = ray_box_entry_inv(o, d, rinv, vec3<f32>(0.0f, f32(y_lo), 0.0f), vec3<f32>(nf, f32(y_hi), nf));
    let ta = max(span.t0, t_lo);
    let tb = min(span.t1, t_hi);
    if (ta > tb) {
        return no_hit();
    }
    let p = o + exact3(d * ta);
    let lo = vec3<i32>(0i, i32(y_lo), 0i);
    let hi = vec3<i32>(i32(nl) - 1i, i32(y_hi) - 1i, i32(nl) - 1i);
    let sx = dda_setup(d.x, rinv.x);
    let sy = dda_setup(d.y, rinv.y);
    let sz = dda_setup(d.z, rinv.z);
    let step_dir = vec3<i32>(sx.step_dir, sy.step_dir, sz.step_dir);
    let inv = vec3<f32>(sx.inv, sy.inv, sz.inv);
    var cell = clamp(vec3<i32>(floor(p)), lo, hi);
    var t_next = vec3<f32>(
        dda_first_boundary(o.x, inv.x, step_dir.x, cell.x, 1.0f, 0.0f),
        dda_first_boundary(o.y, inv.y, step_dir.y, cell.y, 1.0f, 0.0f),
        dda_first_boundary(o.z, inv.z, step_dir.z, cell.z, 1.0f, 0.0f),
    );
    var face_axis = span.axis;
    var t_in = ta;
#ifdef FEAT_CUBE
    let cube = (frame.flags & FLAG_CUBE) != 0u;
#endif
#ifdef FEAT_OCCUPANCY
    let use_bits = (frame.flags & FLAG_OCCUPANCY) != 0u;
#ifdef FEAT_BRICKS
    let use_bricks = use_bits && (frame.flags & FLAG_BRICKS) != 0u;
#endif
    var brick = vec3<i32>(cell.x >> bshift, cell.y >> bshift, cell.z >> bshift);
    // The current brick's words, loaded when the walk enters it (`fresh`).
    var words = vec2<u32>(0xFFFFFFFFu);
    var fresh = true;
#endif
    // Inside (1) / outside (0) where the walk is (-1: not known yet), and whether a tested cell put
    // it there: a crossing that rounds onto the face between two cells is a hit at the face.
    var prev_side = -1i;
    var prev_tested = false;
    // Bounded: every iteration first adds one to `*steps`, and the walk ends at `frame.max_steps`.
    loop {
        if (*steps >= frame.max_steps) {
            return no_hit();
        }
        *steps += 1u;
#ifdef FEAT_OCCUPANCY
        if (fresh && use_bits) {
            words = brick_words(rec, n, vec3<u32>(brick));
        }
        fresh = false;
#ifdef FEAT_BRICKS
        if (use_bricks && (words.x | words.y) == 0u) {
            if (face_crossing(rec, cell, level, &prev_side, prev_tested)) {
                return level_hit(o, d, s, level, t_in, slot, rec_index, vec3<u32>(cell), face_axis);
            }
            prev_tested = false;
            // Skip the empty brick: leave it through its nearest face, enter the next one.
            let bt = vec3<f32>(
                dda_first_boundary(o.x, inv.x, step_dir.x, brick.x, f32(bl), 0.0f),
                dda_first_boundary(o.y, inv.y, step_dir.y, brick.y, f32(bl), 0.0f),
                dda_first_boundary(o.z, inv.z, step_dir.z, brick.z, f32(bl), 0.0f),
            );
            let a = dda_step_axis(bt);
            let ba = axis_f(bt, a);
            if (ba >= tb) {
                return no_hit();
            }
            let nb_a = axis_i(brick, a) + axis_i(step_dir, a);
            if (nb_a < (axis_i(lo, a) >> bshift) || nb_a > (axis_i(hi, a) >> bshift)) {
                return no_hit();
            }
            let m = axis_mask(a);
            brick = select(brick, vec3<i32>(nb_a), m);
            t_in = ba;
            face_axis = a;
            let q = o + exact3(d * t_in);
            let c_lo = max(brick * bl, lo);
            let c_hi = min(brick * bl + bl - 1i, hi); // fma-safe: integer
            // The entered face's row of cells on axis `a`, the entry point's cell on the others.
            cell = select(clamp(vec3<i32>(floor(q)), c_lo, c_hi), select(c_hi, c_lo, step_dir > vec3<i32>(0i)), m);
            t_next = vec3<f32>(
                dda_first_boundary(o.x, inv.x, step_dir.x, cell.x, 1.0f, 0.0f),
                dda_first_boundary(o.y, inv.y, step_dir.y, cell.y, 1.0f, 0.0f),
                dda_first_boundary(o.z, inv.z, step_dir.z, cell.z, 1.0f, 0.0f),
            );
            fresh = true;
            continue;
        }
#endif
#endif
        let t_out = max(min(min(min(t_next.x, t_next.y), t_next.z), tb), t_in);
        let c = vec3<u32>(cell);
        // `!use_bits || level_bit(..)`, short-circuit as in the reference.
        var probe = true;
#ifdef FEAT_OCCUPANCY
        if (use_bits) {
            probe = level_bit(words, c, level);
        }
        if (!probe) {
            var cube_on = false;
#ifdef FEAT_CUBE
            cube_on = cube;
#endif
            if (!cube_on && face_crossing(rec, cell, level, &prev_side, prev_tested)) {
                return level_hit(o, d, s, level, t_in, slot, rec_index, c, face_axis);
            }
            prev_tested = false;
        }
#endif
        if (probe) {
            let corners = load_level_corners(rec, n, frame.precision_, c, level);
            let cf = vec3<f32>(c);
#ifdef FEAT_CUBE
            if (cube) {
                var hi_v = corners[0];
                for (var k = 1u; k < 8u; k++) {
                    hi_v = max(hi_v, corners[k]);
                }
                if (hi_v >= frame.iso) {
                    return level_hit(o, d, s, level, t_in, slot, rec_index, c, face_axis);
                }
            } else {
#endif
                let qa = o + exact3(d * t_in) - cf;
                let qb = o + exact3(d * t_out) - cf;
                let side = select(0i, 1i, inside(trilinear(corners, qa) - frame.iso));
                let at_face = prev_side >= 0i && side != prev_side;
                // No hit: the cell ends on the side it starts (no change found in it).
                prev_side = side;
                prev_tested = true;
                if (at_face) {
                    return level_hit(o, d, s, level, t_in, slot, rec_index, c, face_axis);
                }
                if (any_hit) {
                    if (cell_crosses(frame.method, corners, qa, qb, frame.iso)) {
                        return level_hit(o, d, s, level, t_in, slot, rec_index, c, face_axis);
                    }
                } else {
                    let root = intersect_cell(frame.method, frame.neubauer_iters, corners, qa, qb, frame.iso);
                    if (root.found) {
                        let t = t_in + exact((t_out - t_in) * root.s);
                        return level_hit(o, d, s, level, t, slot, rec_index, c, face_axis);
                    }
                }
#ifdef FEAT_CUBE
            }
#endif
        }
        if (t_out >= tb) {
            return no_hit();
        }
        let a = dda_step_axis(t_next);
        let m = axis_mask(a);
        let ca = axis_i(cell, a) + axis_i(step_dir, a);
        if (ca < axis_i(lo, a) || ca > axis_i(hi, a)) {
            return no_hit();
        }
        cell = select(cell, vec3<i32>(ca), m);
        t_in = axis_f(t_next, a);
        let t_a = dda_first_boundary(axis_f(o, a), axis_f(inv, a), axis_i(step_dir, a), ca, 1.0f, 0.0f);
        t_next = select(t_next, vec3<f32>(t_a), m);
        face_axis = a;
#ifdef FEAT_OCCUPANCY
        if ((ca >> bshift) != axis_i(brick, a)) {
            brick = select(brick, vec3<i32>(ca >> bshift), m);
            fresh = true;
        }
#endif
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
        f32(frame.grid.x * n - frame.frame_origin.x), // fma-safe: integer
        f32(-frame.frame_origin.y),
        f32(frame.grid.y * n - frame.frame_origin.z), // fma-safe: integer
    );
    return WorldBox(lo, lo + vec3<f32>(f32(frame.grid.z * n), f32(n), f32(frame.grid.w * n)));
}

// The world's border as a clean cut: outside the world box is air, so a ray entering the box from
// outside at a solid point hits the face there (reference `border_hit`).
fn border_hit(ray: Ray, t_box: f32, axis: u32, cx: i32, cz: i32) -> Hit {
    let slot = u32(cz * frame.grid.z + cx); // fma-safe: integer
    let r = grid[slot];
    if (r == NO_CHUNK) {
        return no_hit();
    }
    let rec = records[r];
    let n = frame.chunk_size;
    let nf = f32(n);
    let base = chunk_base(rec);
    // The entry point, held inside the chunk against rounding.
    let local = clamp(ray.o + exact3(ray.d * t_box) - base, vec3<f32>(0.0f), vec3<f32>(nf));
    var c = vec3<u32>(0u);
    for (var i = 0u; i < 3u; i++) {
        c[i] = u32(clamp(i32(floor(local[i])), 0i, i32(n) - 1i));
    }
    var solid = rec.kind == CHUNK_SOLID;
    if (rec.kind == CHUNK_DENSE) {
        let corners = load_corners(rec, n, frame.precision_, c);
#ifdef FEAT_CUBE
        if ((frame.flags & FLAG_CUBE) != 0u) {
            var hi_v = corners[0];
            for (var k = 1u; k < 8u; k++) {
                hi_v = max(hi_v, corners[k]);
            }
            solid = hi_v > frame.iso;
        } else {
            solid = trilinear(corners, local - vec3<f32>(c)) - frame.iso > 0.0f;
        }
#else
        solid = trilinear(corners, local - vec3<f32>(c)) - frame.iso > 0.0f;
#endif
    }
    if (!solid) {
        return no_hit();
    }
    return Hit(true, t_box, slot, r, c, local, axis, true);
}

#ifdef FEAT_LOD
// The seam between chunks of two levels (`chunk_level`): where the ray enters chunk `r` (level
// `level`) through its side, between `t_lo` and `t_hi`, at a point inside the solid of that level's
// field, the face is hit there (a skirt: the level it came from ended in air). The hit's normal is the
// field's gradient, as for any hit. Cube mode tests the entry cell like the walk does (its largest
// corner).
fn seam_hit(ray: Ray, rinv: vec3<f32>, slot: u32, r: u32, level: u32, t_lo: f32, t_hi: f32) -> Hit {
    let rec = records[r];
    let n = frame.chunk_size;
    let nf = f32(n);
    let base = chunk_base(rec);
    let o = ray.o - base;
    let span = ray_box_entry_inv(o, ray.d, rinv, vec3<f32>(0.0f), vec3<f32>(nf));
    let ta = span.t0;
    // Only an entry through a side face, inside the segment (a ray starting in the chunk or entering
    // from above or below crosses no seam).
    if (span.axis == 1u || ta < t_lo || ta > span.t1 || ta > t_hi) {
        return no_hit();
    }
    let local = clamp(o + exact3(ray.d * ta), vec3<f32>(0.0f), vec3<f32>(nf));
    let nl = n >> level;
    let s = f32(1u << level);
    var c = vec3<u32>(0u);
    for (var i = 0u; i < 3u; i++) {
        c[i] = u32(clamp(i32(floor(div_rn(local[i], s))), 0i, i32(nl) - 1i));
    }
    let corners = load_level_corners(rec, n, frame.precision_, c, level);
    var solid = false;
#ifdef FEAT_CUBE
    if ((frame.flags & FLAG_CUBE) != 0u) {
        var hi_v = corners[0];
        for (var k = 1u; k < 8u; k++) {
            hi_v = max(hi_v, corners[k]);
        }
        solid = hi_v >= frame.iso;
    } else {
        solid = inside(trilinear(corners, exact3(local * div_rn(1.0f, s)) - vec3<f32>(c)) - frame.iso);
    }
#else
    solid = inside(trilinear(corners, exact3(local * div_rn(1.0f, s)) - vec3<f32>(c)) - frame.iso);
#endif
    if (!solid) {
        return no_hit();
    }
    return Hit(true, ta, slot, r, level_cell(local, c, level), local, span.axis, false);
}
#endif

// Traces a ray through the world from `t_min` to `t_max`: the chunk-grid DDA, then each dense chunk's
// bricks and voxels. Returns the first hit (any-hit: the first crossing cell) and adds the steps taken
// to `*steps`.
fn trace_world(ray: Ray, t_min: f32, t_max: f32, any_hit: bool, steps: ptr<function, u32>) -> Hit {
    let nf = f32(frame.chunk_size);
    let gw = frame.grid.z;
    let gd = frame.grid.w;
    let wb = world_box();
    let lo = wb.lo;
    let hi = wb.hi;
    let inv = ray_inv(ray.d);
    let span = ray_box_entry_inv(ray.o, ray.d, inv, lo, hi);
    let t0 = max(span.t0, t_min);
    let t1 = min(span.t1, t_max);
    if (t0 > t1) {
        return no_hit();
    }
    let p = ray.o + exact3(ray.d * t0);
    var cx = clamp(i32(floor(div_rn(p.x - lo.x, nf))), 0i, gw - 1i);
    var cz = clamp(i32(floor(div_rn(p.z - lo.z, nf))), 0i, gd - 1i);
    if (span.t0 >= t_min) {
        let cut = border_hit(ray, span.t0, span.axis, cx, cz);
        if (cut.found) {
            return cut;
        }
    }
    let ax = dda_setup(ray.d.x, inv.x);
    let az = dda_setup(ray.d.z, inv.z);
    var tnx = dda_first_boundary(ray.o.x, ax.inv, ax.step_dir, cx, nf, lo.x);
    var tnz = dda_first_boundary(ray.o.z, az.inv, az.step_dir, cz, nf, lo.z);
    // They feed `tnx += dtx`, `tnz += dtz`.
    let dtx = exact(ax.delta * nf);
    let dtz = exact(az.delta * nf);
#ifdef FEAT_LOD
    // The level of the last dense chunk walked (-1: none, or air since).
    var prev_level = -1i;
#endif
    // A ray crosses at most gw + gd chunk columns.
    for (var i = 0i; i < gw + gd; i++) {
        let tc1 = min(min(tnx, tnz), t1);
        let slot = u32(cz * gw + cx); // fma-safe: integer
        let r = grid[slot];
        if (r != NO_CHUNK && records[r].kind == CHUNK_DENSE) {
            let level = chunk_level(records[r]);
#ifdef FEAT_LOD
            // Where the walk crosses into a chunk of another level, the fields of the two levels
            // differ on the shared face: entering solid from air there is a hit on the face (a
            // skirt), so no ray sees through the seam.
            if (prev_level >= 0i && prev_level != i32(level)) {
                let sh = seam_hit(ray, inv, slot, r, level, t0, t1);
                if (sh.found) {
                    return sh;
                }
            }
            prev_level = i32(level);
#endif
            // Clipped to the chunk's own box, not to [tc, tc1] (see the reference).
            let h = trace_chunk(ray, inv, slot, r, level, t0, t1, any_hit, steps);
            if (h.found) {
                return h;
            }
#ifdef FEAT_LOD
        } else {
            // Air, solid and missing chunks have no field of their own to differ from.
            prev_level = -1i;
#endif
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
