//! The world-file command line, run as the built binary: the kill -9 test of atomic saves, the
//! thesis scenario across processes, import → edit → export, and bad input (clear error, non-zero
//! exit, file untouched).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use tempfile::tempdir;
use terrain_core::edit::{apply_stroke, BrushKind, Stroke};
use terrain_core::world::Chunk;
use terrain_io::worldfile::{WorldDoc, WorldFileError};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_isoterra"))
}

fn run(args: &[&str]) -> Output {
    let out = bin().args(args).output().expect("running isoterra");
    eprintln!(
        "$ isoterra {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(out.status.success(), "isoterra {} failed", args.join(" "));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs a command that must fail: non-zero exit, and the error's text.
fn fails(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        !out.status.success(),
        "isoterra {} succeeded",
        args.join(" ")
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn chunks(d: &WorldDoc) -> Vec<Chunk> {
    d.world().chunks().cloned().collect()
}

fn temporaries(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().contains(".tmp-"))
        .collect()
}

/// `kill -9` of a process in the middle of saving leaves the old world or the new one, never a
/// broken file: each trial kills the saving child at a different moment, the file must load, and
/// it must hold exactly the strokes of the last announced save or of the one after it.
#[test]
fn kill_during_save_leaves_the_old_or_the_new_world() {
    let dir = tempdir().unwrap();
    let w = dir.path().join("k.isoterra");
    ok(&[
        "new",
        "--out",
        s(&w),
        "--scene",
        "overview",
        "--chunks",
        "3x3",
        "--chunk-size",
        "32",
    ]);
    let base = WorldDoc::load(&w).unwrap();
    // Every stroke applied to the file so far, in order, and the replayed state after them.
    let mut strokes: Vec<Stroke> = Vec::new();
    let mut state = base.world().clone();
    let (mut mid_save, mut new_world) = (0, 0);
    let trials = 16;
    for trial in 0..trials {
        let mut child = bin()
            .args(["save-loop", s(&w), "--iterations", "100000"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let first = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("child says ready");
        assert_eq!(first, "ready");
        let pid = child.id();
        let mine = |d: &Path| {
            temporaries(d)
                .iter()
                .any(|p| p.to_string_lossy().contains(&format!(".tmp-{pid}-")))
        };
        let delay = if trial % 2 == 0 {
            // Pseudo-random delay, 0 to 150 ms: kills land all over the save cycle.
            let ms = (trial as u64 * 7919 + 13) % 151;
            std::thread::sleep(Duration::from_millis(ms));
            format!("{ms} ms")
        } else {
            // Wait for this child's temporary to appear (a save is writing), then kill it a
            // pseudo-random 0 to 1.5 ms later: the kill lands inside the write, fsync or rename.
            let t = Instant::now();
            while !mine(dir.path()) {
                assert!(t.elapsed() < Duration::from_secs(20), "no save started");
                std::thread::sleep(Duration::from_micros(100));
            }
            let us = (trial as u64 * 3331 + 7) % 1500;
            std::thread::sleep(Duration::from_micros(us));
            format!("{us} µs into a save")
        };
        child.kill().unwrap(); // SIGKILL on Unix
        child.wait().unwrap();
        if mine(dir.path()) {
            mid_save += 1;
        }
        reader.join().unwrap();
        let lines: Vec<String> = rx.try_iter().collect();
        let mut announced: Vec<Stroke> = Vec::new();
        let mut saved = 0;
        for l in &lines {
            if let Some(rest) = l.strip_prefix("stroke ") {
                // `stroke I KIND CX CY CZ R`, the numbers as hexadecimal bits (exact).
                let f: Vec<&str> = rest.split(' ').collect();
                let kind = match f[1] {
                    "add" => BrushKind::Add,
                    _ => BrushKind::Remove,
                };
                let x = |i: usize| f64::from_bits(u64::from_str_radix(f[i], 16).unwrap());
                let r = f32::from_bits(u32::from_str_radix(f[5], 16).unwrap());
                announced.push(Stroke::sphere(kind, [x(2), x(3), x(4)], r));
            } else if l.starts_with("saved ") {
                saved += 1;
            }
        }
        let doc = WorldDoc::load(&w)
            .unwrap_or_else(|e| panic!("trial {trial} (killed after {delay}): {e}"));
        let got: Vec<Chunk> = chunks(&doc);
        // Replay the confirmed strokes; the file holds them, or them and the next one.
        for st in &announced[..saved] {
            apply_stroke(&mut state, st).unwrap();
        }
        strokes.extend(announced[..saved].iter().cloned());
        let confirmed: Vec<Chunk> = state.chunks().cloned().collect();
        if got != confirmed {
            let next = announced.get(saved).unwrap_or_else(|| {
                panic!("trial {trial}: the file is neither the old nor the new world")
            });
            apply_stroke(&mut state, next).unwrap();
            strokes.push(next.clone());
            let after: Vec<Chunk> = state.chunks().cloned().collect();
            assert!(
                got == after,
                "trial {trial}: the file is neither the old nor the new world"
            );
            new_world += 1;
        }
        eprintln!(
            "trial {trial}: killed after {delay}, {saved} saves confirmed, temporaries {}",
            temporaries(dir.path()).len()
        );
    }
    assert!(
        strokes.len() >= 3,
        "the children saved: {} strokes",
        strokes.len()
    );
    assert!(
        mid_save >= 2,
        "kills inside a save (leaving the child's temporary): {mid_save} of {trials}"
    );
    eprintln!(
        "{trials} kills: {mid_save} inside a save, {new_world} after the rename but before the \
         announcement, {} strokes in the file",
        strokes.len()
    );
    // A finishing save removes the dead processes' temporaries.
    ok(&["save-loop", s(&w), "--iterations", "1"]);
    assert!(
        temporaries(dir.path()).is_empty(),
        "stale temporaries removed"
    );
}

/// The thesis scenario across processes: dig a tunnel at water level with `isoterra edit`, then
/// start again (a new process loads the file): the tunnel is there, and renders.
#[test]
fn tunnel_dug_by_the_cli_is_there_after_restart() {
    let dir = tempdir().unwrap();
    let w = dir.path().join("t.isoterra");
    ok(&[
        "new",
        "--out",
        s(&w),
        "--scene",
        "water",
        "--chunks",
        "2x2",
        "--chunk-size",
        "32",
    ]);
    let before = WorldDoc::load(&w).unwrap();
    // Water level of the water preset: 0.3 of the height.
    let y = (0.3f64 * 32.0).round();
    let axis: Vec<[i32; 3]> = (4..=60).map(|x| [x, y as i32, 30]).collect();
    let solid = axis
        .iter()
        .filter(|p| before.world().sample(**p).unwrap() >= 0.5)
        .count();
    assert!(
        solid * 3 > axis.len(),
        "the tunnel goes through ground ({solid} solid)"
    );
    let brush = dir.path().join("tunnel.toml");
    std::fs::write(
        &brush,
        format!(
            "[[stroke]]\nkind = \"remove\"\ncenter = [4.0, {y:.1}, 30.0]\nto = [60.0, {y:.1}, 30.0]\nradius = 3.0\n"
        ),
    )
    .unwrap();
    let out = ok(&["edit", s(&w), "--brush", s(&brush)]);
    assert!(out.contains("bytes"), "the size is reported: {out}");
    let after = WorldDoc::load(&w).unwrap();
    for p in &axis {
        assert!(
            after.world().sample(*p).unwrap() < 0.5,
            "tunnel open at {p:?}"
        );
    }
    assert!(after.edited().count() >= 2 && after.edited().count() <= 4);
    let png = dir.path().join("t.png");
    ok(&[
        "render",
        "--world",
        s(&w),
        "--backend",
        "cpu",
        "--scene",
        "cave",
        "--size",
        "48x32",
        "--out",
        s(&png),
    ]);
    assert!(png.exists());
}

#[test]
fn import_edit_export_pipeline() {
    let dir = tempdir().unwrap();
    let png = dir.path().join("h.png");
    image::GrayImage::from_fn(40, 40, |x, y| image::Luma([((x * 5 + y * 2) % 256) as u8]))
        .save(&png)
        .unwrap();
    let w = dir.path().join("h.isoterra");
    let out = ok(&[
        "import",
        "heightmap",
        s(&png),
        "--out",
        s(&w),
        "--height-scale",
        "20",
        "--horizontal-scale",
        "0.8",
    ]);
    assert!(out.contains("bytes"), "{out}");
    let doc = WorldDoc::load(&w).unwrap();
    assert_eq!(doc.world().chunk_size(), 24);
    assert_eq!(doc.extent(), [2, 2]);

    // A 10³ cube of ones in zeros, iso 0.5.
    let npy = dir.path().join("v.npy");
    let mut h = "{'descr': '|u1', 'fortran_order': False, 'shape': (12, 12, 12), }".to_string();
    while !(h.len() + 11).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
    bytes.extend_from_slice(h.as_bytes());
    for i in 0..12 {
        for j in 0..12 {
            for k in 0..12 {
                let inside = [i, j, k].iter().all(|&c| (1..11).contains(&c));
                bytes.push(inside as u8);
            }
        }
    }
    std::fs::write(&npy, &bytes).unwrap();
    let v = dir.path().join("v.isoterra");
    ok(&["import", "npy", s(&npy), "--iso", "0.5", "--out", s(&v)]);
    let brush = dir.path().join("b.toml");
    std::fs::write(
        &brush,
        "[[stroke]]\nkind = \"remove\"\ncenter = [7.0, 7.0, 7.0]\nradius = 2.5\nfalloff = 0.0\n",
    )
    .unwrap();
    ok(&["edit", s(&v), "--brush", s(&brush)]);
    assert!(
        WorldDoc::load(&v)
            .unwrap()
            .world()
            .sample([7, 7, 7])
            .unwrap()
            < 0.5
    );
    let glb = dir.path().join("v.glb");
    let out = ok(&["export-mesh", s(&v), "--out", s(&glb)]);
    assert!(out.contains("triangles"), "{out}");
    assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
    let obj = dir.path().join("h.obj");
    ok(&["export-mesh", s(&w), "--out", s(&obj), "--scale", "0.5"]);
    assert!(std::fs::read_to_string(&obj).unwrap().contains("\nf "));
}

#[test]
fn bad_input_fails_clearly_and_touches_nothing() {
    let dir = tempdir().unwrap();
    let w = dir.path().join("w.isoterra");
    ok(&[
        "new",
        "--out",
        s(&w),
        "--chunks",
        "2x2",
        "--chunk-size",
        "16",
    ]);
    let brush = dir.path().join("b.toml");
    std::fs::write(
        &brush,
        "[[stroke]]\nkind = \"remove\"\ncenter = [8.0, 8.0, 8.0]\nradius = 3.0\n",
    )
    .unwrap();
    ok(&["edit", s(&w), "--brush", s(&brush)]);
    let good = std::fs::read(&w).unwrap();

    // Truncated.
    let t = dir.path().join("trunc.isoterra");
    std::fs::write(&t, &good[..good.len() / 2]).unwrap();
    let err = fails(&["edit", s(&t), "--brush", s(&brush)]);
    assert!(
        err.contains("truncated") && err.contains("trunc.isoterra"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&t).unwrap(),
        &good[..good.len() / 2],
        "edit never wrote it"
    );

    // Corrupted: the first byte flip (from the end, where the chunk blobs are) that the loader
    // reports as corruption.
    let c = dir.path().join("corrupt.isoterra");
    let bad = (1..good.len() / 97)
        .map(|k| {
            let mut b = good.clone();
            b[good.len() - 97 * k] ^= 0xFF;
            b
        })
        .find(|b| {
            std::fs::write(&c, b).unwrap();
            matches!(WorldDoc::load(&c), Err(WorldFileError::Corrupt { .. }))
        })
        .expect("some flip is detected as corruption");
    let err = fails(&["export-mesh", s(&c), "--out", s(&dir.path().join("x.glb"))]);
    assert!(
        err.contains("corrupt") && err.contains("corrupt.isoterra"),
        "{err}"
    );
    assert!(!dir.path().join("x.glb").exists());
    let err = fails(&["edit", s(&c), "--brush", s(&brush)]);
    assert!(err.contains("corrupt"), "{err}");
    assert_eq!(std::fs::read(&c).unwrap(), bad);

    // Not a world.
    let txt = dir.path().join("notes.txt");
    std::fs::write(&txt, "hello ".repeat(50)).unwrap();
    let err = fails(&[
        "render",
        "--world",
        s(&txt),
        "--size",
        "8x8",
        "--out",
        s(&dir.path().join("r.png")),
    ]);
    assert!(err.contains("not an isoterra world file"), "{err}");

    // A bad brush file: named, and the world untouched.
    let bb = dir.path().join("bad.toml");
    std::fs::write(
        &bb,
        "[[stroke]]\nkind = \"dig\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0\n",
    )
    .unwrap();
    let err = fails(&["edit", s(&w), "--brush", s(&bb)]);
    assert!(err.contains("bad.toml"), "{err}");
    assert_eq!(std::fs::read(&w).unwrap(), good);

    // NaN in a volume: named, nothing written.
    let npy = dir.path().join("nan.npy");
    let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }          \n";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
    bytes.extend_from_slice(h.as_bytes());
    for v in [0.0f32, f32::NAN, 1.0, 0.5] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(&npy, &bytes).unwrap();
    let out = dir.path().join("nan.isoterra");
    let err = fails(&["import", "npy", s(&npy), "--iso", "0.5", "--out", s(&out)]);
    assert!(err.contains("NaN") && err.contains("nan.npy"), "{err}");
    assert!(!out.exists());
    let err = fails(&["import", "heightmap", s(&txt), "--out", s(&out)]);
    assert!(err.contains("not a PNG"), "{err}");
    assert!(!out.exists());
}

#[test]
fn wrong_versions_are_named_on_the_command_line() {
    let dir = tempdir().unwrap();
    let w = dir.path().join("v.isoterra");
    ok(&[
        "new",
        "--out",
        s(&w),
        "--chunks",
        "1x1",
        "--chunk-size",
        "16",
    ]);
    // Bump the format version in SQLite's header (user_version, offset 60) by hand.
    let mut b = std::fs::read(&w).unwrap();
    b[60..64].copy_from_slice(&7u32.to_be_bytes());
    std::fs::write(&w, &b).unwrap();
    let t = Instant::now();
    let err = fails(&["export-mesh", s(&w), "--out", s(&dir.path().join("m.glb"))]);
    assert!(err.contains("format version 7"), "{err}");
    assert!(t.elapsed() < Duration::from_secs(30));
    assert_eq!(std::fs::read(&w).unwrap(), b);
}

/// Issue 6's "done when": an imported heightmap renders in all three backends, and they agree
/// (wgpu and OpenCL are tested against the CPU reference elsewhere; here the whole CLI path:
/// import → world file → `render --world`). GPU backends are skipped without a device unless
/// `ISOTERRA_REQUIRE_GPU=1`.
#[test]
fn imported_heightmap_renders_in_every_backend() {
    let dir = tempdir().unwrap();
    let png = dir.path().join("island.png");
    // A 16-bit island: a smooth bump, so the picture has terrain under sky.
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(64, 64, |x, y| {
        let (dx, dy) = (x as f64 - 32.0, y as f64 - 32.0);
        let h = (-(dx * dx + dy * dy) / 300.0).exp();
        image::Luma([(h * 60000.0) as u16])
    })
    .save(&png)
    .unwrap();
    let w = dir.path().join("island.isoterra");
    ok(&[
        "import",
        "heightmap",
        s(&png),
        "--out",
        s(&w),
        "--height-scale",
        "24",
    ]);
    let require = std::env::var("ISOTERRA_REQUIRE_GPU").is_ok_and(|v| v == "1");
    let mut images = Vec::new();
    for backend in ["cpu", "wgpu", "ocl"] {
        let out = dir.path().join(format!("{backend}.png"));
        let r = run(&[
            "render",
            "--backend",
            backend,
            "--world",
            s(&w),
            "--scene",
            "overview",
            "--size",
            "64x48",
            "--out",
            s(&out),
        ]);
        if !r.status.success() {
            let err = String::from_utf8_lossy(&r.stderr);
            assert!(backend == "cpu" || !require, "{backend}: {err}");
            assert_ne!(backend, "cpu", "cpu render failed: {err}");
            eprintln!("SKIPPED {backend}: {err}");
            continue;
        }
        images.push((backend, image::open(&out).unwrap().to_rgba8()));
    }
    let (_, cpu) = &images[0];
    let sky = cpu
        .pixels()
        .filter(|p| p.0[2] > 180 && p.0[2] >= p.0[0])
        .count();
    let n = (cpu.width() * cpu.height()) as usize;
    assert!(
        sky > n / 20 && sky < n * 19 / 20,
        "no terrain under sky: {sky} of {n} sky-like"
    );
    for (b, img) in &images[1..] {
        // Same kernels, contraction off: bit-identical on lavapipe/PoCL; one level allowed.
        let worst = cpu
            .as_raw()
            .iter()
            .zip(img.as_raw())
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(worst <= 1, "{b} differs from cpu by {worst} levels");
    }
}

// ---- File safety (README "File safety"). ----

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A brush file that digs a small hole (no falloff) at `p`.
fn hole(dir: &Path, name: &str, p: [i32; 3]) -> PathBuf {
    let b = dir.join(name);
    std::fs::write(
        &b,
        format!(
            "[[stroke]]\nkind = \"remove\"\ncenter = [{:.1}, {:.1}, {:.1}]\nradius = 1.5\nfalloff = 0.0\n",
            p[0], p[1], p[2]
        ),
    )
    .unwrap();
    b
}

/// Defect 4 across processes: two `isoterra edit`s of one world started at the same moment
/// both exited 0 and one edit was lost. Now the later one waits for the earlier one's lock: in
/// every round both succeed and both holes are in the file.
#[test]
fn concurrent_edits_are_serialised_and_none_is_lost() {
    let dir = tempdir().unwrap();
    let w = dir.path().join("c.isoterra");
    ok(&[
        "new",
        "--out",
        s(&w),
        "--chunks",
        "2x2",
        "--chunk-size",
        "16",
    ]);
    let base = WorldDoc::load(&w).unwrap();
    let (lo, _) = base.world().chunk_bounds().unwrap();
    let (x0, z0) = (lo.x * 16, lo.z * 16);
    let pts: Vec<[i32; 3]> = (0..8)
        .flat_map(|i| (0..8).map(move |k| [x0 + 2 + 4 * i, 3, z0 + 2 + 4 * k]))
        .filter(|p| base.world().sample(*p).unwrap() >= 0.5)
        .take(8)
        .collect();
    assert_eq!(pts.len(), 8, "enough solid points");
    for round in 0..4 {
        let brushes: Vec<PathBuf> = (0..2)
            .map(|j| hole(dir.path(), &format!("b{round}{j}.toml"), pts[round * 2 + j]))
            .collect();
        let children: Vec<_> = brushes
            .iter()
            .map(|b| {
                bin()
                    .args(["edit", s(&w), "--brush", s(b), "--backend", "cpu"])
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        for c in children {
            let o = c.wait_with_output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            eprintln!("round {round}: {err}");
            assert!(o.status.success(), "round {round}: {err}");
        }
        let d = WorldDoc::load(&w).unwrap();
        for p in &pts[..round * 2 + 2] {
            assert!(
                d.world().sample(*p).unwrap() < 0.5,
                "round {round}: the hole at {p:?} was lost"
            );
        }
    }
    assert!(
        !names(dir.path())
            .iter()
            .any(|n| n.ends_with(".lock") || n.contains(".tmp-")),
        "no lock file or temporary left: {:?}",
        names(dir.path())
    );
}

/// Defects 1, 2, 3 and 5 through the command line: `new` and `edit` write a symlink's target
/// and keep the link and the target's mode; a directory or a FIFO as the output is refused and
/// left alone; a render of a WAL-mode world leaves no `-wal`/`-shm` behind.
#[cfg(unix)]
#[test]
fn cli_saves_follow_links_keep_modes_and_refuse_special_files() {
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};
    let dir = tempdir().unwrap();
    let real = dir.path().join("real.isoterra");
    let link = dir.path().join("link.isoterra");
    std::os::unix::fs::symlink("real.isoterra", &link).unwrap();
    ok(&[
        "new",
        "--out",
        s(&link),
        "--chunks",
        "1x1",
        "--chunk-size",
        "16",
    ]);
    let is_link = |p: &Path| {
        std::fs::symlink_metadata(p)
            .unwrap()
            .file_type()
            .is_symlink()
    };
    assert!(is_link(&link), "the link stays a link");
    assert!(std::fs::symlink_metadata(&real).unwrap().is_file());
    let base = WorldDoc::load(&real).unwrap();
    let (lo, _) = base.world().chunk_bounds().unwrap();
    let p = (0..16)
        .map(|i| [lo.x * 16 + i, 2, lo.z * 16 + 8])
        .find(|p| base.world().sample(*p).unwrap() >= 0.5)
        .expect("a solid point");
    std::fs::set_permissions(&real, std::fs::Permissions::from_mode(0o600)).unwrap();
    let brush = hole(dir.path(), "b.toml", p);
    ok(&["edit", s(&link), "--brush", s(&brush), "--backend", "cpu"]);
    assert!(is_link(&link));
    let mode = std::fs::metadata(&real).unwrap().permissions().mode() & 0o7777;
    assert_eq!(mode, 0o600, "a private world stays private");
    assert!(WorldDoc::load(&real).unwrap().world().sample(p).unwrap() < 0.5);

    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    let err = fails(&[
        "new",
        "--out",
        s(&sub),
        "--chunks",
        "1x1",
        "--chunk-size",
        "16",
    ]);
    // (The command line may refuse a directory before the save does; either way it is named.)
    assert!(
        err.contains("is a directory") && err.contains(s(&sub)),
        "{err}"
    );
    assert!(std::fs::read_dir(&sub).unwrap().next().is_none());
    let fifo = dir.path().join("fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let good = std::fs::read(&real).unwrap();
    let err = fails(&[
        "edit",
        s(&real),
        "--brush",
        s(&brush),
        "--backend",
        "cpu",
        "--out",
        s(&fifo),
    ]);
    assert!(
        err.contains("a FIFO") && err.contains("not a regular file") && err.contains(s(&fifo)),
        "{err}"
    );
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    assert_eq!(std::fs::read(&real).unwrap(), good);

    // WAL mode is bytes 18 and 19 of SQLite's header set to 2 (what `PRAGMA journal_mode = WAL`
    // writes; with no -wal file the database is fully checkpointed).
    let mut b = good.clone();
    b[18] = 2;
    b[19] = 2;
    std::fs::write(&real, &b).unwrap();
    let before = names(dir.path());
    ok(&[
        "render",
        "--world",
        s(&link),
        "--backend",
        "cpu",
        "--size",
        "16x16",
        "--out",
        s(&dir.path().join("r.png")),
    ]);
    let mut want = before.clone();
    want.push("r.png".into());
    want.sort();
    assert_eq!(names(dir.path()), want, "no -wal or -shm left by a render");
}
