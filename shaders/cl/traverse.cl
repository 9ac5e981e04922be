// Traversal: ray–box slabs, the chunk-grid DDA (front to back) and the voxel DDA inside a chunk.
//
// Twin of crates/terrain-core/src/reference/traverse.rs. `Option<Hit>` becomes a bool result with
// the hit written through `out`; per-axis arrays indexed by a run-time axis become explicit selects
// so that they stay in registers. Every loop has the reference's bound (grid size, max_steps).
#pragma OPENCL FP_CONTRACT OFF

typedef struct Ray {
    // Origin relative to the frame origin.
    float3 o;
    // Unit direction.
    float3 d;
} Ray;

typedef struct Hit {
    float t;
    uint slot;
    uint rec;
    uint3 cell;
    float3 local_pos;
    uint face_axis;
    // On the world's cut border (`border_hit`): the normal is the box face's.
    bool cut;
} Hit;

// The ray's reciprocal direction as the DDA uses it: 1/d per axis, 0 where |d| < DIR_EPS; computed
// once per traced ray.
float3 ray_inv(float3 d) {
    return (float3)(fabs(d.x) < DIR_EPS ? 0.0f : 1.0f / d.x, fabs(d.y) < DIR_EPS ? 0.0f : 1.0f / d.y,
                    fabs(d.z) < DIR_EPS ? 0.0f : 1.0f / d.z);
}

// One axis of the slab test (`inv` = the axis' `ray_inv`); returns false when the ray misses the box
// on this axis.
bool ray_box_axis(float o, float d, float inv, float lo, float hi, uint i, float* t0, float* t1,
                  uint* axis) {
    if (fabs(d) < DIR_EPS) {
        if (o < lo || o > hi) {
            return false;
        }
    } else {
        float ta = (lo - o) * inv;
        float tb = (hi - o) * inv;
        float near = fmin(ta, tb);
        float far = fmax(ta, tb);
        if (near > *t0) {
            *t0 = near;
            *axis = i;
        }
        *t1 = fmin(*t1, far);
    }
    return true;
}

// Slab test of o + t·d against [lo, hi] with the ray's `ray_inv`: (t_enter, t_exit, entry_axis);
// empty when t_enter > t_exit.
void ray_box_entry_inv(float3 o, float3 d, float3 inv, float3 lo, float3 hi, float* t_enter,
                       float* t_exit, uint* entry_axis) {
    float t0 = -BIG;
    float t1 = BIG;
    uint axis = 0u;
    if (!ray_box_axis(o.x, d.x, inv.x, lo.x, hi.x, 0u, &t0, &t1, &axis) ||
        !ray_box_axis(o.y, d.y, inv.y, lo.y, hi.y, 1u, &t0, &t1, &axis) ||
        !ray_box_axis(o.z, d.z, inv.z, lo.z, hi.z, 2u, &t0, &t1, &axis)) {
        *t_enter = BIG;
        *t_exit = -BIG;
        *entry_axis = 0u;
        return;
    }
    *t_enter = t0;
    *t_exit = t1;
    *entry_axis = axis;
}

// Slab test of o + t·d against [lo, hi]: (t_enter, t_exit, entry_axis); empty when t_enter > t_exit.
void ray_box_entry(float3 o, float3 d, float3 lo, float3 hi, float* t_enter, float* t_exit,
                   uint* entry_axis) {
    ray_box_entry_inv(o, d, ray_inv(d), lo, hi, t_enter, t_exit, entry_axis);
}

// Per-axis DDA constants from a direction component and its `ray_inv` component: step direction,
// |1/d| (or BIG), and 1/d (or 0).
void dda_setup(float d, float inv, int* step, float* delta, float* inv_out) {
    if (fabs(d) < DIR_EPS) {
        *step = 0;
        *delta = BIG;
        *inv_out = 0.0f;
    } else {
        *step = d > 0.0f ? 1 : -1;
        *delta = fabs(inv);
        *inv_out = inv;
    }
}

// Ray parameter where the ray leaves cell coordinate c along one axis: BIG for a zero component.
float dda_first_boundary(float o, float inv, int step, int c, float size, float base) {
    if (step == 0) {
        return BIG;
    }
    float edge = base + (float)(c + (step > 0 ? 1 : 0)) * size;
    return (edge - o) * inv;
}

// Index of the smallest of three (ties: x before y before z).
uint dda_step_axis(float3 t) {
    if (t.x <= t.y && t.x <= t.z) {
        return 0u;
    } else if (t.y <= t.z) {
        return 1u;
    }
    return 2u;
}

// Component `a` of a vector (the per-axis arrays of the reference, kept in registers).
int axis_i(int3 v, uint a) {
    return a == 0u ? v.x : (a == 1u ? v.y : v.z);
}

float axis_f(float3 v, uint a) {
    return a == 0u ? v.x : (a == 1u ? v.y : v.z);
}

#ifdef FEAT_OCCUPANCY
// The two occupancy words of brick `b` of chunk `rec` (the 64 bits of its 4^3 cells, layout
// occupancy.rs).
uint2 brick_words(const SceneView* view, const ChunkRecord* rec, uint n, uint3 b) {
#ifdef SPARSE
    if (rec->storage == STORAGE_SPARSE) {
        // A sparse brick's two words sit just before its samples (layout: sparse.rs).
        __global const uint* page = sample_page(view, rec->sample_page);
        uint sw = brick_base(view, rec, n, b) - OCC_BRICK_WORDS;
        return (uint2)(page[sw], page[sw + 1u]);
    }
#endif
    uint nb = (n + 3u) / 4u;
    uint w = rec->occ_offset + OCC_BRICK_WORDS * (b.x + nb * (b.y + nb * b.z));
    return (uint2)(view->occupancy[w], view->occupancy[w + 1u]);
}

// Bit of cell `c` in its brick's words.
bool brick_bit(uint2 words, uint3 c) {
    uint j = (c.x & 3u) + 4u * (c.y & 3u) + 16u * (c.z & 3u);
    uint w = (j >> 5) == 0u ? words.x : words.y;
    return ((w >> (j & 31u)) & 1u) == 1u;
}
#endif

#ifdef FEAT_OCCUPANCY
// The walk enters cell `cell` (of level `level`, `chunk_level`), whose occupancy bit is clear (a
// cell of an empty brick included): the cell lies wholly on one side. Coming from a tested cell,
// the side is read from the cell's first sample; a change against `*prev_side` is a crossing on
// the shared face, a hit at the cell's entry (the reference returns its `t_in`, here a bool).
// Otherwise the side carries over.
bool face_crossing(__constant FrameUniform* f, const SceneView* view, const ChunkRecord* rec,
                   int3 cell, uint level, int* prev_side, bool prev_tested) {
    if (!prev_tested || *prev_side < 0) {
        return false;
    }
    // The cell's first corner: sample `s·cell` of a level-`level` cell (`s = 1 << level`).
    uint3 c = convert_uint3(cell) << level;
    float v = load_sample(view, rec, f->chunk_size, FRAME_PRECISION(f), c >> 2, c);
    int side = inside(v - f->iso) ? 1 : 0;
    bool crossed = side != *prev_side;
    *prev_side = side;
    return crossed;
}
#endif

// Chunk `rec`'s sample (0, 0, 0) relative to the frame origin, from integer differences (exact while
// they fit 24 bits; reference `chunk_base`).
float3 chunk_base(__constant FrameUniform* f, const ChunkRecord* rec) {
    return (float3)((float)(rec->origin_x - f->frame_origin.x), (float)(-f->frame_origin.y),
                    (float)(rec->origin_z - f->frame_origin.z));
}

#ifdef FEAT_LOD
// The level chunk `rec` is walked at in this frame (far view, FLAG_LOD): 0 (cells of one voxel),
// 1 (cells of 2^3 voxels) or 2 (cells of 4^3 voxels, one occupancy brick each), by the distance
// from the camera to the chunk's square in x/z: level 1 beyond `lod_distance`, level 2 beyond twice
// that. A level cell's corners are the samples at its corners, its occupancy the OR of its voxel
// cells' bits (`level_bit`). A level needs `n` divisible by `1 << level`. Without FEAT_LOD the
// call is replaced by 0u (trace_world), and the walk folds to the voxel walk.
uint chunk_level(__constant FrameUniform* f, const ChunkRecord* rec) {
    if (!FEATURE_ON(f, FLAG_LOD) || f->lod_distance <= 0.0f) {
        return 0u;
    }
    uint n = f->chunk_size;
    float nf = (float)n;
    float3 base = chunk_base(f, rec);
    float dx = fmax(fmax(base.x - f->cam_pos.x, f->cam_pos.x - (base.x + nf)), 0.0f);
    float dz = fmax(fmax(base.z - f->cam_pos.z, f->cam_pos.z - (base.z + nf)), 0.0f);
    float d2 = dx * dx + dz * dz;
    float l1 = f->lod_distance;
    float l2 = l1 * 2.0f;
    if (d2 > l2 * l2 && n % 4u == 0u) {
        return 2u;
    } else if (d2 > l1 * l1 && n % 2u == 0u) {
        return 1u;
    }
    return 0u;
}
#endif

#ifdef FEAT_OCCUPANCY
// Whether level cell `c` (level `level`, `chunk_level`) may hold surface, from the two words of its
// brick: the OR of the bits of its s^3 voxel cells (`s = 1 << level`; they lie in one brick).
bool level_bit(uint2 words, uint3 c, uint level) {
    if (level == 0u) {
        return brick_bit(words, c);
    } else if (level == 1u) {
        // The 2^3 voxel cells: bits x + 4y + 16z at x, y, z in {2(c & 1), 2(c & 1) + 1}, all in word
        // c.z & 1 (reference `level_bit`).
        uint w = (c.z & 1u) != 0u ? words.y : words.x;
        return (w & (0x00330033u << (2u * (c.x & 1u) + 8u * (c.y & 1u)))) != 0u;
    }
    return (words.x | words.y) != 0u;
}
#endif

// The 8 corners of level cell `c`: the samples `s·(c + k)`, k in {0, 1}^3 (corner order of
// `load_corners`, which is level 0), all in the brick of sample `s·c`.
void load_level_corners(const SceneView* view, const ChunkRecord* rec, uint n, uint precision,
                        uint3 c, uint level, float out[8]) {
    load_corners_strided(view, rec, n, precision, c << level, 1u << level, out);
}

// The voxel cell of level cell `c` (level `level`) that holds chunk-local position `local_pos`
// (voxels): a hit's `cell` at level > 0 (reference `level_cell`).
uint3 level_cell(float3 local_pos, uint3 c, uint level) {
    uint3 lo = c << level;
    uint3 hi = lo + (uint3)((1u << level) - 1u);
    uint3 v = (uint3)(f32_to_u32(fmax(floor(local_pos.x), 0.0f)),
                      f32_to_u32(fmax(floor(local_pos.y), 0.0f)),
                      f32_to_u32(fmax(floor(local_pos.z), 0.0f)));
    return min(max(v, lo), hi);
}

// The hit at `t` in level cell `c` of a walk at level `level` (reference: trace_chunk's `hit_at`;
// `o`, `d` in level coordinates, `s` = 1 << level): position and cell in voxels (the voxel cell of
// the level cell that holds the position).
void hit_at(float3 o, float3 d, float s, uint level, float t, uint3 c, uint slot, uint rec_index,
            uint face_axis, Hit* out) {
    float3 local_pos = (o + d * t) * s;
    out->t = t;
    out->slot = slot;
    out->rec = rec_index;
    if (level == 0u) {
        out->cell = c;
    } else {
        out->cell = level_cell(local_pos, c, level);
    }
    out->local_pos = local_pos;
    out->face_axis = face_axis;
    out->cut = false;
}

// Walks chunk `rec_index` from t_lo to t_hi at level `level` (`chunk_level`); returns the first hit
// (with `any_hit`, the first cell whose segment crosses the iso value, `t` its entry, no root
// refinement). Two levels as in the reference: empty 4^3 bricks are stepped over whole
// (FEAT_BRICKS), cells walked inside the others; boundaries computed directly from integer
// coordinates. At level L > 0 the same walk runs in level coordinates (the ray scaled by 2^-L,
// exact, so `t` is the voxel walk's): cells of 2^L voxels, bricks of 4 / 2^L level cells; the hit's
// `local_pos` and `cell` are in voxels, as at level 0.
bool trace_chunk(__constant FrameUniform* f, const SceneView* view, const Ray* ray, float3 rinv, uint slot,
                 uint rec_index, uint level, float t_lo, float t_hi, bool any_hit, uint* steps,
                 Hit* out) {
#ifndef FEAT_LOD
    // No far view: every chunk at level 0, so the walk below folds to the voxel walk.
    level = 0u;
#endif
    ChunkRecord rec = view->records[rec_index];
    uint n = f->chunk_size;
    uint y_lo = 0u;
    uint y_hi = n;
#ifdef FEAT_TIGHT_BOX
    if (FEATURE_ON(f, FLAG_TIGHT_BOX)) {
        y_lo = rec.y_min;
        y_hi = rec.y_max;
    }
#endif
    if (y_lo >= y_hi) {
        return false;
    }
    // Level coordinates: cells of `s` voxels, `nl` of them per edge, bricks of `bl` cells; the
    // tight box widened to whole level cells.
    float s = (float)(1u << level);
    float sinv = 1.0f / s;
    uint nl = n >> level;
    int bl = 4 >> level;
    int bshift = 2 - (int)level;
    y_lo = y_lo >> level;
    y_hi = (y_hi + (1u << level) - 1u) >> level;
    float3 base = chunk_base(f, &rec);
    float3 o = (ray->o - base) * sinv;
    float3 d = ray->d * sinv;
    float3 inv = rinv * s;
    float nf = (float)nl;
    float ta;
    float tb;
    uint entry_axis;
    ray_box_entry_inv(o, d, inv, (float3)(0.0f, (float)y_lo, 0.0f), (float3)(nf, (float)y_hi, nf),
                      &ta, &tb, &entry_axis);
    ta = fmax(ta, t_lo);
    tb = fmin(tb, t_hi);
    if (ta > tb) {
        return false;
    }
    float3 p = o + d * ta;
    int3 lo = (int3)(0, (int)y_lo, 0);
    int3 hi = (int3)((int)nl - 1, (int)y_hi - 1, (int)nl - 1);
    int3 cell;
    int3 step;
    float3 t_next;
    // One axis at a time, as the reference's loop (no addresses of vector elements in OpenCL C).
    int st;
    float delta;
    float iv;
    cell.x = clamp_i32(f32_to_i32(floor(p.x)), lo.x, hi.x);
    dda_setup(d.x, inv.x, &st, &delta, &iv);
    step.x = st;
    t_next.x = dda_first_boundary(o.x, inv.x, st, cell.x, 1.0f, 0.0f);
    cell.y = clamp_i32(f32_to_i32(floor(p.y)), lo.y, hi.y);
    dda_setup(d.y, inv.y, &st, &delta, &iv);
    step.y = st;
    t_next.y = dda_first_boundary(o.y, inv.y, st, cell.y, 1.0f, 0.0f);
    cell.z = clamp_i32(f32_to_i32(floor(p.z)), lo.z, hi.z);
    dda_setup(d.z, inv.z, &st, &delta, &iv);
    step.z = st;
    t_next.z = dda_first_boundary(o.z, inv.z, st, cell.z, 1.0f, 0.0f);
    uint face_axis = entry_axis;
    float t_in = ta;
    uint precision = FRAME_PRECISION(f);
#ifdef FEAT_OCCUPANCY
    bool use_bits = FEATURE_ON(f, FLAG_OCCUPANCY);
#ifdef FEAT_BRICKS
    bool use_bricks = use_bits && FEATURE_ON(f, FLAG_BRICKS);
#endif
    int3 brick = cell >> bshift;
    // The current brick's words, loaded when the walk enters it (`fresh`).
    uint2 words = (uint2)(0xFFFFFFFFu);
    bool fresh = true;
#endif
    // Inside (1) / outside (0) where the walk is (-1: not known yet), and whether a tested cell put
    // it there: a crossing that rounds onto the face between two cells is a hit at the face.
    int prev_side = -1;
    bool prev_tested = false;
    // Bounded: every iteration first adds one to `*steps`, and the walk ends at `f->max_steps`.
    for (;;) {
        if (*steps >= f->max_steps) {
            return false;
        }
        *steps += 1u;
#ifdef FEAT_OCCUPANCY
        if (fresh && use_bits) {
            words = brick_words(view, &rec, n, convert_uint3(brick));
        }
        fresh = false;
#ifdef FEAT_BRICKS
        if (use_bricks && (words.x | words.y) == 0u) {
            if (face_crossing(f, view, &rec, cell, level, &prev_side, prev_tested)) {
                hit_at(o, d, s, level, t_in, convert_uint3(cell), slot, rec_index, face_axis, out);
                return true;
            }
            prev_tested = false;
            // Skip the empty brick: leave it through its nearest face, enter the next one.
            float3 bt;
            bt.x = dda_first_boundary(o.x, inv.x, step.x, brick.x, (float)bl, 0.0f);
            bt.y = dda_first_boundary(o.y, inv.y, step.y, brick.y, (float)bl, 0.0f);
            bt.z = dda_first_boundary(o.z, inv.z, step.z, brick.z, (float)bl, 0.0f);
            uint a = dda_step_axis(bt);
            float ba = axis_f(bt, a);
            if (ba >= tb) {
                return false;
            }
            int nb_a = axis_i(brick, a) + axis_i(step, a);
            if (nb_a < (axis_i(lo, a) >> bshift) || nb_a > (axis_i(hi, a) >> bshift)) {
                return false;
            }
            brick.x = a == 0u ? nb_a : brick.x;
            brick.y = a == 1u ? nb_a : brick.y;
            brick.z = a == 2u ? nb_a : brick.z;
            t_in = ba;
            face_axis = a;
            float3 q = o + d * t_in;
            int3 c_lo = max(brick * bl, lo);
            int3 c_hi = min(brick * bl + bl - 1, hi);
            cell.x = a == 0u ? (step.x > 0 ? c_lo.x : c_hi.x)
                             : clamp_i32(f32_to_i32(floor(q.x)), c_lo.x, c_hi.x);
            cell.y = a == 1u ? (step.y > 0 ? c_lo.y : c_hi.y)
                             : clamp_i32(f32_to_i32(floor(q.y)), c_lo.y, c_hi.y);
            cell.z = a == 2u ? (step.z > 0 ? c_lo.z : c_hi.z)
                             : clamp_i32(f32_to_i32(floor(q.z)), c_lo.z, c_hi.z);
            t_next.x = dda_first_boundary(o.x, inv.x, step.x, cell.x, 1.0f, 0.0f);
            t_next.y = dda_first_boundary(o.y, inv.y, step.y, cell.y, 1.0f, 0.0f);
            t_next.z = dda_first_boundary(o.z, inv.z, step.z, cell.z, 1.0f, 0.0f);
            fresh = true;
            continue;
        }
#endif
#endif
        float t_out = fmax(fmin(fmin(fmin(t_next.x, t_next.y), t_next.z), tb), t_in);
        uint3 c = convert_uint3(cell);
        bool visit = true;
        bool cube = false;
#ifdef FEAT_CUBE
        cube = FEATURE_ON(f, FLAG_CUBE);
#endif
#ifdef FEAT_OCCUPANCY
        if (use_bits) {
            visit = level_bit(words, c, level);
        }
        if (!visit) {
            if (!cube && face_crossing(f, view, &rec, cell, level, &prev_side, prev_tested)) {
                hit_at(o, d, s, level, t_in, c, slot, rec_index, face_axis, out);
                return true;
            }
            prev_tested = false;
        }
#endif
        if (visit) {
            float corners[8];
            load_level_corners(view, &rec, n, precision, c, level, corners);
            float3 cf = convert_float3(c);
            bool is_hit = false;
            float hit_t = 0.0f;
            if (cube) {
                float hi_v = corners[0];
                for (uint k = 1u; k < 8u; ++k) {
                    hi_v = fmax(hi_v, corners[k]);
                }
                is_hit = hi_v >= f->iso;
                hit_t = t_in;
            } else {
                float3 qa = o + d * t_in - cf;
                float3 qb = o + d * t_out - cf;
                int side = inside(trilinear(corners, qa) - f->iso) ? 1 : 0;
                bool at_face = prev_side >= 0 && side != prev_side;
                // No hit: the cell ends on the side it starts (no change found in it).
                prev_side = side;
                prev_tested = true;
                if (at_face) {
                    is_hit = true;
                    hit_t = t_in;
                } else if (any_hit) {
                    is_hit = cell_crosses(FRAME_METHOD(f), corners, qa, qb, f->iso);
                    hit_t = t_in;
                } else {
                    float sr;
                    is_hit = intersect_cell(FRAME_METHOD(f), FRAME_NEUBAUER_ITERS(f), corners, qa,
                                            qb, f->iso, &sr);
                    if (is_hit) {
                        hit_t = t_in + (t_out - t_in) * sr;
                    }
                }
            }
            if (is_hit) {
                hit_at(o, d, s, level, hit_t, c, slot, rec_index, face_axis, out);
                return true;
            }
        }
        if (t_out >= tb) {
            return false;
        }
        uint a = dda_step_axis(t_next);
        int ca = axis_i(cell, a) + axis_i(step, a);
        if (ca < axis_i(lo, a) || ca > axis_i(hi, a)) {
            return false;
        }
        t_in = axis_f(t_next, a);
        float tn = dda_first_boundary(axis_f(o, a), axis_f(inv, a), axis_i(step, a), ca, 1.0f, 0.0f);
        if (a == 0u) {
            cell.x = ca;
            t_next.x = tn;
        } else if (a == 1u) {
            cell.y = ca;
            t_next.y = tn;
        } else {
            cell.z = ca;
            t_next.z = tn;
        }
        face_axis = a;
#ifdef FEAT_OCCUPANCY
        if ((ca >> bshift) != axis_i(brick, a)) {
            brick = cell >> bshift;
            fresh = true;
        }
#endif
    }
}

// The box of the chunk grid relative to the frame origin: (lo, hi).
void world_box(__constant FrameUniform* f, float3* lo_out, float3* hi_out) {
    int n = (int)f->chunk_size;
    float3 lo = (float3)((float)(f->grid.x * n - f->frame_origin.x), (float)(-f->frame_origin.y),
                         (float)(f->grid.y * n - f->frame_origin.z));
    *lo_out = lo;
    *hi_out = lo + (float3)((float)(f->grid.z * n), (float)n, (float)(f->grid.w * n));
}

// Traces a ray through the world from t_min to t_max: the chunk-grid DDA, then each dense chunk's
// bricks and voxels. Returns the first hit (any-hit: the first crossing cell) and adds the steps taken
// to *steps.
// The world's border as a clean cut: outside the world box is air, so a ray entering the box from
// outside at a solid point hits the face there (reference `border_hit`).
bool border_hit(__constant FrameUniform* f, const SceneView* view, const Ray* ray, float t_box,
                uint axis, int cx, int cz, Hit* out) {
    uint slot = (uint)(cz * f->grid.z + cx);
    uint r = view->grid[slot];
    if (r == NO_CHUNK) {
        return false;
    }
    ChunkRecord rec = view->records[r];
    uint n = f->chunk_size;
    float nf = (float)n;
    float3 base = chunk_base(f, &rec);
    // The entry point, held inside the chunk against rounding.
    float3 entry = fmin(fmax(ray->o + ray->d * t_box - base, (float3)(0.0f)), (float3)(nf));
    uint3 c = (uint3)((uint)clamp_i32(f32_to_i32(floor(entry.x)), 0, (int)n - 1),
                      (uint)clamp_i32(f32_to_i32(floor(entry.y)), 0, (int)n - 1),
                      (uint)clamp_i32(f32_to_i32(floor(entry.z)), 0, (int)n - 1));
    bool solid = rec.kind == CHUNK_SOLID;
    if (rec.kind == CHUNK_DENSE) {
        float corners[8];
        load_corners(view, &rec, n, FRAME_PRECISION(f), c, corners);
        bool cube = false;
#ifdef FEAT_CUBE
        cube = FEATURE_ON(f, FLAG_CUBE);
#endif
        if (cube) {
            float hi_v = corners[0];
            for (uint k = 1u; k < 8u; ++k) {
                hi_v = fmax(hi_v, corners[k]);
            }
            solid = hi_v > f->iso;
        } else {
            solid = trilinear(corners, entry - convert_float3(c)) - f->iso > 0.0f;
        }
    }
    if (!solid) {
        return false;
    }
    out->t = t_box;
    out->slot = slot;
    out->rec = r;
    out->cell = c;
    out->local_pos = entry;
    out->face_axis = axis;
    out->cut = true;
    return true;
}

#ifdef FEAT_LOD
// The seam between chunks of two levels (`chunk_level`): where the ray enters chunk `r` (level
// `level`) through its side, between t_lo and t_hi, at a point inside the solid of that level's
// field, the face is hit there (a skirt: the level it came from ended in air). The hit's normal is
// the field's gradient, as for any hit. Cube mode tests the entry cell like the walk does (its
// largest corner).
bool seam_hit(__constant FrameUniform* f, const SceneView* view, const Ray* ray, float3 rinv,
              uint slot, uint r, uint level, float t_lo, float t_hi, Hit* out) {
    ChunkRecord rec = view->records[r];
    uint n = f->chunk_size;
    float nf = (float)n;
    float3 base = chunk_base(f, &rec);
    float3 o = ray->o - base;
    float ta;
    float tb;
    uint axis;
    ray_box_entry_inv(o, ray->d, rinv, (float3)(0.0f), (float3)(nf), &ta, &tb, &axis);
    // Only an entry through a side face, inside the segment (a ray starting in the chunk or
    // entering from above or below crosses no seam).
    if (axis == 1u || ta < t_lo || ta > tb || ta > t_hi) {
        return false;
    }
    float3 local_pos = vclamp3(o + ray->d * ta, (float3)(0.0f), (float3)(nf));
    uint nl = n >> level;
    float s = (float)(1u << level);
    uint3 c = (uint3)((uint)clamp_i32(f32_to_i32(floor(local_pos.x / s)), 0, (int)nl - 1),
                      (uint)clamp_i32(f32_to_i32(floor(local_pos.y / s)), 0, (int)nl - 1),
                      (uint)clamp_i32(f32_to_i32(floor(local_pos.z / s)), 0, (int)nl - 1));
    float corners[8];
    load_level_corners(view, &rec, n, FRAME_PRECISION(f), c, level, corners);
    bool cube = false;
#ifdef FEAT_CUBE
    cube = FEATURE_ON(f, FLAG_CUBE);
#endif
    bool solid;
    if (cube) {
        float hi_v = corners[0];
        for (uint k = 1u; k < 8u; ++k) {
            hi_v = fmax(hi_v, corners[k]);
        }
        solid = hi_v >= f->iso;
    } else {
        float3 cf = convert_float3(c);
        solid = inside(trilinear(corners, local_pos * (1.0f / s) - cf) - f->iso);
    }
    if (!solid) {
        return false;
    }
    out->t = ta;
    out->slot = slot;
    out->rec = r;
    out->cell = level_cell(local_pos, c, level);
    out->local_pos = local_pos;
    out->face_axis = axis;
    out->cut = false;
    return true;
}
#endif

// TRACE_NOINLINE keeps one copy of the traversal as a call instead of one inlined per call site
// (first-hit, any-hit): an A/B option (`ISOTERRA_OCL_OPTIONS=-DTRACE_NOINLINE`; NVIDIA's default
// from 2026-12-24 until the inlined copies measured faster on 2026-12-25); wgpu's
// `ISOTERRA_SPIRV=noinline` is its twin switch.
#ifdef TRACE_NOINLINE
__attribute__((noinline))
#endif
bool trace_world(__constant FrameUniform* f, const SceneView* view, const Ray* ray, float t_min,
                 float t_max, bool any_hit, uint* steps, Hit* out) {
    float nf = (float)f->chunk_size;
    int gw = f->grid.z;
    int gd = f->grid.w;
    float3 lo;
    float3 hi;
    world_box(f, &lo, &hi);
    float t_box;
    float t1;
    uint axis;
    float3 inv = ray_inv(ray->d);
    ray_box_entry_inv(ray->o, ray->d, inv, lo, hi, &t_box, &t1, &axis);
    float t0 = fmax(t_box, t_min);
    t1 = fmin(t1, t_max);
    if (t0 > t1) {
        return false;
    }
    float3 p = ray->o + ray->d * t0;
    int cx = clamp_i32(f32_to_i32(floor((p.x - lo.x) / nf)), 0, gw - 1);
    int cz = clamp_i32(f32_to_i32(floor((p.z - lo.z) / nf)), 0, gd - 1);
    if (t_box >= t_min && border_hit(f, view, ray, t_box, axis, cx, cz, out)) {
        return true;
    }
    int sx;
    int sz;
    float dtx;
    float dtz;
    float invx;
    float invz;
    dda_setup(ray->d.x, inv.x, &sx, &dtx, &invx);
    dda_setup(ray->d.z, inv.z, &sz, &dtz, &invz);
    float tnx = dda_first_boundary(ray->o.x, invx, sx, cx, nf, lo.x);
    float tnz = dda_first_boundary(ray->o.z, invz, sz, cz, nf, lo.z);
    dtx = dtx * nf;
    dtz = dtz * nf;
#ifdef FEAT_LOD
    // The level of the last dense chunk walked (-1: none, or air since).
    int prev_level = -1;
#endif
    // A ray crosses at most gw + gd chunk columns.
    for (int it = 0; it < gw + gd; ++it) {
        float tc1 = fmin(fmin(tnx, tnz), t1);
        uint slot = (uint)(cz * gw + cx);
        uint r = view->grid[slot];
        if (r != NO_CHUNK && view->records[r].kind == CHUNK_DENSE) {
            // The chunk's level: without FEAT_LOD the call is replaced by 0u (the voxel walk).
            uint level = 0u;
#ifdef FEAT_LOD
            ChunkRecord rec = view->records[r];
            level = chunk_level(f, &rec);
            // Where the walk crosses into a chunk of another level, the fields of the two levels
            // differ on the shared face: entering solid from air there is a hit on the face (a
            // skirt), so no ray sees through the seam.
            if (prev_level >= 0 && prev_level != (int)level &&
                seam_hit(f, view, ray, inv, slot, r, level, t0, t1, out)) {
                return true;
            }
            prev_level = (int)level;
#endif
            // Clipped to the chunk's own box, as in the reference.
            if (trace_chunk(f, view, ray, inv, slot, r, level, t0, t1, any_hit, steps, out)) {
                return true;
            }
        }
#ifdef FEAT_LOD
        else {
            // Air, solid and missing chunks have no field of their own to differ from.
            prev_level = -1;
        }
#endif
        if (tc1 >= t1) {
            break;
        }
        if (tnx <= tnz) {
            cx += sx;
            tnx += dtx;
        } else {
            cz += sz;
            tnz += dtz;
        }
        if (cx < 0 || cx >= gw || cz < 0 || cz >= gd) {
            break;
        }
    }
    return false;
}
