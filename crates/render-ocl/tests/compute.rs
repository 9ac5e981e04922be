//! What only the OpenCL compute program (generate.cl, occupancy.cl, brush.cl, edit.cl, pack.cl) has to
//! show: its sources follow the kernel rules, every `.cl` file belongs to a program, the files
//! mirror their twins by name, and the bit-pattern constants are spelled as Rust does. The kernels
//! against the CPU reference (generation and brush, bit for bit) are one body for both GPU backends
//! in `tests/tests/compute.rs` of the cross-backend test crate (`compute_ocl::*`).

use render_ocl::compute::{compute_source, kernel_constants, GenUniform, COMPUTE_SOURCES};
use render_ocl::source::{check_defines, SOURCES};
use terrain_core::reference::brush::BrushUniform;

#[test]
fn compute_sources_follow_the_kernel_rules() {
    if let Err(e) = check_defines(&COMPUTE_SOURCES) {
        let lines: Vec<String> = e.iter().map(|v| v.to_string()).collect();
        panic!("{}", lines.join("\n"));
    }
    let forbidden = [
        "normalize(",
        "length(",
        "pow(",
        "rsqrt(",
        "native_",
        "half_",
        "mad(",
        "fma(",
        " dot(",
    ];
    for f in COMPUTE_SOURCES {
        assert!(
            f.text.lines().next().unwrap_or("").starts_with("// "),
            "{}",
            f.path
        );
        if f.path.ends_with(".cl") {
            assert!(
                f.text.contains("#pragma OPENCL FP_CONTRACT OFF"),
                "{}",
                f.path
            );
        }
        for (ln, line) in f.text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for w in forbidden {
                assert!(!code.contains(w), "{}:{}: uses `{w}`", f.path, ln + 1);
            }
        }
    }
    // The render program compiles only generate.cl's hashes (GENERATE_KERNELS defaults to 0) and
    // never the brush.
    assert!(!SOURCES.iter().any(|f| f.path.ends_with("brush.cl")));
    let g = SOURCES
        .iter()
        .find(|f| f.path.ends_with("generate.cl"))
        .unwrap();
    let guard = g.text.find("#if GENERATE_KERNELS").expect("guard");
    assert!(g.text.find("__kernel").unwrap() > guard);
    assert!(g.text.find("float4 density_word(").unwrap() > guard);
    assert!(compute_source().contains("#line 1 \"shaders/cl/brush.cl\""));
    // The occupancy kernels are compute-only too, and come after generate.cl (they decode with
    // its `decode`).
    assert!(!SOURCES.iter().any(|f| f.path.ends_with("occupancy.cl")));
    let order: Vec<&str> = COMPUTE_SOURCES.iter().map(|f| f.path).collect();
    let pos = |name: &str| order.iter().position(|p| p.ends_with(name));
    assert!(pos("generate.cl") < pos("occupancy.cl") && pos("occupancy.cl").is_some());
    // The edit kernels too, after the occupancy kernels (`load_sample`) and the brush.
    assert!(!SOURCES.iter().any(|f| f.path.ends_with("edit.cl")));
    assert!(pos("occupancy.cl") < pos("edit.cl") && pos("brush.cl") < pos("edit.cl"));
    // The packing kernels too, after the occupancy kernels (`load_sample`).
    assert!(!SOURCES.iter().any(|f| f.path.ends_with("pack.cl")));
    assert!(pos("occupancy.cl") < pos("pack.cl"));
}

/// Every `.cl` file under shaders/cl is compiled by some program: the render program, the compute
/// program, the query program (the render sources + query.cl), or the storage micro-benchmark's
/// (fetch.cl, built on its own).
#[test]
fn every_cl_file_belongs_to_a_program() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders/cl");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".cl") || f.ends_with(".h"))
        .collect();
    files.sort();
    for f in &files {
        let path = format!("shaders/cl/{f}");
        let used = SOURCES
            .iter()
            .chain(&COMPUTE_SOURCES)
            .chain(std::iter::once(&render_ocl::source::QUERY_SOURCE))
            .any(|s| s.path == path)
            || f == "fetch.cl";
        assert!(
            used,
            "{path} is in no program (render_ocl::SOURCES, COMPUTE_SOURCES, QUERY_SOURCE)"
        );
    }
    assert!(files.iter().any(|f| f == "occupancy.cl"), "{files:?}");
    assert!(files.iter().any(|f| f == "edit.cl"), "{files:?}");
    assert!(files.iter().any(|f| f == "pack.cl"), "{files:?}");
}

/// The function names of a Rust source (`fn name(` / `pub fn name(`).
fn rust_fns(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let l = l.strip_prefix("pub ").unwrap_or(l);
            let name = l.strip_prefix("fn ")?;
            Some(name.split(['(', '<']).next()?.to_string())
        })
        .collect()
}

/// pack.cl mirrors the reference: the header names it, the kernels and the per-invocation helpers
/// have the reference's names, it reuses occupancy.cl's `load_sample` and generate.cl's
/// `per_word`, and every loop is bounded. The WGSL twin is checked for the kernels' names once it
/// exists (another change writes it).
#[test]
fn pack_cl_mirrors_its_twins() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let f = COMPUTE_SOURCES
        .iter()
        .find(|f| f.path == "shaders/cl/pack.cl")
        .expect("pack.cl in the compute program");
    assert!(f
        .text
        .contains("// Twin of crates/terrain-core/src/reference/pack.rs"));
    let reference =
        std::fs::read_to_string(root.join("crates/terrain-core/src/reference/pack.rs")).unwrap();
    let fns = rust_fns(&reference);
    // Host-side helpers of the reference (the parameters and the scratch size are the host's).
    let host_only = ["precision", "pack_params", "scratch_words"];
    for name in &fns {
        if host_only.contains(&name.as_str()) {
            continue;
        }
        let kernel = name.starts_with("pack_");
        let found = if kernel {
            f.text.contains(&format!(" void {name}("))
        } else {
            f.text
                .lines()
                .any(|l| !l.starts_with(' ') && l.contains(&format!(" {name}(")))
        };
        assert!(found, "pack.cl lacks the reference's `{name}`");
    }
    assert!(fns.iter().any(|n| n == "table_counts"), "{fns:?}");
    assert!(f.text.contains("reqd_work_group_size(PACK_GROUP, 1, 1)"));
    for name in ["float load_sample(", "uint per_word(", "float decode("] {
        assert!(!f.text.contains(name), "pack.cl redefines `{name}`");
    }
    // Every loop is bounded: terrain-core's `bounded_loops` test reads every kernel file.
    match std::fs::read_to_string(root.join("shaders/wgsl/pack.wgsl")) {
        Ok(wgsl) => {
            for name in ["fn pack_table(", "fn pack_bricks("] {
                assert!(wgsl.contains(name), "pack.wgsl lacks `{name}`");
            }
        }
        Err(e) => eprintln!("shaders/wgsl/pack.wgsl not checked: {e}"),
    }
}

/// edit.cl mirrors its WGSL twin and the reference: the header names the reference module, the
/// kernels and helpers have the WGSL names, and it reuses generate.cl's packing instead of a copy.
#[test]
fn edit_cl_mirrors_its_twins() {
    let f = COMPUTE_SOURCES
        .iter()
        .find(|f| f.path == "shaders/cl/edit.cl")
        .expect("edit.cl in the compute program");
    assert!(f
        .text
        .contains("// Twin of crates/terrain-core/src/reference/edit.rs"));
    assert!(f.text.contains("#pragma OPENCL FP_CONTRACT OFF"));
    for name in [
        "__kernel void fill_absent(",
        "__kernel void gather_box(",
        "__kernel void scatter_box(",
        "int3 local_lo(",
        "int3 local_hi(",
    ] {
        assert!(f.text.contains(name), "edit.cl lacks `{name}`");
    }
    // Packing comes from generate.cl / occupancy.cl, once.
    for name in [
        "uint encode(",
        "float decode(",
        "uint per_word(",
        "float load_sample(",
    ] {
        assert!(!f.text.contains(name), "edit.cl redefines `{name}`");
    }
    // Every loop is bounded by a constant.
    for (ln, line) in f.text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        assert!(!code.contains("while"), "edit.cl:{}: `while`", ln + 1);
        if code.contains("for (") {
            assert!(code.contains("< 4u"), "edit.cl:{}: unbounded loop", ln + 1);
        }
    }
    let wgsl = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders/wgsl/edit.wgsl"),
    )
    .unwrap();
    for name in [
        "fn fill_absent(",
        "fn gather_box(",
        "fn scatter_box(",
        "fn local_lo(",
        "fn local_hi(",
    ] {
        assert!(wgsl.contains(name), "edit.wgsl lacks `{name}`");
    }
}

/// occupancy.cl mirrors its WGSL twin and the reference: the header names the reference module,
/// and the kernels and helper have the WGSL names.
#[test]
fn occupancy_cl_mirrors_its_twins() {
    let f = COMPUTE_SOURCES
        .iter()
        .find(|f| f.path == "shaders/cl/occupancy.cl")
        .expect("occupancy.cl in the compute program");
    assert!(f
        .text
        .contains("// Twin of crates/terrain-core/src/reference/occupancy.rs"));
    for name in [
        "float load_sample(",
        " void occupancy_words(",
        " void box_words(",
        "__kernel void chunk_box(",
    ] {
        assert!(f.text.contains(name), "occupancy.cl lacks `{name}`");
    }
    assert!(f.text.contains("reqd_work_group_size(BOX_GROUP, 1, 1)"));
    let wgsl = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders/wgsl/occupancy.wgsl"),
    )
    .unwrap();
    for name in [
        "fn load_sample(",
        "fn occupancy_words(",
        "fn box_words(",
        "fn chunk_box(",
    ] {
        assert!(wgsl.contains(name), "occupancy.wgsl lacks `{name}`");
    }
}

#[test]
fn bit_pattern_constants_match_rust_and_the_sources() {
    let text = compute_source();
    for (name, bits, value) in kernel_constants() {
        assert_eq!(bits, value.to_bits(), "{name}");
        let def = format!("#define {name} ");
        let line = text
            .lines()
            .find(|l| l.starts_with(&def))
            .unwrap_or_else(|| panic!("no `{def}`"));
        assert!(line.contains(&format!("{bits:#010x}u")), "{line}");
    }
    assert_eq!(std::mem::size_of::<GenUniform>(), 192);
    assert_eq!(std::mem::size_of::<BrushUniform>(), 80);
}
