//! The compute kernels of both GPU backends (`generate.wgsl` / `generate.cl`, `brush.wgsl` /
//! `brush.cl`) against the CPU reference, one body per property expanded for wgpu (`GpuCompute`)
//! and OpenCL (`OclCompute`) through [`ComputeDevice`]: device chunks must equal
//! `world::generate_chunk` and device brush output must equal `run_brush`, bit for bit. Small
//! chunks (16³, 32³) keep the run to seconds on lavapipe and PoCL; the 129³ timing test is
//! `--ignored`. Each API's own checks (naga validation, OpenCL source rules, the constants in each
//! kernel language) stay in `crates/render-wgpu/tests/compute.rs` and
//! `crates/render-ocl/tests/compute.rs`.
//!
//! Without a device the tests print SKIPPED and pass, unless `ISOTERRA_REQUIRE_GPU=1`.

use isoterra_tests::{on_compute_devices, GpuComputeDevice};
use render_wgpu::compute::{GpuCompute, BRUSH_WGSL, GENERATE_WGSL};
use terrain_core::compute::ComputeDevice;
use terrain_core::config::Precision;
use terrain_core::edit::{BrushDispatch, BrushKind, Stroke};
use terrain_core::generator::{GeneratorParams, Octave};
use terrain_core::reference::brush::run_brush;
use terrain_core::world::{generate_chunk, load_sample, ChunkCoord, ChunkData, World, WorldDesc};

fn desc(chunk_size: u32, precision: Precision) -> WorldDesc {
    WorldDesc {
        chunk_size,
        precision,
        iso: 0.5,
    }
}

/// Bit differences between two packed sample arrays: (differing samples, max |decoded difference|).
fn sample_diff(p: Precision, a: &[u32], b: &[u32], count: usize) -> (usize, f32) {
    let mut differing = 0;
    let mut max = 0.0f32;
    for i in 0..count {
        let (x, y) = (load_sample(p, a, i), load_sample(p, b, i));
        if x.to_bits() != y.to_bits() {
            differing += 1;
            max = max.max((x - y).abs());
        }
    }
    (differing, max)
}

/// GPU chunks of `coords` vs the CPU; panics with the measured difference on any mismatch.
fn check_chunks(
    gpu: &dyn GpuComputeDevice,
    d: &WorldDesc,
    params: &GeneratorParams,
    seed: u64,
    coords: &[ChunkCoord],
) -> Option<f64> {
    let g = gpu.generate_chunks(d, params, seed, coords).unwrap();
    assert_eq!(g.chunks.len(), coords.len());
    let count = (d.chunk_size as usize + 1).pow(3);
    for (c, got) in coords.iter().zip(&g.chunks) {
        let want = generate_chunk(d, params, seed, *c);
        assert_eq!(got.coord, *c);
        if let (ChunkData::Dense { samples: w, .. }, ChunkData::Dense { samples: s, .. }) =
            (&want.data, &got.data)
        {
            let (n, max) = sample_diff(d.precision, w, s, count);
            assert_eq!(
                (n, max),
                (0, 0.0),
                "{:?} n={} chunk {c:?} seed {seed}: {n} of {count} samples differ, max {max}",
                d.precision,
                d.chunk_size
            );
            assert_eq!(w, s, "{:?}: padding bits differ", d.precision);
        }
        assert_eq!(got, &want, "{:?} chunk {c:?}", d.precision);
    }
    g.gpu_ms
}

/// Eight octaves exercising every rotation and shifts down to 1 (fade at coarse fractions).
fn busy_params() -> GeneratorParams {
    let mut p = GeneratorParams::for_height(32);
    p.octaves = (0..8)
        .map(|i| Octave {
            shift: [1, 2, 3, 4, 5, 7, 11, 20][i],
            amplitude: 0.9 / (i as f32 + 1.0),
            rotation: (i % 3) as u32,
        })
        .collect();
    p.cave_ceiling = 30.0;
    p.cave_width = 0.2;
    p
}

/// No noise, ground far above: every sample clamps to 1 (a uniform solid chunk).
fn solid_params() -> GeneratorParams {
    GeneratorParams {
        ground_level: 1000.0,
        octaves: Vec::new(),
        cave_ceiling: -10.0,
        ..GeneratorParams::default()
    }
}

const SEED: u64 = 0x1234_5678_9abc_def0;

fn generated_chunks_equal_the_cpu_bit_for_bit(gpu: &dyn GpuComputeDevice, _device: &str) {
    // Far-from-origin chunks too: sample coordinates near ±1.6e6, rotated up to ±1.8e7.
    let coords = [
        ChunkCoord { x: 0, z: 0 },
        ChunkCoord { x: 1, z: 0 },
        ChunkCoord { x: -1, z: 2 },
        ChunkCoord {
            x: 100_000,
            z: -77_777,
        },
    ];
    for p in Precision::ALL {
        check_chunks(
            gpu,
            &desc(16, p),
            &GeneratorParams::for_height(16),
            SEED,
            &coords,
        );
        check_chunks(gpu, &desc(16, p), &busy_params(), 99, &coords[..2]);
    }
    check_chunks(
        gpu,
        &desc(32, Precision::F32),
        &GeneratorParams::for_height(32),
        7,
        &coords,
    );
    // Odd sample count per word (17³ u8 → the last word is partial) is covered above; uniform:
    for p in Precision::ALL {
        let g = gpu
            .generate_chunks(&desc(16, p), &solid_params(), 1, &coords[..1])
            .unwrap();
        assert_eq!(g.chunks[0].data, ChunkData::Uniform { value: 1.0 }, "{p:?}");
        check_chunks(gpu, &desc(16, p), &solid_params(), 1, &coords[..1]);
    }
}

fn a_different_seed_gives_different_samples(gpu: &dyn GpuComputeDevice, _device: &str) {
    let d = desc(16, Precision::F32);
    let params = GeneratorParams::for_height(16);
    let a = gpu
        .generate_samples(&d, &params, SEED, &[[0, 0, 0]])
        .unwrap();
    let b2 = gpu
        .generate_samples(&d, &params, SEED + 1, &[[0, 0, 0]])
        .unwrap();
    let count = 17usize.pow(3);
    let (n, _) = sample_diff(Precision::F32, a.chunk(0), b2.chunk(0), count);
    assert!(n > count / 2, "only {n} of {count} samples differ");
    // ...and so does the CPU's, sample for sample with the GPU's.
    let cpu = generate_chunk(&d, &params, SEED + 1, ChunkCoord { x: 0, z: 0 });
    let ChunkData::Dense { samples, .. } = cpu.data else {
        panic!("dense expected")
    };
    assert_eq!(samples, b2.chunk(0));
    // A shifted origin is a different chunk: generation depends on world coordinates only.
    let shifted = gpu
        .generate_samples(&d, &params, SEED, &[[16, 0, 0]])
        .unwrap();
    let (n, _) = sample_diff(Precision::F32, a.chunk(0), shifted.chunk(0), count);
    assert!(n > count / 2);
}

fn generated_world_equals_world_generate_and_shares_borders(
    gpu: &dyn GpuComputeDevice,
    _device: &str,
) {
    let d = desc(16, Precision::U8);
    let params = GeneratorParams::for_height(16);
    let origin = ChunkCoord { x: -1, z: 3 };
    let (world, ms) = gpu.generate_world(d, &params, 5, origin, 3, 2).unwrap();
    let cpu = World::generate(d, &params, 5, origin, 3, 2).unwrap();
    assert_eq!(world.chunk_count(), 6);
    for c in cpu.chunks() {
        assert_eq!(world.chunk(c.coord), Some(c), "{:?}", c.coord);
    }
    // Neighbours agree on their shared face (x = 0 of chunk (0, 3) is x = 16 of chunk (-1, 3)).
    for y in 0..=16 {
        for z in 48..=64 {
            let v = world.sample([0, y, z]).unwrap();
            assert_eq!(Some(v), cpu.sample([0, y, z]));
        }
    }
    eprintln!("generate_world 3x2 chunks of 17^3 u8: gpu {ms:?} ms");
    // Bad input is refused, not run.
    let mut bad = params.clone();
    bad.octaves[0].shift = 40;
    assert!(gpu.generate_world(d, &bad, 5, origin, 1, 1).is_err());
}

fn chunk_timing_33(gpu: &dyn GpuComputeDevice, device: &str) {
    let d = desc(32, Precision::F32);
    let params = GeneratorParams::for_height(32);
    let coords = [ChunkCoord { x: 3, z: -2 }];
    let ms = check_chunks(gpu, &d, &params, SEED, &coords);
    // Second run: warm pipeline.
    let ms2 = check_chunks(gpu, &d, &params, SEED, &coords);
    eprintln!(
        "generate_chunk 33^3 f32 on {}: {ms:?} ms, again {ms2:?} ms (timestamps {})",
        device,
        gpu.has_timestamps()
    );
    if gpu.has_timestamps() {
        assert!(ms2.is_some());
    }
}

fn chunk_timing_129(gpu: &dyn GpuComputeDevice, device: &str) {
    let d = desc(128, Precision::F32);
    let params = GeneratorParams::default();
    let coords = [ChunkCoord { x: 1, z: 1 }];
    let t = std::time::Instant::now();
    let ms = check_chunks(gpu, &d, &params, SEED, &coords);
    let wall = t.elapsed();
    let g = gpu
        .generate_samples(&d, &params, SEED, &[[128, 0, 128]; 2])
        .unwrap();
    eprintln!(
        "generate_chunk 129^3 f32 on {}: {ms:?} ms (check incl. CPU {wall:?}); batch of 2: {:?} ms in {} dispatches",
        device,
        g.gpu_ms,
        g.dispatches
    );
    for p in [Precision::F16, Precision::U16, Precision::U8] {
        check_chunks(gpu, &desc(128, p), &params, SEED, &coords);
    }
}

/// A 2 × 2-chunk world of 16³ chunks with terrain around y = 6.
fn brush_world(p: Precision) -> World {
    World::generate(
        desc(16, p),
        &GeneratorParams::for_height(16),
        7,
        ChunkCoord { x: 0, z: 0 },
        2,
        2,
    )
    .unwrap()
}

fn strokes() -> Vec<(&'static str, Stroke)> {
    let mut add_line = Stroke::line(BrushKind::Add, [4.0, 8.0, 4.0], [12.0, 10.0, 10.0], 3.0);
    add_line.falloff = 0.3;
    let mut smooth = Stroke::sphere(BrushKind::Smooth, [10.0, 6.0, 10.0], 5.0);
    smooth.strength = 0.8;
    let mut flatten = Stroke::sphere(BrushKind::Flatten, [8.5, 6.0, 7.5], 5.0);
    flatten.height = Some(7.25);
    let mut hard = Stroke::sphere(BrushKind::Add, [16.0, 8.0, 16.0], 3.0);
    hard.falloff = 0.0;
    let mut path = Stroke::line(BrushKind::Smooth, [8.0, 6.0, 14.0], [9.0, 6.5, 18.0], 3.5);
    path.path = vec![[12.0, 8.0, 20.0], [20.0, 5.0, 21.0]];
    vec![
        (
            "remove sphere",
            Stroke::sphere(BrushKind::Remove, [8.0, 6.0, 8.0], 4.0),
        ),
        ("add line", add_line),
        ("smooth sphere", smooth),
        ("flatten", flatten),
        (
            "remove across the x chunk border",
            Stroke::line(BrushKind::Remove, [12.0, 6.0, 8.0], [20.0, 6.0, 10.0], 3.0),
        ),
        ("hard-edged add on a chunk corner", hard),
        ("smooth polyline across z and x borders", path),
        (
            "smooth at the world's top and x = 0 edge (absent halo)",
            Stroke::sphere(BrushKind::Smooth, [1.0, 14.0, 4.0], 4.0),
        ),
        (
            "flatten at the world's bottom (absent halo)",
            Stroke::sphere(BrushKind::Flatten, [24.0, 1.0, 24.0], 4.0),
        ),
    ]
}

/// (dispatch, snapshot) of a stroke, as `edit::apply_stroke` gathers them.
fn brush_inputs(world: &World, stroke: &Stroke) -> (BrushDispatch, Vec<f32>) {
    let d = BrushDispatch::new(world, stroke)
        .unwrap()
        .expect("stroke hits the world");
    let input = d.gather_input(world);
    (d, input)
}

/// (differing samples, max |difference|) between two brush outputs.
fn f32_diff(a: &[f32], b: &[f32]) -> (usize, f32) {
    assert_eq!(a.len(), b.len());
    let mut n = 0;
    let mut max = 0.0f32;
    for (x, y) in a.iter().zip(b) {
        if x.to_bits() != y.to_bits() {
            n += 1;
            max = max.max((x - y).abs());
        }
    }
    (n, max)
}

fn brush_equals_run_brush_bit_for_bit(gpu: &dyn GpuComputeDevice, _device: &str) {
    for p in [Precision::F32, Precision::U8] {
        let world = brush_world(p);
        for (name, stroke) in strokes() {
            let (d, input) = brush_inputs(&world, &stroke);
            let want = run_brush(&d.uniform, &d.points, &input);
            let got = gpu.brush(&d.uniform, &d.points, &input).unwrap();
            let (n, max) = f32_diff(&want, &got.samples);
            assert_eq!(
                (n, max),
                (0, 0.0),
                "{p:?} {name}: {n} of {} samples differ, max {max}",
                want.len()
            );
            // The stroke must do something, or the comparison proves little.
            let dims = d.box_dims();
            let changed = (0..want.len())
                .filter(|&i| {
                    let (x, y, z) = (
                        i % dims[0] as usize,
                        (i / dims[0] as usize) % dims[1] as usize,
                        i / (dims[0] * dims[1]) as usize,
                    );
                    let old = input[terrain_core::reference::brush::input_index(
                        &d.uniform,
                        x as u32 + 1,
                        y as u32 + 1,
                        z as u32 + 1,
                    )];
                    old != want[i]
                })
                .count();
            assert!(changed > 0, "{p:?} {name}: the stroke changed nothing");
            if p == Precision::F32 {
                eprintln!(
                    "brush {name}: box {:?}, {} points, {changed} samples changed, gpu {:?} ms",
                    dims, d.uniform.point_count, got.gpu_ms
                );
            }
        }
    }
}

fn brush_comparison_can_fail_and_bad_input_is_refused(gpu: &dyn GpuComputeDevice, _device: &str) {
    let world = brush_world(Precision::F32);
    let (d, input) = brush_inputs(
        &world,
        &Stroke::sphere(BrushKind::Remove, [8.0, 6.0, 8.0], 4.0),
    );
    let want = run_brush(&d.uniform, &d.points, &input);
    let mut weaker = d.uniform;
    weaker.strength = 0.5;
    let got = gpu.brush(&weaker, &d.points, &input).unwrap();
    let (n, _) = f32_diff(&want, &got.samples);
    assert!(n > 0, "a weaker stroke should differ");
    // Garbage in `zero` (the kernel's barrier word) and `_pad1` is ignored: uploaded as zeros.
    let mut padded = d.uniform;
    (padded.zero, padded._pad1) = (0xFFFF_FFFF, 7);
    let got = gpu.brush(&padded, &d.points, &input).unwrap();
    assert_eq!(f32_diff(&want, &got.samples).0, 0);
    assert!(gpu
        .brush(&d.uniform, &d.points, &input[..input.len() - 1])
        .is_err());
    let mut no_points = d.uniform;
    no_points.point_count = 0;
    assert!(gpu.brush(&no_points, &d.points, &input).is_err());
}

on_compute_devices!(
    generated_chunks_equal_the_cpu_bit_for_bit,
    a_different_seed_gives_different_samples,
    generated_world_equals_world_generate_and_shares_borders,
    chunk_timing_33,
    #[ignore = "129^3 chunk (seconds on a CPU device): cargo test -p isoterra-tests --test compute -- --ignored"]
    chunk_timing_129,
    brush_equals_run_brush_bit_for_bit,
    brush_comparison_can_fail_and_bad_input_is_refused,
);

/// Diagnostic, not a requirement: the same kernels with `exact()` reduced to the identity, i.e. with
/// the driver free to fuse products into FMAs. Prints how many samples then differ from the CPU (0 on
/// a device that never contracts); the real kernels above must differ in none either way. wgpu
/// only (it rewrites the WGSL), here for the strokes and comparisons of the bodies above.
#[test]
fn without_the_contraction_barrier_wgpu() {
    let Some(b) = isoterra_tests::wgpu("without_the_contraction_barrier_wgpu") else {
        return;
    };
    let gen = GENERATE_WGSL.replace(
        "return bitcast<f32>(bitcast<u32>(x) | params.zero);",
        "return x;",
    );
    let brush = BRUSH_WGSL.replace(
        "return bitcast<f32>(bitcast<u32>(x) | b.zero);",
        "return x;",
    );
    assert!(gen != GENERATE_WGSL && brush != BRUSH_WGSL);
    let raw = GpuCompute::with_sources(&b, &gen, &brush).unwrap();
    let d = desc(32, Precision::F32);
    let params = GeneratorParams::for_height(32);
    let c = ChunkCoord { x: 2, z: -3 };
    let got = raw
        .generate_samples(&d, &params, SEED, &[[64, 0, -96]])
        .unwrap();
    let ChunkData::Dense { samples, .. } = generate_chunk(&d, &params, SEED, c).data else {
        panic!("dense expected")
    };
    let count = 33usize.pow(3);
    let (n, max) = sample_diff(Precision::F32, &samples, got.chunk(0), count);
    eprintln!(
        "without the barrier on {}: generate 33^3 f32: {n} of {count} samples differ, max {max:e}",
        b.adapter_info().name
    );
    let world = brush_world(Precision::F32);
    for (name, stroke) in strokes() {
        let (d, input) = brush_inputs(&world, &stroke);
        let want = run_brush(&d.uniform, &d.points, &input);
        let got = raw.brush(&d.uniform, &d.points, &input).unwrap();
        let (n, max) = f32_diff(&want, &got.samples);
        eprintln!(
            "without the barrier: brush {name}: {n} of {} samples differ, max {max:e}",
            want.len()
        );
    }
}
