//! Hostile command lines, run as the built binary on the CPU backend with tiny worlds: every bad
//! request is refused up front with a clear message (never a panic, never a hang, never a file
//! left behind), and the good neighbours of each still work.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tempfile::tempdir;
use terrain_io::worldfile::WorldDoc;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

struct Run {
    ok: bool,
    stdout: String,
    stderr: String,
}

/// Runs isoterra with `env` added; kills it (and fails the test) after `limit`.
fn run_env(args: &[&str], env: &[(&str, &str)], limit: Duration) -> Run {
    let mut child = Command::new(env!("CARGO_BIN_EXE_isoterra"))
        .args(args)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("running isoterra");
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = r.read_to_end(&mut v);
            String::from_utf8_lossy(&v).into_owned()
        })
    };
    let out = drain(Box::new(child.stdout.take().unwrap()));
    let err = drain(Box::new(child.stderr.take().unwrap()));
    let t = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "isoterra {} still running after {limit:?} (not refused up front); stderr so far:\n{}",
                args.join(" "),
                err.join().unwrap()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let r = Run {
        ok: status.success(),
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    };
    eprintln!("$ isoterra {}\n{}{}", args.join(" "), r.stdout, r.stderr);
    r
}

/// A request that must be refused quickly: non-zero exit, no panic; returns the error text.
fn refused_env(args: &[&str], env: &[(&str, &str)]) -> String {
    let r = run_env(args, env, Duration::from_secs(30));
    assert!(!r.ok, "isoterra {} succeeded", args.join(" "));
    assert!(
        !r.stderr.contains("panicked"),
        "isoterra {} panicked:\n{}",
        args.join(" "),
        r.stderr
    );
    assert!(
        r.stderr.contains("Error:"),
        "isoterra {}: no error message:\n{}",
        args.join(" "),
        r.stderr
    );
    r.stderr
}

fn refused(args: &[&str]) -> String {
    refused_env(args, &[])
}

fn ok(args: &[&str]) -> Run {
    let r = run_env(args, &[], Duration::from_secs(300));
    assert!(r.ok, "isoterra {} failed:\n{}", args.join(" "), r.stderr);
    r
}

/// A tiny world and a small image: the rest of a render command line.
const TINY: [&str; 8] = [
    "--backend",
    "cpu",
    "--chunks",
    "1x1",
    "--chunk-size",
    "8",
    "--size",
    "8x8",
];

fn scene_file(dir: &Path, name: &str, world: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!("name = \"hostile\"\n[world]\n{world}\n[camera]\n[render]\n"),
    )
    .unwrap();
    p
}

#[test]
fn origin_beyond_i32_voxels_is_refused() {
    let dir = tempdir().unwrap();
    let f = scene_file(
        dir.path(),
        "far.toml",
        "chunks = [1, 1]\nchunk_size = 8\norigin = [2147483647, 2147483647]",
    );
    let png = dir.path().join("far.png");
    let args = [
        "render",
        "--backend",
        "cpu",
        "--scene",
        s(&f),
        "--size",
        "8x8",
        "--out",
        s(&png),
    ];
    let err = refused(&args);
    assert!(
        err.contains("origin [2147483647, 2147483647]") && err.contains("must be in"),
        "{err}"
    );
    // 1 chunk of 8: the origin may reach ±2^30 / 8 = ±134217728, less the extent.
    assert!(err.contains("-134217728..=134217727"), "{err}");
    assert!(!png.exists());
    let w = dir.path().join("far.isoterra");
    let err = refused(&["new", "--out", s(&w), "--scene", s(&f)]);
    assert!(err.contains("2147483647"), "{err}");
    assert!(!w.exists(), "new wrote the world");
    // The edge of the allowed range renders.
    let near = scene_file(
        dir.path(),
        "near.toml",
        "chunks = [1, 1]\nchunk_size = 8\norigin = [134217727, -134217728]",
    );
    ok(&[
        "render",
        "--backend",
        "cpu",
        "--scene",
        s(&near),
        "--size",
        "8x8",
        "--out",
        s(&png),
    ]);
    assert!(png.exists());
}

#[test]
fn seeds_above_i64_max_are_refused_by_every_command() {
    let dir = tempdir().unwrap();
    let big = "9223372036854775808";
    let png = dir.path().join("s.png");
    let w = dir.path().join("s.isoterra");
    let small = ["--chunks", "1x1", "--chunk-size", "8"];
    let cases: Vec<Vec<&str>> = vec![
        vec!["scene", "--seed", big],
        [&["render", "--seed", big, "--out", s(&png)][..], &TINY].concat(),
        [&["new", "--seed", big, "--out", s(&w)][..], &small].concat(),
        [
            &[
                "compare",
                "--backends",
                "cpu,cpu",
                "--size",
                "8x8",
                "--seed",
                big,
            ][..],
            &small,
        ]
        .concat(),
    ];
    for args in &cases {
        let err = refused(args);
        assert!(
            err.contains(big) && err.contains("0..=9223372036854775807"),
            "{args:?}: {err}"
        );
    }
    assert!(!png.exists() && !w.exists());
    // The largest seed goes through a scene and back.
    let out = ok(&["scene", "--seed", "9223372036854775807"]).stdout;
    assert!(out.contains("seed = 9223372036854775807"), "{out}");
    let f = dir.path().join("max.toml");
    std::fs::write(&f, &out).unwrap();
    ok(&[&["render", "--scene", s(&f), "--out", s(&png)][..], &TINY].concat());
}

#[test]
fn requests_beyond_memory_are_refused_before_generating() {
    let dir = tempdir().unwrap();
    let png = dir.path().join("m.png");
    let err = refused(&[
        "render",
        "--backend",
        "cpu",
        "--chunks",
        "4096x4096",
        "--chunk-size",
        "32",
        "--size",
        "8x8",
        "--out",
        s(&png),
    ]);
    assert!(
        err.contains("4096x4096 chunks of 32^3")
            && err.contains("available")
            && err.contains("--chunks"),
        "{err}"
    );
    assert!(!err.contains("backend cpu:"), "a backend was opened: {err}");
    let w = dir.path().join("m.isoterra");
    let err = refused(&[
        "new",
        "--out",
        s(&w),
        "--chunks",
        "4096x4096",
        "--chunk-size",
        "32",
    ]);
    assert!(err.contains("--chunks"), "{err}");
    assert!(!w.exists());
    let err = refused(&[
        "compare",
        "--backends",
        "cpu,cpu",
        "--chunks",
        "4096x4096",
        "--chunk-size",
        "32",
        "--size",
        "8x8",
    ]);
    assert!(err.contains("--chunks"), "{err}");
    // The largest image, with the limit made small (machines differ in memory): 16384² pixels of
    // 32-byte output are 8 GiB.
    let limit = [("ISOTERRA_MEMORY_LIMIT", "1073741824")];
    let err = refused_env(
        &[
            &["render", "--out", s(&png)][..],
            &TINY[..6],
            &["--size", "16384x16384"],
        ]
        .concat(),
        &limit,
    );
    assert!(
        err.contains("output 16384x16384")
            && err.contains("1.00 GiB (1073741824 bytes) are available")
            && err.contains("--size"),
        "{err}"
    );
    assert!(!png.exists());
    // What fits goes through under the same limit.
    let r = run_env(
        &[&["render", "--out", s(&png)][..], &TINY].concat(),
        &limit,
        Duration::from_secs(300),
    );
    assert!(r.ok, "{}", r.stderr);
}

#[test]
fn scene_arrays_and_world_flags_are_checked() {
    let dir = tempdir().unwrap();
    let f = scene_file(
        dir.path(),
        "three.toml",
        "chunks = [4, 4, 4]\nchunk_size = 8",
    );
    let err = refused(&["scene", "--scene", s(&f)]);
    assert!(
        err.contains("three.toml") && err.contains("3 values given, exactly 2 expected"),
        "{err}"
    );
    let f = scene_file(dir.path(), "two.toml", "chunks = [2, 3]\nchunk_size = 8");
    let out = ok(&["scene", "--scene", s(&f)]).stdout;
    assert!(out.contains("chunk_size = 8"), "{out}");

    let w = dir.path().join("w.isoterra");
    ok(&[
        "new",
        "--out",
        s(&w),
        "--chunks",
        "1x1",
        "--chunk-size",
        "8",
    ]);
    let png = dir.path().join("w.png");
    for extra in [
        &["--chunks", "2x2"][..],
        &["--precision", "f16"],
        &["--chunk-size", "16"],
        &["--seed", "5"],
    ] {
        let base = [
            "render",
            "--backend",
            "cpu",
            "--world",
            s(&w),
            "--size",
            "8x8",
            "--out",
            s(&png),
        ];
        let err = refused(&[&base[..], extra].concat());
        assert!(
            err.contains(extra[0]) && err.contains("cannot be combined with --world"),
            "{extra:?}: {err}"
        );
        assert!(!png.exists());
    }
    ok(&[
        "render",
        "--backend",
        "cpu",
        "--world",
        s(&w),
        "--size",
        "8x8",
        "--out",
        s(&png),
    ]);
    assert!(png.exists());
}

#[test]
fn zero_frames_and_sizes_are_refused() {
    let dir = tempdir().unwrap();
    let small = ["--chunks", "1x1", "--chunk-size", "8"];
    let json = dir.path().join("b.json");
    let err = refused(
        &[
            &[
                "bench",
                "--frames",
                "0",
                "--backends",
                "cpu",
                "--scenes",
                "overview",
                "--sizes",
                "8x8",
                "--sections",
                "render",
                "--out",
                s(&json),
            ][..],
            &small,
        ]
        .concat(),
    );
    assert!(err.contains("--frames 0"), "{err}");
    assert!(!json.exists());
    let md = dir.path().join("a.md");
    let err = refused(
        &[
            &[
                "accuracy",
                "--frames",
                "0",
                "--backends",
                "cpu",
                "--size",
                "8x8",
                "--out",
                s(&md),
            ][..],
            &small,
        ]
        .concat(),
    );
    assert!(err.contains("--frames 0"), "{err}");
    assert!(!md.exists());
    let err = refused(&["compare", "--size", "0x0", "--backends", "cpu,wgpu"]);
    assert!(
        err.contains("--size 0x0") && err.contains("at least 1"),
        "{err}"
    );
    let png = dir.path().join("z.png");
    for size in ["0x8", "8x0", "16385x8"] {
        let err = refused(&[
            "render",
            "--backend",
            "cpu",
            "--size",
            size,
            "--out",
            s(&png),
        ]);
        assert!(err.contains(&format!("--size {size}")), "{err}");
    }
    let err = refused(
        &[
            &["compare", "--backends", "cpu,cpu", "--size", "8x16385"][..],
            &small,
        ]
        .concat(),
    );
    assert!(err.contains("1..=16384"), "{err}");
    let err = refused(
        &[
            &["render", "--out", s(&png)][..],
            &TINY[..2],
            &["--chunks", "0x2"],
        ]
        .concat(),
    );
    assert!(err.contains("--chunks 0x2"), "{err}");
    assert!(!png.exists());
}

#[test]
fn bad_out_paths_are_refused_before_any_work() {
    let dir = tempdir().unwrap();
    let jpg = dir.path().join("x.jpg");
    let err = refused(&[&["render", "--out", s(&jpg)][..], &TINY].concat());
    assert!(
        err.contains("unsupported file type .jpg") && err.contains(".png"),
        "{err}"
    );
    // No backend was opened (the default is auto: wgpu, else the CPU).
    assert!(!err.contains("backend "), "work was done first: {err}");
    assert!(!jpg.exists(), "a file was left behind");
    let missing = dir.path().join("no/such/dir/x.png");
    let err = refused(&[&["render", "--out", s(&missing)][..], &TINY].concat());
    assert!(err.contains("does not exist"), "{err}");
    // No backend was opened (the default is auto: wgpu, else the CPU).
    assert!(!err.contains("backend "), "work was done first: {err}");
    let err = refused(&[&["render", "--out", s(dir.path())][..], &TINY].concat());
    assert!(err.contains("unsupported file type"), "{err}");

    // An import never overwrites its own input, however the path is spelt.
    let png = dir.path().join("a.png");
    image::GrayImage::from_fn(12, 12, |x, y| image::Luma([(x * 9 + y * 5) as u8]))
        .save(&png)
        .unwrap();
    let before = std::fs::read(&png).unwrap();
    let dotted = dir.path().join(".").join("a.png");
    for out in [&png, &dotted] {
        let err = refused(&["import", "heightmap", s(&png), "--out", s(out)]);
        assert!(err.contains("itself"), "{err}");
        assert_eq!(
            std::fs::read(&png).unwrap(),
            before,
            "the input was overwritten"
        );
    }
    let w = dir.path().join("a.isoterra");
    let err = refused(&[
        "import",
        "heightmap",
        s(&png),
        "--out",
        s(&dir.path().join("missing/a.isoterra")),
    ]);
    assert!(err.contains("does not exist"), "{err}");
    ok(&["import", "heightmap", s(&png), "--out", s(&w)]);
    let err = refused(&["export-mesh", s(&w), "--out", s(&dir.path().join("m.stl"))]);
    assert!(err.contains(".glb or .obj"), "{err}");
}

/// A `.npy` (format 1.0, C order) of little-endian f32 values.
fn npy_f32(shape: [usize; 3], values: &[f32]) -> Vec<u8> {
    let mut h = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, {}), }}",
        shape[0], shape[1], shape[2]
    );
    while !(h.len() + 11).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(h.len() as u16).to_le_bytes());
    b.extend_from_slice(h.as_bytes());
    for v in values {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

#[test]
fn heightmap_padding_is_air_and_iso_must_cut_the_volume() {
    let dir = tempdir().unwrap();
    let png = dir.path().join("white.png");
    image::GrayImage::from_pixel(10, 6, image::Luma([255u8]))
        .save(&png)
        .unwrap();
    let w = dir.path().join("white.isoterra");
    let r = ok(&[
        "import",
        "heightmap",
        s(&png),
        "--out",
        s(&w),
        "--chunk-size",
        "16",
        "--height-scale",
        "8",
    ]);
    let lines: Vec<&str> = r
        .stderr
        .lines()
        .filter(|l| l.contains("padded with air"))
        .collect();
    assert_eq!(lines.len(), 1, "{}", r.stderr);
    assert!(
        lines[0].contains("7 pixels (7 voxels) on the +x")
            && lines[0].contains("11 pixels (11 voxels) on the +z"),
        "{}",
        lines[0]
    );
    let doc = WorldDoc::load(&w).unwrap();
    let world = doc.world();
    let iso = world.desc.iso;
    assert!(
        world.sample([9, 4, 5]).unwrap() >= iso,
        "the image is ground"
    );
    for p in [[10, 0, 2], [16, 4, 2], [3, 0, 6], [3, 4, 16], [12, 1, 12]] {
        assert!(
            world.sample(p).unwrap() < iso,
            "padding at {p:?} is not air"
        );
    }

    let npy = dir.path().join("v.npy");
    let values: Vec<f32> = (0..27).map(|i| (i % 2) as f32).collect();
    std::fs::write(&npy, npy_f32([3, 3, 3], &values)).unwrap();
    let v = dir.path().join("v.isoterra");
    for (iso, what) in [
        ("5", "entirely empty"),
        ("-1", "entirely solid"),
        ("0", "entirely solid"),
    ] {
        let err = refused(&["import", "npy", s(&npy), "--iso", iso, "--out", s(&v)]);
        assert!(
            err.contains(what) && err.contains("[0, 1]"),
            "iso {iso}: {err}"
        );
        assert!(!v.exists());
    }
    let err = refused(&[
        "import",
        "npy",
        s(&npy),
        "--iso",
        "1.5",
        "--invert",
        "--out",
        s(&v),
    ]);
    assert!(err.contains("entirely solid"), "{err}");
    ok(&["import", "npy", s(&npy), "--iso", "0.5", "--out", s(&v)]);
    assert!(v.exists());
}
