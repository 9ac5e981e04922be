//! The scripted viewer session of issue 5, under Xvfb with lavapipe and PoCL: start, fly, switch
//! wgpu → ocl → wgpu, dig with the brush at a pixel, take screenshots, quit.
//!
//! Checks: the process exits 0; terrain is visible (neither all sky nor all terrain); the wgpu and
//! ocl screenshots of the same view agree within the named tolerance; the dig changed pixels of the
//! next frame, and those pixels lie around the clicked pixel; a wgpu frame read back at most 4 KiB
//! (issue 11: the frame is presented from the device it was rendered on).
//!
//! Needs `xvfb-run` (package `xvfb`); without it the test is skipped with a message, unless
//! `ISOTERRA_REQUIRE_GPU=1`, where it fails.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The window (and, at render scale 1, the screenshot) size.
const W: u32 = 480;
const H: u32 = 360;
/// The pixel the script clicks.
const CLICK: (u32, u32) = (240, 230);

/// Colour tolerance between the wgpu and OpenCL screenshots of one view: the kernels are the same
/// code with FP contraction off in both, and on lavapipe/PoCL they agree bit for bit today; one
/// level of a channel is allowed for a driver that rounds a final colour conversion differently,
/// and at most 0.1 % of pixels may differ more (a different hit along a grazing ray).
const MAX_CHANNEL_DIFF: u8 = 1;
const MAX_OUTLIER_FRACTION: f64 = 0.001;

fn require_gpu() -> bool {
    std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

fn have(cmd: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {cmd}"))
        .output()
        .is_ok_and(|o| o.status.success())
}

fn load(path: &Path) -> image::RgbaImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("screenshot {} not readable: {e}", path.display()))
        .to_rgba8()
}

fn sky_like(p: &image::Rgba<u8>) -> bool {
    // The sky gradient is light blue: blue dominant and bright.
    let [r, g, b, _] = p.0;
    b > 180 && b >= g && g >= r && r > 120
}

#[test]
fn scripted_session_switches_backends_and_digs() {
    if !have("xvfb-run") {
        assert!(!require_gpu(), "xvfb-run is missing (install xvfb)");
        eprintln!("SKIPPED scripted_session_switches_backends_and_digs: no xvfb-run");
        return;
    }
    let dir: PathBuf = std::env::temp_dir().join(format!("isoterra-viewer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shot = |n: &str| dir.join(format!("{n}.png"));
    let script = format!(
        "# issue 5: fly, switch, dig, screenshot, quit\n\
         0.2 preset overview\n\
         0.4 move 4 0 0\n\
         0.6 look 2 -1\n\
         0.8 screenshot {a}\n\
         1.0 backend ocl\n\
         1.2 screenshot {b}\n\
         1.4 backend wgpu\n\
         1.6 screenshot {c}\n\
         1.8 brush remove 5 1.0\n\
         2.0 click {cx} {cy}\n\
         2.2 screenshot {d}\n\
         2.3 readback\n\
         2.35 steps\n\
         2.36 walk\n\
         2.39 walk\n\
         2.4 quit\n",
        a = shot("wgpu").display(),
        b = shot("ocl").display(),
        c = shot("wgpu-again").display(),
        d = shot("dug").display(),
        cx = CLICK.0,
        cy = CLICK.1,
    );
    let (ok, log) = run_script_with(
        &dir,
        &[
            "--backend",
            "wgpu",
            "--scene",
            "overview",
            "--chunks",
            "4x4",
            "--chunk-size",
            "32",
            "--size",
            &format!("{W}x{H}"),
        ],
        &script,
        &dir.join("viewer.toml"),
    );
    assert!(ok, "viewer failed\n{log}");
    for n in ["wgpu", "ocl", "wgpu-again", "dug"] {
        assert!(shot(n).exists(), "screenshot {n} missing\n{log}");
    }
    assert!(
        log.contains("backend ocl"),
        "no switch to ocl in the log\n{log}"
    );
    // Issue 11: a wgpu frame stays on the device; per frame at most the timestamps come back.
    let read_back: Vec<u64> = log
        .lines()
        .filter_map(|l| l.strip_prefix("viewer: read-back "))
        .filter_map(|l| l.split_whitespace().next()?.parse().ok())
        .collect();
    assert_eq!(read_back.len(), 1, "no read-back report in the log\n{log}");
    assert!(
        read_back[0] <= 4096,
        "a wgpu frame read back {} bytes (at most 4 KiB)\n{log}",
        read_back[0]
    );

    // Issue 12: steps per ray on request.
    let primary: Vec<f64> = log
        .lines()
        .filter_map(|l| l.strip_prefix("viewer: steps/ray primary "))
        .filter_map(|l| l.split_whitespace().next()?.parse().ok())
        .collect();
    assert_eq!(primary.len(), 1, "no steps report in the log\n{log}");
    assert!(
        primary[0] > 0.0 && primary[0] < 512.0,
        "steps/ray {}\n{log}",
        primary[0]
    );

    // Issue 16: walk mode on and off (the walker falls from the camera towards the ground).
    assert!(
        log.contains("viewer: walk mode on at") && log.contains("viewer: walk mode off, walker at"),
        "no walk mode in the log\n{log}"
    );

    let a = load(&shot("wgpu"));
    let b = load(&shot("ocl"));
    let c = load(&shot("wgpu-again"));
    let d = load(&shot("dug"));
    assert_eq!((a.width(), a.height()), (W, H), "screenshot size");

    // Terrain visible: a real share of both sky and terrain.
    let sky = a.pixels().filter(|p| sky_like(p)).count() as f64 / (W * H) as f64;
    assert!(
        (0.05..0.95).contains(&sky),
        "sky fraction {sky:.3}: the window does not show terrain under a sky"
    );

    // wgpu and OpenCL agree.
    let mut outliers = 0usize;
    for (p, q) in b.pixels().zip(c.pixels()) {
        let diff =
            p.0.iter()
                .zip(q.0)
                .map(|(x, y)| x.abs_diff(y))
                .max()
                .unwrap();
        if diff > MAX_CHANNEL_DIFF {
            outliers += 1;
        }
    }
    let frac = outliers as f64 / (W * H) as f64;
    assert!(
        frac <= MAX_OUTLIER_FRACTION,
        "ocl and wgpu screenshots differ in {outliers} pixels ({frac:.5}); see {}",
        dir.display()
    );
    // Switching away and back (no camera motion in between) reproduces the picture exactly.
    assert!(
        a.as_raw() == c.as_raw(),
        "wgpu screenshots before and after the ocl round trip differ; see {}",
        dir.display()
    );

    // The dig changed pixels, around the click.
    let mut changed = 0usize;
    let mut near = 0usize;
    for (x, y, p) in d.enumerate_pixels() {
        if p != c.get_pixel(x, y) {
            changed += 1;
            let dx = x as f64 - CLICK.0 as f64;
            let dy = y as f64 - CLICK.1 as f64;
            if dx * dx + dy * dy <= 80.0 * 80.0 {
                near += 1;
            }
        }
    }
    assert!(
        changed >= 30,
        "the dig changed only {changed} pixels\n{log}"
    );
    assert!(
        near as f64 >= 0.8 * changed as f64,
        "{changed} pixels changed but only {near} within 80 px of the click {CLICK:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Resident memory may grow by at most this much between the 10th and the 100th backend switch:
/// both backends are created once and cached, so a switch allocates nothing that outlives it; the
/// allowance covers allocator fragmentation and driver-side caches that settle after warm-up.
const MAX_RSS_GROWTH_KIB: u64 = 32 * 1024;

#[test]
fn hundred_backend_switches_do_not_grow_memory() {
    if !have("xvfb-run") {
        assert!(!require_gpu(), "xvfb-run is missing (install xvfb)");
        eprintln!("SKIPPED hundred_backend_switches_do_not_grow_memory: no xvfb-run");
        return;
    }
    let dir: PathBuf = std::env::temp_dir().join(format!("isoterra-switch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut script = String::from("0.1 preset overview\n");
    let mut t = 0.2;
    for i in 0..100 {
        if i == 10 {
            script += &format!("{t:.2} memory\n");
        }
        script += &format!(
            "{t:.2} backend {}\n",
            if i % 2 == 0 { "ocl" } else { "wgpu" }
        );
        t += 0.01;
    }
    script += &format!("{t:.2} memory\n{:.2} quit\n", t + 0.01);
    let (ok, log) = run_script_with(
        &dir,
        &[
            "--backend",
            "wgpu",
            "--scene",
            "overview",
            "--chunks",
            "2x2",
            "--chunk-size",
            "16",
            "--size",
            "160x120",
        ],
        &script,
        &dir.join("viewer.toml"),
    );
    assert!(ok, "viewer failed\n{log}");
    let rss: Vec<u64> = log
        .lines()
        .filter_map(|l| l.strip_prefix("viewer: rss "))
        .filter_map(|l| l.trim_end_matches(" KiB").parse().ok())
        .collect();
    assert_eq!(rss.len(), 2, "expected two memory readings\n{log}");
    let switches = log.matches("script line").count();
    assert!(switches >= 100, "only {switches} script actions ran\n{log}");
    let growth = rss[1].saturating_sub(rss[0]);
    eprintln!(
        "rss after 10 switches {} KiB, after 100 {} KiB",
        rss[0], rss[1]
    );
    assert!(
        growth <= MAX_RSS_GROWTH_KIB,
        "resident memory grew by {growth} KiB over 90 backend switches"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 19: the key help, the collapsible panel, a small window, files opened as if dropped (a
/// bad one explained, a good one opened), and remembered settings that survive a corrupt file.
#[test]
fn help_panel_drops_and_settings() {
    if !have("xvfb-run") {
        assert!(!require_gpu(), "xvfb-run is missing (install xvfb)");
        eprintln!("SKIPPED help_panel_drops_and_settings: no xvfb-run");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A world to open, made by the CLI.
    let world = d.join("small.isoterra");
    let made = Command::new(env!("CARGO_BIN_EXE_isoterra"))
        .args([
            "-q",
            "new",
            "--chunks",
            "2x2",
            "--chunk-size",
            "16",
            "--seed",
            "9",
        ])
        .arg("--out")
        .arg(&world)
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let not_png = d.join("notes.png");
    std::fs::write(&not_png, "not a picture").unwrap();
    let other = d.join("readme.txt");
    std::fs::write(&other, "hello").unwrap();
    let config = d.join("config").join("viewer.toml");
    std::fs::create_dir_all(config.parent().unwrap()).unwrap();
    std::fs::write(&config, "render_scale = [[[ corrupt").unwrap();
    let script = format!(
        "0.2 resize 320 240\n\
         0.4 help\n\
         0.6 help\n\
         0.7 panel\n\
         0.8 open {bad}\n\
         0.9 open {other}\n\
         1.0 open {missing}\n\
         1.1 open {world}\n\
         1.3 screenshot {shot}\n\
         1.4 quit\n",
        bad = not_png.display(),
        other = other.display(),
        missing = d.join("missing.isoterra").display(),
        world = world.display(),
        shot = d.join("after-open.png").display(),
    );
    let (ok, log) = run_script_with(
        d,
        &[
            "--backend",
            "wgpu",
            "--chunks",
            "2x2",
            "--chunk-size",
            "16",
            "--size",
            "480x360",
        ],
        &script,
        &config,
    );
    assert!(ok, "viewer failed\n{log}");
    assert!(
        log.contains("warning: viewer settings") && log.contains("using the defaults"),
        "the corrupt settings file is reported\n{log}"
    );
    assert!(
        log.contains("viewer: key help shown"),
        "the help overlay was drawn\n{log}"
    );
    let failed: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("viewer: open failed:"))
        .collect();
    assert_eq!(failed.len(), 3, "three files do not open\n{log}");
    assert!(failed[0].contains("notes.png"), "{}", failed[0]);
    assert!(
        failed[1].contains("readme.txt") && failed[1].contains(".isoterra, .png or .npy"),
        "{}",
        failed[1]
    );
    assert!(failed[2].contains("missing.isoterra"), "{}", failed[2]);
    assert!(
        log.contains(&format!(
            "viewer: opened {} (2x2 chunks of 16^3)",
            world.display()
        )),
        "the world opened\n{log}"
    );
    assert!(
        d.join("after-open.png").exists(),
        "a frame after the open\n{log}"
    );
    // The settings were written on exit, with the panel hidden as the script left it.
    let text = std::fs::read_to_string(&config).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(v["panel_open"].as_bool(), Some(false), "{text}");
    assert_eq!(v["render_scale"].as_float(), Some(1.0), "{text}");
}

/// Runs the viewer under Xvfb on `args` with `script`, in `dir` (its own runtime directory and
/// settings file); returns whether it exited 0 and its log.
fn run_script(dir: &Path, args: &[&str], script: &str) -> (bool, String) {
    run_script_with(dir, args, script, &dir.join("viewer.toml"))
}

/// [`run_script`] with the viewer's settings file at `config`.
fn run_script_with(dir: &Path, args: &[&str], script: &str, config: &Path) -> (bool, String) {
    let script_path = dir.join("script.txt");
    std::fs::write(&script_path, script).unwrap();
    let runtime = dir.join("xdg");
    std::fs::create_dir_all(&runtime).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&runtime, std::fs::Permissions::from_mode(0o700)).unwrap();
    }
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 640x480x24"])
        .arg(env!("CARGO_BIN_EXE_isoterra"))
        .arg("view")
        .args(args)
        .arg("--script")
        .arg(&script_path)
        .env("XDG_RUNTIME_DIR", &runtime)
        // Never the user's settings: a file of the test's own.
        .env("ISOTERRA_VIEWER_CONFIG", config)
        .output()
        .expect("running xvfb-run");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The walker positions the script printed (`viewer: walker at X Y Z (...)`), in order.
fn walker_positions(log: &str) -> Vec<[f64; 3]> {
    log.lines()
        .filter_map(|l| l.split_once("viewer: walker at ").map(|(_, r)| r))
        .map(|r| {
            let v: Vec<f64> = r
                .split_whitespace()
                .take(3)
                .map(|x| x.parse().unwrap_or_else(|e| panic!("`{r}`: {e}")))
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// The rock the test digs in: two bars of solid laid with the add brush (radius 7: solid to about
/// 5 voxels from the axis whatever the generator made there), along x at height `Y`, at z `ZA`
/// (the tunnel) and `ZB` (the control). The tunnel is dug with remove radius 3 (air to about 2.2
/// voxels from its axis) from `X0` to `X1`; the control only a pocket at `X0`.
const Y: f64 = 18.0;
const ZA: f64 = 40.0;
const ZB: f64 = 90.0;
const X0: f64 = 46.0;
const X1: f64 = 62.0;

/// Issue 16: a scripted walk through a tunnel dug with the brush. The walker enters at the mouth
/// and, holding W, comes to the far end at the height it entered; in the same rock with only a
/// pocket dug at the mouth (the control) the same walk is stopped by the wall at once.
#[test]
fn scripted_walk_through_a_dug_tunnel() {
    if !have("xvfb-run") {
        assert!(!require_gpu(), "xvfb-run is missing (install xvfb)");
        eprintln!("SKIPPED scripted_walk_through_a_dug_tunnel: no xvfb-run");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Walking speed is 6 voxels/s: the tunnel (16 voxels) takes under 3 s, the hold is 3.5 s (of
    // frame time: the next line waits for its end, however slow the frames).
    let script = format!(
        "0.1 brush add 7 1\n\
         0.1 stroke {a0} {Y} {ZA} {a1} {Y} {ZA}\n\
         0.1 stroke {a0} {Y} {ZB} {a1} {Y} {ZB}\n\
         0.1 brush remove 3 1\n\
         0.1 stroke {X0} {Y} {ZA} {X1} {Y} {ZA}\n\
         0.1 stroke {X0} {Y} {ZB} {X0} {Y} {ZB}\n\
         0.1 camera {x} {Y} {ZA} 90 0\n\
         0.1 walk\n\
         0.1 walker\n\
         0.1 hold w 3.5\n\
         0.1 walker\n\
         0.1 walk\n\
         0.1 camera {x} {Y} {ZB} 90 0\n\
         0.1 walk\n\
         0.1 walker\n\
         0.1 hold w 1.0\n\
         0.1 walker\n\
         0.1 quit\n",
        a0 = X0 - 6.0,
        a1 = X1 + 8.0,
        x = X0 + 0.5,
    );
    let (ok, log) = run_script(
        dir.path(),
        &[
            "--backend",
            "wgpu",
            "--scene",
            "overview",
            "--chunks",
            "4x4",
            "--chunk-size",
            "32",
            "--size",
            "320x240",
        ],
        &script,
    );
    assert!(ok, "the viewer failed\n{log}");
    let strokes = log.matches("viewer: brush at ").count();
    assert_eq!(strokes, 4, "four strokes applied\n{log}");
    let p = walker_positions(&log);
    assert_eq!(p.len(), 4, "four walker positions\n{log}");
    let (start, end, c_start, c_end) = (p[0], p[1], p[2], p[3]);
    eprintln!("walker: tunnel {start:?} -> {end:?}, control {c_start:?} -> {c_end:?}");
    // Walk mode started at the mouths (the walker falls from the camera: x and z stay).
    for (q, z) in [(start, ZA), (c_start, ZB)] {
        assert!(
            (q[0] - (X0 + 0.5)).abs() < 0.3 && (q[2] - z).abs() < 0.3,
            "walk mode started at {q:?}\n{log}"
        );
    }
    // Both walks end on a hole's floor (about 2.2 below its axis), not in the rock below.
    for q in [end, c_end] {
        assert!(
            (Y - 3.0..Y - 1.0).contains(&q[1]),
            "the walker stands at height {} in a hole of axis {Y}\n{log}",
            q[1]
        );
    }
    // Through the tunnel: up to the far end wall (the walker's radius short of it), and no
    // further (it did not pass through the rock); straight along x.
    let length = X1 - X0;
    let advanced = end[0] - start[0];
    assert!(
        advanced >= 0.85 * length && advanced <= length + 3.0,
        "the walker advanced {advanced:.2} voxels through a tunnel of {length}\n{log}"
    );
    assert!(
        (end[2] - ZA).abs() < 1.0,
        "off the tunnel's axis: z {}\n{log}",
        end[2]
    );
    // The control: the wall a step ahead stops the same walk (unblocked, a second of walking goes
    // about 5 voxels; the pocket leaves under 2).
    let blocked = c_end[0] - c_start[0];
    assert!(
        blocked < 3.0,
        "the walker advanced {blocked:.2} voxels into undug rock\n{log}"
    );
}

/// Issue 13: `view --stream` over a world without edges. The camera jumps far past any world
/// rectangle (thousands of voxels), the window follows and the terrain is there; a crater dug
/// there survives a switch to OpenCL (the stream moves with its store) and, kept in the `--world`
/// file, a restart: the second session at the same place shows the same picture, the first
/// session's post-edit frame, and says its store holds the edited chunks. A control: the same
/// place without the file shows no crater (the picture differs around the click).
#[test]
fn streamed_flight_keeps_its_edits() {
    if !have("xvfb-run") {
        assert!(!require_gpu(), "xvfb-run is missing (install xvfb)");
        eprintln!("SKIPPED streamed_flight_keeps_its_edits: no xvfb-run");
        return;
    }
    let dir = std::env::temp_dir().join(format!("isoterra-stream-view-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let shot = |n: &str| dir.join(format!("{n}.png"));
    let file = dir.join("flight.isoterra");
    let base = [
        "--backend",
        "wgpu",
        "--stream",
        "--stream-radius",
        "3",
        "--stream-budget",
        "64",
        "--size",
        "320x240",
    ];
    // The first session and the control make the world from flags; the restart takes the file's.
    let mut args: Vec<&str> = base.to_vec();
    args.extend(["--chunks", "4x4", "--chunk-size", "32"]);
    let far = "camera 9000 40 -7000 45 -15";
    let first = format!(
        "0.3 screenshot {start}\n\
         0.4 {far}\n\
         1.5 screenshot {far_shot}\n\
         1.6 brush remove 10 1.0\n\
         1.7 click 150 215\n\
         2.0 screenshot {dug}\n\
         2.1 backend ocl\n\
         2.8 screenshot {dug_ocl}\n\
         2.9 save {file}\n\
         3.0 quit\n",
        start = shot("start").display(),
        far_shot = shot("far").display(),
        dug = shot("dug").display(),
        dug_ocl = shot("dug-ocl").display(),
        file = file.display(),
    );
    let (ok, log) = run_script(&dir, &args, &first);
    assert!(ok, "first session failed\n{log}");
    assert!(
        log.contains("wgpu streams a window of radius 3") && log.contains("ocl streams a window"),
        "{log}"
    );
    assert!(log.contains("on the streamed world"), "no stroke\n{log}");
    for n in ["start", "far", "dug", "dug-ocl"] {
        let img = load(&shot(n));
        let sky = img.pixels().filter(|p| sky_like(p)).count();
        let total = img.pixels().count();
        assert!(
            sky < total * 9 / 10,
            "{n}: {sky} of {total} pixels are sky: no terrain where the camera went\n{log}"
        );
    }
    let diff = |a: &str, b: &str| {
        let (x, y) = (load(&shot(a)), load(&shot(b)));
        x.pixels()
            .zip(y.pixels())
            .filter(|(p, q)| p.0.iter().zip(q.0).any(|(u, v)| u.abs_diff(v) > 2))
            .count()
    };
    assert!(
        diff("far", "dug") > 200,
        "the crater changed too little\n{log}"
    );
    let d = diff("dug", "dug-ocl");
    assert!(
        d < 100,
        "the edit did not move to OpenCL ({d} pixels differ)\n{log}"
    );
    assert!(file.exists(), "no world file\n{log}");

    // Restart over the file: the crater is there.
    let again = format!(
        "0.3 {far}\n1.5 screenshot {s}\n1.6 quit\n",
        s = shot("again").display()
    );
    let mut with_file: Vec<&str> = base.to_vec();
    let fs = file.display().to_string();
    with_file.extend(["--world", &fs]);
    let (ok, log2) = run_script(&dir, &with_file, &again);
    assert!(ok, "second session failed\n{log2}");
    let stored: Vec<usize> = log2
        .lines()
        .filter_map(|l| l.split(" slots, ").nth(1))
        .filter_map(|l| l.split_whitespace().next()?.parse().ok())
        .collect();
    assert!(
        stored.first().is_some_and(|&n| n >= 1),
        "no stored chunks\n{log2}"
    );
    assert!(
        diff("dug", "again") < 100,
        "the restart lost the crater\n{log2}"
    );
    // Control: without the file the same place is undug.
    let control = format!(
        "0.3 {far}\n1.5 screenshot {s}\n1.6 quit\n",
        s = shot("control").display()
    );
    let (ok, log3) = run_script(&dir, &args, &control);
    assert!(ok, "control session failed\n{log3}");
    assert!(
        diff("dug", "control") > 200,
        "the control shows the crater too\n{log3}"
    );
    assert!(
        diff("far", "control") < 100,
        "the control differs from the undug view\n{log3}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
