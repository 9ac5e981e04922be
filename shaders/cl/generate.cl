// The terrain generator: integer hashes (the renderer's bump map uses them) and GPU chunk generation.
//
// Twin of crates/terrain-core/src/reference/generate.rs (`hash_u32`, `hash3`, `grad3`, `fade`, `lerp`,
// `CellCache`, `cached_noise`, `rotate`, `saturation`, `saturated_density`, `bedrock_term`, `cave_bound`,
// `amplitude_total`, `density_run` as `density_word`) and of the sample packing of crates/terrain-core/src/world.rs
// (`encode`, `decode`, `quantize`, `store_sample`), same names and the same float operations in the same
// order, no contraction (pragma below), so the result is bit-exact with the CPU.
//
// Only the hashes are part of the render program (render_ocl::source::SOURCES). Everything else is
// compiled only with GENERATE_KERNELS=1, which the compute program (render_ocl::compute) passes, so the
// render program's text and build time do not change.
//
// Deviations: `rotate` is an OpenCL built-in (integer bit rotation), so the lattice rotation is
// `rotate_lattice`; GeneratorParams is shared.h's `GenUniform` (octaves in a fixed array of
// MAX_OCTAVES, plus the dispatch fields), passed by pointer; the 64-bit seed is passed as (low, high) words; signed
// wrapping arithmetic goes through uint (signed overflow is undefined in OpenCL C); 2^-shift is built
// from its exponent bits, and 1 / 0.07, 1 / 65535, 1 / 255 are the f32 bit patterns Rust computes.
#pragma OPENCL FP_CONTRACT OFF

// "lowbias32" (C. Wellons); uint multiplication wraps like Rust's wrapping_mul.
uint hash_u32(uint x) {
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

// Lattice hash: coordinates spread by odd multipliers, mixed, then fully avalanched once.
uint hash3(int x, int y, int z, uint seed) {
    uint h = ((uint)x * 0x8da6b343u) ^ ((uint)y * 0xd8163841u) ^ ((uint)z * 0xcb1ab31fu);
    return hash_u32(h ^ seed);
}

#ifndef GENERATE_KERNELS
#define GENERATE_KERNELS 0
#endif

#if GENERATE_KERNELS

// Rust `1.0f32 / 0.07f32` (the cave profile's scale), `1.0f32 / 65535.0`, `1.0f32 / 255.0`.
#define INV_CAVE_PROFILE_BITS 0x41649249u
#define INV_65535_BITS 0x37800080u
#define INV_255_BITS 0x3b808081u

// Rust i32 wrapping_add / wrapping_mul.
int wrap_add(int a, int b) {
    return (int)((uint)a + (uint)b);
}

int wrap_mul(int a, int b) {
    return (int)((uint)a * (uint)b);
}

// Perlin's improved-noise gradient: dot of one of 12 edge directions with (x, y, z).
float grad3(uint h, float x, float y, float z) {
    h &= 15u;
    float u = h < 8u ? x : y;
    float v = h < 4u ? y : ((h == 12u || h == 14u) ? x : z);
    float a = (h & 1u) == 0u ? u : -u;
    float b = (h & 2u) == 0u ? v : -v;
    return a + b;
}

float fade(float t) {
    return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f);
}

float lerp(float a, float b, float t) {
    return a + t * (b - a);
}

// The 8 corner hashes of the lattice cell an octave's last sample fell in (reference `CellCache`):
// the samples of a word nearly always share it, so a word hashes a cell once per octave.
typedef struct CellCache {
    int3 cell;
    bool have;
    uint h[8];
} CellCache;

// `gradient_noise` with the cell's hashes taken from `cache` when `p` lies in its cell (reference
// `cached_noise`): the same value, the same float operations in the same order.
float cached_noise(int3 p, uint shift, uint seed, CellCache* cache) {
    int mask = (1 << shift) - 1;
    float inv = as_float((127u - shift) << 23); // 2^-shift, exact
    // `>>` of a negative int is arithmetic on every OpenCL compiler (clang-based), as in Rust.
    int3 c = (int3)(p.x >> shift, p.y >> shift, p.z >> shift);
    if (!cache->have || c.x != cache->cell.x || c.y != cache->cell.y || c.z != cache->cell.z) {
        cache->have = true;
        cache->cell = c;
        cache->h[0] = hash3(c.x, c.y, c.z, seed);
        cache->h[1] = hash3(wrap_add(c.x, 1), c.y, c.z, seed);
        cache->h[2] = hash3(c.x, wrap_add(c.y, 1), c.z, seed);
        cache->h[3] = hash3(wrap_add(c.x, 1), wrap_add(c.y, 1), c.z, seed);
        cache->h[4] = hash3(c.x, c.y, wrap_add(c.z, 1), seed);
        cache->h[5] = hash3(wrap_add(c.x, 1), c.y, wrap_add(c.z, 1), seed);
        cache->h[6] = hash3(c.x, wrap_add(c.y, 1), wrap_add(c.z, 1), seed);
        cache->h[7] = hash3(wrap_add(c.x, 1), wrap_add(c.y, 1), wrap_add(c.z, 1), seed);
    }
    float3 f = (float3)((float)(p.x & mask) * inv, (float)(p.y & mask) * inv, (float)(p.z & mask) * inv);
    float u = fade(f.x);
    float v = fade(f.y);
    float w = fade(f.z);
    float3 g = f - (float3)(1.0f);
    float x00 = lerp(grad3(cache->h[0], f.x, f.y, f.z), grad3(cache->h[1], g.x, f.y, f.z), u);
    float x10 = lerp(grad3(cache->h[2], f.x, g.y, f.z), grad3(cache->h[3], g.x, g.y, f.z), u);
    float x01 = lerp(grad3(cache->h[4], f.x, f.y, g.z), grad3(cache->h[5], g.x, f.y, g.z), u);
    float x11 = lerp(grad3(cache->h[6], f.x, g.y, g.z), grad3(cache->h[7], g.x, g.y, g.z), u);
    return lerp(lerp(x00, x10, v), lerp(x01, x11, v), w);
}

int rot_row(int r0, int r1, int r2, int3 p) {
    return wrap_add(wrap_add(wrap_mul(r0, p.x), wrap_mul(r1, p.y)), wrap_mul(r2, p.z));
}

// The reference's `rotate`: integer rotations (rows orthogonal, equal length): 0 = identity,
// 1 = |row| 3, 2 = |row| 7.
int3 rotate_lattice(int3 p, uint rotation) {
    if (rotation == 1u) {
        return (int3)(rot_row(2, 1, -2, p), rot_row(-2, 2, -1, p), rot_row(1, 2, 2, p));
    }
    if (rotation == 2u) {
        return (int3)(rot_row(6, 2, 3, p), rot_row(-3, 6, 2, p), rot_row(-2, -3, 6, p));
    }
    return p;
}

// One octave's term of a sample (reference `density_run`'s octave loop body).
float octave_term(GenOctave o, uint shift, uint seed, int3 p, CellCache* cache) {
    return o.amplitude * cached_noise(rotate_lattice(p, o.rotation), shift, seed, cache);
}

// Reference `saturation`: whether a sample's density is decided before its remaining terms (`raw`
// the sum so far, `fixed` the bedrock still to come, `rest` a bound on the others): 2 (exactly
// 1.0 whatever they add), 1 (exactly 0.0), 0 (not decided).
uint saturation(float raw, float fixed, float rest) {
    float known = raw + fixed;
    float slack = SATURATION_MARGIN + (fabs(known) + rest) * (1.0f / 65536.0f);
    if (known - rest >= 1.0f + slack) {
        return 2u;
    }
    if (known + rest <= -1.0f - slack) {
        return 1u;
    }
    return 0u;
}

float saturated_density(uint sat) {
    return sat == 2u ? 1.0f : 0.0f;
}

float bedrock_term(__global const GenUniform* params, float y) {
    return fmax(params->bedrock_level - y, 0.0f) * params->bedrock_slope;
}

float cave_bound(__global const GenUniform* params, float y) {
    return y < params->cave_ceiling ? fabs(params->cave_depth) : 0.0f;
}

// The octaves' summed amplitude magnitudes (reference `amplitude_total`).
float amplitude_total(__global const GenUniform* params) {
    float total = 0.0f;
    uint count = min(params->octave_count, MAX_OCTAVES);
    for (uint i = 0u; i < count; i++) {
        total += fabs(params->octaves[i].amplitude);
    }
    return total;
}

// One octave of one sample (reference `density_run`'s octave loop body): an undecided sample
// (`*st` 0) is tested against `rest` (the remaining octaves' bound) and, still undecided, gets the
// octave's term.
float octave_step(__global const GenUniform* params, GenOctave o, uint shift, uint seed, int3 p,
                  float raw, float rest, uint* st, CellCache* cache) {
    if (*st != 0u) {
        return raw;
    }
    float y = (float)p.y;
    *st = saturation(raw, bedrock_term(params, y), rest + cave_bound(params, y));
    if (*st != 0u) {
        return raw;
    }
    return raw + octave_term(o, shift, seed, p, cache);
}

// The caves, the bedrock and the clamp of one sample after its octaves (reference `density_run`),
// or its saturated value when it is decided (`st`, or the test against the caves' bound).
float density_finish(__global const GenUniform* params, float raw0, uint st, int3 p, uint seed,
                     CellCache* cache) {
    float y = (float)p.y;
    if (st == 0u) {
        st = saturation(raw0, bedrock_term(params, y), cave_bound(params, y));
    }
    if (st != 0u) {
        return saturated_density(st);
    }
    float raw = raw0;
    if (y < params->cave_ceiling) {
        float c = cached_noise(rotate_lattice(p, 2u), params->cave_shift + 3u, seed, cache);
        float t = fmax(params->cave_width - fabs(c), 0.0f) * as_float(INV_CAVE_PROFILE_BITS);
        // Fade the caves out over the 8 voxels below the ceiling.
        float fade_in = fmin((params->cave_ceiling - y) * 0.125f, 1.0f);
        raw -= params->cave_depth * fmin(t, 1.0f) * fade_in;
    }
    raw += bedrock_term(params, y);
    return clamp_f32(0.5f + 0.5f * raw, 0.0f, 1.0f);
}

// The densities of a word's samples p[0..n) (n, the word's sample count 1, 2 or 4; the others are
// left 0), in [0, 1]; the seed is (seed as u32, seed >> 32). Reference `density_run`: octave by
// octave, each through one cell cache, each sample's terms summed in `density`'s order, each
// sample's saturation tested before every octave and before the caves.
float4 density_word(__global const GenUniform* params, uint seed_lo, uint seed_hi, int3 p0, int3 p1,
                    int3 p2, int3 p3, uint n) {
    uint s0 = seed_lo ^ hash_u32(seed_hi);
    float4 raw = (float4)((params->ground_level - (float)p0.y) * params->height_slope,
                          (params->ground_level - (float)p1.y) * params->height_slope,
                          (params->ground_level - (float)p2.y) * params->height_slope,
                          (params->ground_level - (float)p3.y) * params->height_slope);
    uint st0 = 0u;
    uint st1 = 0u;
    uint st2 = 0u;
    uint st3 = 0u;
    float total = amplitude_total(params);
    float done = 0.0f;
    uint count = min(params->octave_count, MAX_OCTAVES);
    for (uint i = 0u; i < count; i++) {
        GenOctave o = params->octaves[i];
        uint extra = o.rotation == 1u ? 2u : (o.rotation == 2u ? 3u : 0u);
        uint shift = o.shift + extra;
        uint seed = hash_u32(s0 ^ (i + 1u));
        float rest = NOISE_BOUND * (total - done);
        CellCache cache;
        cache.have = false;
        raw.x = octave_step(params, o, shift, seed, p0, raw.x, rest, &st0, &cache);
        if (n > 1u) {
            raw.y = octave_step(params, o, shift, seed, p1, raw.y, rest, &st1, &cache);
        }
        if (n > 2u) {
            raw.z = octave_step(params, o, shift, seed, p2, raw.z, rest, &st2, &cache);
            raw.w = octave_step(params, o, shift, seed, p3, raw.w, rest, &st3, &cache);
        }
        done += fabs(o.amplitude);
    }
    uint seed = hash_u32(s0 ^ 0xCAFEu);
    CellCache cache;
    cache.have = false;
    float4 out = (float4)(0.0f);
    out.x = density_finish(params, raw.x, st0, p0, seed, &cache);
    if (n > 1u) {
        out.y = density_finish(params, raw.y, st1, p1, seed, &cache);
    }
    if (n > 2u) {
        out.z = density_finish(params, raw.z, st2, p2, seed, &cache);
        out.w = density_finish(params, raw.w, st3, p3, seed, &cache);
    }
    return out;
}

// half::f16::from_f32: round to nearest, ties to even; subnormals, overflow to infinity, NaN kept quiet.
uint f32_to_f16_bits(float v) {
    uint x = as_uint(v);
    uint sign = (x >> 16) & 0x8000u;
    uint e = (x >> 23) & 0xFFu;
    uint m = x & 0x7FFFFFu;
    if (e == 0xFFu) {
        return sign | 0x7C00u | (m != 0u ? (0x200u | (m >> 13)) : 0u);
    }
    int he = (int)e - 112; // f16 biased exponent
    if (he >= 31) {
        return sign | 0x7C00u;
    }
    if (he <= 0) {
        if (he < -10) {
            return sign; // below half the smallest subnormal: rounds to zero
        }
        uint mm = m | 0x800000u;
        uint sh = (uint)(14 - he); // 14..24
        uint r = mm >> sh;
        uint rem = mm & ((1u << sh) - 1u);
        uint halfway = 1u << (sh - 1u);
        if (rem > halfway || (rem == halfway && (r & 1u) != 0u)) {
            r += 1u;
        }
        return sign | r;
    }
    uint r = ((uint)he << 10) | (m >> 13);
    uint rem = m & 0x1FFFu;
    if (rem > 0x1000u || (rem == 0x1000u && (r & 1u) != 0u)) {
        r += 1u; // a carry into the exponent is the correct rounding (up to infinity)
    }
    return sign | r;
}

// f16 bits to f32, exact for every f16.
float f16_bits_to_f32(uint h) {
    uint sign = (h & 0x8000u) << 16;
    uint e = (h >> 10) & 0x1Fu;
    uint m = h & 0x3FFu;
    if (e == 0u) {
        float v = (float)m * 0x1.0p-24f; // exact
        return sign != 0u ? -v : v;
    }
    if (e == 31u) {
        return as_float(sign | 0x7F800000u | (m << 13));
    }
    return as_float(sign | ((e + 112u) << 23) | (m << 13));
}

// world::encode: the stored representation of one density (low bits of a word).
uint encode(uint precision, float v) {
    switch (precision) {
    case PRECISION_F16:
        return f32_to_f16_bits(v);
    case PRECISION_U16:
        return f32_to_u32(clamp_f32(v, 0.0f, 1.0f) * 65535.0f + 0.5f);
    case PRECISION_U8:
        return f32_to_u32(clamp_f32(v, 0.0f, 1.0f) * 255.0f + 0.5f);
    default:
        return as_uint(v);
    }
}

// world::decode.
float decode(uint precision, uint bits) {
    switch (precision) {
    case PRECISION_F16:
        return f16_bits_to_f32(bits);
    case PRECISION_U16:
        return (float)bits * as_float(INV_65535_BITS);
    case PRECISION_U8:
        return (float)bits * as_float(INV_255_BITS);
    default:
        return as_float(bits);
    }
}

float quantize(uint precision, float v) {
    return decode(precision, encode(precision, v));
}

uint per_word(uint precision) {
    return precision == PRECISION_U8 ? 4u : (precision == PRECISION_F32 ? 1u : 2u);
}

// Sample index i of a chunk of s³ samples as (x, y, z), x fastest.
int3 sample_rel(uint i, uint s) {
    return (int3)((int)(i % s), (int)((i / s) % s), (int)(i / (s * s)));
}

// The sample after `r` (chunk-relative, x fastest) without dividing: x steps, wrapping into y,
// then z.
int3 next_rel(int3 r, uint s) {
    int e = (int)s;
    if (r.x + 1 < e) {
        return (int3)(r.x + 1, r.y, r.z);
    }
    if (r.y + 1 < e) {
        return (int3)(0, r.y + 1, r.z);
    }
    return (int3)(0, 0, r.z + 1);
}

// One work-item per packed output word (global id 0; global id 1 = chunk of the batch): it computes
// the 1, 2 or 4 samples of that word (what world::generate_chunk stores, sample (x, y, z) at index
// x + s·(y + s·z)) and writes the word whole, so no two work-items share a word. Bits of the last word
// past the chunk's last sample stay 0.
__kernel void generate_chunk(__global const GenUniform* params, __global const int* origins,
                             __global uint* out) {
    uint word = (uint)get_global_id(0);
    uint chunk = (uint)get_global_id(1);
    if (word >= params->words_per_chunk || chunk >= params->chunk_count) {
        return;
    }
    int4 o4 = vload4(chunk, origins);
    int3 origin = o4.xyz;
    uint s = params->edge;
    uint total = s * s * s;
    uint precision = params->prec;
    uint per = per_word(precision);
    uint bits_per = 32u / per;
    uint seed_lo = params->seed_lo;
    uint seed_hi = params->seed_hi;
    // The word's samples (those past the chunk's last repeat it: computed, never stored).
    uint i0 = word * per;
    uint last = total - 1u;
    // One division for the word: its other samples step from the first (`next_rel`).
    int3 r0 = sample_rel(i0, s);
    int3 r1 = i0 + 1u <= last ? next_rel(r0, s) : r0;
    int3 r2 = i0 + 2u <= last ? next_rel(r1, s) : r1;
    int3 r3 = i0 + 3u <= last ? next_rel(r2, s) : r2;
    int3 p0 = as_int3(as_uint3(origin) + as_uint3(r0));
    int3 p1 = as_int3(as_uint3(origin) + as_uint3(r1));
    int3 p2 = as_int3(as_uint3(origin) + as_uint3(r2));
    int3 p3 = as_int3(as_uint3(origin) + as_uint3(r3));
    float4 d = density_word(params, seed_lo, seed_hi, p0, p1, p2, p3, per);
    float dj[4] = {d.x, d.y, d.z, d.w};
    uint packed = 0u;
    for (uint j = 0u; j < per; j++) {
        if (i0 + j < total) {
            float v = quantize(precision, dj[j]);
            packed |= encode(precision, v) << (j * bits_per);
        }
    }
    // origins[chunk].w: the chunk's slot in `out` (its index in a read-back batch, its slot in the
    // sample page for a world made on the device).
    out[(uint)o4.w * params->words_per_chunk + word] = packed;
}

#endif
