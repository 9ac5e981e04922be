// Fetching densities: decode a stored sample, a cell's 8 corners, an occupancy bit, trilinear density.
//
// Twin of crates/terrain-core/src/reference/sample.rs. Deviation: the reference indexes a slice of
// pages; here a record's `sample_page` selects one of MAX_SAMPLE_PAGES (12) buffer arguments; the
// sparse path (brick table, sparse.rs) compiles only with SPARSE. All sample reads go through
// `decode_at`, the one place a second storage path (3D images) plugs in.
#pragma OPENCL FP_CONTRACT OFF

// The buffers the render kernel binds (reference: `SceneView`); the pages' fields, arguments and
// switch cases are generated from MAX_SAMPLE_PAGES into shared.h.
typedef struct SceneView {
    __global const ChunkRecord* records;
    __global const uint* grid;
    __global const uint* occupancy;
    SCENE_VIEW_PAGES
} SceneView;

// A world in one page (MULTI_PAGE off, set by the backend) skips the switch, as sample.wgsl does.
__global const uint* sample_page(const SceneView* view, uint page) {
#ifndef MULTI_PAGE
    return view->page0;
#else
    switch (page) {
        SAMPLE_PAGE_CASES(view)
    }
#endif
}

// Sample `i` of the words at `base` in page `page`. f16: the device is little-endian (checked on
// the host), so half `2·base + i` of the page is the (i & 1) half of word base + (i >> 1);
// vload_half converts exactly, as `half::f16::to_f32` does.
float decode_at(const SceneView* view, uint page_index, uint base, uint precision, uint i) {
    __global const uint* page = sample_page(view, page_index);
    if (precision == PRECISION_F16) {
        return vload_half(2u * base + i, (__global const half*)page);
    } else if (precision == PRECISION_U16) {
        uint w = page[base + (i >> 1)];
        // 0x1.000100p-16f is the f32 `1.0 / 65535.0` the reference multiplies by.
        return (float)((w >> ((i & 1u) * 16u)) & 0xFFFFu) * 0x1.000100p-16f;
    } else if (precision == PRECISION_U8) {
        uint w = page[base + (i >> 2)];
        // 0x1.010102p-8f is the f32 `1.0 / 255.0`.
        return (float)((w >> ((i & 3u) * 8u)) & 0xFFu) * 0x1.010102p-8f;
    }
    return as_float(page[base + i]);
}

#ifdef SPARSE
// Word offset (in the record's page) of the samples of brick `b` of a sparse chunk: its table entry
// added to the region's start (layout: sparse.rs).
uint brick_base(const SceneView* view, const ChunkRecord* rec, uint n, uint3 b) {
    uint nb = (n + 3u) >> 2;
    __global const uint* page = sample_page(view, rec->sample_page);
    return rec->sample_offset + page[rec->sample_offset + b.x + nb * (b.y + nb * b.z)];
}
#endif

// The sample at vertex `v` of chunk `rec` as the cell of brick `b` reads it: dense chunks by index,
// sparse ones from the brick (`v - 4b` in 0..=4; SPARSE, set by the backend for a sparse world).
float load_sample(const SceneView* view, const ChunkRecord* rec, uint n, uint precision, uint3 b,
                  uint3 v) {
#ifdef SPARSE
    if (rec->storage == STORAGE_SPARSE) {
        uint base = brick_base(view, rec, n, b);
        uint e = SPARSE_BRICK + 1u;
        uint3 l = v - 4u * b;
        return decode_at(view, rec->sample_page, base, precision, l.x + e * (l.y + e * l.z));
    }
#endif
    uint s = n + 1u;
    return decode_at(view, rec->sample_page, rec->sample_offset, precision,
                     v.x + s * (v.y + s * v.z));
}

// The samples v + s k, k in {0, 1}^3 (corner order of `load_corners`, which is s = 1), all in the
// brick of `v` (a cell, or a level cell of traverse.cl's `load_level_corners`); a sparse chunk reads
// that brick's table entry once.
void load_corners_strided(const SceneView* view, const ChunkRecord* rec, uint n, uint precision,
                          uint3 v, uint s, float out[8]) {
#ifdef SPARSE
    if (rec->storage == STORAGE_SPARSE) {
        uint base = brick_base(view, rec, n, v >> 2);
        uint e = SPARSE_BRICK + 1u;
        uint l0 = (v.x & 3u) + e * ((v.y & 3u) + e * (v.z & 3u));
        for (uint k = 0u; k < 8u; ++k) {
            uint i = l0 + s * (k & 1u) + e * s * ((k >> 1) & 1u) + e * e * s * (k >> 2);
            out[k] = decode_at(view, rec->sample_page, base, precision, i);
        }
        return;
    }
#endif
    uint sn = n + 1u;
    uint base = v.x + sn * (v.y + sn * v.z);
    for (uint k = 0u; k < 8u; ++k) {
        uint i = base + s * (k & 1u) + sn * s * ((k >> 1) & 1u) + sn * sn * s * (k >> 2);
        out[k] = decode_at(view, rec->sample_page, rec->sample_offset, precision, i);
    }
}

// The 8 corners of cell `c`; corner k at offset (k & 1, (k >> 1) & 1, k >> 2). A sparse chunk reads
// them from the cell's brick, whose table entry is read once.
void load_corners(const SceneView* view, const ChunkRecord* rec, uint n, uint precision, uint3 c,
                  float out[8]) {
    load_corners_strided(view, rec, n, precision, c, 1u, out);
}

// Whether occupancy brick `b` (4^3 cells) of chunk `rec` holds no set bit: no surface, and in sparse
// storage a flag instead of samples.
bool brick_empty(const SceneView* view, const ChunkRecord* rec, uint n, uint3 b) {
#ifdef SPARSE
    if (rec->storage == STORAGE_SPARSE) {
        // A sparse brick's two words sit just before its samples (layout: sparse.rs).
        __global const uint* page = sample_page(view, rec->sample_page);
        uint sw = brick_base(view, rec, n, b) - OCC_BRICK_WORDS;
        return (page[sw] | page[sw + 1u]) == 0u;
    }
#endif
    uint nb = (n + 3u) >> 2;
    uint w = rec->occ_offset + OCC_BRICK_WORDS * (b.x + nb * (b.y + nb * b.z));
    return (view->occupancy[w] | view->occupancy[w + 1u]) == 0u;
}

// Bit index of cell `c` (occupancy.rs `bit_index`: bricks of 4^3 cells, 64 bits = 2 words each).
uint occ_bit_index(uint n, uint3 c) {
    uint nb = (n + 3u) >> 2;
    uint b = (c.x >> 2) + nb * ((c.y >> 2) + nb * (c.z >> 2));
    return 64u * b + (c.x & 3u) + 4u * (c.y & 3u) + 16u * (c.z & 3u);
}

// Occupancy bit of cell `c` (layout: occupancy.rs).
bool occupancy_bit(const SceneView* view, const ChunkRecord* rec, uint n, uint3 c) {
    uint i = occ_bit_index(n, c);
#ifdef SPARSE
    if (rec->storage == STORAGE_SPARSE) {
        __global const uint* page = sample_page(view, rec->sample_page);
        uint sw = brick_base(view, rec, n, c >> 2) - OCC_BRICK_WORDS + ((i & 63u) >> 5);
        return ((page[sw] >> (i & 31u)) & 1u) == 1u;
    }
#endif
    uint w = view->occupancy[rec->occ_offset + (i >> 5)];
    return ((w >> (i & 31u)) & 1u) == 1u;
}

// Trilinear interpolation at cell-local f: lerp in x, then y, then z.
float trilinear(const float c[8], float3 f) {
    float x00 = c[0] + (c[1] - c[0]) * f.x;
    float x10 = c[2] + (c[3] - c[2]) * f.x;
    float x01 = c[4] + (c[5] - c[4]) * f.x;
    float x11 = c[6] + (c[7] - c[6]) * f.x;
    float y0 = x00 + (x10 - x00) * f.y;
    float y1 = x01 + (x11 - x01) * f.y;
    return y0 + (y1 - y0) * f.z;
}

// Density at chunk-local p, clamped into [0, n]^3.
float density_at(const SceneView* view, const ChunkRecord* rec, uint n, uint precision, float3 p) {
    float nf = (float)n;
    float3 q = vclamp3(p, (float3)(0.0f), (float3)(nf));
    uint cx = min(f32_to_u32(floor(q.x)), n - 1u);
    uint cy = min(f32_to_u32(floor(q.y)), n - 1u);
    uint cz = min(f32_to_u32(floor(q.z)), n - 1u);
    float3 f = q - (float3)((float)cx, (float)cy, (float)cz);
    float c[8];
    load_corners(view, rec, n, precision, (uint3)(cx, cy, cz), c);
    return trilinear(c, f);
}

// Density at chunk-local p from a cell of brick `b` (the cell containing p, clamped into the
// brick's cells): a point on a face between two bricks is read from the one named.
float density_in_brick(const SceneView* view, const ChunkRecord* rec, uint n, uint precision,
                       float3 p, uint3 b) {
    uint3 lo = 4u * b;
    uint3 hi = min(lo + (uint3)(3u), (uint3)(n - 1u));
    uint3 c = (uint3)(f32_to_u32(fmax(floor(p.x), 0.0f)), f32_to_u32(fmax(floor(p.y), 0.0f)),
                      f32_to_u32(fmax(floor(p.z), 0.0f)));
    c = min(max(c, lo), hi);
    float3 f = p - (float3)((float)c.x, (float)c.y, (float)c.z);
    float corners[8];
    load_corners(view, rec, n, precision, c, corners);
    return trilinear(corners, f);
}
