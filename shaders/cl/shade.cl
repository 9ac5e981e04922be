// Shading: gradient normals, height ramp, triplanar + bump, Phong with shadow rays, water, sky, haze.
//
// Twin of crates/terrain-core/src/reference/shade.rs. `sin`/`cos`/`exp` are the device's (a few ULP
// from Rust's libm), which is why colours are compared with a tolerance and ids exactly. Features a
// variant leaves out are compiled out (`#ifdef FEAT_*`, config.h).
#pragma OPENCL FP_CONTRACT OFF

// Gradient of the interpolated density at p in cell `cell` by central differences (6 trilinear
// fetches), each divided by the length of its interval; an end that would fall in an empty
// neighbouring brick is clamped into the cell's brick (reference: why).
float3 density_gradient(__constant FrameUniform* f, const SceneView* view, const ChunkRecord* rec,
                        float3 p, uint3 cell) {
    float h = f->normal_eps;
    uint n = f->chunk_size;
    uint pr = FRAME_PRECISION(f);
    float nf = (float)n;
    float3 q = vclamp3(p, (float3)(0.0f), (float3)(nf));
    uint3 b = cell >> 2;
    float3 g = (float3)(0.0f);
    for (uint a = 0u; a < 3u; ++a) {
        float hi = fmin(get3(q, a) + h, nf);
        float lo = fmax(get3(q, a) - h, 0.0f);
        uint ba = getu3(b, a);
        uint3 bh = setu3(b, a, min(f32_to_u32(floor(hi)), n - 1u) >> 2);
        if (getu3(bh, a) != ba && brick_empty(view, rec, n, bh)) {
            hi = fmin(hi, (float)(4u * ba + 4u));
            bh = b;
        }
        uint3 bl = setu3(b, a, min(f32_to_u32(floor(lo)), n - 1u) >> 2);
        if (getu3(bl, a) != ba && brick_empty(view, rec, n, bl)) {
            lo = fmax(lo, (float)(4u * ba));
            bl = b;
        }
        float d = density_in_brick(view, rec, n, pr, set3(q, a, hi), bh) -
                  density_in_brick(view, rec, n, pr, set3(q, a, lo), bl);
        g = set3(g, a, d / (hi - lo));
    }
    return g;
}

// Outward surface normal at a hit: −∇/|∇| (density grows into the solid); cube mode: face normal.
float3 surface_normal(__constant FrameUniform* f, const SceneView* view, const Hit* hit, float3 d) {
    bool face = hit->cut;
#ifdef FEAT_CUBE
    face = face || FEATURE_ON(f, FLAG_CUBE);
#endif
    if (face) {
        float3 n = (float3)(0.0f);
        uint a = hit->face_axis;
        if (a == 0u) {
            n.x = d.x > 0.0f ? -1.0f : 1.0f;
        } else if (a == 1u) {
            n.y = d.y > 0.0f ? -1.0f : 1.0f;
        } else {
            n.z = d.z > 0.0f ? -1.0f : 1.0f;
        }
        return n;
    }
    ChunkRecord rec = view->records[hit->rec];
    float3 g = density_gradient(f, view, &rec, hit->local_pos, hit->cell);
    float len2 = dot3(g, g);
    if (len2 < 1.0e-24f) {
        return -d;
    }
    return -g * (1.0f / sqrt(len2));
}

float3 ramp_stop(uint i) {
    if (i == 0u) {
        return (float3)(RAMP0_R, RAMP0_G, RAMP0_B);
    } else if (i == 1u) {
        return (float3)(RAMP1_R, RAMP1_G, RAMP1_B);
    } else if (i == 2u) {
        return (float3)(RAMP2_R, RAMP2_G, RAMP2_B);
    } else if (i == 3u) {
        return (float3)(RAMP3_R, RAMP3_G, RAMP3_B);
    }
    return (float3)(RAMP4_R, RAMP4_G, RAMP4_B);
}

// Piecewise-linear height ramp at normalised height h (stops at 0, 1/4, 1/2, 3/4, 1).
float3 height_color(float h) {
    float x = clamp_f32(h, 0.0f, 1.0f) * 4.0f;
    uint i = min(f32_to_u32(floor(x)), 3u);
    float t = x - (float)i;
    float3 a = ramp_stop(i);
    return a + (ramp_stop(i + 1u) - a) * t;
}

// Triplanar weights of thesis Alg. 9: max((|n| − 0.2)·7, 0), normalised.
float3 triplanar_weights(float3 n) {
    float3 w = vmax3((fabs(n) - (float3)(0.2f)) * 7.0f, (float3)(0.0f));
    return w * (1.0f / (w.x + w.y + w.z));
}

float bump_value(int a, int b, uint plane) {
    // 0x1.0p-24f is the f32 `1.0 / 16_777_216.0`.
    return (float)(hash3(a, b, (int)plane, 0xB0Bu) >> 8) * 0x1.0p-24f;
}

// Value noise on the integer lattice (iu, iv) with fraction (fu, fv): its gradient (du, dv).
float2 bump_gradient(int iu, int iv, float fu, float fv, uint plane) {
    float a = bump_value(iu, iv, plane);
    float b = bump_value(iu + 1, iv, plane);
    float c = bump_value(iu, iv + 1, plane);
    float d = bump_value(iu + 1, iv + 1, plane);
    float su = fu * fu * (3.0f - 2.0f * fu);
    float sv = fv * fv * (3.0f - 2.0f * fv);
    float du = 6.0f * fu * (1.0f - fu);
    float dv = 6.0f * fv * (1.0f - fv);
    float k = a - b - c + d;
    return (float2)(du * ((b - a) + k * sv), dv * ((c - a) + k * su));
}

// Bump-mapped normal: each planar projection's noise gradient tilts the normal, weighted by w.
float3 bump_normal(__constant FrameUniform* f, const ChunkRecord* rec, float3 local_pos, float3 n,
                   float3 w) {
    // Two lattice cells per voxel; the integer part includes the chunk origin (exact).
    float3 q = local_pos * 2.0f;
    float3 fl = floor(q);
    float3 fr = q - fl;
    int ix = f32_to_i32(fl.x) + rec->origin_x * 2;
    int iy = f32_to_i32(fl.y);
    int iz = f32_to_i32(fl.z) + rec->origin_z * 2;
    float2 g0 = bump_gradient(iy, iz, fr.y, fr.z, 0u);
    float2 g1 = bump_gradient(ix, iz, fr.x, fr.z, 1u);
    float2 g2 = bump_gradient(ix, iy, fr.x, fr.y, 2u);
    float3 t = (float3)(0.0f, g0.x, g0.y) * w.x + (float3)(g1.x, 0.0f, g1.y) * w.y +
               (float3)(g2.x, g2.y, 0.0f) * w.z;
    return normalize3(n - t * f->bump_strength);
}

// The sun's colour (glow, disc and the haze's forward scattering).
#define SUN_COLOR ((float3)(1.0f, 0.9f, 0.7f))

// Haze colour in direction `d`: the horizon colour brightened towards the sun (g^8).
float3 haze_color(__constant FrameUniform* f, float3 d) {
    float g = fmax(dot3(d, v3(f->sun_dir)), 0.0f);
    float g2 = g * g;
    float g4 = g2 * g2;
    return v3(f->sky_horizon) + SUN_COLOR * (0.25f * (g4 * g4));
}

// Sky colour for a miss: haze at the horizon rising to the zenith colour, sun glow and disc.
float3 sky_color(__constant FrameUniform* f, float3 d) {
    float up = 1.0f - clamp_f32(d.y, 0.0f, 1.0f);
    float rise = 1.0f - up * up;
    float3 haze = haze_color(f, d);
    float3 base = haze + (v3(f->sky_zenith) - haze) * rise;
    float c = fmax(dot3(d, v3(f->sun_dir)), 0.0f);
    float g = c;
    for (uint i = 0u; i < 8u; ++i) {
        g *= g; // g^256
    }
    float rim = 1.0f - f->sun_cos_radius;
    float disc = 0.0f;
    if (rim > 0.0f) {
        disc = clamp_f32((c - f->sun_cos_radius) * (4.0f / rim), 0.0f, 1.0f);
    }
    return base + SUN_COLOR * g + (float3)(4.0f, 3.6f, 3.0f) * disc;
}

// x^16 by squaring.
float pow16(float x) {
    float x2 = x * x;
    float x4 = x2 * x2;
    float x8 = x4 * x4;
    return x8 * x8;
}

float3 reflect3(float3 d, float3 n) {
    return d - n * (2.0f * dot3(d, n));
}

// Steps and rays of one pixel's secondary rays (reference `RayCounts`): "shadow" counts every
// any-hit ray (sun shadows and AO), "reflect" the reflected ray.
typedef struct RayCounts {
    uint shadow_steps;
    uint reflect_steps;
    uint shadow_rays;
    uint reflect_rays;
} RayCounts;

// A point of the unit disc, uniform in area: radius sqrt(u1), angle 2 pi u2.
float2 turn_cos_sin(float t);

float2 disc_point(float2 u) {
    float r = sqrt(u.x);
    float2 cs = turn_cos_sin(u.y);
    return (float2)(r * cs.x, r * cs.y);
}

// e^x for x in [-80, 0] (reference `exp_down`): the power of two of the integer part of x log2 e
// times a Taylor polynomial in the fraction (contraction is off: every product is rounded; the
// built-in exp need not be the CPU's).
float exp_down(float x) {
    float y = clamp_f32(x, -80.0f, 0.0f) * 1.442695f;
    float n = floor(y);
    float fr = y - n;
    float p = 1.3215487e-6f;
    p = 1.5252734e-5f + p * fr;
    p = 1.540353e-4f + p * fr;
    p = 1.3333558e-3f + p * fr;
    p = 9.618129e-3f + p * fr;
    p = 5.550411e-2f + p * fr;
    p = 0.2402265f + p * fr;
    p = 0.6931472f + p * fr;
    p = 1.0f + p * fr;
    return p * as_float((uint)((int)n + 127) << 23);
}

// (cos 2 pi t, sin 2 pi t) for t in [0, 1) (reference `turn_cos_sin`): the quadrant, then Taylor
// polynomials in x = pi/2 f (contraction is off in these sources: every product is rounded).
float2 turn_cos_sin(float t) {
    float t4 = 4.0f * t;
    uint q = min((uint)floor(t4), 3u);
    float f = t4 - (float)q;
    float x = f * 1.5707964f;
    float x2 = x * x;
    float ps = -2.5052108e-8f;
    ps = 2.7557319e-6f + ps * x2;
    ps = -1.984127e-4f + ps * x2;
    ps = 8.333334e-3f + ps * x2;
    ps = -1.6666667e-1f + ps * x2;
    float sn = x + (x * x2) * ps;
    float pc = 2.0876756e-9f;
    pc = -2.755732e-7f + pc * x2;
    pc = 2.4801588e-5f + pc * x2;
    pc = -1.3888889e-3f + pc * x2;
    pc = 4.1666668e-2f + pc * x2;
    pc = -0.5f + pc * x2;
    float cs = 1.0f + x2 * pc;
    if (q == 0u) {
        return (float2)(cs, sn);
    }
    if (q == 1u) {
        return (float2)(-sn, cs);
    }
    if (q == 2u) {
        return (float2)(-cs, -sn);
    }
    return (float2)(sn, -cs);
}

// Two unit vectors making an orthonormal basis with unit `n` (Duff et al. 2017).
void basis(float3 n, float3* t, float3* b) {
    float s = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (s + n.z);
    float bb = n.x * n.y * a;
    *t = (float3)(1.0f + s * n.x * n.x * a, s * bb, -s * n.x);
    *b = (float3)(bb, s + n.y * n.y * a, -n.y);
}

#ifdef FEAT_AO
// A cosine-weighted direction of the hemisphere around `n` (the disc point lifted).
float3 cosine_direction(float3 n, float2 u) {
    float2 xy = disc_point(u);
    float z = sqrt(fmax(1.0f - u.x, 0.0f));
    float3 t;
    float3 b;
    basis(n, &t, &b);
    return t * xy.x + b * xy.y + n * z;
}

// AO ray `k` from `p` around the geometric normal `n` (reference `ao_ray`).
Ray ao_ray(float3 p, float3 n, uint seed, uint k) {
    Ray r;
    r.o = p;
    r.d = cosine_direction(n, sample2(seed, k));
    return r;
}

// The fraction of the ambient light that reaches a point `occluded` of whose `rays` AO rays hit
// something (reference `ao_factor`).
float ao_factor(__constant FrameUniform* f, uint occluded, uint rays) {
    if (rays == 0u) {
        return 1.0f;
    }
    return 1.0f - f->ao_strength * ((float)occluded / (float)rays);
}
#endif

#ifdef FEAT_SOFT_SHADOWS
// Direction towards a point of the sun's disc for sample `k` (reference `sun_sample`).
float3 sun_sample(__constant FrameUniform* f, uint seed, uint k) {
    float3 l = v3(f->sun_dir);
    float2 xy = disc_point(sample2(seed, k));
    float3 t;
    float3 b;
    basis(l, &t, &b);
    return normalize3(l + (t * xy.x + b * xy.y) * f->sun_tan_radius);
}
#endif

// Colour of a terrain hit seen along `ray`: ramp/triplanar colour, bump, Phong, shadow ray (soft:
// towards a point of the sun's disc), AO for a primary hit, the lamp at the camera.
float3 shade_hit(__constant FrameUniform* f, const SceneView* view, const Ray* ray, const Hit* hit,
                 uint seed, bool primary, RayCounts* counts) {
    ChunkRecord rec = view->records[hit->rec];
    float3 ng = surface_normal(f, view, hit, ray->d);
    float3 n = ng;
    float3 base = height_color(hit->local_pos.y / (float)f->chunk_size);
    float3 color = base;
#ifdef FEAT_TRIPLANAR
    if (FEATURE_ON(f, FLAG_TRIPLANAR)) {
        float3 w = triplanar_weights(n);
#ifdef FEAT_BUMP
        if (FEATURE_ON(f, FLAG_BUMP)) {
            n = bump_normal(f, &rec, hit->local_pos, n, w);
        }
#endif
        float3 rock = (float3)(ROCK_R, ROCK_G, ROCK_B);
        color = rock * w.x + base * w.y + rock * w.z;
    }
#endif
#ifdef FEAT_PHONG
    if (FEATURE_ON(f, FLAG_PHONG)) {
        float3 ph = ray->o + ray->d * hit->t;
        float3 l = v3(f->sun_dir);
#if defined(FEAT_SOFT_SHADOWS) && defined(FEAT_SHADOWS)
        if (FEATURE_ON(f, FLAG_SOFT_SHADOWS) && FEATURE_ON(f, FLAG_SHADOWS)) {
            l = sun_sample(f, seed, MAX_AO_RAYS + (primary ? 0u : 1u));
        }
#endif
        float ndl = fmax(dot3(n, l), 0.0f);
        float lit = 1.0f;
        float ambient = f->ambient;
#if defined(FEAT_SHADOWS) || defined(FEAT_AO)
        // The shadow ray (0) and the AO rays (1..=ao) through one traversal call site (reference
        // `shade_hit`): one inlined copy of the walk for every any-hit ray.
        bool shadow = false;
#ifdef FEAT_SHADOWS
        shadow = FEATURE_ON(f, FLAG_SHADOWS) && ndl > 0.0f;
#endif
        bool ao = false;
        uint ao_rays = 0u;
#ifdef FEAT_AO
        ao = FEATURE_ON(f, FLAG_AO) && primary;
        ao_rays = ao ? min(f->ao_rays, MAX_AO_RAYS) : 0u;
#endif
        uint occluded = 0u;
        for (uint j = 0u; j < 1u + ao_rays; ++j) {
            if (j == 0u && !shadow) {
                continue;
            }
            // Any-hit: the first crossing cell decides, its root is not refined. Secondary rays
            // count their own steps (each ray its own max_steps budget).
            Ray r;
            r.o = ph + n * 0.05f;
            r.d = l;
            float t_max = BIG;
#ifdef FEAT_AO
            if (j != 0u) {
                r = ao_ray(ph + ng * 0.05f, ng, seed, j - 1u);
                t_max = f->ao_length;
            }
#endif
            uint steps = 0u;
            Hit sh;
            bool found = trace_world(f, view, &r, 0.0f, t_max, true, &steps, &sh);
            if (j == 0u) {
                if (found) {
                    lit = 0.0f;
                }
            } else if (found) {
                occluded += 1u;
            }
            counts->shadow_rays += 1u;
            counts->shadow_steps += steps;
        }
#ifdef FEAT_AO
        if (ao) {
            ambient *= ao_factor(f, occluded, ao_rays);
        }
#endif
#endif
        float lamp = 0.0f;
#ifdef FEAT_LAMP
        if (FEATURE_ON(f, FLAG_LAMP)) {
            // Unshadowed, falling to half at `lamp_range`.
            float3 to = v3(f->cam_pos) - ph;
            float d2 = fmax(dot3(to, to), 1.0e-12f);
            float ndl_lamp = fmax(dot3(n, to) * (1.0f / sqrt(d2)), 0.0f);
            float q = d2 * (1.0f / (f->lamp_range * f->lamp_range));
            lamp = ndl_lamp * (f->lamp / (1.0f + q));
        }
#endif
        float3 r = reflect3(-l, n);
        float spec = pow16(fmax(dot3(r, -ray->d), 0.0f));
        return color * (ambient + f->diffuse * ndl * lit + lamp) + (float3)(f->specular * spec * lit);
    }
#endif
    return color;
}

// Slope (dh/dx, dh/dz) of the wave height field (three travelling sines, periods dividing 1024).
float2 wave_slope(__constant FrameUniform* f, float x, float z) {
    // 0x1.921fb6p-8f is the f32 `TAU / 1024.0`.
    const float K = 0x1.921fb6p-8f;
    const float kxs[3] = {40.0f, -23.0f, 61.0f};
    const float kzs[3] = {12.0f, 37.0f, -17.0f};
    const float ws[3] = {1.3f, 1.7f, 2.3f};
    float sx = 0.0f;
    float sz = 0.0f;
    for (uint i = 0u; i < 3u; ++i) {
        float kx = kxs[i];
        float kz = kzs[i];
        // The phase in turns, its fraction to turn_cos_sin (reference `wave_slope`).
        float a = (kx * x + kz * z) * (1.0f / 1024.0f) + (ws[i] * f->time) * 0.15915494f;
        float c = turn_cos_sin(a - floor(a)).x * f->wave_amplitude;
        sx += c * K * kx;
        sz += c * K * kz;
    }
    return (float2)(sx, sz);
}

#ifdef FEAT_WATER
// Where a primary ray looks at the water surface (reference `WaterSurface`; `on` false: it does not).
typedef struct WaterSurface {
    bool on;
    float tw;
    float3 nw;
    Ray reflected;
} WaterSurface;

// The water surface `ray` looks at in front of the terrain at `seen_t` (reference `water_surface`).
WaterSurface water_surface(__constant FrameUniform* f, const Ray* ray, float seen_t) {
    WaterSurface s;
    s.on = false;
    float wl = f->water_level + (float)(-f->frame_origin.y);
    if (!(ray->o.y > wl && ray->d.y < -DIR_EPS)) {
        return s;
    }
    float tw = (wl - ray->o.y) / ray->d.y;
    float3 pw = ray->o + ray->d * tw;
    float3 lo;
    float3 hi;
    world_box(f, &lo, &hi);
    // The lake is bounded by the world's box: no water plane beyond its edges.
    bool inside_box = pw.x >= lo.x && pw.x <= hi.x && pw.z >= lo.z && pw.z <= hi.z;
    if (!(tw < seen_t && inside_box)) {
        return s;
    }
    float ox = (float)(f->frame_origin.x & 1023);
    float oz = (float)(f->frame_origin.z & 1023);
    float2 sl = wave_slope(f, pw.x + ox, pw.z + oz);
    // Waves flatten with distance so that they do not alias into moire far away.
    float k = 1.0f / (1.0f + tw * (1.0f / 128.0f));
    float3 nw = normalize3((float3)(-sl.x * k, 1.0f, -sl.y * k));
    float3 rd = reflect3(ray->d, nw);
    rd = (float3)(rd.x, fabs(rd.y), rd.z);
    s.on = true;
    s.tw = tw;
    s.nw = nw;
    s.reflected.o = pw + (float3)(0.0f, 0.01f, 0.0f);
    s.reflected.d = rd;
    return s;
}
#endif

// The first-hit rays of a pixel (reference `FirstHits`): how many were traced (1, or 2 with the
// reflected ray), the primary hit and steps, the water surface it looks at, and the reflected ray's
// hit.
typedef struct FirstHits {
    uint passes;
    bool has_hit;
    Hit hit;
    uint steps;
#ifdef FEAT_WATER
    WaterSurface surface;
#endif
    bool has_reflected;
    Hit reflected;
} FirstHits;

// The primary ray, then (looking at water with reflections) the reflected ray, through one
// traversal call site (reference `first_hits`: a loop of one or two passes).
FirstHits first_hits(__constant FrameUniform* f, const SceneView* view, const Ray* ray,
                     RayCounts* counts) {
    FirstHits out;
    out.passes = 1u;
    out.has_hit = false;
    out.steps = 0u;
    out.has_reflected = false;
#ifdef FEAT_WATER
    out.surface.on = false;
#endif
    // `out.passes` is 1 or 2.
    for (uint trip = 0u; trip < out.passes; ++trip) {
        Ray r = *ray;
#ifdef FEAT_WATER
        if (trip != 0u) {
            r = out.surface.reflected;
        }
#endif
        uint steps = 0u;
        Hit h;
        bool found = trace_world(f, view, &r, 0.0f, BIG, false, &steps, &h);
        if (trip == 0u) {
            out.has_hit = found;
            out.hit = h;
            out.steps = steps;
#ifdef FEAT_WATER
            if (FEATURE_ON(f, FLAG_WATER)) {
                out.surface = water_surface(f, ray, found ? h.t : BIG);
            }
#ifdef FEAT_REFLECTIONS
            if (out.surface.on && FEATURE_ON(f, FLAG_REFLECTIONS)) {
                out.passes = 2u;
            }
#endif
#endif
        } else {
            out.has_reflected = found;
            out.reflected = h;
            counts->reflect_rays += 1u;
            counts->reflect_steps += steps;
        }
    }
    return out;
}

// Final colour of a primary ray, with water and haze, from its `first_hits`. The primary hit and
// the reflected ray's go through one `shade_hit` call site (reference `shade_primary`: a loop of one
// or two layers).
float3 shade_primary(__constant FrameUniform* f, const SceneView* view, const Ray* ray,
                     const FirstHits* fh, uint seed, RayCounts* counts) {
    bool has_hit = fh->has_hit;
    const Hit* hit = &fh->hit;
    float seen_t = has_hit ? hit->t : BIG;
    float3 color = sky_color(f, ray->d);
#ifdef FEAT_WATER
    bool water = FEATURE_ON(f, FLAG_WATER);
    float wl = f->water_level + (float)(-f->frame_origin.y);
    float3 wc = v3(f->water_color);
    WaterSurface surface = fh->surface;
    float3 refl = (float3)(0.0f);
    if (surface.on) {
        refl = sky_color(f, surface.reflected.d);
    }
#endif
    // One layer a traced first-hit ray: the primary hit, then the reflected one.
    for (uint layer = 0u; layer < fh->passes; ++layer) {
        bool found = has_hit;
        const Ray* r = ray;
        const Hit* h = hit;
#ifdef FEAT_WATER
        if (layer != 0u) {
            found = fh->has_reflected;
            r = &surface.reflected;
            h = &fh->reflected;
        }
#endif
        if (found) {
            float3 c = shade_hit(f, view, r, h, seed, layer == 0u, counts);
            if (layer == 0u) {
                color = c;
            }
#ifdef FEAT_WATER
            if (layer != 0u) {
                refl = c;
            }
#endif
        }
    }
#ifdef FEAT_WATER
    if (surface.on) {
        // Looking at the water surface: tinted terrain below, reflection above.
        float tw = surface.tw;
        float3 nw = surface.nw;
        float depth = has_hit ? hit->t - tw : BIG;
        float a = exp_down(fmax(-depth * (1.0f / f->water_extinction), -80.0f));
        float3 under = wc + (color - wc) * a;
        float c = 1.0f - clamp_f32(-dot3(ray->d, nw), 0.0f, 1.0f);
        float c2 = c * c;
        float fresnel = 0.02f + 0.98f * c2 * c2 * c;
        color = under + (refl - under) * fresnel;
        seen_t = tw;
    } else if (water && ray->o.y <= wl) {
        // Camera under water: everything is seen through water.
        float a = exp_down(fmax(-seen_t * (1.0f / f->water_extinction), -80.0f));
        color = wc + (color - wc) * a;
    }
#endif
    if (seen_t < BIG) {
        float h = fmin(seen_t * (1.0f / f->fog_distance), 1.0f);
        color = color + (haze_color(f, ray->d) - color) * (h * h);
    }
    return color;
}

// RGBA8 packing as WGSL's pack4x8unorm: floor(0.5 + 255·clamp(c, 0, 1)), alpha 255.
uint pack_channel(float x) {
    return f32_to_u32(floor(0.5f + 255.0f * clamp_f32(x, 0.0f, 1.0f)));
}

uint pack_rgba8(float3 c) {
    return pack_channel(c.x) | (pack_channel(c.y) << 8) | (pack_channel(c.z) << 16) | (255u << 24);
}
