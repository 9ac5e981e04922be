//! `cargo bench`: the backends compared on small scenes (runs on lavapipe/PoCL here, on whatever
//! adapter/device is found elsewhere). Prints the device each backend ran on.
//!
//! Groups: `render/<scene>` (one frame, 256×256, 4×4 chunks of 32³, the scene's specialised kernel,
//! read-back included — what a caller of `Backend::render` pays), `generate` (one 33³ chunk on
//! every backend: CPU reference, WGSL, OpenCL).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use terrain_core::backend::{Backend, CpuBackend};
use terrain_core::compute::ComputeDevice;
use terrain_core::scene::Scene;
use terrain_core::world::{generate_chunk, ChunkCoord};

const SIZE: u32 = 256;

fn backends() -> Vec<(&'static str, Box<dyn Backend>)> {
    let mut out: Vec<(&'static str, Box<dyn Backend>)> = vec![("cpu", Box::new(CpuBackend::new()))];
    match render_wgpu::WgpuBackend::new(&render_wgpu::WgpuOptions {
        verbose: false,
        ..Default::default()
    }) {
        Ok(b) => out.push(("wgpu", Box::new(b))),
        Err(e) => eprintln!("bench: wgpu unavailable: {e}"),
    }
    match render_ocl::OclBackend::new(&render_ocl::OclOptions {
        platform: None,
        device: None,
    }) {
        Ok(b) => out.push(("ocl", Box::new(b))),
        Err(e) => eprintln!("bench: ocl unavailable: {e}"),
    }
    for (n, b) in &out {
        let i = b.info();
        eprintln!("bench: {n} runs on {} ({})", i.device, i.driver);
    }
    out
}

fn render(c: &mut Criterion) {
    let mut bes = backends();
    for name in ["close-up", "birds-eye", "overview"] {
        let mut scene = Scene::preset(name).expect("preset");
        scene.set_world_size([4, 4], 32);
        let world = scene.build_world().expect("world");
        let frame = scene.frame(&world, SIZE, SIZE);
        let mut g = c.benchmark_group(format!("render/{name}"));
        g.sample_size(10);
        for (bn, be) in bes.iter_mut() {
            be.upload_world(&world).expect("upload");
            be.render(&frame, scene.kernel_config()).expect("warm-up");
            g.bench_function(BenchmarkId::from_parameter(*bn), |b| {
                b.iter(|| be.render(&frame, scene.kernel_config()).expect("render"))
            });
        }
        g.finish();
    }
}

fn generate(c: &mut Criterion) {
    let mut scene = Scene::preset("overview").expect("preset");
    scene.set_world_size([1, 1], 32);
    let desc = scene.world_desc();
    let params = scene.generator();
    let seed = scene.world.seed;
    let coord = ChunkCoord { x: 0, z: 0 };
    let mut g = c.benchmark_group("generate");
    g.sample_size(10);
    g.bench_function("cpu", |b| {
        b.iter(|| generate_chunk(&desc, &params, seed, coord))
    });
    if let Ok(be) = render_wgpu::WgpuBackend::new(&render_wgpu::WgpuOptions {
        verbose: false,
        ..Default::default()
    }) {
        let gc = render_wgpu::compute::GpuCompute::new(&be).expect("wgpu compute");
        g.bench_function("wgpu", |b| {
            b.iter(|| {
                gc.generate_chunks(&desc, &params, seed, &[coord])
                    .expect("generate")
            })
        });
    }
    if let Ok(be) = render_ocl::OclBackend::new(&render_ocl::OclOptions {
        platform: None,
        device: None,
    }) {
        let gc = render_ocl::compute::OclCompute::new(&be).expect("ocl compute");
        g.bench_function("ocl", |b| {
            b.iter(|| {
                gc.generate_chunks(&desc, &params, seed, &[coord])
                    .expect("generate")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, render, generate);
criterion_main!(benches);
