//! The course the controller's cost is measured on, written once for its three readers: the
//! ignored test `controller_step_cost` (`tests/collide.rs`), the criterion bench `controller`
//! (`benches/benches/controller.rs`) and the CPU row of `isoterra bench --sections queries`.
//!
//! A default [`Walker`] walks circles (the wished direction turns at 0.5 rad/s) for 20 s of
//! simulated time, jumping for 50 ms every 3 s, on generated terrain in each storage precision
//! (2 × 2 chunks of 32 voxels) and on a flat floor, never leaving the world
//! (`course_walks_stay_on_the_world`). The walk is
//! the same whatever the caller's rate: only the number of [`Walker::step`] calls per second
//! changes, so a 60 Hz step runs four substeps and a 240 Hz step one.

use std::time::{Duration, Instant};

use glam::{DVec2, DVec3};

use super::{WalkInput, Walker};
use crate::config::Precision;
use crate::generator::GeneratorParams;
use crate::world::sdf_world;
use crate::world::{ChunkCoord, World, WorldDesc};

/// Simulated seconds of one walk.
pub const COURSE_SECONDS: f64 = 20.0;

/// One scene of the course.
#[derive(Clone, Debug)]
pub struct Course {
    pub name: &'static str,
    pub world: World,
    /// The walker's feet at the start.
    pub start: DVec3,
}

/// Generated terrain of 2 × 2 chunks of `n` voxels at iso 0.5 (`GeneratorParams::for_height(n)`).
pub fn generated_terrain(seed: u64, n: u32, precision: Precision) -> World {
    World::generate(
        WorldDesc {
            chunk_size: n,
            precision,
            iso: 0.5,
        },
        &GeneratorParams::for_height(n),
        seed,
        ChunkCoord { x: 0, z: 0 },
        2,
        2,
    )
    .expect("course terrain")
}

/// The course's scenes: terrain in f32, f16 and u8 storage, and a flat floor at y = 10.5.
pub fn courses() -> Vec<Course> {
    vec![
        Course {
            name: "terrain f32",
            world: generated_terrain(11, 32, Precision::F32),
            start: DVec3::new(32.0, 31.0, 32.0),
        },
        Course {
            name: "terrain f16",
            world: generated_terrain(12, 32, Precision::F16),
            start: DVec3::new(20.0, 31.0, 40.0),
        },
        // Chunks of 32 like the others: the walk's circle (about 11 voxels of radius) stays on
        // the terrain (on 2 × 2 chunks of 16 it walked off the world's edge after 4 s and fell).
        Course {
            name: "terrain u8",
            world: generated_terrain(13, 32, Precision::U8),
            start: DVec3::new(32.0, 31.0, 24.0),
        },
        Course {
            name: "flat floor",
            world: sdf_world(2, 2, 32, |p| 10.5 - p.y),
            start: DVec3::new(32.0, 11.0, 32.0),
        },
    ]
}

/// The input held at simulated time `t`.
pub fn input_at(t: f64) -> WalkInput {
    WalkInput {
        wish_dir_xz: DVec2::new((t * 0.5).cos(), (t * 0.5).sin()),
        jump: (t % 3.0) < 0.05,
    }
}

/// One walk of the course at a caller rate, timed.
#[derive(Clone, Debug)]
pub struct Walk {
    /// [`Walker::step`] calls.
    pub steps: usize,
    /// Substeps they ran.
    pub substeps: u32,
    /// Wall time of the steps.
    pub elapsed: Duration,
    /// The walker at the end.
    pub walker: Walker,
}

impl Walk {
    pub fn us_per_step(&self) -> f64 {
        self.elapsed.as_secs_f64() * 1e6 / self.steps as f64
    }
    pub fn us_per_substep(&self) -> f64 {
        self.elapsed.as_secs_f64() * 1e6 / self.substeps.max(1) as f64
    }
}

/// Steps of one walk at `hz`.
pub fn steps_at(hz: f64) -> usize {
    (COURSE_SECONDS * hz) as usize
}

/// Walks `course` from its start at `hz` calls per second for [`COURSE_SECONDS`].
pub fn walk(course: &Course, hz: f64) -> Walk {
    let mut walker = Walker::new(course.start);
    let steps = steps_at(hz);
    let mut substeps = 0;
    let t0 = Instant::now();
    for i in 0..steps {
        substeps += walker
            .step(&course.world, input_at(i as f64 / hz), 1.0 / hz)
            .substeps;
    }
    Walk {
        steps,
        substeps,
        elapsed: t0.elapsed(),
        walker,
    }
}
