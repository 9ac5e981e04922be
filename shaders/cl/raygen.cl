// Primary rays: one per pixel centre (frame 0) or point (later progressive frames), pixel (0, 0) at
// the top left.
//
// Twin of crates/terrain-core/src/reference/raygen.rs.
#pragma OPENCL FP_CONTRACT OFF

float3 v3(float4 a) {
    return a.xyz;
}

// v / |v| spelled out (no `normalize` builtin, whose precision is the implementation's).
float3 normalize3(float3 v) {
    return v * (1.0f / sqrt(dot3(v, v)));
}

// The seed of pixel `(px, py)`'s sample sequence in frame `frame_index` (hash3: generate.cl).
uint pixel_seed(__constant FrameUniform* f, uint px, uint py) {
    return hash3((int)px, (int)py, (int)f->frame_index, 0x5EEDu);
}

// Sample `k` of a pixel's sequence: two uniforms in [0, 1), 24 bits each (exact).
float2 sample2(uint seed, uint k) {
    uint a = hash_u32(seed ^ (k * 0x9E3779B9u));
    uint b = hash_u32(a ^ 0x68E31DA4u);
    return (float2)((float)(a >> 8) * 0x1.0p-24f, (float)(b >> 8) * 0x1.0p-24f);
}

Ray primary_ray(__constant FrameUniform* f, uint px, uint py) {
    // Frames after the first of a progressive sequence aim at a point of the pixel (antialiasing).
    float2 j = (float2)(0.5f, 0.5f);
    if (f->frame_index > 0u) {
        j = sample2(pixel_seed(f, px, py), MAX_AO_RAYS + 2u);
    }
    float u = (2.0f * ((float)px + j.x)) / (float)f->width - 1.0f;
    float v = 1.0f - (2.0f * ((float)py + j.y)) / (float)f->height;
    float3 d = v3(f->cam_forward) + v3(f->cam_right) * u + v3(f->cam_up) * v;
    Ray r;
    r.o = v3(f->cam_pos);
    r.d = normalize3(d);
    return r;
}
