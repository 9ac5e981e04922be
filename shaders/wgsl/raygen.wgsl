// Primary rays: one per pixel centre, pixel (0, 0) at the top left.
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
    return exact3(v * (1.0f / sqrt(dot3(v, v))));
}

fn primary_ray(px: u32, py: u32) -> Ray {
    // The 2 * products only feed divisions.
    let u = (2.0f * (f32(px) + 0.5f)) / f32(frame.width) - 1.0f;
    let v = 1.0f - (2.0f * (f32(py) + 0.5f)) / f32(frame.height);
    let d = frame.cam_forward.xyz + exact3(frame.cam_right.xyz * u) + exact3(frame.cam_up.xyz * v);
    return Ray(frame.cam_pos.xyz, normalize3(d));
}
