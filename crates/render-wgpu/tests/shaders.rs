//! Kernel sources without a GPU: the generated header, the one-to-one mirror of the CPU reference,
//! preprocessing, and naga parse + validation of every kind of variant (with negative controls).

use std::path::{Path, PathBuf};

use render_wgpu::preprocess::PreprocessError;
use render_wgpu::shaders::{self, ShaderError, KERNEL_FILES};
use terrain_core::kernels::page_numbers;
use terrain_core::layout::{shared_constants, shared_structs, ConstValue};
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
    // The page bindings are generated the same way.
    let pages = repo_root().join(shaders::PAGES_WGSL_PATH);
    let on_disk =
        std::fs::read_to_string(&pages).unwrap_or_else(|e| panic!("{}: {e}", pages.display()));
    assert_eq!(
        on_disk,
        render_wgpu::shaders::generated_pages(),
        "{}; {hint}",
        pages.display()
    );
    assert_eq!(shaders::PAGES_WGSL, on_disk, "embedded pages.wgsl is stale");
}

/// No name the generated header spells (constants, structs, fields' WGSL names) is a WGSL reserved
/// word, and a field's WGSL name differs from its Rust name only where the Rust name is reserved.
#[test]
fn no_shared_name_is_a_wgsl_reserved_word() {
    let reserved = |n: &str| naga::keywords::wgsl::RESERVED.contains(&n);
    // The check can fail: the Rust name of FrameUniform::precision is reserved.
    assert!(reserved("precision"));
    let mut renamed = Vec::new();
    for (name, fields, _) in shared_structs() {
        assert!(!reserved(name), "struct {name}");
        for f in fields {
            assert!(!reserved(f.wgsl_name), "{name}.{}", f.wgsl_name);
            if f.wgsl_name != f.name {
                assert!(reserved(f.name), "{name}.{} renamed without need", f.name);
                renamed.push(format!("{name}.{}", f.name));
            }
        }
    }
    for (name, _) in shared_constants() {
        assert!(!reserved(name), "const {name}");
    }
    assert_eq!(renamed, ["FrameUniform.precision"]);
    // The header is the generator's text, unpatched.
    assert_eq!(
        render_wgpu::generated_header(),
        terrain_core::layout::wgsl_header()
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
        let got = find_const(&module, name);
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
        // The accuracy report's AO estimate; the kernels trace the same rays (`ao_ray`) in
        // `shade_hit`'s one loop of any-hit rays and weigh them with `ao_factor`.
        ("shade", "ambient_occlusion"),
    ];
    // The kernel registry's render stages, all of them in KERNEL_FILES in its order.
    let stages: Vec<String> = terrain_core::kernels::RENDER_STAGES
        .iter()
        .map(|s| format!("{s}.wgsl"))
        .collect();
    let files: Vec<&str> = KERNEL_FILES[2..].iter().map(|(f, _)| *f).collect();
    assert_eq!(files, stages);
    for stem in terrain_core::kernels::RENDER_STAGES {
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
        ("query", "query_batch"),       // the dispatch itself (`@compute fn query`)
        ("pack", "pack_params"),        // host side: the dispatch's parameters
        ("pack", "scratch_words"),      // host side: the scratch's size
    ];
    for (stem, wgsl) in [
        ("occupancy", render_wgpu::shaders::OCCUPANCY_WGSL),
        ("edit", render_wgpu::compute::EDIT_WGSL),
        ("query", render_wgpu::shaders::QUERY_WGSL),
        ("pack", render_wgpu::shaders::PACK_WGSL),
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
        // The variant of devices whose `/` and `sqrt` are not IEEE (WgpuBackend::cr_divide).
        let cr = terrain_core::packed::WorldVariant {
            cr_divide: true,
            ..Default::default()
        };
        let c = shaders::kernel_source_variant(&cfg, cr, false).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            c.text.contains("fn next_float("),
            "{}: CR_DIVIDE",
            cfg.label()
        );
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

// ---- FMA contraction guard (sample.wgsl's head comment: every product that feeds `+`/`-` goes
// through `exact`/`exact3`, since WGSL lets the driver fuse `a * b + c`). ----

/// The render kernel's own files (everything in `KERNEL_FILES` but the generated files).
const CONTRACTION_CHECKED: [&str; 6] = [
    "sample.wgsl",
    "intersect.wgsl",
    "traverse.wgsl",
    "raygen.wgsl",
    "shade.wgsl",
    "render.wgsl",
];

/// A line whose comment holds this is exempt (integer arithmetic, exact power-of-two products).
const FMA_SAFE: &str = "fma-safe:";

const WGSL_KEYWORDS: [&str; 10] = [
    "return", "let", "var", "if", "else", "loop", "for", "while", "switch", "case",
];

fn ident_char(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Tokens of one line of WGSL: identifiers with their member accesses (`frame.cam_up.xyz`) and
/// generic arguments (`vec3<f32>`), member accesses after a call or an index (`.x`), numbers
/// (`5.9604645e-8f`, `0x8da6b343u`), and operators and punctuation (longest match first).
fn wgsl_tokens(line: &str) -> Vec<String> {
    const OPS: [&str; 16] = [
        "<<=", ">>=", "+=", "-=", "*=", "/=", "%=", "==", "!=", "<=", ">=", "&&", "||", "->", "<<",
        ">>",
    ];
    let c: Vec<char> = line.chars().collect();
    let member_at = |i: usize| c[i] == '.' && c.get(i + 1).is_some_and(|&n| ident_char(n));
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        if c[i].is_whitespace() {
            i += 1;
            continue;
        }
        let start = i;
        if c[i].is_ascii_digit() {
            let hex = c[i] == '0' && matches!(c.get(i + 1), Some('x' | 'X'));
            while i < c.len() && (ident_char(c[i]) || c[i] == '.') {
                let exponent = !hex && matches!(c[i], 'e' | 'E');
                i += if exponent && matches!(c.get(i + 1), Some('+' | '-')) {
                    2
                } else {
                    1
                };
            }
        } else if ident_char(c[i]) || member_at(i) {
            i += 1;
            while i < c.len() && (ident_char(c[i]) || member_at(i)) {
                i += 1;
            }
            // Generic arguments written without spaces before `<` (`array<f32, 8>`); comparisons in
            // the kernel files are spaced (`a < b`).
            if c.get(i) == Some(&'<') && !matches!(c.get(i + 1), Some('<' | '=')) {
                let mut depth = 0i32;
                let mut j = i;
                while j < c.len() {
                    match c[j] {
                        '<' => depth += 1,
                        '>' => {
                            depth -= 1;
                            if depth == 0 {
                                break;
                            }
                        }
                        x if ident_char(x) || x == ',' || x == ' ' => {}
                        _ => break,
                    }
                    j += 1;
                }
                if j < c.len() && c[j] == '>' && depth == 0 {
                    i = j + 1;
                }
            }
        } else {
            let rest: String = c[i..].iter().take(3).collect();
            i += OPS
                .iter()
                .find(|op| rest.starts_with(**op))
                .map_or(1, |op| op.len());
        }
        out.push(c[start..i].iter().collect());
    }
    out
}

fn is_name(t: &str) -> bool {
    t.starts_with(|c: char| c.is_alphabetic() || c == '_') && !WGSL_KEYWORDS.contains(&t)
}

/// Whether an operand can end with token `t` (so that a following `*` is binary).
fn ends_operand(t: &str) -> bool {
    t == ")"
        || t == "]"
        || t.starts_with('.')
        || t.starts_with(|c: char| c.is_ascii_digit())
        || is_name(t)
}

/// Index of the `(`/`[` matching the closer at `j` (0 if the line does not hold it).
fn matching_open(t: &[String], j: usize) -> usize {
    let mut depth = 0;
    for k in (0..=j).rev() {
        match t[k].as_str() {
            ")" | "]" => depth += 1,
            "(" | "[" => {
                depth -= 1;
                if depth == 0 {
                    return k;
                }
            }
            _ => {}
        }
    }
    0
}

/// Index of the `)`/`]` matching the opener at `j` (the last token if the line does not hold it).
fn matching_close(t: &[String], j: usize) -> usize {
    let mut depth = 0;
    for (k, tok) in t.iter().enumerate().skip(j) {
        match tok.as_str() {
            "(" | "[" => depth += 1,
            ")" | "]" => {
                depth -= 1;
                if depth == 0 {
                    return k;
                }
            }
            _ => {}
        }
    }
    t.len() - 1
}

/// First token of the operand (unary prefixes, call, index and member chains included) that ends at
/// token `j`.
fn operand_start(t: &[String], mut j: usize) -> usize {
    let mut start = loop {
        let tok = t[j].as_str();
        if tok == ")" || tok == "]" {
            let k = matching_open(t, j);
            if t[k] == "[" && k > 0 && ends_operand(&t[k - 1]) {
                j = k - 1; // `a[i]`, `f(x)[i]`: the indexed expression
                continue;
            }
            break if t[k] == "(" && k > 0 && is_name(&t[k - 1]) {
                k - 1 // a call `f(x)`
            } else {
                k
            };
        }
        if tok.starts_with('.') && j > 0 {
            j -= 1; // `f(x).y`
            continue;
        }
        break j;
    };
    while start > 0
        && matches!(t[start - 1].as_str(), "-" | "!" | "~")
        && (start == 1 || !ends_operand(&t[start - 2]))
    {
        start -= 1;
    }
    start
}

/// One past the last token of the operand that starts at token `j`.
fn operand_end(t: &[String], j: usize) -> usize {
    let mut k = j;
    while k < t.len() && matches!(t[k].as_str(), "-" | "!" | "~") {
        k += 1;
    }
    if k >= t.len() {
        return k;
    }
    if t[k] == "(" || t[k] == "[" {
        k = matching_close(t, k) + 1;
    } else {
        let call = is_name(&t[k]);
        k += 1;
        if call && t.get(k).is_some_and(|x| x == "(") {
            k = matching_close(t, k) + 1;
        }
    }
    while k < t.len() {
        if t[k] == "[" {
            k = matching_close(t, k) + 1;
        } else if t[k].starts_with('.') {
            k += 1;
        } else {
            break;
        }
    }
    k
}

/// Whether code (one line, comment stripped) holds a product that meets `+`/`-` unprotected: a term
/// `x * y` (a chain of `*`, `/`, `%` whose last operation is `*`) with a `+`, `-`, `+=` or `-=` beside
/// it at the same nesting level. `exact(x * y) + z` passes, `z + x * y / w` too (the product feeds a
/// division).
fn has_fusable_product(code: &str) -> bool {
    let t = wgsl_tokens(code);
    let additive =
        |s: Option<&String>| s.is_some_and(|s| matches!(s.as_str(), "+" | "-" | "+=" | "-="));
    for i in 1..t.len() {
        if t[i] != "*" || !ends_operand(&t[i - 1]) {
            continue;
        }
        let mut start = operand_start(&t, i - 1);
        while start >= 2
            && matches!(t[start - 1].as_str(), "*" | "/" | "%")
            && ends_operand(&t[start - 2])
        {
            start = operand_start(&t, start - 2);
        }
        let mut end = operand_end(&t, i + 1);
        let mut top = "*";
        while end < t.len() && matches!(t[end].as_str(), "*" | "/" | "%") {
            top = t[end].as_str();
            end = operand_end(&t, end + 1);
        }
        if top == "*" && (additive(start.checked_sub(1).map(|k| &t[k])) || additive(t.get(end))) {
            return true;
        }
    }
    false
}

/// The brief's plain rule: `+ name * ` or `- name * ` on a line that never says `exact`.
fn has_plain_pattern(code: &str) -> bool {
    if code.contains("exact") {
        return false;
    }
    let b = code.as_bytes();
    for i in 0..b.len().saturating_sub(2) {
        if !matches!(b[i], b'+' | b'-') || b[i + 1] != b' ' {
            continue;
        }
        let name_start = i + 2;
        if !(b[name_start].is_ascii_alphabetic() || b[name_start] == b'_') {
            continue;
        }
        let mut k = name_start;
        while k < b.len() && (b[k].is_ascii_alphanumeric() || b[k] == b'_' || b[k] == b'.') {
            k += 1;
        }
        if code[k..].starts_with(" * ") {
            return true;
        }
    }
    false
}

/// `file:line: text` of every line of `text` with a product the driver could fuse with a sum.
/// Comments and preprocessor lines are skipped; a line whose comment says `fma-safe:` is exempt.
fn contraction_hazards(file: &str, text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let (code, comment) = line.split_once("//").unwrap_or((line, ""));
        if code.trim_start().starts_with('#') || comment.contains(FMA_SAFE) {
            continue;
        }
        if has_fusable_product(code) || has_plain_pattern(code) {
            out.push(format!("{file}:{}: {}", n + 1, line.trim()));
        }
    }
    out
}

#[test]
fn contraction_checker_catches_unprotected_products() {
    let bad = [
        "let p = a + b * c;",
        "let p = a - b * c;",
        "    let d = frame.cam_forward.xyz + frame.cam_right.xyz * u;",
        "let x00 = c[0] + (c[1] - c[0]) * f.x;",
        "return ((k.w * s + k.z) * s + k.y) * s + k.x;",
        "let disc = exact(qb * qb) - 4.0f * qa * qc;",
        "sx += c * WAVE_K * kx;",
        "let v = -g * (1.0f / sqrt(l)) + h;",
        "let a = vec3<f32>(1.0f, 0.9f, 0.7f) * g + b;",
        "let t = exact(x) * y - z;",
        "return vec2<f32>(c0 + k * qax, exact(k * dx));",
        "let q = a + b * c / d;", // the plain rule: no `exact` on the line
    ];
    for code in bad {
        assert_eq!(
            contraction_hazards("t.wgsl", code).len(),
            1,
            "not caught: `{code}`"
        );
    }
    let good = [
        "let p = a + exact(b * c);",
        "let x00 = c[0] + exact((c[1] - c[0]) * f.x);",
        "return exact((exact((exact(k.w * s) + k.z) * s) + k.y) * s) + k.x;",
        "let disc = exact(qb * qb) - exact(4.0f * qa * qc);",
        "let d = frame.cam_forward.xyz + exact3(frame.cam_right.xyz * u) + exact3(frame.cam_up.xyz * v);",
        "let u = (2.0f * (f32(px) + 0.5f)) / f32(frame.width) - 1.0f;",
        "let v = 5.9604645e-8f * m;", // the exponent's `-` is no subtraction
        "if (abs(qa) > 1.0e-20f) {",
        "let ta = (lo[i] - o[i]) * inv;",
        "let a = exp(max(-depth * (1.0f / w), -80.0f));",
        "    *steps += 1u;",
        "(*counts).shadow_steps += shadow_steps;",
        "let base = c.x + s * (c.y + s * c.z); // fma-safe: integer",
        "let q = x; // o + d * t",
        "if (a < b * c) {",
        "let h = (bitcast<u32>(x) * 0x8da6b343u) ^ (bitcast<u32>(y) * 0xd8163841u);",
        "let q = -0.5f * (qb + select(-sq, sq, qb >= 0.0f));",
        "#if GENERIC || PRECISION == PRECISION_F16",
    ];
    for code in good {
        assert!(
            contraction_hazards("t.wgsl", code).is_empty(),
            "false alarm: `{code}`"
        );
    }
    // A whole file: the line is reported by number.
    let text = "fn f(a: f32, b: f32, c: f32) -> f32 {\n    return a + b * c;\n}\n";
    assert_eq!(
        contraction_hazards("f.wgsl", text),
        vec!["f.wgsl:2: return a + b * c;".to_string()]
    );
}

/// The render kernel defines the contraction barrier in every variant, and none of its files holds a
/// product that a driver could fuse with the sum it feeds (`contraction_hazards`).
#[test]
fn render_kernel_products_are_not_contractible() {
    for cfg in variants() {
        let text = shaders::compose(&cfg).unwrap().text;
        for def in ["fn exact(", "fn exact3("] {
            assert_eq!(
                text.matches(def).count(),
                1,
                "{}: `{def}` must be defined once",
                cfg.label()
            );
        }
    }
    let mut hazards = Vec::new();
    for file in CONTRACTION_CHECKED {
        let (_, text) = KERNEL_FILES
            .iter()
            .find(|(f, _)| *f == file)
            .unwrap_or_else(|| panic!("{file} missing"));
        hazards.extend(contraction_hazards(file, text));
    }
    // The query kernel is composed after the render kernel's files and follows the same rule.
    hazards.extend(contraction_hazards(
        "query.wgsl",
        render_wgpu::shaders::QUERY_WGSL,
    ));
    assert!(
        hazards.is_empty(),
        "products that can be fused with the sum they feed (wrap them in exact()/exact3(), or mark \
         the line `// {FMA_SAFE} <why>`):\n{}",
        hazards.join("\n")
    );
}

/// WGSL cannot index bindings dynamically, so each page is a binding: pages.wgsl (generated from
/// `MAX_SAMPLE_PAGES`) binds exactly `page0..page{MAX_SAMPLE_PAGES - 1}` at `BINDING_PAGE0 + k` and
/// reads each in `page_word`; the pixels come right after them (`BINDING_PIXELS`, what the host's
/// bind group layout uses), and no hand-written file spells a page by number.
#[test]
fn kernel_spells_exactly_max_sample_pages() {
    use terrain_core::packed::MAX_SAMPLE_PAGES;
    let file = |name: &str| {
        KERNEL_FILES
            .iter()
            .find(|(f, _)| *f == name)
            .unwrap_or_else(|| panic!("{name} missing"))
            .1
    };
    let (render, pages) = (file("render.wgsl"), file("pages.wgsl"));
    let all: Vec<usize> = (0..MAX_SAMPLE_PAGES).collect();
    assert_eq!(page_numbers(pages), all, "pages.wgsl");
    for k in 0..MAX_SAMPLE_PAGES {
        let decl = format!(
            "@group(0) @binding({}) var<storage, read> page{k}: array<u32>;\n",
            shaders::BINDING_PAGE0 as usize + k
        );
        assert_eq!(pages.matches(&decl).count(), 1, "{decl}");
        let read = if k + 1 < MAX_SAMPLE_PAGES {
            format!("case {k}u: {{ return page{k}[i]; }}")
        } else {
            format!("default: {{ return page{k}[i]; }}")
        };
        assert_eq!(pages.matches(&read).count(), 1, "{read}");
    }
    for (name, text) in KERNEL_FILES.iter().filter(|(f, _)| *f != "pages.wgsl") {
        assert!(
            page_numbers(text).is_empty(),
            "{name} spells a page by number"
        );
    }
    let pixels = format!(
        "@group(0) @binding({}) var<storage, read_write> pixels:",
        shaders::BINDING_PIXELS
    );
    assert_eq!(
        render.matches(&pixels).count(),
        2,
        "{pixels} (DISPLAY and PixelOut)"
    );
    // The check can fail: a thirteenth page is caught.
    assert_ne!(
        page_numbers(&format!("{pages}\nvar<storage> page12: u32;")),
        all
    );
}

/// The query module (render files + `query.wgsl`) validates for every precision, in one page and
/// in several, and for specialised variants; it binds its buffers after the render output.
#[test]
fn query_module_validates() {
    let mut vs: Vec<KernelConfig> = Precision::ALL
        .iter()
        .map(|&precision| KernelConfig::Generic { precision })
        .collect();
    vs.push(KernelConfig::Specialised {
        method: Method::Linear,
        precision: Precision::U8,
        features: Features::default(),
    });
    vs.push(KernelConfig::Specialised {
        method: Method::Exact,
        precision: Precision::F16,
        features: Features {
            occupancy: false,
            bricks: false,
            tight_box: false,
            ..Features::default()
        },
    });
    for cfg in vs {
        for (multi_page, sparse) in [(false, false), (true, false), (true, true)] {
            let world = terrain_core::packed::WorldVariant {
                multi_page,
                sparse,
                cr_divide: multi_page,
            };
            for kinds in [
                terrain_core::query::QueryKinds::Mixed,
                terrain_core::query::QueryKinds::Spheres,
            ] {
                let c = shaders::query_source_paged(&cfg, world, kinds)
                    .unwrap_or_else(|e| panic!("{kinds:?}: {e}"));
                assert!(c.text.contains("fn query("));
                // A batch of sphere casts alone leaves the ray path out of `query_one`.
                use terrain_core::query::QueryKinds as K;
                assert!(c.text.contains("return sphere_cast(q);"));
                assert_eq!(c.text.contains("return ray_query(q);"), kinds != K::Spheres);
            }
        }
    }
    let q = render_wgpu::shaders::QUERY_WGSL;
    assert!(q.starts_with("// "), "query.wgsl: purpose comment first");
    for (b, name) in [
        (render_wgpu::shaders::BINDING_QUERIES, "queries"),
        (render_wgpu::shaders::BINDING_QUERY_RESULTS, "results"),
        (render_wgpu::shaders::BINDING_QUERY_PARAMS, "query_params"),
    ] {
        assert!(
            q.contains(&format!("@group(0) @binding({b}) var")) && q.contains(name),
            "query.wgsl: binding {b} ({name})"
        );
    }
}

/// The packing module (the generated header, then `pack.wgsl`) parses and validates with naga, with
/// its two entry points at the shared workgroup sizes.
#[test]
fn pack_module_validates() {
    let text = shaders::pack_source();
    let module = render_wgpu::compute::validate_wgsl("pack.wgsl", &text).unwrap_or_else(|e| {
        panic!("{e}");
    });
    for (name, size) in [
        ("pack_table", terrain_core::layout::PACK_GROUP),
        ("pack_bricks", terrain_core::layout::PACK_BRICKS_GROUP),
    ] {
        let ep = module
            .entry_points
            .iter()
            .find(|e| e.name == name)
            .unwrap_or_else(|| panic!("pack.wgsl: no entry point {name}"));
        assert_eq!(ep.workgroup_size, [size, 1, 1], "{name}");
    }
}
