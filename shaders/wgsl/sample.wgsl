// Fetching densities: decode a stored sample, a cell's 8 corners, an occupancy bit, trilinear density.
//
// Twin of crates/terrain-core/src/reference/sample.rs (same function names, same float operations in
// the same order). Deviations: buffers are the module-scope bindings of render.wgsl instead of a
// `SceneView`; the sparse path (brick table, sparse.rs) compiles only with SPARSE; the page `rec.sample_page` is picked by `page_word` (pages.wgsl, generated) from the MAX_SAMPLE_PAGES page bindings; the
// precision parameter is called `prec` (`precision` is a WGSL reserved word). Specialised variants
// compile only their own precision's decoder; GENERIC switches on the run-time code.
//
// FMA contraction (the whole render kernel: sample, intersect, traverse, raygen, shade, render.wgsl):
// WGSL lets the driver fuse `a * b + c` into one fused multiply-add (naga emits no SPIR-V
// `NoContraction`; NVIDIA's Vulkan driver does fuse), which Rust never does and the OpenCL twin forbids
// (`FP_CONTRACT OFF`). Every floating-point product whose result feeds an addition or subtraction,
// directly or through a `let`, a return value or a vector component, therefore goes through `exact()`
// (`exact3()` for vectors), defined here: an integer OR with the uniform word `frame.zero` (always 0,
// unknown to the compiler), so the product is rounded to f32 before the sum exactly as in Rust (see
// generate.wgsl's head comment, which introduced it). Not wrapped: products by a power of two >= 1 of
// bounded operands (exact, so fused or not the sum rounds once; marked `fma-safe:`), and products that
// only feed other products, a division, min/max/clamp/abs or a comparison (no `+`/`-` to fuse with).
// Integer arithmetic is never contracted (lines marked `fma-safe: integer`). render-wgpu's test
// `render_kernel_products_are_not_contractible` scans these files for unprotected `x + y * z`.

// The identity on `x`, opaque to the compiler: `x` is rounded to f32 here, so a product passed through
// it is never fused with the addition it feeds.
fn exact(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) | frame.zero);
}

// `exact` on each component.
fn exact3(v: vec3<f32>) -> vec3<f32> {
    return bitcast<vec3<f32>>(bitcast<vec3<u32>>(v) | vec3<u32>(frame.zero));
}

// `a / b` and `sqrt(x)` rounded to nearest as in IEEE 754, as the CPU twin (Rust) and OpenCL
// (`-cl-fp32-correctly-rounded-divide-sqrt`) round them. Vulkan lets `/` err by 2.5 ULP and `sqrt`
// by more, and NVIDIA's driver uses its fast approximations: a last bit decides which cell a ray on a
// face belongs to. With CR_DIVIDE (every adapter but a CPU one, WgpuBackend::cr_divide) the
// approximation gets one Newton step and then the neighbour that the exact residual picks: with a
// fused `fma`, `a - q b` is exact for q within a few ULP of a / b, the quotient nearer a / b has the
// smaller residual, and no quotient lies halfway between two floats; for `sqrt`, `x - s^2` is exact
// and `s + u/2` (u the neighbour's distance) is passed iff `x - s^2 > s u` (the u^2/4 term lies below
// the residuals' granularity). Outside [1e-30, 1e30] (never a cell-deciding value) the refined
// approximation is returned. Without CR_DIVIDE these are the plain operators.
#ifdef CR_DIVIDE
// The float next to finite nonzero `x`, towards +inf (`up`) or -inf.
fn next_float(x: f32, up: bool) -> f32 {
    return bitcast<f32>(bitcast<i32>(x) + select(-1i, 1i, up == (x > 0.0f)));
}

fn div_rn(a: f32, b: f32) -> f32 {
    var q = a / b;
    if (!(abs(q) >= 1e-30f && abs(q) <= 1e30f && abs(a) >= 1e-30f && abs(a) <= 1e30f)) {
        return q;
    }
    q = fma(fma(-q, b, a), 1.0f / b, q);
    let r = fma(-q, b, a);
    // a / b = q + r / b: the neighbour on that side.
    let n = next_float(q, (r > 0.0f) == (b > 0.0f));
    return select(q, n, abs(fma(-n, b, a)) < abs(r));
}

fn sqrt_rn(x: f32) -> f32 {
    var s = sqrt(x);
    if (!(x >= 1e-30f && x <= 1e30f)) {
        return s;
    }
    s = fma(fma(-s, s, x), 0.5f / s, s);
    let r = fma(-s, s, x);
    if (r > 0.0f) {
        let up = next_float(s, true);
        return select(s, up, fma(-s, up - s, r) > 0.0f);
    }
    let down = next_float(s, false);
    return select(s, down, fma(s, s - down, r) <= 0.0f);
}
#else
fn div_rn(a: f32, b: f32) -> f32 {
    return a / b;
}

fn sqrt_rn(x: f32) -> f32 {
    return sqrt(x);
}
#endif

#if GENERIC || PRECISION == PRECISION_F16
// f16 bits to f32 with integer operations (unpack2x16float needs a capability some devices lack); exact
// for every finite f16. Inf/NaN (exponent 31) decode to finite values 2^16..2^17 instead: the world never
// stores them (densities are clamped to [0, 1]) and the kernel must not produce them.
fn decode_f16(page: u32, base: u32, i: u32) -> f32 {
    let w = page_word(page, base + (i >> 1u));
    let h = (w >> ((i & 1u) * 16u)) & 0xFFFFu;
    let sign = (h & 0x8000u) << 16u;
    let e = (h >> 10u) & 0x1Fu;
    let m = h & 0x3FFu;
    if (e == 0u) {
        // Zero or subnormal: m * 2^-24, exact (the product is a normal f32), so it needs no `exact`.
        let v = f32(m) * 5.9604645e-8f; // fma-safe: exact power-of-two scaling
        return select(v, -v, sign != 0u);
    }
    return bitcast<f32>(sign | ((e + 112u) << 23u) | (m << 13u));
}
#endif

#if GENERIC || PRECISION == PRECISION_U16
fn decode_u16(page: u32, base: u32, i: u32) -> f32 {
    let w = page_word(page, base + (i >> 1u));
    // The sample feeds `trilinear`'s differences: rounded here, not fused there.
    return exact(f32((w >> ((i & 1u) * 16u)) & 0xFFFFu) * (1.0f / 65535.0f));
}
#endif

#if GENERIC || PRECISION == PRECISION_U8
fn decode_u8(page: u32, base: u32, i: u32) -> f32 {
    let w = page_word(page, base + (i >> 2u));
    return exact(f32((w >> ((i & 3u) * 8u)) & 0xFFu) * (1.0f / 255.0f));
}
#endif

#if GENERIC || PRECISION == PRECISION_F32
fn decode_f32(page: u32, base: u32, i: u32) -> f32 {
    return bitcast<f32>(page_word(page, base + i));
}
#endif

// Decodes sample `i` of the words at `base` in page `page`.
fn decode_at(page: u32, base: u32, prec: u32, i: u32) -> f32 {
#ifdef GENERIC
    switch prec {
        case PRECISION_F16: { return decode_f16(page, base, i); }
        case PRECISION_U16: { return decode_u16(page, base, i); }
        case PRECISION_U8: { return decode_u8(page, base, i); }
        default: { return decode_f32(page, base, i); }
    }
#elif PRECISION == PRECISION_F16
    return decode_f16(page, base, i);
#elif PRECISION == PRECISION_U16
    return decode_u16(page, base, i);
#elif PRECISION == PRECISION_U8
    return decode_u8(page, base, i);
#else
    return decode_f32(page, base, i);
#endif
}

#ifdef SPARSE
// Word offset (in the record's page) of the samples of brick `b` of a sparse chunk: its table entry
// added to the region's start (layout: sparse.rs).
fn brick_base(rec: ChunkRecord, n: u32, b: vec3<u32>) -> u32 {
    let nb = (n + 3u) >> 2u;
    return rec.sample_offset + page_word(rec.sample_page, rec.sample_offset + b.x + nb * (b.y + nb * b.z)); // fma-safe: integer
}
#endif

// The sample at vertex `v` of chunk `rec` as the cell of brick `b` reads it: dense chunks by index,
// sparse ones from the brick (`v - 4b` in 0..=4; SPARSE, set by the backend for a sparse world).
fn load_sample(rec: ChunkRecord, n: u32, prec: u32, b: vec3<u32>, v: vec3<u32>) -> f32 {
#ifdef SPARSE
    if (rec.storage == STORAGE_SPARSE) {
        let base = brick_base(rec, n, b);
        let e = SPARSE_BRICK + 1u;
        let l = v - 4u * b; // fma-safe: integer
        return decode_at(rec.sample_page, base, prec, l.x + e * (l.y + e * l.z)); // fma-safe: integer
    }
#endif
    let s = n + 1u;
    return decode_at(rec.sample_page, rec.sample_offset, prec, v.x + s * (v.y + s * v.z)); // fma-safe: integer
}

// The 8 corners of cell `c`; corner `k` sits at offset `(k & 1, (k >> 1) & 1, k >> 2)`. A sparse
// chunk reads them from the cell's brick, whose table entry is read once.
fn load_corners(rec: ChunkRecord, n: u32, prec: u32, c: vec3<u32>) -> array<f32, 8> {
    return load_corners_strided(rec, n, prec, c, 1u);
}

// The samples `v + s k`, `k` in {0, 1}^3 (corner order of `load_corners`, which is s = 1), all in the
// brick of `v` (a cell, or a level cell of traverse.wgsl's `load_level_corners`); a sparse chunk
// reads that brick's table entry once.
fn load_corners_strided(rec: ChunkRecord, n: u32, prec: u32, v: vec3<u32>, s: u32) -> array<f32, 8> {
    var out: array<f32, 8>;
#ifdef SPARSE
    if (rec.storage == STORAGE_SPARSE) {
        let base = brick_base(rec, n, v >> vec3<u32>(2u));
        let e = SPARSE_BRICK + 1u;
        let l0 = (v.x & 3u) + e * ((v.y & 3u) + e * (v.z & 3u)); // fma-safe: integer
        for (var k = 0u; k < 8u; k++) {
            let i = l0 + s * (k & 1u) + e * s * ((k >> 1u) & 1u) + e * e * s * (k >> 2u); // fma-safe: integer
            out[k] = decode_at(rec.sample_page, base, prec, i);
        }
        return out;
    }
#endif
    let sn = n + 1u;
    let base = v.x + sn * (v.y + sn * v.z); // fma-safe: integer
    for (var k = 0u; k < 8u; k++) {
        let i = base + s * (k & 1u) + sn * s * ((k >> 1u) & 1u) + sn * sn * s * (k >> 2u); // fma-safe: integer
        out[k] = decode_at(rec.sample_page, rec.sample_offset, prec, i);
    }
    return out;
}

// Whether occupancy brick `b` (4^3 cells) of chunk `rec` holds no set bit: no surface, and in
// sparse storage a flag instead of samples.
fn brick_empty(rec: ChunkRecord, n: u32, b: vec3<u32>) -> bool {
#ifdef SPARSE
    if (rec.storage == STORAGE_SPARSE) {
        // A sparse brick's two words sit just before its samples (layout: sparse.rs).
        let sw = brick_base(rec, n, b) - OCC_BRICK_WORDS;
        return (page_word(rec.sample_page, sw) | page_word(rec.sample_page, sw + 1u)) == 0u;
    }
#endif
    let nb = (n + 3u) >> 2u;
    let w = rec.occ_offset + OCC_BRICK_WORDS * (b.x + nb * (b.y + nb * b.z)); // fma-safe: integer
    return (occupancy[w] | occupancy[w + 1u]) == 0u;
}

#ifdef FEAT_OCCUPANCY
// Bit index of cell `c` (occupancy.rs `bit_index`: bricks of 4^3 cells, 64 bits = 2 words each).
fn occ_bit_index(n: u32, c: vec3<u32>) -> u32 {
    let nb = (n + 3u) >> 2u;
    let b = (c.x >> 2u) + nb * ((c.y >> 2u) + nb * (c.z >> 2u)); // fma-safe: integer
    return 64u * b + (c.x & 3u) + 4u * (c.y & 3u) + 16u * (c.z & 3u); // fma-safe: integer
}

// Occupancy bit of cell `c` (layout: occupancy.rs).
fn occupancy_bit(rec: ChunkRecord, n: u32, c: vec3<u32>) -> bool {
    let i = occ_bit_index(n, c);
#ifdef SPARSE
    if (rec.storage == STORAGE_SPARSE) {
        let sw = brick_base(rec, n, c >> vec3<u32>(2u)) - OCC_BRICK_WORDS + ((i & 63u) >> 5u);
        return ((page_word(rec.sample_page, sw) >> (i & 31u)) & 1u) == 1u;
    }
#endif
    let w = occupancy[rec.occ_offset + (i >> 5u)];
    return ((w >> (i & 31u)) & 1u) == 1u;
}
#endif

// Trilinear interpolation of corners `c` at cell-local `f` in [0,1]^3: lerp in x, then y, then z.
fn trilinear(c: array<f32, 8>, f: vec3<f32>) -> f32 {
    let x00 = c[0] + exact((c[1] - c[0]) * f.x);
    let x10 = c[2] + exact((c[3] - c[2]) * f.x);
    let x01 = c[4] + exact((c[5] - c[4]) * f.x);
    let x11 = c[6] + exact((c[7] - c[6]) * f.x);
    let y0 = x00 + exact((x10 - x00) * f.y);
    let y1 = x01 + exact((x11 - x01) * f.y);
    return y0 + exact((y1 - y0) * f.z);
}

// Density at chunk-local point `p`, clamped into the chunk (`[0, n]^3`).
fn density_at(rec: ChunkRecord, n: u32, prec: u32, p: vec3<f32>) -> f32 {
    let nf = f32(n);
    let q = min(max(p, vec3<f32>(0.0f)), vec3<f32>(nf));
    let cx = min(u32(floor(q.x)), n - 1u);
    let cy = min(u32(floor(q.y)), n - 1u);
    let cz = min(u32(floor(q.z)), n - 1u);
    let f = q - vec3<f32>(f32(cx), f32(cy), f32(cz));
    return trilinear(load_corners(rec, n, prec, vec3<u32>(cx, cy, cz)), f);
}

// Density at chunk-local point `p` from a cell of brick `b` (the cell containing `p`, clamped into
// the brick's cells): a point on a face between two bricks is read from the one named.
fn density_in_brick(rec: ChunkRecord, n: u32, prec: u32, p: vec3<f32>, b: vec3<u32>) -> f32 {
    let lo = 4u * b; // fma-safe: integer
    let hi = min(lo + vec3<u32>(3u), vec3<u32>(n - 1u));
    let c = clamp(vec3<u32>(max(floor(p), vec3<f32>(0.0f))), lo, hi);
    let f = p - vec3<f32>(c);
    return trilinear(load_corners(rec, n, prec, c), f);
}
