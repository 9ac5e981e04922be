//! `div_rn` and `sqrt_rn` (sample.wgsl, the `CR_DIVIDE` variant) round as IEEE 754 does, on this
//! device: the CPU twin's `a / b` and `x.sqrt()` bit for bit, for random operands over the whole
//! range the kernels use and for operands built to sit next to a rounding midpoint. The plain WGSL
//! operators are run beside them and their mismatches printed: on lavapipe there are none, on
//! NVIDIA's Vulkan driver they are what the correction exists for.
//!
//! Method: the `#ifdef CR_DIVIDE` block of sample.wgsl, cut out of the file verbatim (so the test
//! exercises the kernel's own text), composed into a one-entry compute shader over an array of
//! operand pairs.

mod common;

use render_wgpu::shaders::KERNEL_FILES;

/// The `#ifdef CR_DIVIDE` block of sample.wgsl (without the directives).
fn cr_block() -> String {
    let sample = KERNEL_FILES
        .iter()
        .find(|(name, _)| *name == "sample.wgsl")
        .expect("sample.wgsl in the kernel")
        .1;
    let start = sample.find("#ifdef CR_DIVIDE\n").expect("CR_DIVIDE block") + 17;
    let end = start + sample[start..].find("#else\n").expect("its #else");
    sample[start..end].to_string()
}

fn source() -> String {
    format!(
        "{}
@group(0) @binding(0) var<storage, read> operands: array<vec2<f32>>;
@group(0) @binding(1) var<storage, read_write> results: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read_write> fused: array<u32>;

@compute @workgroup_size(64)
fn probe(@builtin(global_invocation_id) id: vec3<u32>) {{
    let i = id.x;
    if (i >= arrayLength(&operands)) {{
        return;
    }}
    let a = operands[i].x;
    let b = operands[i].y;
    // A fused fma returns the product's rounding error here, an unfused one 0.
    if (fma(a, b, -(a * b)) != 0.0f) {{
        fused[0] = 1u;
    }}
    results[i] = vec4<u32>(
        bitcast<u32>(div_rn(a, b)),
        bitcast<u32>(sqrt_rn(abs(a))),
        bitcast<u32>(a / b),
        bitcast<u32>(sqrt(abs(a))),
    );
}}
",
        cr_block()
    )
}

/// xorshift64*: deterministic operands.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// A float of random sign, mantissa and exponent in 2^[-lo, hi).
    fn float(&mut self, lo: i32, hi: i32) -> f32 {
        let r = self.next();
        let e = (r % (lo + hi) as u64) as i32 - lo;
        let m = 1.0 + ((r >> 20) & 0x7F_FFFF) as f32 / 8_388_608.0;
        let s = if r >> 63 == 1 { -1.0 } else { 1.0 };
        s * m * 2f32.powi(e)
    }
}

/// Operand pairs: random over 2^[-40, 40) (quotients and roots well inside [1e-30, 1e30]), small
/// integers and powers of two (the kernels divide by chunk sizes and image sizes), and pairs whose
/// exact quotient or root lies within a few ULP of a midpoint between two floats.
fn operands() -> Vec<[f32; 2]> {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut v = Vec::new();
    for _ in 0..200_000 {
        v.push([rng.float(40, 40), rng.float(40, 40)]);
    }
    for a in 1..=300 {
        for b in [
            1.0f32, 3.0, 7.0, 32.0, 100.0, 128.0, 768.0, 1080.0, 1920.0, 3840.0,
        ] {
            v.push([a as f32 * 0.5 + 0.25, b]);
        }
    }
    for _ in 0..100_000 {
        // b * q + half an ULP of q, rounded: a quotient next to a midpoint.
        let b = rng.float(10, 10);
        let q = rng.float(10, 10);
        let mid = q as f64 + q.abs() as f64 * f32::EPSILON as f64 * 0.5;
        let a = (b as f64 * mid) as f32;
        v.push([a, b]);
        // A square next to the square of a midpoint.
        let s = rng.float(20, 20).abs();
        let m = s as f64 * (1.0 + f32::EPSILON as f64 * 0.5);
        v.push([(m * m) as f32, 1.0]);
    }
    v
}

/// Runs `source`'s `probe` entry over `ops`: the four result words per operand pair, and the flag
/// word (binding 2: two words, zero before the dispatch; the second stays zero).
fn dispatch(
    backend: &render_wgpu::WgpuBackend,
    source: String,
    ops: &[[f32; 2]],
) -> (Vec<[u32; 4]>, u32) {
    let device = backend.device();
    let queue = backend.queue();
    // Made as the kernels' modules are (the backend's `ShaderFactory`: on a device that offers
    // them, naga's SPIR-V with the float controls), so the probe sees the kernels' arithmetic.
    let storage = |binding, read_only| {
        render_wgpu::compute::layout_entry(
            binding,
            wgpu::BufferBindingType::Storage { read_only },
            0,
        )
    };
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("rounding probe"),
        entries: &[storage(0, true), storage(1, false), storage(2, false)],
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("rounding probe"),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = backend
        .shaders()
        .compute_pipeline(
            device,
            "rounding probe",
            &source,
            &pipeline_layout,
            &[0, 1, 2],
            "probe",
        )
        .expect("probe compiles");
    use wgpu::BufferUsages as U;
    let input = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("operands"),
        size: (ops.len() * 8) as u64,
        usage: U::STORAGE | U::COPY_DST,
        mapped_at_creation: false,
    });
    queue.write_buffer(&input, 0, bytemuck::cast_slice(ops));
    let size = (ops.len() * 16) as u64;
    let output = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("results"),
        size,
        usage: U::STORAGE | U::COPY_SRC,
        mapped_at_creation: false,
    });
    let read = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read back"),
        size,
        usage: U::MAP_READ | U::COPY_DST,
        mapped_at_creation: false,
    });
    let flag = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("fused"),
        size: 8,
        usage: U::STORAGE | U::COPY_SRC | U::COPY_DST,
        mapped_at_creation: false,
    });
    queue.write_buffer(&flag, 0, &[0; 8]);
    let read_flag = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read back fused"),
        size: 4,
        usage: U::MAP_READ | U::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("rounding probe"),
        layout: &layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: input.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: output.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: flag.as_entire_binding(),
            },
        ],
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups((ops.len() as u32).div_ceil(64), 1, 1);
    }
    encoder.copy_buffer_to_buffer(&output, 0, &read, 0, size);
    encoder.copy_buffer_to_buffer(&flag, 0, &read_flag, 0, 4);
    queue.submit([encoder.finish()]);
    for r in [&read, &read_flag] {
        r.slice(..)
            .map_async(wgpu::MapMode::Read, |r| r.expect("map"));
    }
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let flag = read_flag.slice(..).get_mapped_range().unwrap()[0] as u32;
    let got = bytemuck::pod_collect_to_vec(&read.slice(..).get_mapped_range().unwrap());
    (got, flag)
}

#[test]
fn div_rn_and_sqrt_rn_round_as_ieee() {
    let Some(backend) = common::backend("div_rn_and_sqrt_rn_round_as_ieee") else {
        return;
    };
    let ops = operands();
    let (got, fused) = dispatch(&backend, source(), &ops);
    let fused = fused == 1;

    let (mut bad_div, mut bad_sqrt, mut plain_div, mut plain_sqrt) = (Vec::new(), Vec::new(), 0, 0);
    for (&[a, b], g) in ops.iter().zip(&got) {
        let (q, s) = ((a / b).to_bits(), a.abs().sqrt().to_bits());
        if g[0] != q {
            bad_div.push(format!(
                "{a:e} / {b:e}: {:e}, IEEE {:e}",
                f32::from_bits(g[0]),
                a / b
            ));
        }
        if g[1] != s {
            bad_sqrt.push(format!(
                "sqrt {:e}: {:e}, IEEE {:e}",
                a.abs(),
                f32::from_bits(g[1]),
                a.abs().sqrt()
            ));
        }
        plain_div += usize::from(g[2] != q);
        plain_sqrt += usize::from(g[3] != s);
    }
    let name = &backend.adapter_info().name;
    let cr = backend.cr_divide();
    println!(
        "{name}: {} operand pairs; fma fused: {fused}; plain `/` differs from IEEE in {plain_div}, \
         plain `sqrt` in {plain_sqrt}; div_rn in {}, sqrt_rn in {}; the kernels use {}",
        ops.len(),
        bad_div.len(),
        bad_sqrt.len(),
        if cr { "div_rn/sqrt_rn (CR_DIVIDE)" } else { "the plain operators" },
    );
    if cr {
        // The correction's residuals are exact only with a fused fma.
        assert!(fused, "CR_DIVIDE on {name}, whose fma is not fused");
        let show: Vec<&String> = bad_div.iter().chain(&bad_sqrt).take(12).collect();
        assert!(
            bad_div.is_empty() && bad_sqrt.is_empty(),
            "div_rn/sqrt_rn not IEEE on {name}: {} divisions, {} roots, e.g.\n{show:#?}",
            bad_div.len(),
            bad_sqrt.len()
        );
    } else {
        assert!(
            plain_div == 0 && plain_sqrt == 0,
            "{name} runs the plain operators (no CR_DIVIDE), but its `/` differs from IEEE in \
             {plain_div} and its `sqrt` in {plain_sqrt} cases: WgpuBackend::cr_divide must be on here"
        );
    }
}

/// The float semantics the bit-exact kernels assume beyond `/` and `sqrt`, probed on this device
/// with the kernels' own shapes of arithmetic: the smooth brush's unrolled 3×3×3 sum (`smooth_mean`),
/// summed plainly (reported only) and with each partial sum ordered by `exact` as the kernel does
/// (required), then scaled by the constant 1/27; the smoothstep chain `k * (s * s * (3 - 2 s))` with
/// a run-time `k` (`brush_weight`; with a literal `k` lavapipe's compiler reassociates the constant,
/// which the kernels never write); and products whose exact value is subnormal (stiff cells' cubic
/// coefficients): flushed subnormals are counted and printed (Vulkan lets a driver flush them), and
/// where the backend's modules declare `DenormPreserve` (`render_wgpu::spirv`) none may differ.
#[test]
fn driver_float_semantics() {
    let Some(backend) = common::backend("driver_float_semantics") else {
        return;
    };
    const INV_27: f32 = 1.0 / 27.0;
    let source = format!(
        "
@group(0) @binding(0) var<storage, read> operands: array<vec2<f32>>;
@group(0) @binding(1) var<storage, read_write> results: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read_write> flag: array<u32>;

@compute @workgroup_size(64)
fn probe(@builtin(global_invocation_id) id: vec3<u32>) {{
    let n = arrayLength(&operands);
    let i = id.x;
    if (i >= n) {{
        return;
    }}
    // The smooth brush's shape: a 3x3x3 loop of constant trip counts (unrollable), summed plainly
    // and with each partial sum made opaque as the kernel does (`exact`: OR with a zero the
    // compiler cannot see, here flag[1]).
    let zero = flag[1];
    var sum = 0.0f;
    var sum_exact = 0.0f;
    for (var z = 0u; z < 3u; z++) {{
        for (var y = 0u; y < 3u; y++) {{
            for (var x = 0u; x < 3u; x++) {{
                let v = operands[(i + x + 3u * y + 9u * z) % n].x;
                sum += v;
                sum_exact = bitcast<f32>(bitcast<u32>(sum_exact + v) | zero);
            }}
        }}
    }}
    let s = operands[i].x;
    let chain = operands[(i + 7u) % n].x * (s * s * (3.0f - 2.0f * s));
    let tiny = operands[i].y * operands[(i + 1u) % n].y;
    if (tiny == 0.0f) {{
        flag[0] = 1u;
    }}
    results[i] = vec4<u32>(
        bitcast<u32>(sum),
        bitcast<u32>(chain),
        bitcast<u32>(sum_exact * bitcast<f32>({}u)),
        bitcast<u32>(tiny),
    );
}}
",
        INV_27.to_bits()
    );
    // x: densities in [0, 1); y: magnitudes around 2^-64, whose pairwise products are subnormal
    // (down to 2^-140) or just normal.
    let mut rng = Rng(0xD1B5_4A32_D192_ED03);
    let ops: Vec<[f32; 2]> = (0..100_000)
        .map(|_| {
            let x = (rng.next() >> 40) as f32 / 16_777_216.0;
            let y = rng.float(70, -58).abs();
            [x, y]
        })
        .collect();
    let (got, flushed_to_zero) = dispatch(&backend, source, &ops);
    let n = ops.len();
    let (mut plain_sums, mut chains, mut scaled, mut tiny) = (0, 0, 0, 0);
    let mut subnormal = 0;
    for (i, g) in got.iter().enumerate() {
        let mut sum = 0.0f32;
        for k in 0..27 {
            // x + 3 y + 9 z in the shader's loop order.
            sum += ops[(i + k) % n][0];
        }
        let s = ops[i][0];
        let chain = ops[(i + 7) % n][0] * (s * s * (3.0 - 2.0 * s));
        let t = ops[i][1] * ops[(i + 1) % n][1];
        subnormal += usize::from(t != 0.0 && !t.is_normal());
        plain_sums += usize::from(g[0] != sum.to_bits());
        chains += usize::from(g[1] != chain.to_bits());
        scaled += usize::from(g[2] != (sum * INV_27).to_bits());
        tiny += usize::from(g[3] != t.to_bits());
    }
    let name = &backend.adapter_info().name;
    let modules = backend.shaders().describe();
    println!(
        "{name} ({modules}): {n} cases: plain unrolled 27-term sums differ in {plain_sums}, smoothstep chains \
         in {chains}, exact()-ordered sums * (1/27) in {scaled}; products: {subnormal} subnormal, \
         {tiny} differ (flushed to zero seen: {})",
        flushed_to_zero == 1
    );
    // The plain sum is reported, not required: the kernels order their sums with `exact`.
    assert!(
        chains == 0 && scaled == 0,
        "{name} does not evaluate the brush's arithmetic as written: smoothstep chains differ in \
         {chains}, exact()-ordered 27-term sums * (1/27) in {scaled} of {n} cases"
    );
    // Where the modules declare `DenormPreserve`, no subnormal product may be flushed.
    if backend
        .shaders()
        .float_controls()
        .is_some_and(|c| c.denorm_preserve)
    {
        assert!(
            tiny == 0,
            "{name} ({modules}) declares DenormPreserve but {tiny} of {subnormal} subnormal \
             products differ"
        );
    }
}
