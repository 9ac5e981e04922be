use terrain_core::backend::{render_reference, Backend};
use terrain_core::compare::compare;
use terrain_core::scene::{Scene, PRESETS};
use terrain_core::{KernelConfig, Method, Feature};
#[test]
fn smoke() {
    let mut b = render_ocl::OclBackend::new(&Default::default()).unwrap();
    for name in PRESETS {
        let mut s = Scene::preset(name).unwrap();
        s.set_world_size([4, 4], 32);
        let world = s.build_world().unwrap();
        b.upload_world(&world).unwrap();
        for m in [Method::Linear, Method::Neubauer { iterations: 2 }, Method::Exact] {
            s.render.method = m;
            let f = s.frame(&world, 96, 64);
            let r = render_reference(&world, &f).unwrap();
            let a = b.render(&f, KernelConfig::Generic { precision: s.world.precision }).unwrap();
            let st = compare(&r, &a.pixels);
            println!("{name} {m:?} {:?} {st:?}", a.gpu_ms);
            if st.color_outliers > 0 {
                for feat in Feature::ALL {
                    let mut f2 = f;
                    f2.flags &= !feat.flag();
                    if f2.flags == f.flags { continue; }
                    let r = render_reference(&world, &f2).unwrap();
                    let a = b.render(&f2, KernelConfig::Generic { precision: s.world.precision }).unwrap();
                    let st = compare(&r, &a.pixels);
                    println!("   without {feat:?}: max {} outliers {}", st.max_color, st.color_outliers);
                }
                for (i, (x, y)) in r.iter().zip(&a.pixels).enumerate() {
                    if x.color != y.color { let d = (0..3).map(|c| ((x.color >> (8*c)) & 255).abs_diff((y.color >> (8*c)) & 255)).max().unwrap(); if d > 8 { println!("   px {} {} ref {:08x} got {:08x} dist {} chunk {}", i % 96, i / 96, x.color, y.color, x.dist, x.chunk); } }
                }
            }
        }
    }
}
