// Shading: gradient normals, height ramp, triplanar colour and bump, Phong with shadow rays, water, sky, haze.
//
// Twin of crates/terrain-core/src/reference/shade.rs. `cos`, `exp` and `sqrt` are the only builtins
// whose results may differ from Rust by a few ULP; powers are repeated squarings as there. Deviations:
// `Option<Hit>` is `Hit.found`; tuples are vec2; the wave constant K is the module constant `WAVE_K`;
// `hash_u32`/`hash3` (raygen.wgsl) are the twins of reference/generate.rs; `Basis` is a tuple there.
// Features a specialised variant leaves out are compiled out (FEAT_*); the run-time flag checks stay.
// Products that feed a sum go through `exact`/`exact3` (sample.wgsl: FMA contraction).

// Gradient of the interpolated density at `p` in cell `cell` by central differences (6 trilinear
// fetches), each divided by the length of its interval; an end that would fall in an empty
// neighbouring brick is clamped into the cell's brick (reference: why).
fn density_gradient(rec: ChunkRecord, p: vec3<f32>, cell: vec3<u32>) -> vec3<f32> {
    let h = frame.normal_eps;
    let n = frame.chunk_size;
    let pr = frame.precision_;
    let nf = f32(n);
    let q = min(max(p, vec3<f32>(0.0f)), vec3<f32>(nf));
    let b = cell >> vec3<u32>(2u);
    var g = vec3<f32>(0.0f);
    for (var a = 0u; a < 3u; a++) {
        var hi = min(q[a] + h, nf);
        var lo = max(q[a] - h, 0.0f);
        var bh = b;
        var bl = b;
        bh[a] = min(u32(floor(hi)), n - 1u) >> 2u;
        if (bh[a] != b[a] && brick_empty(rec, n, bh)) {
            hi = min(hi, f32(4u * b[a] + 4u)); // fma-safe: integer
            bh[a] = b[a];
        }
        bl[a] = min(u32(floor(lo)), n - 1u) >> 2u;
        if (bl[a] != b[a] && brick_empty(rec, n, bl)) {
            lo = max(lo, f32(4u * b[a])); // fma-safe: integer
            bl[a] = b[a];
        }
        var ph = q;
        var pl = q;
        ph[a] = hi;
        pl[a] = lo;
        let d = density_in_brick(rec, n, pr, ph, bh) - density_in_brick(rec, n, pr, pl, bl);
        g[a] = div_rn(d, hi - lo);
    }
    return g;
}

// Outward surface normal at a hit; density grows into the solid, so it is -grad/|grad|.
fn surface_normal(hit: Hit, d: vec3<f32>) -> vec3<f32> {
    // Cube mode and the world's cut border have the face's normal, facing the ray.
    if (hit.cut) {
        var n = vec3<f32>(0.0f);
        let a = hit.face_axis;
        n[a] = select(1.0f, -1.0f, d[a] > 0.0f);
        return n;
    }
#ifdef FEAT_CUBE
    if ((frame.flags & FLAG_CUBE) != 0u) {
        var n = vec3<f32>(0.0f);
        let a = hit.face_axis;
        n[a] = select(1.0f, -1.0f, d[a] > 0.0f);
        return n;
    }
#endif
    let g = density_gradient(records[hit.rec], hit.local, hit.cell);
    let len2 = dot3(g, g);
    if (len2 < 1.0e-24f) {
        return -d;
    }
    // Rounded here: the normal feeds sums (`bump_normal`'s tilt, the shadow ray's offset).
    return exact3(-g * div_rn(1.0f, sqrt_rn(len2)));
}

// Piecewise-linear height ramp at normalised height `h` in [0, 1] (stops at 0, 1/4, 1/2, 3/4, 1).
fn height_color(h: f32) -> vec3<f32> {
    var stops = array<vec3<f32>, 5>(
        vec3<f32>(RAMP0_R, RAMP0_G, RAMP0_B),
        vec3<f32>(RAMP1_R, RAMP1_G, RAMP1_B),
        vec3<f32>(RAMP2_R, RAMP2_G, RAMP2_B),
        vec3<f32>(RAMP3_R, RAMP3_G, RAMP3_B),
        vec3<f32>(RAMP4_R, RAMP4_G, RAMP4_B),
    );
    let x = clamp(h, 0.0f, 1.0f) * 4.0f; // fma-safe: exact (a power of two >= 1, x in [0, 4])
    let i = min(u32(floor(x)), 3u);
    let t = x - f32(i);
    return stops[i] + exact3((stops[i + 1u] - stops[i]) * t);
}

#ifdef FEAT_TRIPLANAR
// Triplanar weights of thesis Alg. 9: `max((|n| - 0.2) 7, 0)`, normalised.
fn triplanar_weights(n: vec3<f32>) -> vec3<f32> {
    // Both products feed only max or other products (the weights scale colours and gradients).
    let w = max((abs(n) - vec3<f32>(0.2f)) * 7.0f, vec3<f32>(0.0f));
    return w * div_rn(1.0f, w.x + w.y + w.z);
}
#endif

#ifdef FEAT_BUMP
// The reference's closure `val`: lattice value in [0, 1). An integer below 2^24 times 2^-24: exact.
fn bump_value(a: i32, b: i32, plane: u32) -> f32 {
    return f32(hash3(a, b, i32(plane), 0xB0Bu) >> 8u) * (1.0f / 16777216.0f); // fma-safe: exact
}

// Value noise on the integer lattice `(iu, iv)` with fraction `(fu, fv)`: its gradient.
fn bump_gradient(iu: i32, iv: i32, fu: f32, fv: f32, plane: u32) -> vec2<f32> {
    let a = bump_value(iu, iv, plane);
    let b = bump_value(iu + 1i, iv, plane);
    let c = bump_value(iu, iv + 1i, plane);
    let d = bump_value(iu + 1i, iv + 1i, plane);
    // 2 * fu is exact, so 3 - 2 * fu rounds once whether fused or not; su, du only feed products.
    let su = fu * fu * (3.0f - 2.0f * fu); // fma-safe: 2 * fu is exact
    let sv = fv * fv * (3.0f - 2.0f * fv); // fma-safe: 2 * fv is exact
    let du = 6.0f * fu * (1.0f - fu);
    let dv = 6.0f * fv * (1.0f - fv);
    let k = a - b - c + d;
    return vec2<f32>(du * ((b - a) + exact(k * sv)), dv * ((c - a) + exact(k * su)));
}

// Bump-mapped normal: each planar projection's noise gradient tilts the normal, weighted by `w`.
fn bump_normal(rec: ChunkRecord, local: vec3<f32>, n: vec3<f32>, w: vec3<f32>) -> vec3<f32> {
    // Two lattice cells per voxel; the integer part includes the chunk origin (exact).
    let q = local * 2.0f; // fma-safe: exact (a power of two >= 1, local inside the chunk)
    let fl = floor(q);
    let fr = q - fl;
    let ix = i32(fl.x) + rec.origin_x * 2i; // fma-safe: integer
    let iy = i32(fl.y);
    let iz = i32(fl.z) + rec.origin_z * 2i; // fma-safe: integer
    let gyz = bump_gradient(iy, iz, fr.y, fr.z, 0u);
    let gxz = bump_gradient(ix, iz, fr.x, fr.z, 1u);
    let gxy = bump_gradient(ix, iy, fr.x, fr.y, 2u);
    let t = exact3(vec3<f32>(0.0f, gyz.x, gyz.y) * w.x) + exact3(vec3<f32>(gxz.x, 0.0f, gxz.y) * w.y) + exact3(vec3<f32>(gxy.x, gxy.y, 0.0f) * w.z);
    return normalize3(n - exact3(t * frame.bump_strength));
}
#endif

// The sun's colour (glow, disc and the haze's forward scattering).
const SUN_COLOR: vec3<f32> = vec3<f32>(1.0f, 0.9f, 0.7f);

// Haze colour in direction `d`: the horizon colour brightened towards the sun (`g^8`).
fn haze_color(d: vec3<f32>) -> vec3<f32> {
    let g = max(dot3(d, frame.sun_dir.xyz), 0.0f);
    let g2 = g * g;
    let g4 = g2 * g2;
    return frame.sky_horizon.xyz + exact3(SUN_COLOR * (0.25f * (g4 * g4)));
}

// Sky colour for a miss: haze at the horizon rising to the zenith colour, sun glow and disc.
fn sky_color(d: vec3<f32>) -> vec3<f32> {
    let up = 1.0f - clamp(d.y, 0.0f, 1.0f);
    let rise = 1.0f - exact(up * up);
    let haze = haze_color(d);
    let base = haze + exact3((frame.sky_zenith.xyz - haze) * rise);
    let c = max(dot3(d, frame.sun_dir.xyz), 0.0f);
    var g = c;
    for (var i = 0u; i < 8u; i++) {
        g *= g; // g^256
    }
    let rim = 1.0f - frame.sun_cos_radius;
    var disc = 0.0f;
    if (rim > 0.0f) {
        disc = clamp((c - frame.sun_cos_radius) * div_rn(4.0f, rim), 0.0f, 1.0f);
    }
    return base + exact3(SUN_COLOR * g) + exact3(vec3<f32>(4.0f, 3.6f, 3.0f) * disc);
}

// `x^16` by squaring.
fn pow16(x: f32) -> f32 {
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    return x8 * x8;
}

fn reflect3(d: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    return d - exact3(n * (2.0f * dot3(d, n)));
}

// Steps and rays of one pixel's secondary rays (reference `RayCounts`): "shadow" counts every
// any-hit ray (sun shadows and AO), "reflect" the reflected ray.
struct RayCounts {
    shadow_steps: u32,
    reflect_steps: u32,
    shadow_rays: u32,
    reflect_rays: u32,
}

// A point of the unit disc, uniform in area: radius sqrt(u1), angle 2 pi u2.
fn disc_point(u: vec2<f32>) -> vec2<f32> {
    let r = sqrt_rn(u.x);
    let cs = turn_cos_sin(u.y);
    return vec2<f32>(r * cs.x, r * cs.y);
}

// e^x for x in [-80, 0] (reference `exp_down`): the power of two of the integer part of x log2 e
// times a Taylor polynomial in the fraction, each product rounded before its sum (the built-in exp
// need not be the CPU's).
fn exp_down(x: f32) -> f32 {
    let y = exact(clamp(x, -80.0f, 0.0f) * 1.442695f);
    let n = floor(y);
    let fr = y - n;
    var p = 1.3215487e-6f;
    p = 1.5252734e-5f + exact(p * fr);
    p = 1.540353e-4f + exact(p * fr);
    p = 1.3333558e-3f + exact(p * fr);
    p = 9.618129e-3f + exact(p * fr);
    p = 5.550411e-2f + exact(p * fr);
    p = 0.2402265f + exact(p * fr);
    p = 0.6931472f + exact(p * fr);
    p = 1.0f + exact(p * fr);
    return exact(p * bitcast<f32>(u32(i32(n) + 127) << 23u));
}

// (cos 2 pi t, sin 2 pi t) for t in [0, 1) (reference `turn_cos_sin`): the quadrant, then Taylor
// polynomials in x = pi/2 f, each product rounded before its sum. The built-in cos/sin are not
// correctly rounded on every driver (NVIDIA's Vulkan), so the bits are computed here.
fn turn_cos_sin(t: f32) -> vec2<f32> {
    let t4 = 4.0f * t; // fma-safe: exact (a power of two)
    let q = min(u32(floor(t4)), 3u);
    let f = t4 - f32(q);
    let x = exact(f * 1.5707964f);
    let x2 = exact(x * x);
    var ps = -2.5052108e-8f;
    ps = 2.7557319e-6f + exact(ps * x2);
    ps = -1.984127e-4f + exact(ps * x2);
    ps = 8.333334e-3f + exact(ps * x2);
    ps = -1.6666667e-1f + exact(ps * x2);
    let sn = x + exact(exact(x * x2) * ps);
    var pc = 2.0876756e-9f;
    pc = -2.755732e-7f + exact(pc * x2);
    pc = 2.4801588e-5f + exact(pc * x2);
    pc = -1.3888889e-3f + exact(pc * x2);
    pc = 4.1666668e-2f + exact(pc * x2);
    pc = -0.5f + exact(pc * x2);
    let cs = 1.0f + exact(x2 * pc);
    switch q {
        case 0u: {
            return vec2<f32>(cs, sn);
        }
        case 1u: {
            return vec2<f32>(-sn, cs);
        }
        case 2u: {
            return vec2<f32>(-cs, -sn);
        }
        default: {
            return vec2<f32>(sn, -cs);
        }
    }
}

// Two unit vectors making an orthonormal basis with unit `n` (Duff et al. 2017).
struct Basis {
    t: vec3<f32>,
    b: vec3<f32>,
}

fn basis(n: vec3<f32>) -> Basis {
    let s = select(-1.0f, 1.0f, n.z >= 0.0f);
    let a = div_rn(-1.0f, s + n.z);
    let b = n.x * n.y * a;
    return Basis(
        vec3<f32>(1.0f + exact(s * n.x * n.x * a), s * b, -s * n.x),
        vec3<f32>(b, s + exact(n.y * n.y * a), -n.y),
    );
}

#ifdef FEAT_AO
// A cosine-weighted direction of the hemisphere around `n` (the disc point lifted).
fn cosine_direction(n: vec3<f32>, u: vec2<f32>) -> vec3<f32> {
    let xy = disc_point(u);
    let z = sqrt_rn(max(1.0f - u.x, 0.0f));
    let tb = basis(n);
    return exact3(tb.t * xy.x) + exact3(tb.b * xy.y) + exact3(n * z);
}

// AO ray `k` from `p` around the geometric normal `n` (reference `ao_ray`).
fn ao_ray(p: vec3<f32>, n: vec3<f32>, seed: u32, k: u32) -> Ray {
    return Ray(p, cosine_direction(n, sample2(seed, k)));
}

// The fraction of the ambient light that reaches a point `occluded` of whose `rays` AO rays hit
// something (reference `ao_factor`).
fn ao_factor(occluded: u32, rays: u32) -> f32 {
    if (rays == 0u) {
        return 1.0f;
    }
    return 1.0f - exact(frame.ao_strength * div_rn(f32(occluded), f32(rays)));
}
#endif

#ifdef FEAT_SOFT_SHADOWS
// Direction towards a point of the sun's disc for sample `k` (reference `sun_sample`).
fn sun_sample(seed: u32, k: u32) -> vec3<f32> {
    let l = frame.sun_dir.xyz;
    let xy = disc_point(sample2(seed, k));
    let tb = basis(l);
    return normalize3(l + exact3((exact3(tb.t * xy.x) + exact3(tb.b * xy.y)) * frame.sun_tan_radius));
}
#endif

// Colour of a terrain hit seen along `ray`: ramp/triplanar colour, bump, Phong, shadow ray (soft:
// towards a point of the sun's disc), AO for a primary hit, the lamp at the camera.
fn shade_hit(ray: Ray, hit: Hit, seed: u32, primary: bool, counts: ptr<function, RayCounts>) -> vec3<f32> {
    let ng = surface_normal(hit, ray.d);
    var n = ng;
    let base = height_color(div_rn(hit.local.y, f32(frame.chunk_size)));
    var color = base;
#ifdef FEAT_TRIPLANAR
    if ((frame.flags & FLAG_TRIPLANAR) != 0u) {
        let w = triplanar_weights(n);
#ifdef FEAT_BUMP
        if ((frame.flags & FLAG_BUMP) != 0u) {
            n = bump_normal(records[hit.rec], hit.local, n, w);
        }
#endif
        let rock = vec3<f32>(ROCK_R, ROCK_G, ROCK_B);
        color = exact3(rock * w.x) + exact3(base * w.y) + exact3(rock * w.z);
    }
#endif
#ifdef FEAT_PHONG
    if ((frame.flags & FLAG_PHONG) == 0u) {
        return color;
    }
    let ph = ray.o + exact3(ray.d * hit.t);
    var l = frame.sun_dir.xyz;
#ifdef FEAT_SOFT_SHADOWS
#ifdef FEAT_SHADOWS
    if ((frame.flags & FLAG_SOFT_SHADOWS) != 0u && (frame.flags & FLAG_SHADOWS) != 0u) {
        l = sun_sample(seed, MAX_AO_RAYS + select(1u, 0u, primary));
    }
#endif
#endif
    let ndl = max(dot3(n, l), 0.0f);
    var lit = 1.0f;
    var ambient = frame.ambient;
#if FEAT_SHADOWS || FEAT_AO
    // The shadow ray (0) and the AO rays (1..=ao) through one traversal call site (reference
    // `shade_hit`): one inlined copy of the walk for every any-hit ray.
    var shadow = false;
#ifdef FEAT_SHADOWS
    shadow = (frame.flags & FLAG_SHADOWS) != 0u && ndl > 0.0f;
#endif
    var ao = false;
    var ao_rays = 0u;
#ifdef FEAT_AO
    ao = (frame.flags & FLAG_AO) != 0u && primary;
    ao_rays = select(0u, min(frame.ao_rays, MAX_AO_RAYS), ao);
#endif
    var occluded = 0u;
    for (var j = 0u; j < 1u + ao_rays; j++) {
        if (j == 0u && !shadow) {
            continue;
        }
        // Any-hit: the first crossing cell decides, its root is not refined. Secondary rays count
        // their own steps (each ray its own `max_steps` budget).
        var r = Ray(ph + exact3(n * 0.05f), l);
        var t_max = BIG;
#ifdef FEAT_AO
        if (j != 0u) {
            r = ao_ray(ph + exact3(ng * 0.05f), ng, seed, j - 1u);
            t_max = frame.ao_length;
        }
#endif
        var steps = 0u;
        let found = trace_world(r, 0.0f, t_max, true, &steps).found;
        if (j == 0u) {
            if (found) {
                lit = 0.0f;
            }
        } else if (found) {
            occluded += 1u;
        }
        (*counts).shadow_rays += 1u;
        (*counts).shadow_steps += steps;
    }
#ifdef FEAT_AO
    if (ao) {
        ambient = exact(ambient * ao_factor(occluded, ao_rays));
    }
#endif
#endif
    var lamp = 0.0f;
#ifdef FEAT_LAMP
    if ((frame.flags & FLAG_LAMP) != 0u) {
        // Unshadowed, falling to half at `lamp_range`.
        let to = frame.cam_pos.xyz - ph;
        let d2 = max(dot3(to, to), 1.0e-12f);
        let ndl_lamp = max(dot3(n, to) * div_rn(1.0f, sqrt_rn(d2)), 0.0f);
        let q = exact(d2 * div_rn(1.0f, frame.lamp_range * frame.lamp_range));
        lamp = exact(ndl_lamp * div_rn(frame.lamp, 1.0f + q));
    }
#endif
    let r = reflect3(-l, n);
    let spec = pow16(max(dot3(r, -ray.d), 0.0f));
    return exact3(color * (ambient + exact(frame.diffuse * ndl * lit) + lamp)) + vec3<f32>(exact(frame.specular * spec * lit));
#else
    return color;
#endif
}

#ifdef FEAT_WATER
// K of the reference's `wave_slope`: TAU / 1024 (exact: a power-of-two division).
const WAVE_K: f32 = 6.2831855f / 1024.0f;

// Height field of the waves (three travelling sines) and its slope: returns (dh/dx, dh/dz).
fn wave_slope(x: f32, z: f32) -> vec2<f32> {
    var waves = array<vec3<f32>, 3>(
        vec3<f32>(40.0f, 12.0f, 1.3f),
        vec3<f32>(-23.0f, 37.0f, 1.7f),
        vec3<f32>(61.0f, -17.0f, 2.3f),
    );
    var sx = 0.0f;
    var sz = 0.0f;
    for (var i = 0u; i < 3u; i++) {
        let kx = waves[i].x;
        let kz = waves[i].y;
        let w = waves[i].z;
        // The phase in turns, its fraction to `turn_cos_sin` (reference `wave_slope`).
        let a = exact((exact(kx * x) + exact(kz * z)) * (1.0f / 1024.0f)) + exact(exact(w * frame.time) * 0.15915494f);
        let c = exact(turn_cos_sin(a - floor(a)).x * frame.wave_amplitude);
        sx += exact(c * WAVE_K * kx);
        sz += exact(c * WAVE_K * kz);
    }
    return vec2<f32>(sx, sz);
}
#endif

#ifdef FEAT_WATER
// Where a primary ray looks at the water surface (reference `WaterSurface`; `on` false: it does not).
struct WaterSurface {
    on: bool,
    tw: f32,
    nw: vec3<f32>,
    reflected: Ray,
}

// The water surface `ray` looks at in front of the terrain at `seen_t` (reference `water_surface`).
fn water_surface(ray: Ray, seen_t: f32) -> WaterSurface {
    var s: WaterSurface;
    s.on = false;
    let wl = frame.water_level + f32(-frame.frame_origin.y);
    if (!(ray.o.y > wl && ray.d.y < -DIR_EPS)) {
        return s;
    }
    let tw = div_rn(wl - ray.o.y, ray.d.y);
    let pw = ray.o + exact3(ray.d * tw);
    let wb = world_box();
    // The lake is bounded by the world's box: no water plane beyond its edges.
    let inside_box = pw.x >= wb.lo.x && pw.x <= wb.hi.x && pw.z >= wb.lo.z && pw.z <= wb.hi.z;
    if (!(tw < seen_t && inside_box)) {
        return s;
    }
    let ox = f32(frame.frame_origin.x & 1023i);
    let oz = f32(frame.frame_origin.z & 1023i);
    let slope = wave_slope(pw.x + ox, pw.z + oz);
    // Waves flatten with distance so that they do not alias into moire far away.
    // tw / 128 could underflow (inexact), so it is wrapped too.
    let k = div_rn(1.0f, 1.0f + exact(tw * (1.0f / 128.0f)));
    let nw = normalize3(vec3<f32>(-slope.x * k, 1.0f, -slope.y * k));
    let rd0 = reflect3(ray.d, nw);
    let rd = vec3<f32>(rd0.x, abs(rd0.y), rd0.z);
    s.on = true;
    s.tw = tw;
    s.nw = nw;
    s.reflected = Ray(pw + vec3<f32>(0.0f, 0.01f, 0.0f), rd);
    return s;
}
#endif

// The first-hit rays of a pixel (reference `FirstHits`): how many were traced (1, or 2 with the
// reflected ray), the primary hit and steps, the water surface it looks at, and the reflected ray's
// hit (`reflected.found` false without one).
struct FirstHits {
    passes: u32,
    hit: Hit,
    steps: u32,
#ifdef FEAT_WATER
    surface: WaterSurface,
#endif
    reflected: Hit,
}

// The primary ray, then (looking at water with reflections) the reflected ray, through one
// traversal call site (reference `first_hits`: a loop of one or two passes).
fn first_hits(ray: Ray, counts: ptr<function, RayCounts>) -> FirstHits {
    var out: FirstHits;
    out.passes = 1u;
    out.hit = no_hit();
    out.reflected = no_hit();
#ifdef FEAT_WATER
    out.surface.on = false;
#endif
    // `out.passes` is 1 or 2.
    for (var trip = 0u; trip < out.passes; trip++) {
        var r = ray;
#ifdef FEAT_WATER
        if (trip != 0u) {
            r = out.surface.reflected;
        }
#endif
        var steps = 0u;
        let h = trace_world(r, 0.0f, BIG, false, &steps);
        if (trip == 0u) {
            out.hit = h;
            out.steps = steps;
#ifdef FEAT_WATER
            if ((frame.flags & FLAG_WATER) != 0u) {
                out.surface = water_surface(ray, select(BIG, h.t, h.found));
            }
#ifdef FEAT_REFLECTIONS
            if (out.surface.on && (frame.flags & FLAG_REFLECTIONS) != 0u) {
                out.passes = 2u;
            }
#endif
#endif
        } else {
            out.reflected = h;
            (*counts).reflect_rays += 1u;
            (*counts).reflect_steps += steps;
        }
    }
    return out;
}

// Final colour of a primary ray, with water and haze, from its `first_hits`. The primary hit and
// the reflected ray's go through one `shade_hit` call site (reference `shade_primary`: a loop of one
// or two layers).
fn shade_primary(ray: Ray, fh: FirstHits, seed: u32, counts: ptr<function, RayCounts>) -> vec3<f32> {
    let hit = fh.hit;
    var seen_t = select(BIG, hit.t, hit.found);
    var color = sky_color(ray.d);
#ifdef FEAT_WATER
    let wl = frame.water_level + f32(-frame.frame_origin.y);
    let water = (frame.flags & FLAG_WATER) != 0u;
    let wc = frame.water_color.xyz;
    let surface = fh.surface;
    var refl = vec3<f32>(0.0f);
    if (surface.on) {
        refl = sky_color(surface.reflected.d);
    }
#endif
    // One layer a traced first-hit ray: the primary hit, then the reflected one.
    for (var layer = 0u; layer < fh.passes; layer++) {
        var r = ray;
        var h = hit;
#ifdef FEAT_WATER
        if (layer != 0u) {
            r = surface.reflected;
            h = fh.reflected;
        }
#endif
        if (h.found) {
            let c = shade_hit(r, h, seed, layer == 0u, counts);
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
        let tw = surface.tw;
        let nw = surface.nw;
        let depth = select(BIG, hit.t - tw, hit.found);
        let a = exp_down(max(-depth * div_rn(1.0f, frame.water_extinction), -80.0f));
        let under = wc + exact3((color - wc) * a);
        let c = 1.0f - clamp(-dot3(ray.d, nw), 0.0f, 1.0f);
        let c2 = c * c;
        let fresnel = 0.02f + exact(0.98f * c2 * c2 * c);
        color = under + exact3((refl - under) * fresnel);
        seen_t = tw;
    } else if (water && ray.o.y <= wl) {
        // Camera under water: everything is seen through water.
        let a = exp_down(max(-seen_t * div_rn(1.0f, frame.water_extinction), -80.0f));
        color = wc + exact3((color - wc) * a);
    }
#endif
    if (seen_t < BIG) {
        let h = min(seen_t * div_rn(1.0f, frame.fog_distance), 1.0f);
        color = color + exact3((haze_color(ray.d) - color) * (h * h));
    }
    return color;
}

// One channel of `pack_rgba8`: floor(0.5 + 255 clamp(x, 0, 1)), as the reference spells it.
fn pack_channel(x: f32) -> u32 {
    return u32(floor(0.5f + exact(255.0f * clamp(x, 0.0f, 1.0f))));
}

// RGBA8, red in the low byte, alpha 255.
fn pack_rgba8(c: vec3<f32>) -> u32 {
    return pack_channel(c.x) | (pack_channel(c.y) << 8u) | (pack_channel(c.z) << 16u) | (255u << 24u);
}
