// Batched queries: one invocation per QueryIn (first-hit ray, any-hit ray, sphere cast) writes one QueryOut.
//
// Twin of crates/terrain-core/src/reference/query.rs (read its module doc for the overlap test, the
// march and the tolerance). Composed after the render stages and render.wgsl (whose bindings 0-15 it
// reads; `pixels` is not used by this entry point); bindings 17-19 are this kernel's
// (`render_wgpu::shaders::BINDING_QUERIES` ...). Every loop is bounded: the probe loops by 27 and
// 2 * QUERY_MAX_RADIUS + 1, the march by QUERY_MAX_MARCH, the bisection by QUERY_BISECT_STEPS, rays
// as the renderer's. Deviations: the count comes from `QueryParams`; tuples are vec4 (`probe_dir`).
// Products that feed a sum go through `exact`/`exact3` (sample.wgsl: FMA contraction).

@group(0) @binding(17) var<storage, read> queries: array<QueryIn>;
@group(0) @binding(18) var<storage, read_write> results: array<QueryOut>;
@group(0) @binding(19) var<uniform> query_params: QueryParams;

// The record of the chunk holding frame-relative `p`, or NO_CHUNK outside the world box.
fn point_record(p: vec3<f32>) -> u32 {
    let nf = f32(frame.chunk_size);
    let wb = world_box();
    let lo = wb.lo;
    let hi = wb.hi;
    if (p.x < lo.x || p.y < lo.y || p.z < lo.z || p.x > hi.x || p.y > hi.y || p.z > hi.z) {
        return NO_CHUNK;
    }
    let cx = clamp(i32(floor(div_rn(p.x - lo.x, nf))), 0i, frame.grid.z - 1i);
    let cz = clamp(i32(floor(div_rn(p.z - lo.z, nf))), 0i, frame.grid.w - 1i);
    return grid[u32(cz * frame.grid.z + cx)]; // fma-safe: integer
}

// Whether the field is solid at `p` (air outside the world and in missing or air chunks).
fn point_solid(p: vec3<f32>) -> bool {
    return point_solid_in(point_record(p), p);
}

// `point_solid` with `p`'s record `r` already known.
fn point_solid_in(r: u32, p: vec3<f32>) -> bool {
    if (r == NO_CHUNK) {
        return false;
    }
    let rec = records[r];
    if (rec.kind == CHUNK_SOLID) {
        return true;
    }
    if (rec.kind != CHUNK_DENSE) {
        return false;
    }
    let n = frame.chunk_size;
    let local = p - chunk_base(rec);
#ifdef FEAT_OCCUPANCY
    if ((frame.flags & FLAG_OCCUPANCY) != 0u) {
        // The cell `density_at` interpolates in; a clear bit: the side of its first corner.
        let q = min(max(local, vec3<f32>(0.0f)), vec3<f32>(f32(n)));
        let c = vec3<u32>(min(u32(floor(q.x)), n - 1u), min(u32(floor(q.y)), n - 1u), min(u32(floor(q.z)), n - 1u));
        if (!occupancy_bit(rec, n, c)) {
            return inside(load_sample(rec, n, frame.precision_, c >> vec3<u32>(2u), c) - frame.iso);
        }
    }
#endif
    return inside(density_at(rec, n, frame.precision_, local) - frame.iso);
}

// Whether the stored sample at the integer point `q` is solid (reference `sample_solid`).
fn sample_solid(q: vec3<f32>) -> bool {
    return sample_solid_in(point_record(q), q);
}

// `sample_solid` with `q`'s record `r` already known.
fn sample_solid_in(r: u32, q: vec3<f32>) -> bool {
    if (r == NO_CHUNK) {
        return false;
    }
    let rec = records[r];
    if (rec.kind == CHUNK_SOLID) {
        return true;
    }
    if (rec.kind != CHUNK_DENSE) {
        return false;
    }
    let n = i32(frame.chunk_size);
    let l = q - chunk_base(rec);
    let x = u32(clamp(i32(l.x), 0i, n));
    let y = u32(clamp(i32(l.y), 0i, n));
    let z = u32(clamp(i32(l.z), 0i, n));
    // From a brick holding the vertex (reference: why).
    let nb = (frame.chunk_size + 3u) >> 2u;
    let b = min(vec3<u32>(x, y, z) >> vec3<u32>(2u), vec3<u32>(nb - 1u));
    let v = load_sample(rec, frame.chunk_size, frame.precision_, b, vec3<u32>(x, y, z));
    return inside(v - frame.iso);
}

// Probe direction `k` (0..27, 13 unused): xyz the unit vector, w the count of non-zero components.
fn probe_dir(k: u32) -> vec4<f32> {
    let i = i32(k % 3u) - 1i;
    let j = i32((k / 3u) % 3u) - 1i;
    let l = i32(k / 9u) - 1i;
    let m = u32(abs(i) + abs(j) + abs(l));
    var inv = 1.0f;
    if (m == 3u) {
        inv = QUERY_INV_SQRT3;
    } else if (m == 2u) {
        inv = QUERY_INV_SQRT2;
    }
    return vec4<f32>(vec3<f32>(f32(i), f32(j), f32(l)) * inv, f32(m));
}

// The sphere's box of cells in chunk `rec`, widened by one cell (reference `sphere_cells`): lo, hi.
struct CellBox {
    lo: vec3<f32>,
    hi: vec3<f32>,
}

fn sphere_cells(rec: ChunkRecord, c: vec3<f32>, r: f32) -> CellBox {
    let l = c - chunk_base(rec);
    return CellBox(floor(l - vec3<f32>(r)) - vec3<f32>(1.0f), floor(l + vec3<f32>(r)) + vec3<f32>(1.0f));
}

// The dense chunk holding every point the sphere's overlap test reads, with its widened box of cells
// and its record; `ri` is NO_CHUNK where there is none (reference `sphere_chunk`).
struct SphereChunk {
    ri: u32,
    lo: vec3<u32>,
    hi: vec3<u32>,
    rec: ChunkRecord,
}

fn sphere_chunk(c: vec3<f32>, r: f32) -> SphereChunk {
    var s: SphereChunk;
    s.ri = NO_CHUNK;
    let ri = point_record(c);
    if (ri == NO_CHUNK) {
        return s;
    }
    let rec = records[ri];
    if (rec.kind != CHUNK_DENSE) {
        return s;
    }
    let b = sphere_cells(rec, c, r);
    let last = f32(frame.chunk_size - 1u);
    if (b.lo.x < 0.0f || b.lo.y < 0.0f || b.lo.z < 0.0f || b.hi.x > last || b.hi.y > last || b.hi.z > last) {
        return s;
    }
    s.ri = ri;
    s.lo = vec3<u32>(b.lo);
    s.hi = vec3<u32>(b.hi);
    s.rec = rec;
    return s;
}

// `known` where the caller knows it (`sphere_chunk`), else `p`'s record.
fn record_or(known: u32, p: vec3<f32>) -> u32 {
    if (known != NO_CHUNK) {
        return known;
    }
    return point_record(p);
}

// Whether every point `sphere_overlaps` can read lies in empty air, from the occupancy bricks alone
// (reference `sphere_in_empty_air`: why the answer is then `false`); `ri` is the sphere's
// `sphere_chunk`.
fn sphere_in_empty_air(s: SphereChunk) -> bool {
#ifdef FEAT_OCCUPANCY
    if ((frame.flags & FLAG_OCCUPANCY) == 0u || s.ri == NO_CHUNK) {
        return false;
    }
    let rec = s.rec;
    let n = frame.chunk_size;
    let lo = s.lo;
    let hi = s.hi;
    let span = (2u * u32(QUERY_MAX_RADIUS) + 3u) / 4u + 2u; // fma-safe: integer
    for (var bz = 0u; bz < span; bz++) {
        let z = (lo.z >> 2u) + bz;
        if (z > (hi.z >> 2u)) {
            break;
        }
        for (var by = 0u; by < span; by++) {
            let y = (lo.y >> 2u) + by;
            if (y > (hi.y >> 2u)) {
                break;
            }
            for (var bx = 0u; bx < span; bx++) {
                let x = (lo.x >> 2u) + bx;
                if (x > (hi.x >> 2u)) {
                    break;
                }
                let w = brick_words(rec, n, vec3<u32>(x, y, z));
                if ((w.x | w.y) != 0u) {
                    return false;
                }
            }
        }
    }
    return !inside(load_sample(rec, n, frame.precision_, lo >> vec3<u32>(2u), lo) - frame.iso);
#else
    return false;
#endif
}

// The overlap test of a sphere of radius `r` at `c` (reference `sphere_overlaps`).
fn sphere_overlaps(c: vec3<f32>, r: f32) -> bool {
    let s = sphere_chunk(c, r);
    if (sphere_in_empty_air(s)) {
        return false;
    }
    let known = s.ri;
    if (point_solid_in(record_or(known, c), c)) {
        return true;
    }
    for (var k = 0u; k < 27u; k++) {
        if (k == 13u) {
            continue;
        }
        let pd = probe_dir(k);
        let u = pd.xyz;
        let p1 = c + exact3(u * r);
        if (point_solid_in(record_or(known, p1), p1)) {
            return true;
        }
        let p2 = c + exact3(u * (r * 0.5f));
        if (pd.w == 1.0f && point_solid_in(record_or(known, p2), p2)) {
            return true;
        }
    }
    let lo = floor(c - vec3<f32>(r));
    let hi = floor(c + vec3<f32>(r));
    let r2 = r * r;
    let span = 2u * u32(QUERY_MAX_RADIUS) + 1u; // fma-safe: integer
    for (var z = 0u; z < span; z++) {
        let qz = lo.z + f32(z);
        if (qz > hi.z) {
            break;
        }
        for (var y = 0u; y < span; y++) {
            let qy = lo.y + f32(y);
            if (qy > hi.y) {
                break;
            }
            for (var x = 0u; x < span; x++) {
                let qx = lo.x + f32(x);
                if (qx > hi.x) {
                    break;
                }
                let q = vec3<f32>(qx, qy, qz);
                let e = q - c;
                if (dot3(e, e) <= r2 && sample_solid_in(record_or(known, q), q)) {
                    return true;
                }
            }
        }
    }
    return false;
}

// The centre of a sphere cast at fraction `s` of its displacement.
fn sphere_point(c0: vec3<f32>, disp: vec3<f32>, s: f32) -> vec3<f32> {
    return c0 + exact3(disp * s);
}

// The contact normal of an overlapping sphere at `c`, away from the solid (reference `contact_normal`).
fn contact_normal(c: vec3<f32>, r: f32, disp: vec3<f32>) -> vec3<f32> {
    let known = sphere_chunk(c, r).ri;
    var sum = vec3<f32>(0.0f);
    for (var k = 0u; k < 27u; k++) {
        if (k == 13u) {
            continue;
        }
        let u = probe_dir(k).xyz;
        let p = c + exact3(u * r);
        if (point_solid_in(record_or(known, p), p)) {
            sum = sum + u;
        }
    }
    let len2 = dot3(sum, sum);
    if (len2 < 1.0e-12f) {
        let m2 = dot3(disp, disp);
        if (m2 < 1.0e-12f) {
            return vec3<f32>(0.0f, 1.0f, 0.0f);
        }
        return -disp * div_rn(1.0f, sqrt_rn(m2));
    }
    let dir = sum * div_rn(1.0f, sqrt_rn(len2));
    let p = c + exact3(dir * r);
    let ri = point_record(p);
    if (ri != NO_CHUNK) {
        let rec = records[ri];
        if (rec.kind == CHUNK_DENSE) {
            let l = p - chunk_base(rec);
            let g = density_gradient(rec, l, cell_of(l));
            let g2 = dot3(g, g);
            if (g2 >= 1.0e-24f) {
                return -g * div_rn(1.0f, sqrt_rn(g2));
            }
        }
    }
    return -dir;
}

fn out_at(pos: vec3<f32>) -> QueryOut {
    return QueryOut(vec4<f32>(pos, 0.0f), vec4<f32>(0.0f), 0.0f, QUERY_MISS, 0u, NO_HIT, NO_HIT, 0u, 0u, 0u);
}

// A sphere cast (reference `sphere_cast`: one overlap test an iteration, the phase by `k` and `hi`).
fn sphere_cast(q: QueryIn) -> QueryOut {
    let c0 = q.origin.xyz;
    let r = clamp(q.origin.w, QUERY_MIN_RADIUS, QUERY_MAX_RADIUS);
    let disp = q.dir.xyz;
    var res = out_at(c0);
    let len = sqrt_rn(dot3(disp, disp));
    let h = r * 0.5f;
    let need = min(ceil(div_rn(len, h)), f32(QUERY_MAX_MARCH + 1u));
    let n = min(u32(need), QUERY_MAX_MARCH);
    let cut = need > f32(QUERY_MAX_MARCH);
    var s_step = 0.0f;
    if (n != 0u) {
        if (cut) {
            s_step = div_rn(h, len);
        } else {
            s_step = div_rn(1.0f, f32(n));
        }
    }
    // `lo`: the last fraction found free; `hi`: the first found overlapping (< 0: none).
    var lo = select(0.0f, 1.0f, n == 0u);
    var lo_pos = c0;
    var hi = -1.0f;
    var started_inside = false;
    // `k`: the march position tested next (0: the start); `b`: bisection steps done.
    var k = 0u;
    var b = 0u;
    for (var i = 0u; i < 1u + QUERY_MAX_MARCH + QUERY_BISECT_STEPS; i++) {
        var s = 0.0f;
        if (k != 0u) {
            if (hi < 0.0f) {
                s = f32(k) * s_step;
                if (k == n && !cut) {
                    s = 1.0f;
                }
            } else {
                s = (lo + hi) * 0.5f;
            }
        }
        var p = c0;
        if (k != 0u) {
            p = sphere_point(c0, disp, s);
        }
        res.steps += 1u;
        let overlaps = sphere_overlaps(p, r);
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
                if (QUERY_BISECT_STEPS == 0u || exact((hi - lo) * len) <= QUERY_TOLERANCE) {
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
            if (b == QUERY_BISECT_STEPS || exact((hi - lo) * len) <= QUERY_TOLERANCE) {
                break;
            }
        }
    }
    if (started_inside || hi >= 0.0f) {
        var contact = c0;
        if (!started_inside) {
            contact = sphere_point(c0, disp, hi);
        }
        res.normal = vec4<f32>(contact_normal(contact, r, disp), 0.0f);
    }
    if (started_inside) {
        res.hit = QUERY_STARTED_INSIDE;
    } else {
        if (hi >= 0.0f) {
            res.hit = QUERY_HIT;
        }
        res.t = lo;
        res.pos = vec4<f32>(lo_pos, 0.0f);
    }
    return res;
}

// A first-hit or any-hit ray (reference `ray_query`).
fn ray_query(q: QueryIn) -> QueryOut {
    let ray = Ray(q.origin.xyz, q.dir.xyz);
    var steps = 0u;
    let h = trace_world(ray, 0.0f, q.dir.w, q.kind == QUERY_RAY_ANY, &steps);
    var res = out_at(vec3<f32>(0.0f));
    res.t = MISS_DISTANCE;
    if (h.found) {
        let n = frame.chunk_size;
        res.pos = vec4<f32>(ray.o + exact3(ray.d * h.t), 0.0f);
        res.normal = vec4<f32>(surface_normal(h, ray.d), 0.0f);
        res.t = h.t;
        res.hit = QUERY_HIT;
        res.slot = h.slot;
        res.voxel = h.cell.x + n * (h.cell.y + n * h.cell.z); // fma-safe: integer
    }
    res.steps = steps;
    return res;
}

// Deviation: the kernel of a batch of sphere casts alone (`QueryKinds`) has no ray path.
fn query_one(q: QueryIn) -> QueryOut {
#ifdef QUERY_SPHERES_ONLY
    return sphere_cast(q);
#else
    if (q.kind == QUERY_SPHERE) {
        return sphere_cast(q);
    }
    return ray_query(q);
#endif
}

@compute @workgroup_size(QUERY_GROUP, 1, 1)
fn query(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= query_params.count) {
        return;
    }
    results[gid.x] = query_one(queries[gid.x]);
}

// The cell of chunk-local point `l` (clamped into the chunk).
fn cell_of(l: vec3<f32>) -> vec3<u32> {
    let nf = f32(frame.chunk_size);
    return min(vec3<u32>(floor(clamp(l, vec3<f32>(0.0f), vec3<f32>(nf)))), vec3<u32>(frame.chunk_size - 1u));
}
