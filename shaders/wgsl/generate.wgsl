// GPU chunk generation: the procedural density of every sample of a chunk, packed at the world's precision.
//
// Twin of crates/terrain-core/src/reference/generate.rs (`hash_u32`, `hash3`, `grad3`, `fade`, `lerp`,
// `CellCache`, `cached_noise`, `rotate`, `saturation`, `saturated_density`, `bedrock_term`, `cave_bound`,
// `amplitude_total`, `density_run` as `density_word`) and of the sample packing of crates/terrain-core/src/world.rs
// (`encode`, `decode`, `quantize`, `store_sample`), same names, same float operations in the same order.
// A module of its own (not one of the render kernel's KERNEL_FILES), composed after the generated header
// shared.wgsl; the host is crates/render-wgpu/src/compute.rs. edit.wgsl is composed after it and reuses its
// packing (`encode`, `decode`, `per_word`) and contraction barrier.
//
// Deviations:
// - `GeneratorParams` is the uniform `params`, a `GenUniform` (octaves in a fixed array of MAX_OCTAVES);
//   `density_word` reads it directly instead of taking it as an argument, and takes the 64-bit seed as
//   (low, high) words; a run is a word's 1, 2 or 4 samples, passed as four positions and a count.
// - FMA contraction: WGSL lets the driver fuse `a * b + c` (naga emits no SPIR-V `NoContraction`), which
//   Rust never does. Every product whose result feeds an addition or subtraction therefore goes through
//   `exact()`, an integer OR with the uniform word `params.zero` (always 0, unknown to the compiler), so
//   the product is rounded to f32 before the sum exactly as in Rust. Products by a power of two (0.5 *,
//   0.125 *) are exact and need no barrier; products that only feed other products or min/max/clamp
//   cannot be contracted. With this the result is bit-exact with the CPU on any conforming device.
// - Constants the reference computes in f32 (1 / 0.07, 1 / 65535, 1 / 255) are spelled as their f32
//   bit patterns, so no constant folding in another precision can change them; 2^-shift is built from
//   its exponent bits instead of a division (WGSL division is only 2.5 ULP accurate).
// - f32 -> f16 is an integer round-to-nearest-even conversion (WGSL's pack2x16float may round either
//   way), matching `half::f16::from_f32`.

// GenUniform, GenOctave, MAX_OCTAVES, GENERATE_GROUP and PRECISION_* come from the generated header
// shared.wgsl, which the module is composed after (render_wgpu::compute::generate_source).

// Rust `1.0f32 / 0.07f32` (the cave profile's scale).
const INV_CAVE_PROFILE_BITS: u32 = 0x41649249u;
// Rust `1.0f32 / 65535.0` and `1.0f32 / 255.0` (world::decode).
const INV_65535_BITS: u32 = 0x37800080u;
const INV_255_BITS: u32 = 0x3b808081u;

@group(0) @binding(0) var<uniform> params: GenUniform;
// Chunk origins (world sample of the chunk's sample (0, 0, 0)); `w` is the chunk's slot in `out_words`
// (a batch in a read-back buffer: its index; a world on the device: its slot in the sample page).
@group(0) @binding(1) var<storage, read> origins: array<vec4<i32>>;
// `chunk_count` chunks of `words_per_chunk` packed words each.
@group(0) @binding(2) var<storage, read_write> out_words: array<u32>;

// The identity on `x`, opaque to the compiler: `x` is rounded to f32 here, so a product passed through
// it is never fused with the addition it feeds.
fn exact(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) | params.zero);
}

// "lowbias32" (C. Wellons); u32 multiplication wraps like Rust's wrapping_mul.
fn hash_u32(x0: u32) -> u32 {
    var x = x0;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

// Lattice hash: coordinates spread by odd multipliers, mixed, then fully avalanched once.
fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    let h = (bitcast<u32>(x) * 0x8da6b343u) ^ (bitcast<u32>(y) * 0xd8163841u) ^ (bitcast<u32>(z) * 0xcb1ab31fu);
    return hash_u32(h ^ seed);
}

// Perlin's improved-noise gradient: dot of one of 12 edge directions with (x, y, z).
fn grad3(h0: u32, x: f32, y: f32, z: f32) -> f32 {
    let h = h0 & 15u;
    let u = select(y, x, h < 8u);
    var v = z;
    if (h < 4u) {
        v = y;
    } else if (h == 12u || h == 14u) {
        v = x;
    }
    let a = select(-u, u, (h & 1u) == 0u);
    let b = select(-v, v, (h & 2u) == 0u);
    return a + b;
}

// t * t * t * (t * (t * 6 - 15) + 10), products left to right.
fn fade(t: f32) -> f32 {
    let inner = exact(t * 6.0) - 15.0;
    let outer = exact(t * inner) + 10.0;
    return t * t * t * outer;
}

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    return a + exact(t * (b - a));
}

// The 8 corner hashes of the lattice cell an octave's last sample fell in (reference `CellCache`):
// the samples of a word nearly always share it, so a word hashes a cell once per octave.
struct CellCache {
    cell: vec3<i32>,
    have: bool,
    h0: u32,
    h1: u32,
    h2: u32,
    h3: u32,
    h4: u32,
    h5: u32,
    h6: u32,
    h7: u32,
}

// `gradient_noise` with the cell's hashes taken from `cache` when `p` lies in its cell (reference
// `cached_noise`): the same value, the same float operations in the same order.
fn cached_noise(p: vec3<i32>, shift: u32, seed: u32, cache: ptr<function, CellCache>) -> f32 {
    let mask = (1i << shift) - 1i;
    // 2^-shift, exact.
    let inv = bitcast<f32>((127u - shift) << 23u);
    let c = p >> vec3<u32>(shift);
    if (!(*cache).have || any(c != (*cache).cell)) {
        (*cache).have = true;
        (*cache).cell = c;
        (*cache).h0 = hash3(c.x, c.y, c.z, seed);
        (*cache).h1 = hash3(c.x + 1, c.y, c.z, seed);
        (*cache).h2 = hash3(c.x, c.y + 1, c.z, seed);
        (*cache).h3 = hash3(c.x + 1, c.y + 1, c.z, seed);
        (*cache).h4 = hash3(c.x, c.y, c.z + 1, seed);
        (*cache).h5 = hash3(c.x + 1, c.y, c.z + 1, seed);
        (*cache).h6 = hash3(c.x, c.y + 1, c.z + 1, seed);
        (*cache).h7 = hash3(c.x + 1, c.y + 1, c.z + 1, seed);
    }
    let f = vec3<f32>(p & vec3<i32>(mask)) * inv;
    let u = fade(f.x);
    let v = fade(f.y);
    let w = fade(f.z);
    let g = f - vec3<f32>(1.0);
    let x00 = lerp(grad3((*cache).h0, f.x, f.y, f.z), grad3((*cache).h1, g.x, f.y, f.z), u);
    let x10 = lerp(grad3((*cache).h2, f.x, g.y, f.z), grad3((*cache).h3, g.x, g.y, f.z), u);
    let x01 = lerp(grad3((*cache).h4, f.x, f.y, g.z), grad3((*cache).h5, g.x, f.y, g.z), u);
    let x11 = lerp(grad3((*cache).h6, f.x, g.y, g.z), grad3((*cache).h7, g.x, g.y, g.z), u);
    return lerp(lerp(x00, x10, v), lerp(x01, x11, v), w);
}

// Integer rotations (rows orthogonal, equal length): 0 = identity, 1 = |row| 3, 2 = |row| 7. i32
// arithmetic wraps at run time in WGSL, like the reference's wrapping_mul/wrapping_add.
fn rotate(p: vec3<i32>, rotation: u32) -> vec3<i32> {
    if (rotation == 1u) {
        return vec3<i32>(
            2 * p.x + 1 * p.y - 2 * p.z,
            -2 * p.x + 2 * p.y - 1 * p.z,
            1 * p.x + 2 * p.y + 2 * p.z,
        );
    }
    if (rotation == 2u) {
        return vec3<i32>(
            6 * p.x + 2 * p.y + 3 * p.z,
            -3 * p.x + 6 * p.y + 2 * p.z,
            -2 * p.x - 3 * p.y + 6 * p.z,
        );
    }
    return p;
}

// One octave's term of a sample (reference `density_run`'s octave loop body).
fn octave_term(o: GenOctave, shift: u32, seed: u32, p: vec3<i32>, cache: ptr<function, CellCache>) -> f32 {
    return exact(o.amplitude * cached_noise(rotate(p, o.rotation), shift, seed, cache));
}

// Reference `saturation`: whether a sample's density is decided before its remaining terms (`raw`
// the sum so far, `fixed` the bedrock still to come, `rest` a bound on the others): 2 (exactly
// 1.0 whatever they add), 1 (exactly 0.0), 0 (not decided).
fn saturation(raw: f32, fixed: f32, rest: f32) -> u32 {
    let known = raw + fixed;
    let slack = SATURATION_MARGIN + exact((abs(known) + rest) * (1.0 / 65536.0));
    if (known - rest >= 1.0 + slack) {
        return 2u;
    }
    if (known + rest <= -1.0 - slack) {
        return 1u;
    }
    return 0u;
}

fn saturated_density(sat: u32) -> f32 {
    return select(0.0, 1.0, sat == 2u);
}

fn bedrock_term(y: f32) -> f32 {
    return exact(max(params.bedrock_level - y, 0.0) * params.bedrock_slope);
}

fn cave_bound(y: f32) -> f32 {
    return select(0.0, abs(params.cave_depth), y < params.cave_ceiling);
}

// The octaves' summed amplitude magnitudes (reference `amplitude_total`).
fn amplitude_total() -> f32 {
    var total = 0.0;
    let count = min(params.octave_count, MAX_OCTAVES);
    for (var i = 0u; i < count; i++) {
        total += abs(params.octaves[i].amplitude);
    }
    return total;
}

// One octave of one sample (reference `density_run`'s octave loop body): an undecided sample
// (`*st` 0) is tested against `rest` (the remaining octaves' bound) and, still undecided, gets the
// octave's term.
fn octave_step(o: GenOctave, shift: u32, seed: u32, p: vec3<i32>, raw: f32, rest: f32, st: ptr<function, u32>, cache: ptr<function, CellCache>) -> f32 {
    if (*st != 0u) {
        return raw;
    }
    let y = f32(p.y);
    *st = saturation(raw, bedrock_term(y), rest + cave_bound(y));
    if (*st != 0u) {
        return raw;
    }
    return raw + octave_term(o, shift, seed, p, cache);
}

// The caves, the bedrock and the clamp of one sample after its octaves (reference `density_run`),
// or its saturated value when it is decided (`st0`, or the test against the caves' bound).
fn density_finish(raw0: f32, st0: u32, p: vec3<i32>, seed: u32, cache: ptr<function, CellCache>) -> f32 {
    let y = f32(p.y);
    var st = st0;
    if (st == 0u) {
        st = saturation(raw0, bedrock_term(y), cave_bound(y));
    }
    if (st != 0u) {
        return saturated_density(st);
    }
    var raw = raw0;
    if (y < params.cave_ceiling) {
        let c = cached_noise(rotate(p, 2u), params.cave_shift + 3u, seed, cache);
        let t = max(params.cave_width - abs(c), 0.0) * bitcast<f32>(INV_CAVE_PROFILE_BITS);
        let fade_in = min((params.cave_ceiling - y) * 0.125, 1.0);
        raw -= exact(params.cave_depth * min(t, 1.0) * fade_in);
    }
    raw += bedrock_term(y);
    // 0.5 * raw is exact, so fusing it with the addition changes nothing.
    return clamp(0.5 + 0.5 * raw, 0.0, 1.0);
}

// The densities of a word's samples p0..p3 (n, the word's sample count 1, 2 or 4, of them; the
// others are left 0), in [0, 1]; the seed is (seed as u32, seed >> 32). Reference `density_run`: octave by
// octave, each through one cell cache, each sample's terms summed in `density`'s order, each
// sample's saturation tested before every octave and before the caves.
fn density_word(seed_lo: u32, seed_hi: u32, p0: vec3<i32>, p1: vec3<i32>, p2: vec3<i32>, p3: vec3<i32>, n: u32) -> vec4<f32> {
    let s0 = seed_lo ^ hash_u32(seed_hi);
    let y = vec4<f32>(f32(p0.y), f32(p1.y), f32(p2.y), f32(p3.y));
    var raw = vec4<f32>(
        exact((params.ground_level - y.x) * params.height_slope),
        exact((params.ground_level - y.y) * params.height_slope),
        exact((params.ground_level - y.z) * params.height_slope),
        exact((params.ground_level - y.w) * params.height_slope),
    );
    var st0 = 0u;
    var st1 = 0u;
    var st2 = 0u;
    var st3 = 0u;
    let total = amplitude_total();
    var done = 0.0;
    let count = min(params.octave_count, MAX_OCTAVES);
    for (var i = 0u; i < count; i++) {
        let o = params.octaves[i];
        var extra = 0u;
        if (o.rotation == 1u) {
            extra = 2u;
        } else if (o.rotation == 2u) {
            extra = 3u;
        }
        let shift = o.shift + extra;
        let seed = hash_u32(s0 ^ (i + 1u));
        let rest = exact(NOISE_BOUND * (total - done));
        var cache: CellCache;
        cache.have = false;
        raw.x = octave_step(o, shift, seed, p0, raw.x, rest, &st0, &cache);
        if (n > 1u) {
            raw.y = octave_step(o, shift, seed, p1, raw.y, rest, &st1, &cache);
        }
        if (n > 2u) {
            raw.z = octave_step(o, shift, seed, p2, raw.z, rest, &st2, &cache);
            raw.w = octave_step(o, shift, seed, p3, raw.w, rest, &st3, &cache);
        }
        done += abs(o.amplitude);
    }
    let seed = hash_u32(s0 ^ 0xCAFEu);
    var cache: CellCache;
    cache.have = false;
    var out = vec4<f32>(0.0);
    out.x = density_finish(raw.x, st0, p0, seed, &cache);
    if (n > 1u) {
        out.y = density_finish(raw.y, st1, p1, seed, &cache);
    }
    if (n > 2u) {
        out.z = density_finish(raw.z, st2, p2, seed, &cache);
        out.w = density_finish(raw.w, st3, p3, seed, &cache);
    }
    return out;
}

// half::f16::from_f32: round to nearest, ties to even; subnormals, overflow to infinity, NaN kept quiet.
fn f32_to_f16_bits(v: f32) -> u32 {
    let x = bitcast<u32>(v);
    let sign = (x >> 16u) & 0x8000u;
    let e = (x >> 23u) & 0xFFu;
    let m = x & 0x7FFFFFu;
    if (e == 0xFFu) {
        return sign | 0x7C00u | select(0u, 0x200u | (m >> 13u), m != 0u);
    }
    let he = i32(e) - 112; // f16 biased exponent
    if (he >= 31) {
        return sign | 0x7C00u;
    }
    if (he <= 0) {
        if (he < -10) {
            return sign; // below half the smallest subnormal: rounds to zero
        }
        let mm = m | 0x800000u;
        let sh = u32(14 - he); // 14..24
        var r = mm >> sh;
        let rem = mm & ((1u << sh) - 1u);
        let half_ulp = 1u << (sh - 1u);
        if (rem > half_ulp || (rem == half_ulp && (r & 1u) != 0u)) {
            r += 1u;
        }
        return sign | r;
    }
    var r = (u32(he) << 10u) | (m >> 13u);
    let rem = m & 0x1FFFu;
    if (rem > 0x1000u || (rem == 0x1000u && (r & 1u) != 0u)) {
        r += 1u; // a carry into the exponent is the correct rounding (up to infinity)
    }
    return sign | r;
}

// f16 bits to f32, exact for every finite f16 (as sample.wgsl's decode_f16).
fn f16_bits_to_f32(h: u32) -> f32 {
    let sign = (h & 0x8000u) << 16u;
    let e = (h >> 10u) & 0x1Fu;
    let m = h & 0x3FFu;
    if (e == 0u) {
        let v = f32(m) * 5.9604645e-8f; // m * 2^-24, exact
        return select(v, -v, sign != 0u);
    }
    if (e == 31u) {
        return bitcast<f32>(sign | 0x7F800000u | (m << 13u));
    }
    return bitcast<f32>(sign | ((e + 112u) << 23u) | (m << 13u));
}

// world::encode: the stored representation of one density (low bits of a word).
fn encode(prec: u32, v: f32) -> u32 {
    switch prec {
        case PRECISION_F16: {
            return f32_to_f16_bits(v);
        }
        case PRECISION_U16: {
            return u32(exact(clamp(v, 0.0, 1.0) * 65535.0) + 0.5);
        }
        case PRECISION_U8: {
            return u32(exact(clamp(v, 0.0, 1.0) * 255.0) + 0.5);
        }
        default: {
            return bitcast<u32>(v);
        }
    }
}

// world::decode.
fn decode(prec: u32, bits: u32) -> f32 {
    switch prec {
        case PRECISION_F16: {
            return f16_bits_to_f32(bits);
        }
        case PRECISION_U16: {
            return f32(bits) * bitcast<f32>(INV_65535_BITS);
        }
        case PRECISION_U8: {
            return f32(bits) * bitcast<f32>(INV_255_BITS);
        }
        default: {
            return bitcast<f32>(bits);
        }
    }
}

fn quantize(prec: u32, v: f32) -> f32 {
    return decode(prec, encode(prec, v));
}

fn per_word(prec: u32) -> u32 {
    switch prec {
        case PRECISION_F16, PRECISION_U16: {
            return 2u;
        }
        case PRECISION_U8: {
            return 4u;
        }
        default: {
            return 1u;
        }
    }
}

// Sample index i of a chunk of s³ samples as (x, y, z), x fastest.
fn sample_rel(i: u32, s: u32) -> vec3<i32> {
    return vec3<i32>(vec3<u32>(i % s, (i / s) % s, i / (s * s)));
}

// `sample_rel(i + 1, s)` from `r = sample_rel(i, s)` without dividing: x steps, wrapping into y,
// then z.
fn next_rel(r: vec3<i32>, s: u32) -> vec3<i32> {
    let e = i32(s);
    if (r.x + 1 < e) {
        return vec3<i32>(r.x + 1, r.y, r.z);
    }
    if (r.y + 1 < e) {
        return vec3<i32>(0, r.y + 1, r.z);
    }
    return vec3<i32>(0, 0, r.z + 1);
}

// One invocation per packed output word: it computes the 1, 2 or 4 samples of that word (what
// world::generate_chunk stores: `store_sample(encode(quantize(density)))`, sample (x, y, z) at index
// x + s·(y + s·z)) and writes the word whole, so no two invocations share a word. Bits of the last
// word past the chunk's last sample stay 0. Workgroup (x, y) address the word (2D, so a chunk needs
// no more than 65535 groups per dimension), workgroup z is the chunk of the batch.
@compute @workgroup_size(GENERATE_GROUP)
fn generate_chunk(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let word = (wid.y * nwg.x + wid.x) * GENERATE_GROUP + lid;
    let chunk = wid.z;
    if (word >= params.words_per_chunk || chunk >= params.chunk_count) {
        return;
    }
    let origin = origins[chunk].xyz;
    let s = params.edge;
    let total = s * s * s;
    let prec = params.prec;
    let per = per_word(prec);
    let bits_per = 32u / per;
    // The word's samples (those past the chunk's last repeat it: computed, never stored).
    let i0 = word * per;
    let last = total - 1u;
    // One division for the word: its other samples step from the first (`next_rel`).
    let r0 = sample_rel(i0, s);
    let r1 = select(r0, next_rel(r0, s), i0 + 1u <= last);
    let r2 = select(r1, next_rel(r1, s), i0 + 2u <= last);
    let r3 = select(r2, next_rel(r2, s), i0 + 3u <= last);
    let p0 = origin + r0;
    let p1 = origin + r1;
    let p2 = origin + r2;
    let p3 = origin + r3;
    let d = density_word(params.seed_lo, params.seed_hi, p0, p1, p2, p3, per);
    var packed = 0u;
    for (var j = 0u; j < per; j++) {
        if (i0 + j < total) {
            let v = quantize(prec, d[j]);
            packed |= encode(prec, v) << (j * bits_per);
        }
    }
    out_words[u32(origins[chunk].w) * params.words_per_chunk + word] = packed;
}
