// The traversal kernel's entry: the bindings, `render_pixel` per invocation, and `@compute fn render`.
//
// Twin of crates/terrain-core/src/reference/render.rs. The reference's `render_frame` loop over pixels
// is the dispatch: one 8x8 workgroup per tile, invocations outside the image return at once. Binding
// numbers are those of render-wgpu's bind group layout (`render_wgpu::shaders::BINDING_*`). With DISPLAY
// (frames the viewer presents) only colour and distance are stored (`reference::render::display_words`).

@group(0) @binding(0) var<uniform> frame: FrameUniform;
@group(0) @binding(1) var<storage, read> records: array<ChunkRecord>;
@group(0) @binding(2) var<storage, read> grid: array<u32>;
@group(0) @binding(3) var<storage, read> occupancy: array<u32>;
// Bindings 4..15: the sample pages (pages.wgsl, generated from MAX_SAMPLE_PAGES).
#ifdef DISPLAY
// Display frames: `width * height` RGBA8 colours, then as many hit distances (f32 bits) for picking.
@group(0) @binding(16) var<storage, read_write> pixels: array<u32>;
#else
@group(0) @binding(16) var<storage, read_write> pixels: array<PixelOut>;
#endif

fn render_pixel(px: u32, py: u32) -> PixelOut {
    let seed = pixel_seed(px, py);
    let ray = primary_ray(px, py);
    var counts = RayCounts(0u, 0u, 0u, 0u);
    let fh = first_hits(ray, &counts);
    let hit = fh.hit;
    let steps = fh.steps;
    let color = shade_primary(ray, fh, seed, &counts);
    let rays = counts.shadow_rays | (counts.reflect_rays << 16u);
    if (hit.found) {
        let n = frame.chunk_size;
        let voxel = hit.cell.x + n * (hit.cell.y + n * hit.cell.z); // fma-safe: integer
        return PixelOut(pack_rgba8(color), hit.t, hit.slot, voxel, steps, counts.shadow_steps, counts.reflect_steps, rays);
    }
    return PixelOut(pack_rgba8(color), MISS_DISTANCE, NO_HIT, NO_HIT, steps, counts.shadow_steps, counts.reflect_steps, rays);
}

@compute @workgroup_size(8, 8, 1)
fn render(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= frame.width || gid.y >= frame.height) {
        return;
    }
    let i = gid.y * frame.width + gid.x; // fma-safe: integer
#ifdef DISPLAY
    let p = render_pixel(gid.x, gid.y);
    pixels[i] = p.color;
    pixels[frame.width * frame.height + i] = bitcast<u32>(p.dist); // fma-safe: integer
#else
    pixels[i] = render_pixel(gid.x, gid.y);
#endif
}
