use ocl::{Buffer, Kernel};
use terrain_core::backend::Backend;
use terrain_core::scene::Scene;
use terrain_core::KernelConfig;
use terrain_core::layout::*;
use terrain_core::packed::*;
use terrain_core::reference::{SceneView, raygen::*, traverse::*, shade::*};
use glam::Vec3;
#[test]
fn water_probe() {
    let mut b = render_ocl::OclBackend::new(&Default::default()).unwrap();
    let mut s = Scene::preset("water").unwrap();
    s.set_world_size([4, 4], 32);
    let world = s.build_world().unwrap();
    b.upload_world(&world).unwrap();
    let mut f = s.frame(&world, 96, 64);
    f.flags &= !FLAG_REFLECTIONS;
    let (px, py) = (60u32, 33u32);
    // Rust
    let packed = PackedWorld::layout(&world, PagePolicy::PerChunk).unwrap();
    let occ = packed.occupancy(&world);
    let pages = packed.per_chunk_pages(&world);
    let view = SceneView { records: &packed.records, grid: &packed.grid, occupancy: &occ, pages: &pages };
    let ray = primary_ray(&f, px, py);
    let mut st = 0;
    let hit = trace_world(&f, &view, &ray, 0.0, BIG, &mut st).unwrap();
    let c0 = shade_hit(&f, &view, &ray, &hit);
    let wl = f.water_level + (-f.frame_origin[1]) as f32;
    let tw = (wl - ray.o.y) / ray.d.y;
    let pw = ray.o + ray.d * tw;
    let (sx, sz) = wave_slope(&f, pw.x + (f.frame_origin[0] & 1023) as f32, pw.z + (f.frame_origin[2] & 1023) as f32);
    let nw = normalize3(Vec3::new(-sx, 1.0, -sz));
    let rd = reflect3(ray.d, nw);
    let rd = Vec3::new(rd.x, rd.y.abs(), rd.z);
    let refl = sky_color(&f, rd);
    let fin = shade_primary(&f, &view, &ray, Some(hit));
    println!("RS hit t {} c0 {c0:?} tw {tw} sx {sx} sz {sz} nw {nw:?} refl {refl:?} fin {fin:?}", hit.t);
    let mut src = render_ocl::render_source();
    src += r#"
__kernel void probe(__constant FrameUniform* f, __global const ChunkRecord* records, __global const uint* grid, __global const uint* occupancy, __global const uint* page0, __global float* out, uint px, uint py) {
    SceneView view; view.records = records; view.grid = grid; view.occupancy = occupancy; view.page0 = page0; view.page1 = page0; view.page2 = page0; view.page3 = page0;
    Ray ray = primary_ray(f, px, py);
    uint st = 0; Hit hit;
    trace_world(f, &view, &ray, 0.0f, BIG, &st, &hit);
    float3 c0 = shade_hit(f, &view, &ray, &hit);
    float wl = f->water_level + (float)(-f->frame_origin.y);
    float tw = (wl - ray.o.y) / ray.d.y;
    float3 pw = ray.o + ray.d * tw;
    float2 s = wave_slope(f, pw.x + (float)(f->frame_origin.x & 1023), pw.z + (float)(f->frame_origin.z & 1023));
    float3 nw = normalize3((float3)(-s.x, 1.0f, -s.y));
    float3 rd = reflect3(ray.d, nw);
    rd = (float3)(rd.x, fabs(rd.y), rd.z);
    float3 refl = sky_color(f, rd);
    float3 fin = shade_primary(f, &view, &ray, true, &hit);
    float v[] = {hit.t, c0.x, c0.y, c0.z, tw, s.x, s.y, nw.x, nw.y, nw.z, refl.x, refl.y, refl.z, fin.x, fin.y, fin.z};
    for (int i = 0; i < 16; ++i) out[i] = v[i];
}
"#;
    let cfg = KernelConfig::Generic{precision: terrain_core::Precision::F32};
    let prog = b.build_program("probe", &src, &b.build_options(&cfg)).unwrap();
    let q = b.queue().clone();
    let mk = |d: &[u32]| Buffer::<u32>::builder().queue(q.clone()).len(d.len().max(1)).copy_host_slice(d).build().unwrap();
    let fb = mk(bytemuck::cast_slice(std::slice::from_ref(&f)));
    let pk = PackedWorld::layout(&world, PagePolicy::Pooled { max_page_words: 1 << 28 }).unwrap();
    let rb = mk(bytemuck::cast_slice(&pk.records));
    let gb = mk(&pk.grid);
    let ob = mk(&pk.occupancy(&world));
    let pb = mk(&pk.page(&world, 0));
    let outb = Buffer::<f32>::builder().queue(q.clone()).len(16).build().unwrap();
    let kk = Kernel::builder().program(&prog).name("probe").queue(q.clone()).global_work_size(1).arg(&fb).arg(&rb).arg(&gb).arg(&ob).arg(&pb).arg(&outb).arg(px).arg(py).build().unwrap();
    unsafe { kk.enq().unwrap(); }
    let mut out = vec![0f32; 16];
    outb.read(&mut out).enq().unwrap();
    println!("CL {out:?}");
}
