//! `isoterra accuracy` at a CI size on the CPU reference, lavapipe and PoCL: the report, its JSON
//! and its plot are written, every backend reports the same errors (the kernels are the reference),
//! `Exact` at f32 meets its accuracy goals (no missed hit, mean error ≤ 1e-4 voxel), and the
//! measures can tell the methods apart (Linear's error is far above Exact's). Timing goals are
//! checked in the benchmarks, not here.

use std::process::Command;

fn require_gpu() -> bool {
    std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

#[test]
fn accuracy_report_at_ci_size() {
    let dir = std::env::temp_dir().join(format!("isoterra-accuracy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let md = dir.join("ACCURACY.md");
    let runtime = dir.join("xdg");
    std::fs::create_dir_all(&runtime).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&runtime, std::fs::Permissions::from_mode(0o700)).unwrap();
    }
    let backends = if require_gpu() { "cpu,wgpu,ocl" } else { "cpu" };
    let out = Command::new(env!("CARGO_BIN_EXE_isoterra"))
        .args(["accuracy", "--backends", backends, "--size", "64x48"])
        .args(["--chunks", "2x2", "--chunk-size", "32", "--frames", "1"])
        .arg("--out")
        .arg(&md)
        .env("XDG_RUNTIME_DIR", &runtime)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "accuracy failed:\n{log}");
    assert!(
        md.exists() && dir.join("ACCURACY.png").exists(),
        "outputs missing\n{log}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ACCURACY.json")).unwrap()).unwrap();
    let rows = json["rows"].as_array().unwrap();
    // 6 methods × 4 precisions per backend.
    assert_eq!(rows.len(), 24 * backends.split(',').count());
    let get = |b: &str, p: &str, m: &str| {
        rows.iter()
            .find(|r| r["backend"] == b && r["precision"] == p && r["method"] == m)
            .unwrap_or_else(|| panic!("row {b} {p} {m} missing"))
    };
    for b in backends.split(',') {
        let exact = get(b, "f32", "exact");
        let linear = get(b, "f32", "linear");
        assert!(
            exact["oracle_hits"].as_u64().unwrap() > 500,
            "{b}: too few hits to judge"
        );
        assert_eq!(
            exact["missed"].as_u64().unwrap(),
            0,
            "{b}: Exact missed hits"
        );
        let e = exact["mean_error"].as_f64().unwrap();
        let l = linear["mean_error"].as_f64().unwrap();
        assert!(e <= 1e-4, "{b}: Exact mean error {e} > 1e-4 voxel");
        assert!(
            l > 100.0 * e,
            "{b}: Linear ({l}) should be far less accurate than Exact ({e})"
        );
        // The kernels are the reference: identical errors on every backend.
        for p in ["f32", "f16", "u16", "u8"] {
            for m in ["linear", "neubauer-2", "exact"] {
                let (r, c) = (get(b, p, m), get("cpu", p, m));
                for k in ["matched", "missed", "false_hits"] {
                    assert_eq!(
                        r[k], c[k],
                        "{b} {p} {m}: {k} differs from the CPU reference"
                    );
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
