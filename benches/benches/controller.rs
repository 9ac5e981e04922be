//! `cargo bench -p isoterra-benches --bench controller`: one `Walker::step` on the CPU (issue 16's
//! target: ≤ 20 µs), at 60 Hz (four substeps) and 240 Hz (one), on the course of
//! `terrain_core::collide::course` (the ignored test `controller_step_cost` walks the same).
//!
//! One iteration is one step of a walk that goes on from where the last iteration left it, starting
//! over after the course's 20 simulated seconds, so the time per iteration is the mean cost of a
//! step over the course (a step ends in as many substeps at every position of the walk).

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use terrain_core::collide::course::{courses, input_at, steps_at};
use terrain_core::collide::Walker;

fn controller(c: &mut Criterion) {
    eprintln!("bench: controller on the CPU (one thread)");
    for course in courses() {
        let mut g = c.benchmark_group(format!("controller/{}", course.name));
        for hz in [60.0, 240.0] {
            let steps = steps_at(hz);
            let mut walker = Walker::new(course.start);
            let mut i = 0;
            g.bench_function(BenchmarkId::from_parameter(format!("{hz} Hz")), |b| {
                b.iter_custom(|iters| {
                    let mut spent = Duration::ZERO;
                    for _ in 0..iters {
                        if i == steps {
                            (walker, i) = (Walker::new(course.start), 0);
                        }
                        let input = input_at(i as f64 / hz);
                        let t = Instant::now();
                        walker.step(&course.world, input, 1.0 / hz);
                        spent += t.elapsed();
                        i += 1;
                    }
                    spent
                })
            });
        }
        g.finish();
    }
}

criterion_group!(benches, controller);
criterion_main!(benches);
