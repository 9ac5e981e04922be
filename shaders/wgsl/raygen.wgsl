// Primary rays: one per pixel centre (frame 0) or point (later progressive frames), pixel (0, 0) at
// the top left. `hash_u32`/`hash3` are the twins of reference/generate.rs.
//
// Twin of crates/terrain-core/src/reference/raygen.rs. `dot3` and `normalize3` spell out glam's
// `dot` ((x*x + y*y) + z*z) and `v * (1 / sqrt(v.v))`: the `dot`/`normalize` builtins may sum in
// another order or use an approximate inverse square root. Products that feed a sum go through
// `exact`/`exact3` (sample.wgsl: FMA contraction).

fn dot3(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return exact(a.x * b.x) + exact(a.y * b.y) + exact(a.z * b.z);
}

fn normalize3(v: vec3<f32>) -> vec3<f32> {
    // Rounded here: normalised vectors feed sums (`reflect3`, `bump_normal`'s tilt).
    return exact3(v * div_rn(1.0f, sqrt_rn(dot3(v, v))));
}

fn hash_u32(x0: u32) -> u32 {
    var x = x0;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    let h = (bitcast<u32>(x) * 0x8da6b343u) ^ (bitcast<u32>(y) * 0xd8163841u) ^ (bitcast<u32>(z) * 0xcb1ab31fu);
    return hash_u32(h ^ seed);
}


// The seed of pixel `(px, py)`'s sample sequence in frame `frame.frame_index`.
fn pixel_seed(px: u32, py: u32) -> u32 {
    return hash3(i32(px), i32(py), i32(frame.frame_index), 0x5EEDu);
}

// Sample `k` of a pixel's sequence: two uniforms in [0, 1), 24 bits each (exact).
fn sample2(seed: u32, k: u32) -> vec2<f32> {
    let a = hash_u32(seed ^ (k * 0x9E3779B9u));
    let b = hash_u32(a ^ 0x68E31DA4u);
    return vec2<f32>(f32(a >> 8u) * (1.0f / 16777216.0f), f32(b >> 8u) * (1.0f / 16777216.0f)); // fma-safe: exact
}

fn primary_ray(px: u32, py: u32) -> Ray {
    // Frames after the first of a progressive sequence aim at a point of the pixel (antialiasing).
    var j = vec2<f32>(0.5f);
    if (frame.frame_index > 0u) {
        j = sample2(pixel_seed(px, py), MAX_AO_RAYS + 2u);
    }
    // The 2 * products only feed divisions.
    let u = div_rn(2.0f * (f32(px) + j.x), f32(frame.width)) - 1.0f;
    let v = 1.0f - div_rn(2.0f * (f32(py) + j.y), f32(frame.height));
    let d = frame.cam_forward.xyz + exact3(frame.cam_right.xyz * u) + exact3(frame.cam_up.xyz * v);
    return Ray(frame.cam_pos.xyz, normalize3(d));
}
