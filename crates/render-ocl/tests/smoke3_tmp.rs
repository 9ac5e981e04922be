use terrain_core::backend::{render_reference, Backend};
use terrain_core::scene::Scene;
use terrain_core::KernelConfig;
use terrain_core::layout::*;
#[test]
fn water_probe() {
    let mut b = render_ocl::OclBackend::new(&Default::default()).unwrap();
    let mut s = Scene::preset("water").unwrap();
    s.set_world_size([4, 4], 32);
    let world = s.build_world().unwrap();
    b.upload_world(&world).unwrap();
    let mut f = s.frame(&world, 96, 64);
    f.flags &= !FLAG_REFLECTIONS;
    println!("{f:?}");
    let r = render_reference(&world, &f).unwrap();
    let a = b.render(&f, KernelConfig::Generic { precision: s.world.precision }).unwrap();
    for (i, (x, y)) in r.iter().zip(&a.pixels).enumerate() {
        let d = (0..3).map(|c| ((x.color >> (8*c)) & 255).abs_diff((y.color >> (8*c)) & 255)).max().unwrap();
        if d > 2 { println!("px {} {} ref {:08x} got {:08x} dist {} chunk {}", i % 96, i / 96, x.color, y.color, x.dist, x.chunk); }
    }
}
