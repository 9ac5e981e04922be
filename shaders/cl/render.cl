// The traversal kernel's entry: one work-item per pixel writes one PixelOut (2D NDRange).
//
// Twin of crates/terrain-core/src/reference/render.rs (`render_pixel`; `render_frame`'s loop is the
// NDRange). The global size is padded to the work-group size; padding work-items return at once.
// With DISPLAY (frames the viewer presents) only colour and distance are stored, as render.wgsl does
// (`reference::render::display_words`): `out` is a uint buffer of DISPLAY_WORDS_PER_PIXEL words a
// pixel, the width * height RGBA8 colours first, then the hit distances as f32 bits (MISS_DISTANCE for
// a miss), so the host can read back the colours alone and leave the distances for picking.
#pragma OPENCL FP_CONTRACT OFF

PixelOut render_pixel(__constant FrameUniform* f, const SceneView* view, uint px, uint py) {
    uint seed = pixel_seed(f, px, py);
    Ray ray = primary_ray(f, px, py);
    RayCounts counts = {0u, 0u, 0u, 0u};
    FirstHits fh = first_hits(f, view, &ray, &counts);
    uint steps = fh.steps;
    bool has_hit = fh.has_hit;
    Hit hit = fh.hit;
    float3 color = shade_primary(f, view, &ray, &fh, seed, &counts);
    PixelOut out;
    out.color = pack_rgba8(color);
    out.steps = steps;
    out.shadow_steps = counts.shadow_steps;
    out.reflect_steps = counts.reflect_steps;
    out.secondary_rays = counts.shadow_rays | (counts.reflect_rays << 16);
    if (has_hit) {
        out.dist = hit.t;
        out.chunk = hit.slot;
        out.voxel = hit.cell.x + f->chunk_size * (hit.cell.y + f->chunk_size * hit.cell.z);
    } else {
        out.dist = MISS_DISTANCE;
        out.chunk = NO_HIT;
        out.voxel = NO_HIT;
    }
    return out;
}

__kernel void render(__constant FrameUniform* frame, __global const ChunkRecord* records,
                     __global const uint* grid, __global const uint* occupancy,
                     PAGE_PARAMS,
#ifdef DISPLAY
                     __global uint* out) {
#else
                     __global PixelOut* out) {
#endif
    uint px = (uint)get_global_id(0);
    uint py = (uint)get_global_id(1);
    if (px >= frame->width || py >= frame->height) {
        return;
    }
    SceneView view;
    view.records = records;
    view.grid = grid;
    view.occupancy = occupancy;
    COPY_PAGES(view);
    uint i = py * frame->width + px;
#ifdef DISPLAY
    PixelOut p = render_pixel(frame, &view, px, py);
    out[i] = p.color;
    out[frame->width * frame->height + i] = as_uint(p.dist);
#else
    out[i] = render_pixel(frame, &view, px, py);
#endif
}
