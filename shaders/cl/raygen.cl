// Primary rays: one per pixel centre, pixel (0, 0) at the top left.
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

Ray primary_ray(__constant FrameUniform* f, uint px, uint py) {
    float u = (2.0f * ((float)px + 0.5f)) / (float)f->width - 1.0f;
    float v = 1.0f - (2.0f * ((float)py + 0.5f)) / (float)f->height;
    float3 d = v3(f->cam_forward) + v3(f->cam_right) * u + v3(f->cam_up) * v;
    Ray r;
    r.o = v3(f->cam_pos);
    r.d = normalize3(d);
    return r;
}
