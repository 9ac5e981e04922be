//! Kernel sources without a GPU: the generated header, the one-to-one mirror of the CPU reference,
//! preprocessing, and naga parse + validation of every kind of variant (with negative controls).

use std::path::{Path, PathBuf};

use render_wgpu::preprocess::PreprocessError;
use render_wgpu::shaders::{self, ShaderError, KERNEL_FILES};
use terrain_core::layout::{shared_constants, ConstValue};
use terrain_core::{Feature, Features, KernelConfig, Method, Precision};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Rewrites `shaders/wgsl/shared.wgsl` — an explicit command, never part of a normal run:
/// `cargo test -p render-wgpu --test shaders -- --ignored regenerate_header` (or the app's
/// `gen-headers`).
#[test]
#[ignore = "writes shaders/wgsl/shared.wgsl; run explicitly to regenerate"]
fn regenerate_header() {
    let p = render_wgpu::write_generated_header(&repo_root()).unwrap();
    println!("wrote {}", p.display());
}

#[test]
fn generated_header_matches() {
    let path = repo_root().join(shaders::SHARED_WGSL_PATH);
    let on_disk =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let expected = render_wgpu::generated_header();
    let hint = "regenerate with `cargo run -p isoterra -- gen-headers` \
                (or `cargo test -p render-wgpu --test shaders -- --ignored regenerate_header`)";
    if on_disk != expected {
        let first = on_disk
            .lines()
            .zip(expected.lines())
            .position(|(a, b)| a != b);
        panic!(
            "{} differs from terrain_core::layout::wgsl_header() (first differing line: {:?}); {hint}",
            path.display(),
            first.map(|i| i + 1)
        );
    }
    // The kernel embeds the file at build time: a stale build would run the old layout.
    assert_eq!(
        shaders::SHARED_WGSL,
        expected,
        "embedded header is stale; rebuild render-wgpu"
    );
}

/// The committed header is `wgsl_header()` except for reserved words escaped by `wgsl_name`.
#[test]
fn generated_header_only_escapes_reserved_words() {
    let original = terrain_core::layout::wgsl_header();
    let generated = render_wgpu::generated_header();
    assert_eq!(original.lines().count(), generated.lines().count());
    let mut escaped = Vec::new();
    for (o, g) in original.lines().zip(generated.lines()) {
        if o == g {
            continue;
        }
        let name = o
            .trim_start()
            .trim_start_matches("const ")
            .split(':')
            .next()
            .unwrap()
            .trim();
        assert!(
            naga::keywords::wgsl::RESERVED.contains(&name),
            "`{o}` changed to `{g}` but `{name}` is not reserved"
        );
        assert!(
            g.contains(&format!("{name}_:")),
            "`{g}` is not the escape of `{o}`"
        );
        escaped.push(name.to_string());
    }
    // Today exactly FrameUniform::precision; if layout.rs renames it, this list simply shrinks.
    assert!(
        escaped.iter().all(|n| n == "precision"),
        "unexpected escapes: {escaped:?}"
    );
}

fn find_const(module: &naga::Module, name: &str) -> naga::Literal {
    let (_, c) = module
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("constant {name} missing"));
    match module.global_expressions[c.init] {
        naga::Expression::Literal(l) => l,
        ref e => panic!("constant {name} is not a literal: {e:?}"),
    }
}

/// Every shared constant reaches WGSL bit-exactly (decimal literals go through f64 in WGSL).
#[test]
fn shared_constants_are_bit_exact() {
    let cfg = KernelConfig::Generic {
        precision: Precision::F32,
    };
    let composed = shaders::kernel_source(&cfg).unwrap();
    let module = shaders::validate(&composed, "generic").unwrap();
    for (name, value) in shared_constants() {
        let got = find_const(&module, &shaders::wgsl_name(name));
        match (value, got) {
            (ConstValue::U32(a), naga::Literal::U32(b)) => assert_eq!(a, b, "{name}"),
            (ConstValue::F32(a), naga::Literal::F32(b)) => {
                assert_eq!(a.to_bits(), b.to_bits(), "{name}: {a} vs {b}")
            }
            (v, l) => panic!("{name}: {v:?} became {l:?}"),
        }
    }
    // shade.wgsl's spelled-out K of `wave_slope`.
    match find_const(&module, "WAVE_K") {
        naga::Literal::F32(k) => {
            assert_eq!(k.to_bits(), (std::f32::consts::TAU / 1024.0).to_bits())
        }
        l => panic!("WAVE_K is {l:?}"),
    }
}

/// Every public function of `reference/{stem}.rs` has a WGSL function of the same name in `wgsl`
/// (`exempt`: `(stem, name)` pairs with no twin).
fn assert_twins(stem: &str, file: &str, wgsl: &str, exempt: &[(&str, &str)]) {
    let rs_path = repo_root().join(format!("crates/terrain-core/src/reference/{stem}.rs"));
    let rs = std::fs::read_to_string(&rs_path).unwrap();
    for line in rs.lines() {
        let Some(rest) = line.trim_start().strip_prefix("pub fn ") else {
            continue;
        };
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if exempt.contains(&(stem, name.as_str())) {
            continue;
        }
        assert!(
            wgsl.contains(&format!("fn {name}(")),
            "{file} has no twin of reference::{stem}::{name}"
        );
    }
}

/// Same stems as `terrain_core::reference`, a one-line purpose comment first, and a WGSL function for
/// every public reference function (the vello habit: a missing twin fails a test).
#[test]
fn kernel_files_mirror_the_reference() {
    // Reference functions with no WGSL twin, and why.
    let exempt = [
        ("raygen", "v3"),            // `.xyz` swizzle
        ("render", "render_frame"),  // the dispatch itself (`@compute fn render`)
        ("render", "display_words"), // the DISPLAY branch of `@compute fn render`
    ];
    for stem in [
        "sample",
        "intersect",
        "traverse",
        "raygen",
        "shade",
        "render",
    ] {
        let file = format!("{stem}.wgsl");
        let (_, wgsl) = KERNEL_FILES
            .iter()
            .find(|(f, _)| *f == file)
            .unwrap_or_else(|| panic!("{file} missing"));
        let first = wgsl.lines().next().unwrap_or("");
        assert!(
            first.starts_with("// ") && first.len() > 10,
            "{file}: first line must be a purpose comment"
        );
        assert_twins(stem, &file, wgsl, &exempt);
    }
    // The device-resident world's modules (composed on their own, not in KERNEL_FILES).
    let exempt_modules = [
        ("occupancy", "run_occupancy"), // the two dispatches in a row
        ("occupancy", "chunk_kind"),    // the end of `chunk_box`
        ("edit", "local_box"),          // `local_lo` / `local_hi`
        ("edit", "scatter_range"),      // the first lines of `scatter_box`
        ("edit", "per_word"),           // generate.wgsl's `per_word`
    ];
    for (stem, wgsl) in [
        ("occupancy", render_wgpu::shaders::OCCUPANCY_WGSL),
        ("edit", render_wgpu::compute::EDIT_WGSL),
    ] {
        assert!(
            wgsl.starts_with("// "),
            "{stem}.wgsl: first line must be a purpose comment"
        );
        assert_twins(stem, &format!("{stem}.wgsl"), wgsl, &exempt_modules);
    }
    let (_, render) = KERNEL_FILES
        .iter()
        .find(|(f, _)| *f == "render.wgsl")
        .unwrap();
    assert!(render.contains("@compute @workgroup_size(8, 8, 1)\nfn render("));
}

/// The variants the tests compile: Generic for every precision, and Specialised over methods,
/// precisions and feature sets (all, none, default, each feature alone, each feature left out).
fn variants() -> Vec<KernelConfig> {
    let mut v: Vec<KernelConfig> = Precision::ALL
        .iter()
        .map(|&precision| KernelConfig::Generic { precision })
        .collect();
    let mut sets = vec![Features::all(), Features::default()];
    let mut none = Features::all();
    for f in Feature::ALL {
        f.set(&mut none, false);
    }
    sets.push(none);
    for f in Feature::ALL {
        let mut only = none;
        f.set(&mut only, true);
        sets.push(only);
        let mut without = Features::all();
        f.set(&mut without, false);
        sets.push(without);
    }
    let methods = [
        Method::Linear,
        Method::Neubauer { iterations: 1 },
        Method::Neubauer { iterations: 2 },
        Method::Exact,
    ];
    for (i, &features) in sets.iter().enumerate() {
        for (j, &method) in methods.iter().enumerate() {
            // Every method with every precision on the full set; a rotating precision elsewhere.
            let precisions: Vec<Precision> = if i == 0 {
                Precision::ALL.to_vec()
            } else {
                vec![Precision::ALL[(i + j) % 4]]
            };
            for precision in precisions {
                v.push(KernelConfig::Specialised {
                    method,
                    precision,
                    features,
                });
            }
        }
    }
    v
}

#[test]
fn every_variant_parses_and_validates() {
    let vs = variants();
    assert!(vs.len() > 80, "{} variants", vs.len());
    for cfg in vs {
        if let Err(e) = shaders::kernel_source(&cfg) {
            panic!("{e}");
        }
    }
}

/// A feature a specialised variant leaves out is not in its shader at all; method and precision are
/// compile-time choices. Generic has everything.
#[test]
fn specialised_variants_compile_features_out() {
    let text = |cfg: KernelConfig| shaders::compose(&cfg).unwrap().text;
    let generic = text(KernelConfig::Generic {
        precision: Precision::U8,
    });
    for f in Feature::ALL {
        let use_of = format!("& FLAG_{})", &f.define()["FEAT_".len()..]);
        assert!(generic.contains(&use_of), "generic lacks `{use_of}`");
        let mut without = Features::all();
        f.set(&mut without, false);
        let spec = text(KernelConfig::Specialised {
            method: Method::Exact,
            precision: Precision::F32,
            features: without,
        });
        assert!(
            !spec.contains(&use_of),
            "{f:?} left out but `{use_of}` is in the shader"
        );
    }
    for fun in [
        "fn intersect_linear(",
        "fn intersect_neubauer(",
        "fn intersect_exact(",
        "fn decode_f16(",
        "fn decode_u8(",
    ] {
        assert!(generic.contains(fun), "generic lacks {fun}");
    }
    let lin = text(KernelConfig::Specialised {
        method: Method::Linear,
        precision: Precision::F16,
        features: Features::default(),
    });
    assert!(lin.contains("fn intersect_linear(") && lin.contains("fn decode_f16("));
    for fun in [
        "fn intersect_neubauer(",
        "fn intersect_exact(",
        "fn decode_f32(",
        "fn decode_u16(",
        "fn decode_u8(",
        "switch method",
    ] {
        assert!(!lin.contains(fun), "linear/f16 variant contains {fun}");
    }
    let neu = text(KernelConfig::Specialised {
        method: Method::Neubauer { iterations: 3 },
        precision: Precision::F32,
        features: Features::default(),
    });
    assert!(neu.contains("const NEUBAUER_ITERS: u32 = 3u;"));
    assert!(neu.contains("intersect_neubauer(c, qa, qb, iso, NEUBAUER_ITERS)"));
}

/// Negative controls for the toolchain: naga must reject broken WGSL, and the error must name the
/// original file and line.
#[test]
fn broken_shader_is_rejected() {
    let cfg = KernelConfig::Generic {
        precision: Precision::F32,
    };
    let with_extra = |name: &'static str, text: &'static str| {
        let mut files = KERNEL_FILES.to_vec();
        files.push((name, text));
        shaders::compose_sources(&files, &cfg)
            .and_then(|c| shaders::validate(&c, "broken").map(|_| ()))
    };
    // Syntax error.
    let e = with_extra(
        "syntax.wgsl",
        "// a purpose\nfn broken( -> f32 {\n    return 1.0f;\n}\n",
    )
    .unwrap_err();
    assert!(matches!(e, ShaderError::Naga { .. }), "{e}");
    assert!(e.to_string().contains("syntax.wgsl:2"), "{e}");
    // Type error.
    let e = with_extra(
        "types.wgsl",
        "fn broken() -> f32 {\n    return frame.width;\n}\n",
    )
    .unwrap_err();
    assert!(e.to_string().contains("types.wgsl:2"), "{e}");
    // Passes the parser, fails validation: f16 unpacking needs a capability the default lacks.
    let e = with_extra(
        "valid.wgsl",
        "fn broken(x: u32) -> f32 {\n    return unpack2x16float(x).x;\n}\n",
    )
    .unwrap_err();
    assert!(
        matches!(&e, ShaderError::Naga { stage, .. } if *stage == "naga validation"),
        "{e}"
    );
    assert!(e.to_string().contains("valid.wgsl:1"), "{e}");
    // The control's control: the unmodified kernel passes.
    with_extra("fine.wgsl", "fn fine() -> f32 {\n    return 1.0f;\n}\n").unwrap();
}

#[test]
fn unknown_define_is_rejected() {
    let cfg = KernelConfig::Generic {
        precision: Precision::F32,
    };
    // In a real kernel file, inside a branch this variant does not compile.
    let (_, shade) = KERNEL_FILES
        .iter()
        .find(|(f, _)| *f == "shade.wgsl")
        .unwrap();
    assert!(shade.contains("#ifdef FEAT_REFLECTIONS"));
    let line = shade
        .lines()
        .position(|l| l.trim() == "#ifdef FEAT_REFLECTIONS")
        .unwrap()
        + 1;
    let broken = shade.replace("#ifdef FEAT_REFLECTIONS", "#ifdef FEAT_REFLECTION");
    let files: Vec<(&str, &str)> = KERNEL_FILES
        .iter()
        .map(|&(f, t)| {
            if f == "shade.wgsl" {
                (f, broken.as_str())
            } else {
                (f, t)
            }
        })
        .collect();
    let spec = KernelConfig::Specialised {
        method: Method::Linear,
        precision: Precision::F32,
        features: {
            let mut f = Features::all();
            f.water = false;
            f
        },
    };
    for c in [cfg, spec] {
        match shaders::compose_sources(&files, &c) {
            Err(ShaderError::Preprocess {
                source:
                    PreprocessError::UnknownDefine {
                        file,
                        line: l,
                        name,
                        ..
                    },
                ..
            }) => {
                assert_eq!(
                    (file.as_str(), l, name.as_str()),
                    ("shade.wgsl", line, "FEAT_REFLECTION")
                );
            }
            other => panic!("expected an unknown-define error, got {other:?}"),
        }
    }
    // In an `#if` expression.
    let mut files = KERNEL_FILES.to_vec();
    files.push(("extra.wgsl", "\n#if GENERIC || PRECISON == 1\n#endif\n"));
    let e = shaders::compose_sources(&files, &cfg).unwrap_err();
    assert!(
        e.to_string().contains("extra.wgsl:2") && e.to_string().contains("PRECISON"),
        "{e}"
    );
}
