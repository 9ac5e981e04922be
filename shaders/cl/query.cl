// Batched queries: one work-item per QueryIn (first-hit ray, any-hit ray, sphere cast) writes one QueryOut.
//
// Twin of crates/terrain-core/src/reference/query.rs (read its module doc for the overlap test, the
// march and the tolerance) and shaders/wgsl/query.wgsl. Concatenated after the render program's
// sources (render_ocl::source::query_source), whose traversal, sampling and normal functions it
// calls; built as a program of its own. Every loop is bounded as in the reference. Deviations: the
// count is a kernel argument; `probe_dir`'s tuple is a float4 (w: non-zero components).
#pragma OPENCL FP_CONTRACT OFF

// The cell of chunk-local point `l` (clamped into the chunk).
uint3 cell_of(__constant FrameUniform* f, float3 l) {
    float nf = (float)f->chunk_size;
    uint3 c = (uint3)(f32_to_u32(floor(clamp_f32(l.x, 0.0f, nf))),
                      f32_to_u32(floor(clamp_f32(l.y, 0.0f, nf))),
                      f32_to_u32(floor(clamp_f32(l.z, 0.0f, nf))));
    return min(c, (uint3)(f->chunk_size - 1u));
}

// The record of the chunk holding frame-relative `p`, or NO_CHUNK outside the world box.
uint point_record(__constant FrameUniform* f, const SceneView* view, float3 p) {
    float nf = (float)f->chunk_size;
    float3 lo;
    float3 hi;
    world_box(f, &lo, &hi);
    if (p.x < lo.x || p.y < lo.y || p.z < lo.z || p.x > hi.x || p.y > hi.y || p.z > hi.z) {
        return NO_CHUNK;
    }
    int cx = clamp_i32(f32_to_i32(floor((p.x - lo.x) / nf)), 0, f->grid.z - 1);
    int cz = clamp_i32(f32_to_i32(floor((p.z - lo.z) / nf)), 0, f->grid.w - 1);
    return view->grid[(uint)(cz * f->grid.z + cx)];
}

// Whether the field is solid at `p` (air outside the world and in missing or air chunks).
bool point_solid_in(__constant FrameUniform* f, const SceneView* view, uint r, float3 p);

bool point_solid(__constant FrameUniform* f, const SceneView* view, float3 p) {
    return point_solid_in(f, view, point_record(f, view, p), p);
}

// `point_solid` with `p`'s record `r` already known.
bool point_solid_in(__constant FrameUniform* f, const SceneView* view, uint r, float3 p) {
    if (r == NO_CHUNK) {
        return false;
    }
    ChunkRecord rec = view->records[r];
    if (rec.kind == CHUNK_SOLID) {
        return true;
    }
    if (rec.kind != CHUNK_DENSE) {
        return false;
    }
    uint n = f->chunk_size;
    float3 local_p = p - chunk_base(f, &rec);
#ifdef FEAT_OCCUPANCY
    if (FEATURE_ON(f, FLAG_OCCUPANCY)) {
        // The cell `density_at` interpolates in; a clear bit: the side of its first corner.
        float3 q = vclamp3(local_p, (float3)(0.0f), (float3)((float)n));
        uint3 c = (uint3)(min(f32_to_u32(floor(q.x)), n - 1u), min(f32_to_u32(floor(q.y)), n - 1u),
                          min(f32_to_u32(floor(q.z)), n - 1u));
        if (!occupancy_bit(view, &rec, n, c)) {
            return inside(load_sample(view, &rec, n, FRAME_PRECISION(f), c >> 2, c) - f->iso);
        }
    }
#endif
    float d = density_at(view, &rec, n, FRAME_PRECISION(f), local_p);
    return inside(d - f->iso);
}

// Whether the stored sample at the integer point `q` is solid (reference `sample_solid`).
bool sample_solid_in(__constant FrameUniform* f, const SceneView* view, uint r, float3 q);

bool sample_solid(__constant FrameUniform* f, const SceneView* view, float3 q) {
    return sample_solid_in(f, view, point_record(f, view, q), q);
}

// `sample_solid` with `q`'s record `r` already known.
bool sample_solid_in(__constant FrameUniform* f, const SceneView* view, uint r, float3 q) {
    if (r == NO_CHUNK) {
        return false;
    }
    ChunkRecord rec = view->records[r];
    if (rec.kind == CHUNK_SOLID) {
        return true;
    }
    if (rec.kind != CHUNK_DENSE) {
        return false;
    }
    int n = (int)f->chunk_size;
    float3 l = q - chunk_base(f, &rec);
    uint x = (uint)clamp_i32(f32_to_i32(l.x), 0, n);
    uint y = (uint)clamp_i32(f32_to_i32(l.y), 0, n);
    uint z = (uint)clamp_i32(f32_to_i32(l.z), 0, n);
    // From a brick holding the vertex (reference: why).
    uint nb = (f->chunk_size + 3u) >> 2;
    uint3 b = min((uint3)(x, y, z) >> 2, (uint3)(nb - 1u));
    float v = load_sample(view, &rec, f->chunk_size, FRAME_PRECISION(f), b, (uint3)(x, y, z));
    return inside(v - f->iso);
}

// Probe direction `k` (0..27, 13 unused): xyz the unit vector, w the count of non-zero components.
float4 probe_dir(uint k) {
    int i = (int)(k % 3u) - 1;
    int j = (int)((k / 3u) % 3u) - 1;
    int l = (int)(k / 9u) - 1;
    uint m = (uint)(abs(i) + abs(j) + abs(l));
    float inv = 1.0f;
    if (m == 3u) {
        inv = QUERY_INV_SQRT3;
    } else if (m == 2u) {
        inv = QUERY_INV_SQRT2;
    }
    float3 u = (float3)((float)i, (float)j, (float)l) * inv;
    return (float4)(u, (float)m);
}

// The sphere's box of cells in chunk `rec`, widened by one cell (reference `sphere_cells`).
void sphere_cells(__constant FrameUniform* f, const ChunkRecord* rec, float3 c, float r, float3* lo,
                  float3* hi) {
    float3 l = c - chunk_base(f, rec);
    *lo = floor(l - (float3)(r)) - (float3)(1.0f);
    *hi = floor(l + (float3)(r)) + (float3)(1.0f);
}

// The dense chunk holding every point the sphere's overlap test reads, with its widened box of cells
// and its record; `ri` is NO_CHUNK where there is none (reference `sphere_chunk`).
typedef struct {
    uint ri;
    uint3 lo;
    uint3 hi;
    ChunkRecord rec;
} SphereChunk;

SphereChunk sphere_chunk(__constant FrameUniform* f, const SceneView* view, float3 c, float r) {
    SphereChunk s;
    s.ri = NO_CHUNK;
    s.lo = (uint3)(0u);
    s.hi = (uint3)(0u);
    uint ri = point_record(f, view, c);
    if (ri == NO_CHUNK) {
        return s;
    }
    ChunkRecord rec = view->records[ri];
    if (rec.kind != CHUNK_DENSE) {
        return s;
    }
    float3 lo_f;
    float3 hi_f;
    sphere_cells(f, &rec, c, r, &lo_f, &hi_f);
    float last = (float)(f->chunk_size - 1u);
    if (lo_f.x < 0.0f || lo_f.y < 0.0f || lo_f.z < 0.0f || hi_f.x > last || hi_f.y > last ||
        hi_f.z > last) {
        return s;
    }
    s.ri = ri;
    s.lo = (uint3)(f32_to_u32(lo_f.x), f32_to_u32(lo_f.y), f32_to_u32(lo_f.z));
    s.hi = (uint3)(f32_to_u32(hi_f.x), f32_to_u32(hi_f.y), f32_to_u32(hi_f.z));
    s.rec = rec;
    return s;
}

// `known` where the caller knows it (`sphere_chunk`), else `p`'s record.
uint record_or(__constant FrameUniform* f, const SceneView* view, uint known, float3 p) {
    return known != NO_CHUNK ? known : point_record(f, view, p);
}

// Whether every point `sphere_overlaps` can read lies in empty air, from the occupancy bricks alone
// (reference `sphere_in_empty_air`: why the answer is then `false`); `ri` is the sphere's
// `sphere_chunk`.
bool sphere_in_empty_air(__constant FrameUniform* f, const SceneView* view, const SphereChunk* s) {
#ifdef FEAT_OCCUPANCY
    if (!FEATURE_ON(f, FLAG_OCCUPANCY) || s->ri == NO_CHUNK) {
        return false;
    }
    ChunkRecord rec = s->rec;
    uint n = f->chunk_size;
    uint3 lo = s->lo;
    uint3 hi = s->hi;
    uint span = (2u * (uint)QUERY_MAX_RADIUS + 3u) / 4u + 2u;
    for (uint bz = 0u; bz < span; ++bz) {
        uint z = (lo.z >> 2) + bz;
        if (z > (hi.z >> 2)) {
            break;
        }
        for (uint by = 0u; by < span; ++by) {
            uint y = (lo.y >> 2) + by;
            if (y > (hi.y >> 2)) {
                break;
            }
            for (uint bx = 0u; bx < span; ++bx) {
                uint x = (lo.x >> 2) + bx;
                if (x > (hi.x >> 2)) {
                    break;
                }
                uint2 w = brick_words(view, &rec, n, (uint3)(x, y, z));
                if ((w.x | w.y) != 0u) {
                    return false;
                }
            }
        }
    }
    return !inside(load_sample(view, &rec, n, FRAME_PRECISION(f), lo >> 2, lo) - f->iso);
#else
    return false;
#endif
}

// The overlap test of a sphere of radius `r` at `c` (reference `sphere_overlaps`).
bool sphere_overlaps(__constant FrameUniform* f, const SceneView* view, float3 c, float r) {
    SphereChunk s = sphere_chunk(f, view, c, r);
    if (sphere_in_empty_air(f, view, &s)) {
        return false;
    }
    uint known = s.ri;
    if (point_solid_in(f, view, record_or(f, view, known, c), c)) {
        return true;
    }
    for (uint k = 0u; k < 27u; ++k) {
        if (k == 13u) {
            continue;
        }
        float4 pd = probe_dir(k);
        float3 u = pd.xyz;
        float3 p1 = c + u * r;
        if (point_solid_in(f, view, record_or(f, view, known, p1), p1)) {
            return true;
        }
        float3 p2 = c + u * (r * 0.5f);
        if (pd.w == 1.0f && point_solid_in(f, view, record_or(f, view, known, p2), p2)) {
            return true;
        }
    }
    float3 lo = floor(c - (float3)(r));
    float3 hi = floor(c + (float3)(r));
    float r2 = r * r;
    uint span = 2u * (uint)QUERY_MAX_RADIUS + 1u;
    for (uint z = 0u; z < span; ++z) {
        float qz = lo.z + (float)z;
        if (qz > hi.z) {
            break;
        }
        for (uint y = 0u; y < span; ++y) {
            float qy = lo.y + (float)y;
            if (qy > hi.y) {
                break;
            }
            for (uint x = 0u; x < span; ++x) {
                float qx = lo.x + (float)x;
                if (qx > hi.x) {
                    break;
                }
                float3 q = (float3)(qx, qy, qz);
                float3 e = q - c;
                if (dot3(e, e) <= r2 && sample_solid_in(f, view, record_or(f, view, known, q), q)) {
                    return true;
                }
            }
        }
    }
    return false;
}

// The centre of a sphere cast at fraction `s` of its displacement.
float3 sphere_point(float3 c0, float3 disp, float s) {
    return c0 + disp * s;
}

// The contact normal of an overlapping sphere at `c`, away from the solid (reference `contact_normal`).
float3 contact_normal(__constant FrameUniform* f, const SceneView* view, float3 c, float r,
                      float3 disp) {
    uint known = sphere_chunk(f, view, c, r).ri;
    float3 sum = (float3)(0.0f);
    for (uint k = 0u; k < 27u; ++k) {
        if (k == 13u) {
            continue;
        }
        float3 u = probe_dir(k).xyz;
        float3 p = c + u * r;
        if (point_solid_in(f, view, record_or(f, view, known, p), p)) {
            sum = sum + u;
        }
    }
    float len2 = dot3(sum, sum);
    if (len2 < 1.0e-12f) {
        float m2 = dot3(disp, disp);
        if (m2 < 1.0e-12f) {
            return (float3)(0.0f, 1.0f, 0.0f);
        }
        return -disp * (1.0f / sqrt(m2));
    }
    float3 dir = sum * (1.0f / sqrt(len2));
    float3 p = c + dir * r;
    uint ri = point_record(f, view, p);
    if (ri != NO_CHUNK) {
        ChunkRecord rec = view->records[ri];
        if (rec.kind == CHUNK_DENSE) {
            float3 l = p - chunk_base(f, &rec);
            float3 g = density_gradient(f, view, &rec, l, cell_of(f, l));
            float g2 = dot3(g, g);
            if (g2 >= 1.0e-24f) {
                return -g * (1.0f / sqrt(g2));
            }
        }
    }
    return -dir;
}

QueryOut out_at(float3 pos) {
    QueryOut res;
    res.pos = (float4)(pos, 0.0f);
    res.normal = (float4)(0.0f);
    res.t = 0.0f;
    res.hit = QUERY_MISS;
    res.steps = 0u;
    res.slot = NO_HIT;
    res.voxel = NO_HIT;
    res._pad0 = 0u;
    res._pad1 = 0u;
    res._pad2 = 0u;
    return res;
}

// A sphere cast (reference `sphere_cast`: one overlap test an iteration, the phase by `k` and `hi`).
QueryOut sphere_cast(__constant FrameUniform* f, const SceneView* view, QueryIn q) {
    float3 c0 = q.origin.xyz;
    float r = clamp_f32(q.origin.w, QUERY_MIN_RADIUS, QUERY_MAX_RADIUS);
    float3 disp = q.dir.xyz;
    QueryOut res = out_at(c0);
    float len = sqrt(dot3(disp, disp));
    float h = r * 0.5f;
    float need = fmin(ceil(len / h), (float)(QUERY_MAX_MARCH + 1u));
    uint n = min(f32_to_u32(need), QUERY_MAX_MARCH);
    bool cut = need > (float)QUERY_MAX_MARCH;
    float s_step = 0.0f;
    if (n != 0u) {
        s_step = cut ? h / len : 1.0f / (float)n;
    }
    // `lo`: the last fraction found free; `hi`: the first found overlapping (< 0: none).
    float lo = n == 0u ? 1.0f : 0.0f;
    float3 lo_pos = c0;
    float hi = -1.0f;
    bool started_inside = false;
    // `k`: the march position tested next (0: the start); `b`: bisection steps done.
    uint k = 0u;
    uint b = 0u;
    for (uint i = 0u; i < 1u + QUERY_MAX_MARCH + QUERY_BISECT_STEPS; ++i) {
        float s = 0.0f;
        if (k != 0u) {
            s = hi < 0.0f ? ((k == n && !cut) ? 1.0f : (float)k * s_step) : (lo + hi) * 0.5f;
        }
        float3 p = k == 0u ? c0 : sphere_point(c0, disp, s);
        res.steps += 1u;
        bool overlaps = sphere_overlaps(f, view, p, r);
        if (k == 0u) {
            if (overlaps) {
                started_inside = true;
                break;
            }
            if (n == 0u) {
                break;
            }
            k = 1u;
        } else if (hi < 0.0f) {
            if (overlaps) {
                hi = s;
                // Without bisection steps, or with the step within the tolerance, the contact is this
                // march position.
                if (QUERY_BISECT_STEPS == 0u || (hi - lo) * len <= QUERY_TOLERANCE) {
                    break;
                }
            } else {
                lo = s;
                lo_pos = p;
                if (k == n) {
                    break;
                }
                k += 1u;
            }
        } else {
            if (overlaps) {
                hi = s;
            } else {
                lo = s;
                lo_pos = p;
            }
            b += 1u;
            if (b == QUERY_BISECT_STEPS || (hi - lo) * len <= QUERY_TOLERANCE) {
                break;
            }
        }
    }
    if (started_inside || hi >= 0.0f) {
        float3 contact = started_inside ? c0 : sphere_point(c0, disp, hi);
        res.normal = (float4)(contact_normal(f, view, contact, r, disp), 0.0f);
    }
    if (started_inside) {
        res.hit = QUERY_STARTED_INSIDE;
    } else {
        if (hi >= 0.0f) {
            res.hit = QUERY_HIT;
        }
        res.t = lo;
        res.pos = (float4)(lo_pos, 0.0f);
    }
    return res;
}

// A first-hit or any-hit ray (reference `ray_query`).
QueryOut ray_query(__constant FrameUniform* f, const SceneView* view, QueryIn q) {
    Ray ray;
    ray.o = q.origin.xyz;
    ray.d = q.dir.xyz;
    uint steps = 0u;
    Hit h;
    bool found = trace_world(f, view, &ray, 0.0f, q.dir.w, q.kind == QUERY_RAY_ANY, &steps, &h);
    QueryOut res = out_at((float3)(0.0f));
    res.t = MISS_DISTANCE;
    if (found) {
        uint n = f->chunk_size;
        res.pos = (float4)(ray.o + ray.d * h.t, 0.0f);
        res.normal = (float4)(surface_normal(f, view, &h, ray.d), 0.0f);
        res.t = h.t;
        res.hit = QUERY_HIT;
        res.slot = h.slot;
        res.voxel = h.cell.x + n * (h.cell.y + n * h.cell.z);
    }
    res.steps = steps;
    return res;
}

// Deviation: the kernel of a batch of sphere casts alone (`QueryKinds`) has no ray path.
QueryOut query_one(__constant FrameUniform* f, const SceneView* view, QueryIn q) {
#ifdef QUERY_SPHERES_ONLY
    return sphere_cast(f, view, q);
#else
    if (q.kind == QUERY_SPHERE) {
        return sphere_cast(f, view, q);
    }
    return ray_query(f, view, q);
#endif
}

__kernel void query(__constant FrameUniform* frame, __global const ChunkRecord* records,
                    __global const uint* grid, __global const uint* occupancy,
                    PAGE_PARAMS,
                    __global const QueryIn* queries, __global QueryOut* results, uint count) {
    uint i = (uint)get_global_id(0);
    if (i >= count) {
        return;
    }
    SceneView view;
    view.records = records;
    view.grid = grid;
    view.occupancy = occupancy;
    COPY_PAGES(view);
    results[i] = query_one(frame, &view, queries[i]);
}
