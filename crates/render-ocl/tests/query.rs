//! query.cl against its twins by text (the shared query bodies, OpenCL against the CPU twin, are in
//! `tests/tests/query.rs` of the cross-backend test crate, expanded for wgpu and OpenCL).

mod common;

/// query.cl and query.wgsl name every public function of the CPU twin as it does (the dispatch
/// loop `query_batch` is the NDRange), disable contraction and use no implementation-rounded
/// builtin; query.cl builds in every precision.
#[test]
fn query_cl_mirrors_its_twins() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let reference = read("crates/terrain-core/src/reference/query.rs");
    let wgsl = read("shaders/wgsl/query.wgsl");
    let cl = render_ocl::source::QUERY_SOURCE.text;
    assert!(cl.contains("// Twin of crates/terrain-core/src/reference/query.rs"));
    assert!(cl.contains("#pragma OPENCL FP_CONTRACT OFF"));
    let names: Vec<&str> = reference
        .lines()
        .filter_map(|l| l.strip_prefix("pub fn "))
        .filter_map(|l| l.split('(').next())
        .collect();
    assert!(names.len() >= 9, "{names:?}");
    for name in names.iter().filter(|n| **n != "query_batch") {
        assert!(
            wgsl.contains(&format!("fn {name}(")),
            "query.wgsl lacks `{name}`"
        );
        let defined = cl
            .lines()
            .any(|l| !l.starts_with(' ') && l.contains(&format!(" {name}(")));
        assert!(defined, "query.cl lacks `{name}`");
    }
    for w in [
        "normalize(",
        "length(",
        "rsqrt(",
        "native_",
        "mad(",
        "fma(",
        " dot(",
    ] {
        for (ln, line) in cl.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            assert!(!code.contains(w), "query.cl:{}: uses `{w}`", ln + 1);
        }
    }
    let Some(mut b) = common::backend("query_cl_mirrors_its_twins") else {
        return;
    };
    for precision in terrain_core::Precision::ALL {
        for kinds in [
            terrain_core::query::QueryKinds::Mixed,
            terrain_core::query::QueryKinds::Spheres,
        ] {
            b.prepare_query(terrain_core::KernelConfig::Generic { precision }, kinds)
                .unwrap_or_else(|e| panic!("{precision:?} {kinds:?}: {e}"));
        }
    }
}
