// The brush kernel: the new density of every sample of a stroke's box, from a snapshot of the box.
//
// Twin of crates/terrain-core/src/reference/brush.rs (`BrushUniform`, `dot3`, `sub3`,
// `segment_distance2`, `stroke_distance2`, `brush_weight`, `input_index`, `smooth_mean`,
// `brush_sample`, `brush` = one invocation of `run_brush`), same names, same float operations in the
// same order; the contract is at the top of brush.rs. Composed after the generated header shared.wgsl
// (`BrushUniform`, BRUSH_*; render_wgpu::compute::brush_source); the host is
// crates/render-wgpu/src/compute.rs.
//
// Deviations:
// - The uniform and the buffers are module-scope bindings instead of arguments.
// - The uniform's `zero` and `_pad1` are uploaded as 0 by the host (the CPU twin ignores them).
//   `exact()` ORs `zero` into a product, so the product is rounded before the sum it feeds: WGSL lets
//   the driver fuse `a * b + c` into an FMA (naga emits no SPIR-V `NoContraction`), Rust never does.
//   Every product that feeds `+`/`-` goes through it; `2 * s` is exact and needs none. With this the
//   result is bit-exact with `run_brush` on any conforming device.
// - `1 / 27` and BRUSH_ABSENT are spelled as their f32 bit patterns (no constant folding in another
//   precision).
// - `target` (flatten's plane value) is a WGSL reserved word: it is `goal` here.
// - The polyline loop runs at most BRUSH_MAX_POINTS - 1 times whatever `point_count` says.

// Rust `-3.0e38f32` (BRUSH_ABSENT) and `1.0f32 / 27.0`.
const BRUSH_ABSENT_BITS: u32 = 0xff61b1e6u;
const INV_27_BITS: u32 = 0x3d17b426u;

@group(0) @binding(0) var<uniform> b: BrushUniform;
// Relative to box_lo; w = 1 / |segment to the next point|^2.
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
// Decoded snapshot of the box grown by one sample per side (dims box_dims + 2).
@group(0) @binding(2) var<storage, read> input: array<f32>;
// New densities of the box, x fastest.
@group(0) @binding(3) var<storage, read_write> out_samples: array<f32>;

fn exact(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) | b.zero);
}

fn absent() -> f32 {
    return bitcast<f32>(BRUSH_ABSENT_BITS);
}

// (a.x·b.x + a.y·b.y) + a.z·b.z, each product rounded.
fn dot3(a: vec3<f32>, c: vec3<f32>) -> f32 {
    return (exact(a.x * c.x) + exact(a.y * c.y)) + exact(a.z * c.z);
}

fn sub3(a: vec3<f32>, c: vec3<f32>) -> vec3<f32> {
    return a - c;
}

// Squared distance from `q` to segment `a -> e`; `inv_len2` = 1 / |e - a|^2 (0 for a point).
fn segment_distance2(q: vec3<f32>, a: vec3<f32>, e: vec3<f32>, inv_len2: f32) -> f32 {
    let ab = sub3(e, a);
    let aq = sub3(q, a);
    let t = clamp(dot3(aq, ab) * inv_len2, 0.0, 1.0);
    let c = vec3<f32>(a.x + exact(ab.x * t), a.y + exact(ab.y * t), a.z + exact(ab.z * t));
    let d = sub3(q, c);
    return dot3(d, d);
}

// Squared distance from `q` to the stroke's polyline.
fn stroke_distance2(q: vec3<f32>) -> f32 {
    let p0 = points[0];
    let d0 = sub3(q, p0.xyz);
    var best = dot3(d0, d0);
    let count = min(b.point_count, BRUSH_MAX_POINTS);
    for (var s = 1u; s < count; s++) {
        let a = points[s - 1u];
        let e = points[s];
        best = min(best, segment_distance2(q, a.xyz, e.xyz, a.w));
    }
    return best;
}

// The brush weight at `q` (relative to box_lo), in [0, strength].
fn brush_weight(q: vec3<f32>) -> f32 {
    let d2 = stroke_distance2(q);
    let s = clamp((b.r2 - d2) * b.fall_scale, 0.0, 1.0);
    // 2 * s is exact, so 3 - 2 * s rounds once whether fused or not.
    return b.strength * (s * s * (3.0 - 2.0 * s));
}

// Snapshot index of input sample (x, y, z) (halo coordinates: output i is input i + 1).
fn input_index(x: u32, y: u32, z: u32) -> u32 {
    let dx = b.box_dims.x + 2u;
    let dy = b.box_dims.y + 2u;
    return x + dx * (y + dy * z);
}

// Mean of the 3x3x3 neighbourhood of output sample (i, j, k); absent samples count as `old`.
fn smooth_mean(i: u32, j: u32, k: u32, old: f32) -> f32 {
    var sum = 0.0f;
    for (var z = 0u; z < 3u; z++) {
        for (var y = 0u; y < 3u; y++) {
            for (var x = 0u; x < 3u; x++) {
                let v = input[input_index(i + x, j + y, k + z)];
                // Each partial sum passes `exact`: the unrolled 27-term sum must not be re-associated
                // (the smooth brush was 1 ULP off the reference on NVIDIA's Vulkan driver).
                sum = exact(sum + select(v, old, v == absent()));
            }
        }
    }
    // The mean feeds `mean - old` in `brush_sample`: rounded here, or the driver fuses the two
    // (49 of 1331 samples 1 ULP off on the H100, 2026-12-24).
    return exact(sum * bitcast<f32>(INV_27_BITS));
}

// The new (unquantised) density of output sample (i, j, k).
fn brush_sample(i: u32, j: u32, k: u32) -> f32 {
    let old = input[input_index(i + 1u, j + 1u, k + 1u)];
    if (old == absent()) {
        return old;
    }
    let w = brush_weight(vec3<f32>(f32(i), f32(j), f32(k)));
    switch b.kind {
        case BRUSH_REMOVE: {
            return min(old, old + exact((b.air - old) * w));
        }
        case BRUSH_ADD: {
            return max(old, old + exact((b.solid - old) * w));
        }
        case BRUSH_SMOOTH: {
            return old + exact((smooth_mean(i, j, k, old) - old) * w);
        }
        case BRUSH_FLATTEN: {
            let goal = clamp(b.iso + exact((b.plane_y - f32(j)) * b.ramp), b.air, b.solid);
            return old + exact((goal - old) * w);
        }
        default: {
            return old;
        }
    }
}

// One invocation per output sample of the box.
@compute @workgroup_size(BRUSH_GROUP, BRUSH_GROUP, BRUSH_GROUP)
fn brush(@builtin(global_invocation_id) gid: vec3<u32>) {
    let d = b.box_dims.xyz;
    if (any(gid >= d)) {
        return;
    }
    out_samples[gid.x + d.x * (gid.y + d.y * gid.z)] = brush_sample(gid.x, gid.y, gid.z);
}
