//! Brush strokes (edit.rs + reference/brush.rs): what each kind does, shared borders, incremental
//! occupancy against a full recomputation, undo/redo bit-exactness and the history's memory bound.

use proptest::prelude::*;
use terrain_core::edit::{
    apply_stroke, BrushFile, BrushFileError, BrushKind, History, Stroke, StrokeError,
};
use terrain_core::generator::GeneratorParams;
use terrain_core::occupancy::Occupancy;
use terrain_core::scene::surface_height;
use terrain_core::world::{load_sample, quantize, Chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::Precision;

const N: u32 = 16;

fn desc(p: Precision) -> WorldDesc {
    WorldDesc {
        chunk_size: N,
        precision: p,
        iso: 0.5,
    }
}

fn generated(p: Precision) -> World {
    World::generate(
        desc(p),
        &GeneratorParams::for_height(N),
        7,
        ChunkCoord { x: 0, z: 0 },
        2,
        2,
    )
    .unwrap()
}

/// 2×2 chunks, every one uniform solid: strokes must re-expand them (and undo re-elide them).
fn uniform_solid(p: Precision) -> World {
    let mut w = World::new(desc(p)).unwrap();
    for x in 0..2 {
        for z in 0..2 {
            w.insert_chunk(Chunk {
                coord: ChunkCoord { x, z },
                data: ChunkData::Uniform { value: 1.0 },
            });
        }
    }
    w
}

fn local(w: &World, c: ChunkCoord, l: [usize; 3]) -> f32 {
    let s = N as usize + 1;
    match &w.chunk(c).unwrap().data {
        ChunkData::Uniform { value } => *value,
        ChunkData::Dense { samples, .. } => {
            load_sample(w.desc.precision, samples, l[0] + s * (l[1] + s * l[2]))
        }
    }
}

/// Every shared sample of the 2×2 world is bit-equal in every chunk that holds it.
fn assert_shared_samples_equal(w: &World) {
    let n = N as usize;
    let c = |x, z| ChunkCoord { x, z };
    for y in 0..=n {
        for t in 0..=n {
            for row in 0..2 {
                // x faces: chunk (0,row) local x = n against chunk (1,row) local x = 0.
                let a = local(w, c(0, row), [n, y, t]);
                let b = local(w, c(1, row), [0, y, t]);
                assert_eq!(a.to_bits(), b.to_bits(), "x face row {row} at y {y} z {t}");
                // z faces.
                let a = local(w, c(row, 0), [t, y, n]);
                let b = local(w, c(row, 1), [t, y, 0]);
                assert_eq!(a.to_bits(), b.to_bits(), "z face col {row} at x {t} y {y}");
            }
        }
        // The column shared by all four chunks.
        let v = local(w, c(0, 0), [n, y, n]).to_bits();
        for (ch, l) in [
            (c(1, 0), [0, y, n]),
            (c(0, 1), [n, y, 0]),
            (c(1, 1), [0, y, 0]),
        ] {
            assert_eq!(local(w, ch, l).to_bits(), v, "corner column at y {y}");
        }
    }
}

/// Occupancy bits, layer counts and tight boxes equal a recomputation from scratch.
fn assert_occupancy_fresh(w: &World) {
    for c in w.chunks() {
        if let ChunkData::Dense { samples, occupancy } = &c.data {
            let full = Occupancy::compute(w.desc.precision, samples, N, w.desc.iso);
            assert_eq!(occupancy, &full, "chunk {:?}", c.coord);
        }
    }
}

fn all_samples(w: &World) -> Vec<u32> {
    let n = N as i32;
    let mut v = Vec::new();
    for z in 0..=2 * n {
        for y in 0..=n {
            for x in 0..=2 * n {
                v.push(w.sample([x, y, z]).unwrap().to_bits());
            }
        }
    }
    v
}

fn chunk_data(w: &World) -> Vec<Chunk> {
    w.chunks().cloned().collect()
}

#[test]
fn remove_only_removes_and_reaches_air_at_the_centre() {
    for p in Precision::ALL {
        let mut w = uniform_solid(p);
        let before = w.clone();
        let mut s = Stroke::sphere(BrushKind::Remove, [16.0, 8.0, 16.0], 5.0);
        s.falloff = 0.4;
        let e = apply_stroke(&mut w, &s).unwrap();
        // The sphere around the shared corner column touches all four chunks.
        assert_eq!(e.touched.len(), 4, "{p:?}");
        assert!(e.undo.is_some());
        assert_eq!(w.sample([16, 8, 16]), Some(0.0), "{p:?}: centre dug to air");
        assert!(w.sample([16, 8, 16]).unwrap() < w.desc.iso);
        let mut changed = 0;
        for z in 0..=32 {
            for y in 0..=16 {
                for x in 0..=32 {
                    let (a, b) = (
                        before.sample([x, y, z]).unwrap(),
                        w.sample([x, y, z]).unwrap(),
                    );
                    assert!(b <= a, "{p:?}: remove added material at {x} {y} {z}");
                    let d2 = (x - 16).pow(2) + (y - 8).pow(2) + (z - 16).pow(2);
                    if d2 >= 25 {
                        assert_eq!(
                            a.to_bits(),
                            b.to_bits(),
                            "{p:?}: changed outside the radius"
                        );
                    }
                    changed += (a != b) as u32;
                }
            }
        }
        assert!(changed > 300, "{p:?}: only {changed} samples changed");
        assert_shared_samples_equal(&w);
        assert_occupancy_fresh(&w);
    }
}

#[test]
fn add_only_adds_and_builds_a_hill() {
    let mut w = generated(Precision::F32);
    let before = w.clone();
    let top = surface_height(&w, 10, 10).unwrap();
    let cy = (top + 2).min(12);
    assert!(cy + 2 > top, "ground at {top} is too high for this test");
    let mut s = Stroke::sphere(BrushKind::Add, [10.0, cy as f64, 10.0], 3.0);
    s.falloff = 0.0;
    apply_stroke(&mut w, &s).unwrap();
    assert!(
        surface_height(&w, 10, 10).unwrap() >= cy + 2,
        "material added above the ground"
    );
    for (a, b) in all_samples(&before).iter().zip(all_samples(&w)) {
        assert!(f32::from_bits(b) >= f32::from_bits(*a));
    }
    assert_occupancy_fresh(&w);
}

#[test]
fn zero_strength_changes_nothing() {
    let mut w = generated(Precision::F16);
    let before = chunk_data(&w);
    let mut s = Stroke::sphere(BrushKind::Smooth, [16.0, 8.0, 16.0], 6.0);
    s.strength = 0.0;
    let e = apply_stroke(&mut w, &s).unwrap();
    assert!(e.touched.is_empty() && e.undo.is_none());
    assert_eq!(chunk_data(&w), before);
}

#[test]
fn smooth_reduces_roughness() {
    // A rough field: solid below y = 8 plus a checkerboard of ±0.3 in the band 6..=10.
    let mut w = uniform_solid(Precision::F32);
    w.modify_box([0, 0, 0], [32, 16, 32], |p, _| {
        let base = if p[1] < 8 { 0.8 } else { 0.2 };
        let chk = if (p[0] + p[1] + p[2]) % 2 == 0 {
            0.3
        } else {
            -0.3
        };
        if (6..=10).contains(&p[1]) {
            base + chk
        } else {
            base
        }
    });
    let rough = |w: &World| {
        let mut s = 0.0f64;
        for z in 12..=20 {
            for y in 6..=10 {
                for x in 12..=20 {
                    let a = w.sample([x, y, z]).unwrap();
                    let b = w.sample([x + 1, y, z]).unwrap();
                    s += ((a - b) as f64).powi(2);
                }
            }
        }
        s
    };
    let r0 = rough(&w);
    let mut s = Stroke::sphere(BrushKind::Smooth, [16.0, 8.0, 16.0], 7.0);
    s.falloff = 0.2;
    apply_stroke(&mut w, &s).unwrap();
    let r1 = rough(&w);
    assert!(r1 < 0.25 * r0, "roughness {r0} → {r1}");
    assert_shared_samples_equal(&w);
    assert_occupancy_fresh(&w);
}

#[test]
fn flatten_levels_the_ground_at_the_plane() {
    for p in [Precision::F32, Precision::U16] {
        let mut w = generated(p);
        let before = w.clone();
        let (c, r, plane) = ([16.0, 8.0, 16.0], 7.0, 7.3);
        let mut s = Stroke::sphere(BrushKind::Flatten, c, r as f32);
        s.falloff = 0.0;
        s.height = Some(plane);
        apply_stroke(&mut w, &s).unwrap();
        // Hard edge, full strength: inside the sphere a sample is solid exactly when it lies
        // below the plane (the target ramps across it), outside nothing changed.
        let (mut filled, mut cut) = (0, 0);
        for z in 0..=32 {
            for y in 0..=16 {
                for x in 0..=32 {
                    let d2 = (x as f64 - c[0]).powi(2)
                        + (y as f64 - c[1]).powi(2)
                        + (z as f64 - c[2]).powi(2);
                    let (a, b) = (
                        before.sample([x, y, z]).unwrap(),
                        w.sample([x, y, z]).unwrap(),
                    );
                    if d2 < r * r {
                        assert_eq!(b >= 0.5, (y as f64) < plane, "{p:?} {x} {y} {z}: {b}");
                        filled += (a < 0.5 && b >= 0.5) as u32;
                        cut += (a >= 0.5 && b < 0.5) as u32;
                    } else if d2 > (r + 0.01) * (r + 0.01) {
                        assert_eq!(
                            a.to_bits(),
                            b.to_bits(),
                            "{p:?}: changed outside at {x} {y} {z}"
                        );
                    }
                }
            }
        }
        // The generated ground was not flat there: flattening both filled and cut.
        assert!(filled + cut > 20, "{p:?}: filled {filled}, cut {cut}");
        assert_shared_samples_equal(&w);
        assert_occupancy_fresh(&w);
    }
}

#[test]
fn tunnel_line_stroke_crosses_chunks() {
    let mut w = uniform_solid(Precision::U8);
    let s = Stroke::line(BrushKind::Remove, [1.0, 8.0, 16.0], [31.0, 8.0, 16.0], 3.0);
    apply_stroke(&mut w, &s).unwrap();
    for x in 1..=31 {
        assert!(w.sample([x, 8, 16]).unwrap() < 0.5, "tunnel axis at x {x}");
        assert!(
            w.sample([x, 8, 16 + 4]).unwrap() >= 0.5,
            "wall beside the tunnel at x {x}"
        );
    }
    assert_shared_samples_equal(&w);
    assert_occupancy_fresh(&w);
}

#[test]
fn strokes_outside_the_world_do_nothing() {
    let mut w = generated(Precision::F32);
    let before = chunk_data(&w);
    let s = Stroke::sphere(BrushKind::Remove, [500.0, 8.0, -300.0], 4.0);
    let e = apply_stroke(&mut w, &s).unwrap();
    assert!(e.touched.is_empty());
    assert_eq!(chunk_data(&w), before);
}

#[test]
fn invalid_strokes_are_rejected() {
    let mut w = generated(Precision::F32);
    let mut s = Stroke::sphere(BrushKind::Remove, [8.0, 8.0, 8.0], -1.0);
    assert_eq!(apply_stroke(&mut w, &s), Err(StrokeError::Radius(-1.0)));
    s.radius = 2.0;
    s.strength = 1.5;
    assert_eq!(apply_stroke(&mut w, &s), Err(StrokeError::Strength(1.5)));
    s.strength = 1.0;
    s.center[0] = f64::NAN;
    assert!(matches!(
        apply_stroke(&mut w, &s),
        Err(StrokeError::NotFinite(_))
    ));
    // A target beyond what f16 can store is refused before anything is written.
    let mut w = generated(Precision::F16);
    let before = chunk_data(&w);
    let mut s = Stroke::sphere(BrushKind::Add, [8.0, 8.0, 8.0], 3.0);
    s.solid = Some(1.0e6);
    let e = apply_stroke(&mut w, &s).unwrap_err();
    assert!(matches!(e, StrokeError::Unstorable(_, _, "f16")), "{e}");
    assert_eq!(chunk_data(&w), before);
}

fn arb_stroke() -> impl Strategy<Value = Stroke> {
    (
        0usize..4,
        (-4.0f64..36.0, -2.0f64..18.0, -4.0f64..36.0),
        1.0f32..7.0,
        0.0f32..=1.0,
        0.0f32..=1.0,
        prop::option::of((-4.0f64..36.0, -2.0f64..18.0, -4.0f64..36.0)),
    )
        .prop_map(|(k, c, r, strength, falloff, to)| Stroke {
            strength,
            falloff,
            to: to.map(|t| [t.0, t.1, t.2]),
            ..Stroke::sphere(BrushKind::ALL[k], [c.0, c.1, c.2], r)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// After random stroke sequences (every kind, across chunk borders, on generated and on
    /// uniform worlds, every precision): incremental occupancy and tight boxes equal a full
    /// recomputation, shared samples are equal, undoing every stroke gives back the original world
    /// bit for bit (uniform chunks re-elided), and redoing them gives back the edited world.
    #[test]
    fn random_strokes_keep_every_invariant(
        strokes in prop::collection::vec(arb_stroke(), 1..6),
        p in 0usize..4,
        uniform in prop::bool::ANY,
    ) {
        let p = Precision::ALL[p];
        let mut w = if uniform { uniform_solid(p) } else { generated(p) };
        let original = chunk_data(&w);
        let mut h = History::default();
        for s in &strokes {
            let a = h.apply(&mut w, s).unwrap();
            prop_assert!(a.undoable);
        }
        assert_occupancy_fresh(&w);
        assert_shared_samples_equal(&w);
        let edited = chunk_data(&w);
        let recorded = h.undo_len();
        for _ in 0..recorded {
            prop_assert!(h.undo(&mut w).is_some());
            assert_occupancy_fresh(&w);
        }
        prop_assert!(h.undo(&mut w).is_none());
        prop_assert_eq!(&chunk_data(&w), &original);
        for _ in 0..recorded {
            prop_assert!(h.redo(&mut w).is_some());
        }
        prop_assert!(h.redo(&mut w).is_none());
        prop_assert_eq!(&chunk_data(&w), &edited);
        assert_occupancy_fresh(&w);
    }
}

#[test]
fn quantised_results_match_the_precision() {
    // Stored values are what the precision can hold: quantize is idempotent on every sample.
    let mut w = generated(Precision::U8);
    let s = Stroke::sphere(BrushKind::Smooth, [12.0, 8.0, 20.0], 5.0);
    apply_stroke(&mut w, &s).unwrap();
    for v in all_samples(&w) {
        let f = f32::from_bits(v);
        assert_eq!(quantize(Precision::U8, f).to_bits(), v);
    }
}

#[test]
fn new_stroke_clears_redo() {
    let mut w = generated(Precision::F32);
    let mut h = History::default();
    let a = Stroke::sphere(BrushKind::Remove, [8.0, 8.0, 8.0], 3.0);
    let b = Stroke::sphere(BrushKind::Add, [20.0, 8.0, 20.0], 3.0);
    h.apply(&mut w, &a).unwrap();
    h.undo(&mut w).unwrap();
    assert_eq!(h.redo_len(), 1);
    h.apply(&mut w, &b).unwrap();
    assert_eq!(h.redo_len(), 0);
    assert!(h.redo(&mut w).is_none());
    assert_eq!(h.undo_len(), 1);
}

#[test]
fn history_stays_within_its_budget_dropping_the_oldest() {
    let base = generated(Precision::F32);
    let strokes: Vec<Stroke> = (0..12)
        .map(|i| Stroke::sphere(BrushKind::Remove, [4.0 + 2.0 * i as f64, 8.0, 12.0], 3.0))
        .collect();
    // Each entry costs roughly 7³ samples × 4 bytes ≈ 1.4 KB: a 6 KB budget holds a few.
    let budget = 6_000;
    let mut w = base.clone();
    let mut h = History::new(budget);
    let mut states = vec![chunk_data(&w)];
    for s in &strokes {
        let a = h.apply(&mut w, s).unwrap();
        assert!(a.undoable);
        assert!(h.used_bytes() <= budget, "used {} > budget", h.used_bytes());
        states.push(chunk_data(&w));
        assert_ne!(
            states[states.len() - 1],
            states[states.len() - 2],
            "every stroke changes the world"
        );
    }
    let kept = h.undo_len();
    assert!(
        kept >= 2 && kept < strokes.len(),
        "kept {kept} of {}",
        strokes.len()
    );
    while h.undo(&mut w).is_some() {
        assert!(h.used_bytes() <= budget);
    }
    // The oldest strokes were dropped: undoing everything left lands on the state after them.
    assert_eq!(chunk_data(&w), states[strokes.len() - kept]);

    // A stroke bigger than the whole budget is applied but cannot be undone.
    let mut w = base.clone();
    let mut h = History::new(1_000);
    let big = Stroke::sphere(BrushKind::Remove, [16.0, 8.0, 16.0], 6.0);
    let a = h.apply(&mut w, &big).unwrap();
    assert!(!a.undoable);
    assert_eq!(h.undo_len(), 0);
    assert!(h.used_bytes() <= 1_000);
    assert_ne!(chunk_data(&w), chunk_data(&base));
}

#[test]
fn brush_files_parse_with_defaults_and_reject_bad_strokes() {
    let text = r#"
[[stroke]]
kind = "remove"
center = [1.0, 2.0, 3.0]
to = [10.0, 2.0, 3.0]
radius = 4.0

[[stroke]]
kind = "flatten"
center = [5.0, 6.0, 7.0]
radius = 2.5
strength = 0.5
falloff = 0.0
height = 4.0
"#;
    let f = BrushFile::parse(text, "b.toml").unwrap();
    assert_eq!(f.stroke.len(), 2);
    assert_eq!(f.stroke[0].kind, BrushKind::Remove);
    assert_eq!(f.stroke[0].strength, 1.0);
    assert_eq!(f.stroke[0].falloff, 0.5);
    assert_eq!(f.stroke[0].to, Some([10.0, 2.0, 3.0]));
    assert_eq!(f.stroke[1].height, Some(4.0));
    // Round trip through its own TOML.
    assert_eq!(BrushFile::parse(&f.to_toml(), "again").unwrap(), f);

    let err = |t: &str| BrushFile::parse(t, "bad.toml").unwrap_err();
    let e = err("[[stroke]]\nkind = \"dig\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0\n");
    assert!(matches!(e, BrushFileError::Parse { .. }), "{e}");
    assert!(e.to_string().contains("bad.toml"), "{e}");
    let e = err("[[stroke]]\nkind = \"add\"\ncenter = [0.0, 0.0, 0.0]\nradius = 0.0\n");
    assert!(
        matches!(
            e,
            BrushFileError::Stroke {
                index: 0,
                source: StrokeError::Radius(_),
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("radius"), "{e}");
    let e = err("stroke = []\n");
    assert!(matches!(e, BrushFileError::Empty { .. }), "{e}");
    let e = err("[[stroke]]\nkind = \"add\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0\nradios = 2\n");
    assert!(e.to_string().contains("radios"), "{e}");
    let missing = BrushFile::load(std::path::Path::new("/nonexistent/brush.toml")).unwrap_err();
    assert!(matches!(missing, BrushFileError::Io { .. }), "{missing}");
}
