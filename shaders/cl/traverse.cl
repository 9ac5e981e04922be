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
} Hit;

// One axis of the slab test; returns false when the ray misses the box on this axis.
bool ray_box_axis(float o, float d, float lo, float hi, uint i, float* t0, float* t1, uint* axis) {
    if (fabs(d) < DIR_EPS) {
        if (o < lo || o > hi) {
            return false;
        }
    } else {
        float inv = 1.0f / d;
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

// Slab test of o + t·d against [lo, hi]: (t_enter, t_exit, entry_axis); empty when t_enter > t_exit.
void ray_box_entry(float3 o, float3 d, float3 lo, float3 hi, float* t_enter, float* t_exit,
                   uint* entry_axis) {
    float t0 = -BIG;
    float t1 = BIG;
    uint axis = 0u;
    if (!ray_box_axis(o.x, d.x, lo.x, hi.x, 0u, &t0, &t1, &axis) ||
        !ray_box_axis(o.y, d.y, lo.y, hi.y, 1u, &t0, &t1, &axis) ||
        !ray_box_axis(o.z, d.z, lo.z, hi.z, 2u, &t0, &t1, &axis)) {
        *t_enter = BIG;
        *t_exit = -BIG;
        *entry_axis = 0u;
        return;
    }
    *t_enter = t0;
    *t_exit = t1;
    *entry_axis = axis;
}

// Per-axis DDA constants: step direction, |1/d| (or BIG), and 1/d (or 0).
void dda_setup(float d, int* step, float* delta, float* inv_out) {
    if (fabs(d) < DIR_EPS) {
        *step = 0;
        *delta = BIG;
        *inv_out = 0.0f;
    } else {
        float inv = 1.0f / d;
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

// Walks the voxels of chunk `rec_index` from t_lo to t_hi; returns the first hit.
bool trace_chunk(__constant FrameUniform* f, const SceneView* view, const Ray* ray, uint slot,
                 uint rec_index, float t_lo, float t_hi, uint* steps, Hit* out) {
    ChunkRecord rec = view->records[rec_index];
    uint n = f->chunk_size;
    float nf = (float)n;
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
    // Chunk-local origin from integer differences (exact while they fit 24 bits).
    float3 base = (float3)((float)(rec.origin_x - f->frame_origin.x), (float)(-f->frame_origin.y),
                           (float)(rec.origin_z - f->frame_origin.z));
    float3 o = ray->o - base;
    float3 d = ray->d;
    float ta;
    float tb;
    uint entry_axis;
    ray_box_entry(o, d, (float3)(0.0f, (float)y_lo, 0.0f), (float3)(nf, (float)y_hi, nf), &ta, &tb,
                  &entry_axis);
    ta = fmax(ta, t_lo);
    tb = fmin(tb, t_hi);
    if (ta > tb) {
        return false;
    }
    float3 p = o + d * ta;
    int3 lo = (int3)(0, (int)y_lo, 0);
    int3 hi = (int3)((int)n - 1, (int)y_hi - 1, (int)n - 1);
    int3 cell;
    int3 step;
    float3 t_delta;
    float3 t_next;
    // One axis at a time, as the reference's loop (no addresses of vector elements in OpenCL C).
    int s;
    float delta;
    float inv;
    cell.x = clamp_i32(f32_to_i32(floor(p.x)), lo.x, hi.x);
    dda_setup(d.x, &s, &delta, &inv);
    step.x = s;
    t_delta.x = delta;
    t_next.x = dda_first_boundary(o.x, inv, s, cell.x, 1.0f, 0.0f);
    cell.y = clamp_i32(f32_to_i32(floor(p.y)), lo.y, hi.y);
    dda_setup(d.y, &s, &delta, &inv);
    step.y = s;
    t_delta.y = delta;
    t_next.y = dda_first_boundary(o.y, inv, s, cell.y, 1.0f, 0.0f);
    cell.z = clamp_i32(f32_to_i32(floor(p.z)), lo.z, hi.z);
    dda_setup(d.z, &s, &delta, &inv);
    step.z = s;
    t_delta.z = delta;
    t_next.z = dda_first_boundary(o.z, inv, s, cell.z, 1.0f, 0.0f);
    uint face_axis = entry_axis;
    float t_in = ta;
    uint precision = FRAME_PRECISION(f);
    for (;;) {
        if (*steps >= f->max_steps) {
            return false;
        }
        *steps += 1u;
        float t_out = fmin(fmin(fmin(t_next.x, t_next.y), t_next.z), tb);
        uint3 c = convert_uint3(cell);
        bool visit = true;
#ifdef FEAT_OCCUPANCY
        if (FEATURE_ON(f, FLAG_OCCUPANCY)) {
            visit = occupancy_bit(view, &rec, n, c);
        }
#endif
        if (visit) {
            float corners[8];
            load_corners(view, &rec, n, precision, c, corners);
            float3 cf = convert_float3(c);
            bool is_hit = false;
            float hit_t = 0.0f;
            bool cube = false;
#ifdef FEAT_CUBE
            cube = FEATURE_ON(f, FLAG_CUBE);
#endif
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
                float s;
                is_hit = intersect_cell(FRAME_METHOD(f), FRAME_NEUBAUER_ITERS(f), corners, qa, qb,
                                        f->iso, &s);
                if (is_hit) {
                    hit_t = t_in + (t_out - t_in) * s;
                }
            }
            if (is_hit) {
                out->t = hit_t;
                out->slot = slot;
                out->rec = rec_index;
                out->cell = c;
                out->local_pos = o + d * hit_t;
                out->face_axis = face_axis;
                return true;
            }
        }
        if (t_out >= tb) {
            return false;
        }
        uint a = dda_step_axis(t_next);
        if (a == 0u) {
            cell.x += step.x;
            if (cell.x < lo.x || cell.x > hi.x) {
                return false;
            }
            t_in = t_next.x;
            t_next.x += t_delta.x;
        } else if (a == 1u) {
            cell.y += step.y;
            if (cell.y < lo.y || cell.y > hi.y) {
                return false;
            }
            t_in = t_next.y;
            t_next.y += t_delta.y;
        } else {
            cell.z += step.z;
            if (cell.z < lo.z || cell.z > hi.z) {
                return false;
            }
            t_in = t_next.z;
            t_next.z += t_delta.z;
        }
        face_axis = a;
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
// voxels. Returns the first hit and adds the voxel steps taken to *steps.
bool trace_world(__constant FrameUniform* f, const SceneView* view, const Ray* ray, float t_min,
                 float t_max, uint* steps, Hit* out) {
    float nf = (float)f->chunk_size;
    int gw = f->grid.z;
    int gd = f->grid.w;
    float3 lo;
    float3 hi;
    world_box(f, &lo, &hi);
    float t0;
    float t1;
    uint unused_axis;
    ray_box_entry(ray->o, ray->d, lo, hi, &t0, &t1, &unused_axis);
    t0 = fmax(t0, t_min);
    t1 = fmin(t1, t_max);
    if (t0 > t1) {
        return false;
    }
    float3 p = ray->o + ray->d * t0;
    int cx = clamp_i32(f32_to_i32(floor((p.x - lo.x) / nf)), 0, gw - 1);
    int cz = clamp_i32(f32_to_i32(floor((p.z - lo.z) / nf)), 0, gd - 1);
    int sx;
    int sz;
    float dtx;
    float dtz;
    float invx;
    float invz;
    dda_setup(ray->d.x, &sx, &dtx, &invx);
    dda_setup(ray->d.z, &sz, &dtz, &invz);
    float tnx = dda_first_boundary(ray->o.x, invx, sx, cx, nf, lo.x);
    float tnz = dda_first_boundary(ray->o.z, invz, sz, cz, nf, lo.z);
    dtx = dtx * nf;
    dtz = dtz * nf;
    // A ray crosses at most gw + gd chunk columns.
    for (int it = 0; it < gw + gd; ++it) {
        float tc1 = fmin(fmin(tnx, tnz), t1);
        uint slot = (uint)(cz * gw + cx);
        uint r = view->grid[slot];
        if (r != NO_CHUNK && view->records[r].kind == CHUNK_DENSE) {
            // Clipped to the chunk's own box, as in the reference.
            if (trace_chunk(f, view, ray, slot, r, t0, t1, steps, out)) {
                return true;
            }
        }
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
