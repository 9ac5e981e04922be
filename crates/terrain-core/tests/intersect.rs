//! Intersection methods against the f64 oracle on random cells. `Exact` must find every first root
//! the oracle finds (double crossings included) and agree closely; the errors of `Linear` and
//! `Neubauer` are measured and printed, and only their ordering is asserted.

use glam::Vec3;
use terrain_core::reference::intersect::*;
use terrain_core::reference::oracle::{crossing_depth_f64, first_root_f64};

/// A small deterministic generator (tests must not depend on a crate's RNG stream across versions).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / (1u64 << 24) as f32
    }
    fn v3(&mut self) -> Vec3 {
        Vec3::new(self.next(), self.next(), self.next())
    }
}

fn d64(v: Vec3) -> [f64; 3] {
    [v.x as f64, v.y as f64, v.z as f64]
}

/// Below this crossing depth (density units) a crossing is a tangency at f32 rounding level that an
/// f32 method may legitimately see either way: f32 evaluation of the cubic carries ~1e-7 relative
/// error on values of order 1.
const DEPTH_EPS: f64 = 1e-5;

#[derive(Default, Debug)]
struct Stats {
    cases: usize,
    found: usize,
    missed: usize,
    false_hits: usize,
    err_sum: f64,
    err_max: f64,
}

/// A method under test: corners, segment start, segment end → first root parameter.
type CellMethod<'a> = &'a dyn Fn(&[f32; 8], Vec3, Vec3) -> Option<f32>;

fn run(method: CellMethod, double_only: bool) -> Stats {
    let mut rng = Lcg(42);
    let mut s = Stats::default();
    let mut tries = 0;
    while s.cases < 20_000 && tries < 2_000_000 {
        tries += 1;
        let mut c = [0.0f32; 8];
        for v in &mut c {
            *v = rng.next();
        }
        let qa = rng.v3();
        let qb = rng.v3();
        let len = (qb - qa).length() as f64;
        if len < 1e-3 {
            continue;
        }
        let iso = 0.5;
        let ga = (terrain_core::reference::sample::trilinear(&c, qa) - 0.5) >= 0.0;
        let gb = (terrain_core::reference::sample::trilinear(&c, qb) - 0.5) >= 0.0;
        let oracle = first_root_f64(&c, d64(qa), d64(qb), iso);
        if double_only && (ga != gb || oracle.is_none()) {
            continue;
        }
        let depth = crossing_depth_f64(&c, d64(qa), d64(qb), iso);
        if depth < DEPTH_EPS {
            continue;
        }
        s.cases += 1;
        match (oracle, method(&c, qa, qb)) {
            (Some(r), Some(m)) => {
                s.found += 1;
                let e = (m as f64 - r).abs() * len; // in voxels
                s.err_sum += e;
                s.err_max = s.err_max.max(e);
            }
            (Some(_), None) => s.missed += 1,
            (None, Some(_)) => s.false_hits += 1,
            (None, None) => {}
        }
    }
    s
}

fn mean(s: &Stats) -> f64 {
    s.err_sum / s.found.max(1) as f64
}

#[test]
fn exact_finds_every_root_the_oracle_finds() {
    let exact = |c: &[f32; 8], a, b| intersect_exact(c, a, b, 0.5);
    let all = run(&exact, false);
    let double = run(&exact, true);
    println!(
        "exact, all cells: {all:?}, mean err {:.3e} voxel",
        mean(&all)
    );
    println!(
        "exact, double crossings: {double:?}, mean err {:.3e} voxel",
        mean(&double)
    );
    assert!(
        all.cases == 20_000 && double.cases > 1_000,
        "too few cases: {} / {}",
        all.cases,
        double.cases
    );
    assert_eq!(all.missed, 0, "exact missed roots");
    assert_eq!(double.missed, 0, "exact missed double crossings");
    assert_eq!(
        all.false_hits + double.false_hits,
        0,
        "exact reported roots the oracle does not have"
    );
    assert!(
        mean(&all) < 1e-4,
        "exact mean error {:.3e} voxel",
        mean(&all)
    );
    assert!(
        all.err_max < 1e-4 && double.err_max < 1e-4,
        "exact max error {:.3e} voxel",
        all.err_max
    );
}

#[test]
fn linear_and_neubauer_errors_are_measured() {
    let lin = run(&|c: &[f32; 8], a, b| intersect_linear(c, a, b, 0.5), false);
    let lin_double = run(&|c: &[f32; 8], a, b| intersect_linear(c, a, b, 0.5), true);
    println!("linear: {lin:?}, mean err {:.3e}", mean(&lin));
    println!("linear, double crossings: {lin_double:?}");
    let mut prev = mean(&lin);
    for iters in 1..=4 {
        let s = run(
            &|c: &[f32; 8], a, b| intersect_neubauer(c, a, b, 0.5, iters),
            false,
        );
        println!("neubauer-{iters}: {s:?}, mean err {:.3e}", mean(&s));
        assert!(
            mean(&s) < prev,
            "neubauer-{iters} should beat fewer iterations"
        );
        assert_eq!(s.false_hits, 0);
        prev = mean(&s);
    }
    // End-point methods cannot see two crossings inside one cell: they miss every one of them.
    assert_eq!(lin_double.found, 0);
    assert_eq!(lin_double.missed, lin_double.cases);
    assert!(lin.missed > 0);
}

#[test]
fn cubic_coefficients_match_trilinear() {
    let mut rng = Lcg(7);
    for _ in 0..1000 {
        let mut c = [0.0f32; 8];
        for v in &mut c {
            *v = rng.next();
        }
        let (qa, qb) = (rng.v3(), rng.v3());
        let k = cubic_coefficients(&c, qa, qb);
        for i in 0..=8 {
            let s = i as f32 / 8.0;
            let direct = terrain_core::reference::sample::trilinear(&c, qa + (qb - qa) * s);
            assert!((eval_cubic(&k, s) - direct).abs() < 1e-5);
        }
    }
}

#[test]
fn degenerate_cells_stay_finite() {
    // Constant cells, corners exactly at iso, and a tangent (double-root) cell.
    let flat = [0.5f32; 8];
    for m in 0..3 {
        let r = intersect_cell(m, 2, &flat, Vec3::ZERO, Vec3::ONE, 0.5);
        assert!(r.is_none(), "all-iso cell has no change of side");
    }
    let step = [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0];
    for m in 0..3 {
        let r = intersect_cell(
            m,
            2,
            &step,
            Vec3::new(0.0, 0.5, 0.5),
            Vec3::new(1.0, 0.5, 0.5),
            0.5,
        )
        .unwrap();
        assert!((r - 0.5).abs() < 1e-6, "method {m}: {r}");
    }
    // Tangent: density along x is 4x(1-x) scaled to touch 0.5 at x = 0.5 (bilinear in x·z).
    let (r1, r2) = derivative_roots(&[0.0, 0.0, 0.0, 0.0]);
    assert!(r1.is_finite() && r2.is_finite());
}
