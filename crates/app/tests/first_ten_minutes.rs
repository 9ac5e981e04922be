//! Issue 19, "the first ten minutes": what a new user meets on the command line, one test per item.
//! Each runs the built binary as a user would.

use std::path::Path;
use std::process::{Command, Output};

use terrain_core::scene::{Scene, PRESETS};
use terrain_io::worldfile::WorldDoc;

fn require_gpu() -> bool {
    std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_isoterra"))
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    let out = bin()
        .args(args)
        .current_dir(dir)
        .output()
        .expect("running isoterra");
    eprintln!(
        "$ isoterra {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn help(args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
    text(&out.stdout)
}

/// Whether a wgpu adapter opens here (lavapipe in CI); without one the wgpu checks are skipped
/// loudly, and with ISOTERRA_REQUIRE_GPU=1 that is a failure.
fn wgpu_available(dir: &Path) -> bool {
    let out = run_in(
        dir,
        &[
            "-q",
            "render",
            "--backend",
            "wgpu",
            "--chunks",
            "1x1",
            "--chunk-size",
            "8",
            "--size",
            "8x8",
            "--out",
            "probe.png",
        ],
    );
    if !out.status.success() {
        assert!(!require_gpu(), "no wgpu device: {}", text(&out.stderr));
        eprintln!("SKIPPED the wgpu part: no wgpu device");
    }
    out.status.success()
}

const XDG_MESSAGE: &str = "XDG_RUNTIME_DIR";

/// The child of the negative control below: a headless wgpu instance exactly as render-wgpu makes
/// it, without the app's setup, listing the adapters (what makes the device-select layer connect).
#[test]
fn xdg_control_child() {
    if std::env::var_os("ISOTERRA_XDG_CHILD").is_none() {
        return;
    }
    let desc = wgpu::InstanceDescriptor::new_without_display_handle();
    let instance = wgpu::Instance::new(desc);
    let n = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN)).len();
    println!("adapters {n}");
}

/// Item 1: headless commands open no window-system connection, so without XDG_RUNTIME_DIR no
/// libwayland complaint appears. The control proves the check can fail: the same wgpu instance
/// made by a process without the app's setup prints the message here (where Mesa's device-select
/// layer is installed, as on CI's lavapipe).
#[test]
fn headless_commands_print_no_window_system_errors() {
    let dir = tempfile::tempdir().unwrap();
    if !wgpu_available(dir.path()) {
        return;
    }
    let commands: [&[&str]; 3] = [
        &[
            "render",
            "--backend",
            "wgpu",
            "--chunks",
            "2x2",
            "--chunk-size",
            "16",
            "--size",
            "32x32",
            "--out",
            "x.png",
        ],
        &[
            "compare",
            "--backends",
            "cpu,wgpu",
            "--chunks",
            "2x2",
            "--chunk-size",
            "16",
            "--size",
            "32x32",
        ],
        &[
            "new",
            "--chunks",
            "2x2",
            "--chunk-size",
            "16",
            "--out",
            "w.isoterra",
        ],
    ];
    for args in commands {
        let out = bin()
            .args(args)
            .current_dir(dir.path())
            .env_remove("XDG_RUNTIME_DIR")
            .env_remove("NODEVICE_SELECT")
            .env_remove("MESA_VK_DEVICE_SELECT")
            .output()
            .unwrap();
        let err = text(&out.stderr);
        assert!(out.status.success(), "{args:?}\n{err}");
        assert!(
            !err.contains(XDG_MESSAGE),
            "{args:?} touched the window system:\n{err}"
        );
    }
    let layer = Path::new("/usr/share/vulkan/implicit_layer.d/VkLayer_MESA_device_select.json");
    if !layer.exists() {
        eprintln!("control skipped: no Mesa device-select layer here, nothing would print");
        return;
    }
    let control = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "xdg_control_child",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env("ISOTERRA_XDG_CHILD", "1")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .env_remove("MESA_VK_DEVICE_SELECT")
        .output()
        .unwrap();
    let err = text(&control.stderr);
    assert!(control.status.success(), "{err}");
    assert!(
        text(&control.stdout).contains("adapters") && err.contains(XDG_MESSAGE),
        "control: a plain headless wgpu instance should print the message here\n{err}"
    );
}

/// Item 3: `--help` lists the values of the typed flags, explains `--device` wherever it appears,
/// describes the flags that had no text, and the usage line does not make defaults look required.
#[test]
fn help_lists_values_and_explains_flags() {
    let render = help(&["render", "--help"]);
    for v in [
        "auto",
        "wgpu",
        "ocl",
        "cpu",
        "linear",
        "neubauer-2",
        "exact",
        "f32",
        "f16",
        "u16",
        "u8",
    ] {
        assert!(
            render.contains(&format!("- {v}")),
            "render --help lacks `{v}`:\n{render}"
        );
    }
    assert!(
        render.contains("Usage: isoterra render [OPTIONS] --out <OUT>"),
        "{render}"
    );
    assert!(
        render.contains("Generator seed"),
        "--seed is described:\n{render}"
    );
    assert!(
        render.contains("The PNG file to write"),
        "--out is described:\n{render}"
    );
    assert!(render.contains("[default: 768x768]"), "{render}");
    let compare = help(&["compare", "--help"]);
    assert!(
        compare.contains("Image size WxH that every backend renders"),
        "{compare}"
    );
    assert!(
        compare.contains("[default: 768x768]"),
        "one default size:\n{compare}"
    );
    let accuracy = help(&["accuracy", "--help"]);
    let described = |h: &str, flag: &str, what: &str| {
        // Compact or next-line layout: the text follows the flag within a few lines.
        let at = h
            .find(flag)
            .unwrap_or_else(|| panic!("{flag} missing:\n{h}"));
        assert!(
            h[at..].lines().take(3).any(|l| l.contains(what)),
            "{flag} lacks `{what}`:\n{h}"
        );
    };
    described(&accuracy, "--json <JSON>", "Machine-readable");
    described(&accuracy, "--plot <PLOT>", "Plot of error");
    let bench = help(&["bench", "--help"]);
    described(&bench, "--chunks <CHUNKS>", "World size in chunks");
    for cmd in ["render", "view", "compare", "bench", "accuracy", "edit"] {
        let h = help(&[cmd, "--help"]);
        assert!(
            h.contains("--device <DEVICE>") && h.contains("`PLATFORM/DEVICE`"),
            "{cmd} --help does not explain --device:\n{h}"
        );
    }
    let view = help(&["view", "--help"]);
    assert!(
        view.contains("- wgpu") && view.contains("F1 or ?"),
        "{view}"
    );
    // A wrong value is refused by clap with the list, before any work.
    let out = bin()
        .args([
            "render",
            "--backend",
            "vulkan",
            "--out",
            "/nonexistent/x.png",
        ])
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("possible values: auto, wgpu, ocl, cpu"),
        "{err}"
    );
    // The strings scripts pass keep working (`neubauer` is neubauer-2, `neubauer-7` is hidden).
    for m in ["neubauer", "neubauer-7", "exact"] {
        let out = bin()
            .args(["scene", "--method", m, "--precision", "u16"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{m}: {}", text(&out.stderr));
    }
}

/// Item 4: an error prints each distinct cause once.
#[test]
fn errors_print_one_line_per_cause() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_in(
        dir.path(),
        &[
            "render",
            "--backend",
            "cpu",
            "--world",
            "missing.isoterra",
            "--out",
            "x.png",
        ],
    );
    assert!(!out.status.success());
    let err = text(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("No such file")).collect();
    assert_eq!(lines.len(), 1, "the cause is repeated:\n{err}");
    assert!(
        lines[0].starts_with("Error: ") && lines[0].contains("missing.isoterra"),
        "{err}"
    );
    assert!(!err.contains("Caused by"), "{err}");
    // Distinct causes are all kept, one line each.
    let out = run_in(dir.path(), &["view", "--script", "missing-script.txt"]);
    let err = text(&out.stderr);
    assert!(!out.status.success());
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 2, "{err}");
    assert_eq!(lines[0], "Error: reading script missing-script.txt");
    assert!(
        lines[1].starts_with("  caused by: No such file or directory"),
        "{err}"
    );
}

/// Item 6: `isoterra scene` prints hand-editable TOML that reads back to the same scene, through
/// the library and through the command itself.
#[test]
fn scene_toml_is_commented_short_and_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    for name in PRESETS {
        let out = run_in(dir.path(), &["scene", "--scene", name]);
        assert!(out.status.success());
        let toml_text = text(&out.stdout);
        let back: Scene = toml::from_str(&toml_text).unwrap_or_else(|e| panic!("{e}\n{toml_text}"));
        assert_eq!(back, Scene::preset(name).unwrap(), "{name}");
        assert!(
            !toml_text.contains("0000001") && !toml_text.contains("9999999"),
            "{name}: long float digits\n{toml_text}"
        );
        assert!(
            toml_text.contains("\nsky_zenith = [0.22, 0.42, 0.78]\n"),
            "{toml_text}"
        );
        assert!(
            toml_text.contains("\nmethod = { kind = \"neubauer\", iterations = 2 }\n"),
            "{toml_text}"
        );
        let lines: Vec<&str> = toml_text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            if !l.is_empty() && !l.starts_with('#') && !l.starts_with('[') {
                assert!(
                    i > 0 && lines[i - 1].starts_with("# "),
                    "{name}: `{l}` has no comment"
                );
            }
        }
        // Edited by hand and given back: the same text comes out.
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, &toml_text).unwrap();
        let again = run_in(dir.path(), &["scene", "--scene", file.to_str().unwrap()]);
        assert!(again.status.success());
        let again: Scene = toml::from_str(&text(&again.stdout)).unwrap();
        assert_eq!(again, back);
    }
    // Overrides land in the file.
    let out = run_in(
        dir.path(),
        &[
            "scene", "--scene", "cave", "--seed", "7", "--method", "exact", "--chunks", "3x2",
        ],
    );
    let s: Scene = toml::from_str(&text(&out.stdout)).unwrap();
    assert_eq!(
        (s.world.seed, s.world.chunks, s.render.method),
        (7, [3, 2], terrain_core::Method::Exact)
    );
}

/// Items 2 and 10: `-q` prints nothing but errors, and without `-q` a command reports; without a
/// terminal, progress is plain lines.
#[test]
fn quiet_prints_only_errors_and_progress_is_plain_off_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let small = ["--chunks", "2x2", "--chunk-size", "16"];
    let quiet: [Vec<&str>; 3] = [
        [&["-q", "new", "--out", "q.isoterra"][..], &small].concat(),
        [
            &[
                "render",
                "-q",
                "--backend",
                "cpu",
                "--size",
                "16x16",
                "--out",
                "q.png",
            ][..],
            &small,
        ]
        .concat(),
        vec!["-q", "export-mesh", "q.isoterra", "--out", "q.obj"],
    ];
    for args in &quiet {
        let out = run_in(d, args);
        assert!(out.status.success(), "{args:?}");
        assert_eq!(text(&out.stdout), "", "{args:?} printed on stdout");
        assert_eq!(text(&out.stderr), "", "{args:?} printed on stderr");
    }
    assert!(d.join("q.png").exists() && d.join("q.obj").exists());
    // Errors still come through.
    let out = run_in(
        d,
        &[
            "-q",
            "render",
            "--backend",
            "cpu",
            "--world",
            "nope.isoterra",
            "--out",
            "n.png",
        ],
    );
    assert!(!out.status.success());
    assert!(text(&out.stderr).starts_with("Error: cannot read world file nope.isoterra"));
    // The control: the same commands without -q report, progress included (plain lines here,
    // stderr being a pipe).
    let out = run_in(d, &[&["new", "--out", "v.isoterra"][..], &small].concat());
    assert!(
        text(&out.stdout).contains("wrote v.isoterra"),
        "{}",
        text(&out.stdout)
    );
    let out = run_in(
        d,
        &[
            &[
                "render",
                "--backend",
                "cpu",
                "--size",
                "16x16",
                "--out",
                "v.png",
            ][..],
            &small,
        ]
        .concat(),
    );
    let err = text(&out.stderr);
    assert!(err.contains("wrote v.png"), "{err}");
    assert!(
        err.contains("generating 2x2 chunks of 16^3 on cpu: 0 / 4\n"),
        "{err}"
    );
    assert!(
        err.contains("generating 2x2 chunks of 16^3 on cpu: 4 / 4 in "),
        "{err}"
    );
    assert!(
        !err.contains('\r') && !err.contains("\x1b["),
        "no bar drawing off a terminal: {err:?}"
    );
    // -v adds debug lines; -q and -v together are refused.
    let out = run_in(d, &["-q", "-v", "scene"]);
    assert!(!out.status.success());
}

/// Item 7: `accuracy` and `bench` write into the ignored out/ folder unless given paths.
#[test]
fn accuracy_and_bench_write_into_out_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("docs")).unwrap();
    let out = run_in(
        d,
        &[
            "accuracy",
            "--backends",
            "cpu",
            "--size",
            "16x12",
            "--chunks",
            "1x1",
            "--chunk-size",
            "16",
            "--frames",
            "1",
        ],
    );
    assert!(out.status.success());
    for f in ["ACCURACY.md", "ACCURACY.json", "ACCURACY.png"] {
        assert!(d.join("out").join(f).exists(), "out/{f} missing");
    }
    let out = run_in(
        d,
        &[
            "bench",
            "--backends",
            "cpu",
            "--scenes",
            "overview",
            "--sizes",
            "16x16",
            "--chunks",
            "1x1",
            "--chunk-size",
            "16",
            "--frames",
            "1",
            "--warmup",
            "0",
            "--sections",
            "render",
        ],
    );
    assert!(out.status.success());
    assert!(d.join("out/bench.json").exists());
    assert_eq!(
        std::fs::read_dir(d.join("docs")).unwrap().count(),
        0,
        "docs/ was written"
    );
}

/// The example block of the README's "Getting started" (`sh` fenced, after "The same without a
/// window"): its commands and its brush file, as pasted.
fn readme_example() -> (Vec<String>, String) {
    let readme = include_str!("../../../README.md");
    let start = readme
        .find("The same without a window")
        .expect("README has the example");
    let block = &readme[start..];
    let block = &block[block.find("```sh\n").unwrap() + 6..];
    let block = &block[..block.find("```").unwrap()];
    let mut commands = Vec::new();
    let mut brush = String::new();
    let mut in_heredoc = false;
    for l in block.lines() {
        if in_heredoc {
            if l == "EOF" {
                in_heredoc = false;
            } else {
                brush.push_str(l);
                brush.push('\n');
            }
        } else if l.starts_with("cat > strokes.toml <<'EOF'") {
            in_heredoc = true;
        } else if !l.trim().is_empty() {
            commands.push(l.to_string());
        }
    }
    (commands, brush)
}

/// Items 5 and 9: the README's example works when pasted (here on a 4x4-chunk world and a small
/// picture, to keep the test short; the strokes lie inside any world of 4x4 chunks of 128^3), and
/// `edit --help` documents the same brush file.
#[test]
fn readme_getting_started_example_works() {
    let (commands, brush) = readme_example();
    assert_eq!(commands.len(), 3, "{commands:?}");
    assert!(brush.contains("[[stroke]]"), "{brush}");
    let edit_help = help(&["edit", "--help"]);
    let indented: String = brush
        .lines()
        .map(|l| {
            if l.is_empty() {
                "\n".to_string()
            } else {
                format!("    {l}\n")
            }
        })
        .collect();
    assert!(
        edit_help.contains(&indented),
        "edit --help and the README differ:\n{edit_help}"
    );
    for w in ["Kinds:", "Coordinates are world voxels", "y is up"] {
        assert!(edit_help.contains(w), "edit --help lacks `{w}`");
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("strokes.toml"), &brush).unwrap();
    let extra = |c: &str| -> Vec<String> {
        let mut a: Vec<String> = c.split_whitespace().skip(1).map(str::to_string).collect();
        match a[0].as_str() {
            "new" => a.extend(["--chunks", "4x4"].map(String::from)),
            "render" => a.extend(["--size", "96x96"].map(String::from)),
            _ => {}
        }
        a
    };
    for c in &commands {
        assert!(c.starts_with("isoterra "), "{c}");
        let args = extra(c);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = run_in(d, &args);
        assert!(out.status.success(), "`{c}` failed:\n{}", text(&out.stderr));
        if args[0] == "edit" {
            let err = text(&out.stderr);
            let changed: Vec<usize> = err
                .lines()
                .filter(|l| l.starts_with("stroke "))
                .filter_map(|l| {
                    l.split(": ")
                        .nth(1)?
                        .split_whitespace()
                        .next()?
                        .parse()
                        .ok()
                })
                .collect();
            assert_eq!(changed.len(), 2, "{err}");
            assert!(
                changed.iter().all(|&n| n > 0),
                "a stroke changed nothing: {err}"
            );
        }
    }
    let w = WorldDoc::load(&d.join("world.isoterra")).unwrap();
    assert!(w.edited().count() > 0, "the edits are in the file");
    assert!(image::open(d.join("picture.png")).is_ok());
}

/// `new` writes the recipe without generating: the file is the one saving the generated world
/// writes (same header, same world once opened), even for the default 12x12 world, at once.
#[test]
fn new_writes_the_recipe_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = std::time::Instant::now();
    let out = run_in(d, &["new", "--out", "big.isoterra"]);
    assert!(out.status.success());
    assert!(
        t.elapsed().as_secs() < 20,
        "the default world was generated: {:?}",
        t.elapsed()
    );
    let out = run_in(
        d,
        &[
            "new",
            "--out",
            "small.isoterra",
            "--chunks",
            "3x2",
            "--chunk-size",
            "16",
            "--seed",
            "5",
        ],
    );
    assert!(out.status.success());
    let mut scene = Scene::preset("overview").unwrap();
    scene.world.chunks = [3, 2];
    scene.world.chunk_size = 16;
    scene.world.seed = 5;
    WorldDoc::from_scene(&scene)
        .unwrap()
        .save(&d.join("generated.isoterra"))
        .unwrap();
    let a = WorldDoc::load(&d.join("small.isoterra")).unwrap();
    let b = WorldDoc::load(&d.join("generated.isoterra")).unwrap();
    assert_eq!(a.source(), b.source());
    assert_eq!((a.origin(), a.extent()), (b.origin(), b.extent()));
    assert_eq!(a.world().desc, b.world().desc);
    let chunks = |w: &WorldDoc| w.world().chunks().cloned().collect::<Vec<_>>();
    assert_eq!(chunks(&a), chunks(&b), "the same world once opened");
    assert_eq!(a.world().chunk_count(), 6);
}
