//! The kernel sources build for every variant on the device, a broken kernel is rejected with its
//! build log, the committed header is what `layout.rs` generates, and the device lays out every
//! shared struct exactly as Rust does.

mod common;

use ocl::{Buffer, Kernel};
use terrain_core::config::{Features, KernelConfig, Method, Precision};
use terrain_core::layout::{cl_header, flat_fields, shared_structs, FieldType};
use terrain_core::scene::Scene;

use terrain_core::backend::{render_reference, Backend, BackendError};

#[test]
fn generated_header_matches() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders/cl/shared.h");
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == cl_header(),
        "{} differs from terrain_core::layout::cl_header(); regenerate it with \
         `cargo run -p isoterra -- gen-headers` (render_ocl::write_generated_header)",
        path.display()
    );
    // What the kernels are built from is the committed file.
    assert_eq!(
        render_ocl::SOURCES[0].text,
        cl_header(),
        "embedded shared.h is stale: rebuild"
    );
}

/// The variants a test run builds: every precision's generic kernel and specialised kernels that
/// together switch every feature both ways and use every method.
fn variants() -> Vec<KernelConfig> {
    let mut v: Vec<KernelConfig> = Precision::ALL
        .into_iter()
        .map(|precision| KernelConfig::Generic { precision })
        .collect();
    let none = Features::none();
    v.push(KernelConfig::Specialised {
        method: Method::Linear,
        precision: Precision::F32,
        features: none,
    });
    v.push(KernelConfig::Specialised {
        method: Method::Exact,
        precision: Precision::U8,
        features: Features::all(),
    });
    // The light of issue 15 without the sun's shadows (soft shadows then compile to nothing).
    v.push(KernelConfig::Specialised {
        method: Method::Neubauer { iterations: 2 },
        precision: Precision::F16,
        features: Features {
            phong: true,
            ao: true,
            soft_shadows: true,
            lamp: true,
            ..none
        },
    });
    v.push(KernelConfig::Specialised {
        method: Method::Neubauer { iterations: 3 },
        precision: Precision::F16,
        features: Features::default(),
    });
    v.push(Scene::preset("cave").expect("cave preset").kernel_config());
    v
}

#[test]
fn every_variant_builds() {
    let Some(mut b) = common::backend("every_variant_builds") else {
        return;
    };
    for cfg in variants() {
        let t = std::time::Instant::now();
        b.prepare(cfg)
            .unwrap_or_else(|e| panic!("{}: {e}", cfg.label()));
        eprintln!(
            "built {} in {:.2} s with `{}`",
            cfg.label(),
            t.elapsed().as_secs_f64(),
            b.build_options(&cfg)
        );
    }
}

#[test]
fn broken_kernel_is_rejected_with_its_build_log() {
    let Some(b) = common::backend("broken_kernel_is_rejected_with_its_build_log") else {
        return;
    };
    let src = "#line 1 \"shaders/cl/broken.cl\"\n// A kernel that must not compile.\n\
               __kernel void broken(__global uint* out) {\n    out[0] = undeclared_identifier_xyz;\n}\n";
    match b.build_program("broken", src, &b.base_build_options()) {
        Err(BackendError::Build { kernel, log }) => {
            assert_eq!(kernel, "broken");
            assert!(
                log.contains("undeclared_identifier_xyz"),
                "log lacks the culprit:\n{log}"
            );
            // PoCL honours `#line`; NVIDIA's locations are mapped back by the backend.
            assert!(
                log.contains("shaders/cl/broken.cl:3:"),
                "log lacks the original file and line:\n{log}"
            );
            eprintln!("rejected as expected; log:\n{log}");
        }
        Err(e) => panic!("wrong error kind: {e}"),
        Ok(_) => panic!("a kernel using an undeclared identifier was accepted"),
    }
    // The same toolchain accepts a correct kernel: the rejection is about the source.
    let ok = "__kernel void fine(__global uint* out) { out[0] = 1u; }\n";
    b.build_program("fine", ok, &b.base_build_options())
        .expect("a correct kernel builds");
}

/// A probe kernel per shared struct: it reports each field's byte offset as a pointer difference
/// and `sizeof`, and writes a sentinel (field index, lane) into every field of a zeroed struct, so
/// both the compiler's idea of the layout and the bytes it actually writes are checked against
/// `offset_of!`.
fn probe_source() -> String {
    let mut s = render_ocl::source::concat_sources(&render_ocl::SOURCES[..1]);
    for (name, fields, _) in shared_structs() {
        let fields = flat_fields(&fields, false);
        s +=
            &format!("__kernel void probe_{name}(__global {name}* s, __global uint* offsets) {{\n");
        s += "    __global char* base = (__global char*)s;\n";
        for (k, f) in fields.iter().enumerate() {
            s += &format!(
                "    offsets[{k}] = (uint)((__global char*)&s->{} - base);\n",
                f.name
            );
            let tag = |lane: usize| ((k + 1) << 4) | lane;
            let value = match f.ty {
                FieldType::U32 => format!("{}u", tag(0)),
                FieldType::I32 => format!("{}", tag(0)),
                FieldType::F32 => format!("as_float({}u)", tag(0)),
                FieldType::Vec4U => format!(
                    "(uint4)({}u, {}u, {}u, {}u)",
                    tag(0),
                    tag(1),
                    tag(2),
                    tag(3)
                ),
                FieldType::Vec4I => {
                    format!("(int4)({}, {}, {}, {})", tag(0), tag(1), tag(2), tag(3))
                }
                FieldType::Vec4F => format!(
                    "as_float4((uint4)({}u, {}u, {}u, {}u))",
                    tag(0),
                    tag(1),
                    tag(2),
                    tag(3)
                ),
                FieldType::Array { .. } => unreachable!("flat_fields expands arrays"),
            };
            s += &format!("    s->{} = {value};\n", f.name);
        }
        s += &format!(
            "    offsets[{}] = (uint)sizeof({name});\n}}\n",
            fields.len()
        );
    }
    s
}

#[test]
fn layout_probe_matches_rust_offsets() {
    let Some(b) = common::backend("layout_probe_matches_rust_offsets") else {
        return;
    };
    let program = b
        .build_program("layout-probe", &probe_source(), &b.base_build_options())
        .unwrap_or_else(|e| panic!("{e}"));
    let q = b.queue().clone();
    for (name, fields, size) in shared_structs() {
        // Array fields element by element (`octaves[3].amplitude`), as the probe kernel names them.
        let fields = flat_fields(&fields, false);
        let words = size / 4;
        let obj = Buffer::<u32>::builder()
            .queue(q.clone())
            .len(words)
            .fill_val(0)
            .build()
            .unwrap();
        let offs = Buffer::<u32>::builder()
            .queue(q.clone())
            .len(fields.len() + 1)
            .fill_val(u32::MAX)
            .build()
            .unwrap();
        let k = Kernel::builder()
            .program(&program)
            .name(format!("probe_{name}"))
            .queue(q.clone())
            .global_work_size(1)
            .arg(&obj)
            .arg(&offs)
            .build()
            .unwrap();
        // SAFETY: one work-item writes one struct of `size` bytes and `fields + 1` offsets, the
        // sizes of the two buffers.
        unsafe { k.enq().unwrap() };
        let mut o = vec![0u32; fields.len() + 1];
        offs.read(&mut o).enq().unwrap();
        let mut bytes = vec![0u32; words];
        obj.read(&mut bytes).enq().unwrap();
        assert_eq!(
            o[fields.len()] as usize,
            size,
            "sizeof({name}) on the device"
        );
        let mut covered = vec![false; words];
        for (k, f) in fields.iter().enumerate() {
            assert_eq!(
                o[k] as usize, f.offset,
                "{name}.{}: device offset vs offset_of!",
                f.name
            );
            for lane in 0..f.ty.size() / 4 {
                let w = f.offset / 4 + lane;
                let want = (((k + 1) << 4) | lane) as u32;
                assert_eq!(
                    bytes[w], want,
                    "{name}.{} lane {lane}: the device wrote word {w} as {:#x}",
                    f.name, bytes[w]
                );
                covered[w] = true;
            }
        }
        assert!(
            covered.iter().all(|&c| c),
            "{name}: words no field covers (padding): {covered:?}"
        );
    }
}

/// Every storage precision decodes as the reference does (lives here to reuse the generic builds
/// of `every_variant_builds`).
#[test]
fn every_precision_matches_reference() {
    let Some(mut b) = common::backend("every_precision_matches_reference") else {
        return;
    };
    let device = b.info().device;
    let mut failures = Vec::new();
    for precision in Precision::ALL {
        for name in ["close-up", "water"] {
            let mut scene = Scene::preset(name).expect("preset");
            scene.set_world_size([4, 4], 32);
            scene.world.precision = precision;
            let world = scene.build_world().unwrap();
            let frame = scene.frame(&world, common::WIDTH, common::HEIGHT);
            let reference = render_reference(&world, &frame).unwrap();
            b.upload_world(&world).unwrap();
            let out = b
                .render(&frame, KernelConfig::Generic { precision })
                .unwrap();
            let stem = format!("{name}-{}", precision.label());
            match common::check_against(
                &stem,
                &device,
                common::WIDTH,
                common::HEIGHT,
                &reference,
                &out.pixels,
                &common::KERNEL_VS_REFERENCE,
            ) {
                Ok(s) => eprintln!("{stem}: {s:?}"),
                Err(e) => failures.push(e),
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The specialised variants of `variants()` render what the reference renders with the same
/// method, precision and features (cube mode and the all-off variant are covered only here).
#[test]
fn specialised_variants_match_reference() {
    let Some(mut b) = common::backend("specialised_variants_match_reference") else {
        return;
    };
    let device = b.info().device;
    let mut failures = Vec::new();
    for cfg in variants() {
        let KernelConfig::Specialised {
            method,
            precision,
            features,
        } = cfg
        else {
            continue;
        };
        let mut scene = Scene::preset("close-up").expect("preset");
        scene.set_world_size([4, 4], 32);
        scene.world.precision = precision;
        scene.render.method = method;
        scene.render.features = features;
        let world = scene.build_world().unwrap();
        let frame = scene.frame(&world, common::WIDTH, common::HEIGHT);
        assert!(cfg.accepts(&frame), "{}", cfg.label());
        let reference = render_reference(&world, &frame).unwrap();
        b.upload_world(&world).unwrap();
        let out = b
            .render(&frame, cfg)
            .unwrap_or_else(|e| panic!("{}: {e}", cfg.label()));
        match common::check_against(
            &cfg.label(),
            &device,
            common::WIDTH,
            common::HEIGHT,
            &reference,
            &out.pixels,
            &common::KERNEL_VS_REFERENCE,
        ) {
            Ok(s) => eprintln!("{}: {s:?}", cfg.label()),
            Err(e) => failures.push(e),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
