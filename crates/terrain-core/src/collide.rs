//! Walk mode on the CPU: collision queries against the implicit surface and a character
//! controller, with no mesh.
//!
//! # The field
//! The solid is `{p : trilinear density(p) ≥ iso}`, the renderer's `inside()` convention, evaluated
//! in f64 from the stored (decoded) samples of the world ([`Sampler`], [`density`], [`gradient`],
//! [`normal`], [`is_solid`]). Outside the world (below y = 0, above y = n, or in a chunk that is
//! not resident) is air, as the renderer sees it.
//!
//! # Shapes and the overlap test
//! Shapes are vertical capsules ([`Capsule`]; a sphere is a capsule with axis length 0). A capsule
//! overlaps solid iff the density reaches iso somewhere in it. Trilinear interpolation is linear
//! along each axis inside a cell, so from any point one can move along x (towards larger density)
//! to a cell face or the capsule's surface without the density dropping, then along y, then z:
//! **the maximum of the density over a capsule is attained on its surface or at a grid sample
//! inside it**. The test ([`overlaps`]) therefore evaluates
//! - every grid sample within reach of the axis (exact);
//! - a fixed pattern of points on the surface: rings of latitude on both hemispheres (1 + 7 + 12 + 14
//!   directions each, covering every direction within [`PATTERN_COVER_DEG`]) and rings of 14 points
//!   on the cylinder at most `min(r, 0.4)` voxels apart. The points sit at radius `r · INFLATE`,
//!   `INFLATE = 1 / cos(PATTERN_COVER_DEG)` ≈ 1.071, so that any *planar* solid (a half-space) that
//!   touches the capsule of radius `r` already contains a point: planes are detected at or before
//!   contact, never after. The price is a skin of at most `0.071·r` (0.03 voxels for the default
//!   walker) by which contact is declared early;
//! - a local search between the points: from every point whose density, plus the rise its linear
//!   model (value and exact cell gradient) allows over the point's patch of the surface, or plus
//!   `0.01` near iso, could reach iso, a projected gradient ascent on the surface (4 steps of
//!   half, a quarter, … of the patch radius) looks for the local maximum. This catches what the
//!   fixed points alone miss: blobs around a single solid sample and thin "wisps" where the
//!   density lies within a few hundredths of iso (flat near-iso plateaus, the falloff of brush
//!   strokes);
//! - where the capsule crosses the world's top or bottom (which cut solid flat, with a sharp rim),
//!   a circle of points in that plane; where it crosses a chunk face x = k·n or z = k·n (the
//!   world's sides, where the chunk beyond is not resident, cut solid the same way), the outline
//!   of its section in that plane.
//!
//! Tolerance: no proof, but a measurement. Against an independent dense reference (trilinear
//! interpolation of `World::sample` on 600–1500 directions, rings every 0.05 voxels, shells 4 % of
//! r apart, every grid sample inside), no walker step and no sphere sweep has ended with solid
//! inside the radius-`r` shape: 10 000 random cases of each property test (random terrain in f32,
//! f16 and u8 storage, speeds up to 500 voxels/s, caller rates 10–240 Hz, random add/remove
//! strokes, several steps each) and a 27 000-step survey of random walks with edits
//! (`penetration_survey`). The tests assert it with [`PENETRATION_TOLERANCE`] of slack. What can
//! still slip through: solid features narrower than a point's patch (radius 0.16 voxels on the
//! caps, 0.19 on the cylinder of the default walker) whose density gradient does not lead the
//! search to them.
//!
//! # Sweeps
//! [`capsule_cast`] / [`sphere_cast`] move a shape along a segment:
//! 1. the segment is clipped to the world box and cut into pieces of at most [`MAX_SEGMENT`] voxels;
//! 2. broad phase per piece: every cell of the piece's bounding box is classified from the
//!    occupancy bits (a clear bit and a corner below iso prove a cell is air; uniform chunks by
//!    their value). Only the motion interval in which the shape is within reach of a non-air cell
//!    is examined, pattern points in air cells are not evaluated, and the corners of the other
//!    cells are read once per piece;
//! 3. narrow phase: the overlap test at positions at most `max(r/2, 0.01)` voxels apart;
//! 4. the last free / first blocked interval is refined (Illinois regula falsi on the largest
//!    `density − iso` of the test, safeguarded by bisection every third step) until it is at most
//!    [`SWEEP_TOLERANCE`] voxels long. The returned position is the free end: **a sweep never
//!    returns a position that fails the overlap test**, and contact lies within
//!    [`SWEEP_TOLERANCE`] beyond it along the motion. The contact point is the deepest point of the
//!    first blocked position moved onto the surface by one Newton step; the normal is
//!    `−∇/|∇|` there ([`NORMAL_EPS`] central differences).
//!
//! A feature shorter than `r/2` along the motion that the test misses at every march position can
//! be passed through; the controller's substeps move at most 2.1 voxels at 500 voxels/s, so the
//! march, not the speed, bounds what is seen.
//!
//! # Ray casts
//! [`raycast`] / [`RayCaster`] run the renderer's own traversal
//! ([`crate::reference::traverse::trace_world`], method `Exact` by default or the renderer's via
//! [`RayCaster::with_method`], occupancy, bricks and tight boxes on) on a [`SceneView`] of the
//! world, with the frame origin at the floor of the ray's entry into the world box, so the answer
//! is the renderer's. Tolerance: the renderer's f32 hit distance from an origin rebased to within
//! one voxel, i.e. about `1e-5·t + 1e-3` voxels of the renderer's own distance from its camera
//! (what the tests assert) and within `2e-3` of an f64 march of the field, grazing rays aside.
//! Two deliberate differences: a ray that starts in solid hits at `t = 0`, and a ray that enters
//! the world box through a side cut through solid hits that face (the renderer reports where such
//! a ray leaves the solid).
//!
//! # Controller
//! [`Walker`] is a kinematic capsule (feet at `position`) advanced in fixed substeps of [`SUBSTEP`]
//! seconds whatever the caller's frame rate (leftover time carries over to the next call; at most
//! [`MAX_SUBSTEPS`] per call). Each substep:
//! 1. velocity: acceleration towards the wished horizontal velocity (braking too on the ground,
//!    only with input in the air), jump when on the ground, gravity when not;
//! 2. collide and slide with up to [`MAX_SLIDES`] sweeps: walkable surfaces (normal within
//!    `max_slope_deg` of up) are followed as planes at the same horizontal speed; from any other
//!    contact the walker backs off by [`SKIN`] and the velocity and the rest of the move lose their
//!    components into the normal (into the crease of two walls; nothing against three). On the
//!    ground a surface too steep to stand on counts as a vertical wall, so walking into it never
//!    lifts the walker. A walker wedged between surfaces keeps no more velocity than it achieved;
//! 3. stepping up: on the ground against a wall, up by `step_height`, forward by the rest of the
//!    move (or, where that lands on the steep rounded edge that interpolation makes of every ledge,
//!    up to `radius + 1` voxels further), down onto walkable ground; a wall still blocking at step
//!    height is not climbed; a failed try is retried after [`STEP_RETRY`] substeps;
//! 4. ground probe: grounded iff the walker lowered by `2·SKIN` touches walkable ground (at its
//!    deepest contact, or right under its lowest point); while walking it also snaps down by as
//!    much as the slope limit allows, so it follows slopes and stands on them without sliding,
//!    while on steeper ones it is airborne and slides down along them under gravity.
//!
//! Every position the walker ends a substep in passed the overlap test (sweeps return free
//! positions, nudges and snaps are sweeps too). If an edit buried it between two calls,
//! [`Walker::step`] first pushes it out ([`push_out`]; never out through the world's floor) and
//! removes the velocity into the push; where the walker still stands where its last step ended,
//! in a world whose [`World::stamp`] and settings are unchanged, there is nothing to push out of
//! and the test is skipped. Every loop is bounded.
//!
//! # Reuse between overlap tests
//! The overlap test is a function of the world, the shape and the base position alone: the
//! broad-phase box a test comes with only caches cells (every pattern point and grid sample of a
//! position lies in the box of any sweep piece or test it belongs to, and a point outside a box
//! gets the sampler's answer, which is the box's). The controller's cost rests on that:
//! - a sampler remembers its last 32 tests (`EvalMemo`, keyed by the base's bits and the
//!   shape) and answers a repeated one from memory, bit for bit the same. A walker held
//!   against a wall repeats itself: each collide-and-slide pass sweeps from where the last one
//!   left it by what is left of the move, and a wedged walker's substep is the last one again (on
//!   the f16 course 68 % of a 60 Hz step's tests and 23 % of a 240 Hz step's were repeats);
//! - each pattern point remembers the cell that may hold solid it was last found in, with the
//!   cell's corners converted (`PointCells`). Consecutive tests lie a few hundredths of a voxel
//!   apart, so a point is nearly always still there (92 % of the points on the f16 course), and
//!   two vector compares replace its look-up (three floors, the box index, the cell's class: about
//!   half the test's time there). The patch search tries the same cell first for its points. The
//!   field is the same expression of the same corners at the same fraction `p − ⌊p⌋`, since a cell
//!   that may hold solid has the same corners whichever box or sampler reads it;
//! - a test asked only whether a position is blocked stops at the first value that blocks it,
//!   looking at the cheap parts first (grid samples, cut planes, the pattern points, then their
//!   patch searches); a free position's test is always complete, so only a blocked one can be
//!   partial. A sweep asks only that while nothing else is read: its march and bisection are
//!   steered by blocked or free alone until a free position gives the refinement a value to
//!   interpolate from, and a caller that wants only where the sweep stops (the controller's
//!   nudges and the step-up's moves) needs no contact, hence no deepest point. A value needed
//!   after all (a blocked end's, once interpolation starts) is computed in full then, and the
//!   memo answers a partial test's question only, so every sweep takes the same steps to the last
//!   bit (`partial_tests_change_no_sweep`). A wedged walker spends most of its tests in nudges
//!   whose every position is blocked;
//! - such a test first looks at the pattern points that blocked the last ones (`hinted_block`:
//!   the point's field, then its patch search where the full test runs one, the same operations),
//!   and only then at the rest: on the u8 course 83 % of the partial tests of a 240 Hz walk were
//!   answered by a hint, one point and one search instead of ~80 points and ~7 searches
//!   (`hinted_tests_agree_with_full`).
//!
//! [`Walker::step`] keeps both (and the buffers of the tests and boxes) from one step to the next
//! while the world's stamp and settings are unchanged (the walker's `Kept`, a cache and not
//! state).

pub mod course;

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::sync::OnceLock;

use glam::{DVec2, DVec3};

use crate::config::{Method, Precision};
use crate::layout::{FrameUniform, FLAG_BRICKS, FLAG_OCCUPANCY, FLAG_TIGHT_BOX};
use crate::occupancy::Occupancy;
use crate::packed::{PackedWorld, PagePolicy};
use crate::reference::raygen::normalize3;
use crate::reference::traverse::{trace_world, Ray};
use crate::reference::SceneView;
use crate::world::{load_sample, ChunkCoord, ChunkData, World};

/// Central-difference offset of [`gradient`] and [`normal`], in voxels.
pub const NORMAL_EPS: f64 = 0.25;
/// Sweeps refine the time of impact until the free/blocked interval is at most this long (voxels
/// of path length).
pub const SWEEP_TOLERANCE: f64 = 0.004;
/// Every direction lies within this angle of a direction of the surface pattern (degrees).
pub const PATTERN_COVER_DEG: f64 = 21.0;
/// The slack the tests allow for solid reaching into a shape that passed the overlap test, in
/// voxels (measured: none, see the module docs; planes: none by construction).
pub const PENETRATION_TOLERANCE: f64 = 0.02;
/// Longest piece a sweep is cut into (voxels), which bounds the broad phase's box.
pub const MAX_SEGMENT: f64 = 4.0;
/// The controller's fixed timestep (seconds).
pub const SUBSTEP: f64 = 1.0 / 240.0;
/// Most substeps one [`Walker::step`] runs (a quarter second); time beyond is dropped.
pub const MAX_SUBSTEPS: u32 = 60;
/// Gap the controller keeps between the walker and the surfaces it touches (voxels).
pub const SKIN: f64 = 0.02;
/// Sweeps per substep of collide-and-slide.
pub const MAX_SLIDES: usize = 4;
/// Forward distances a step-up tries beyond the move itself.
const STEP_PROBES: usize = 4;
/// Substeps between two tries of a step-up that failed.
pub const STEP_RETRY: u32 = 6;

/// Hemisphere pattern: (polar angle from the pole in degrees, directions on the ring).
const HEMI_RINGS: [(f64, usize); 4] = [(0.0, 1), (30.0, 7), (60.0, 12), (90.0, 14)];
/// Points per ring on the cylinder of a capsule (the equator's count).
const CYL_RING: usize = 14;
/// Iterations of time-of-impact refinement (the bracket halves at least every third one).
const MAX_REFINE: usize = 48;
/// Normal-direction iterations of [`push_out`] before its fallback search.
const PUSH_ITERS: usize = 16;
/// Steps of the local search between pattern points.
const ASCENT_STEPS: usize = 4;
/// A pattern point is searched around when its density plus the larger of the rise of its linear
/// model over its patch and `ASCENT_BAND` reaches iso.
const ASCENT_BAND: f64 = 0.01;

fn inflate() -> f64 {
    1.0 / PATTERN_COVER_DEG.to_radians().cos()
}

// ---------------------------------------------------------------------------------------------
// Sampling
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug)]
enum ChunkRef<'w> {
    Dense(&'w [u32], &'w Occupancy),
    Uniform(f32),
    Absent,
}

/// Fast density queries on one world: caches the last chunk looked up. Create one per batch of
/// queries (it borrows the world, so the world cannot change meanwhile).
#[derive(Debug)]
pub struct Sampler<'w> {
    world: &'w World,
    n: i32,
    precision: Precision,
    iso: f64,
    /// The last chunk looked up: the world cell of its sample (0, 0) in x and z, and its data.
    last: Cell<([i32; 2], ChunkRef<'w>)>,
    /// The buffers of the last broad-phase box, reused by the next.
    pool: RefCell<Option<BroadBuffers>>,
    /// Overlap tests already run on this world.
    memo: RefCell<EvalMemo>,
    /// The cells the pattern points of the last overlap test were in.
    cells: RefCell<PointCells>,
    /// The buffers of the last overlap test, reused by the next.
    scratch: RefCell<EvalScratch>,
    /// Whether a test asked only whether a position is blocked may stop at the first blocking
    /// value (always, but for the test that shows it changes nothing).
    partial_tests: bool,
}

/// A broad-phase box's cell classes and loaded cells.
type BroadBuffers = (Vec<u16>, Vec<CellModel>);

/// `floor` as an integer, saturating (f64::floor is a library call on baseline x86-64).
#[inline]
fn ifloor(x: f64) -> i32 {
    let i = x as i32;
    // Branch-free: called for every probe of the overlap test.
    i.saturating_sub(((i as f64) > x) as i32)
}

#[inline]
fn trilinear(c: &[f32; 8], f: [f64; 3]) -> f64 {
    let l = |a: f32, b: f32, t: f64| a as f64 + (b as f64 - a as f64) * t;
    let x00 = l(c[0], c[1], f[0]);
    let x10 = l(c[2], c[3], f[0]);
    let x01 = l(c[4], c[5], f[0]);
    let x11 = l(c[6], c[7], f[0]);
    let y0 = x00 + (x10 - x00) * f[1];
    let y1 = x01 + (x11 - x01) * f[1];
    y0 + (y1 - y0) * f[2]
}

/// A cell's corners as [`trilinear_grad`] reads them, converted to f64 once: corners 0, 2, 4, 6
/// (`c`, the x = 0 edge of each yz pair) and the four differences along x (`e`).
#[derive(Clone, Copy, Debug)]
struct CellModel {
    c: [f64; 4],
    e: [f64; 4],
}

impl CellModel {
    #[inline]
    fn new(k: &[f32; 8]) -> CellModel {
        let c = k.map(|v| v as f64);
        CellModel {
            c: [c[0], c[2], c[4], c[6]],
            e: [c[1] - c[0], c[3] - c[2], c[5] - c[4], c[7] - c[6]],
        }
    }
}

/// Trilinear value and its gradient (cell-local, exact inside the cell) at fractions `f`.
#[inline]
fn trilinear_grad(k: &[f32; 8], f: [f64; 3]) -> (f64, DVec3) {
    cell_trilinear_grad(&CellModel::new(k), f)
}

/// [`trilinear_grad`] of a converted cell (the same operations).
#[inline]
fn cell_trilinear_grad(m: &CellModel, f: [f64; 3]) -> (f64, DVec3) {
    let (c, e) = (&m.c, &m.e);
    let (x, y, z) = (f[0], f[1], f[2]);
    let x00 = c[0] + e[0] * x;
    let x10 = c[1] + e[1] * x;
    let x01 = c[2] + e[2] * x;
    let x11 = c[3] + e[3] * x;
    let y0 = x00 + (x10 - x00) * y;
    let y1 = x01 + (x11 - x01) * y;
    let dx0 = e[0] + (e[1] - e[0]) * y;
    let dx1 = e[2] + (e[3] - e[2]) * y;
    let g = DVec3::new(
        dx0 + (dx1 - dx0) * z,
        (x10 - x00) + ((x11 - x01) - (x10 - x00)) * z,
        y1 - y0,
    );
    (y0 + (y1 - y0) * z, g)
}

/// State of a cell for the broad phase.
const CELL_AIR: u8 = 0;
const CELL_MAYBE: u8 = 1;
const CELL_ABSENT: u8 = 2;

impl<'w> Sampler<'w> {
    pub fn new(world: &'w World) -> Sampler<'w> {
        Sampler {
            world,
            n: world.desc.chunk_size as i32,
            precision: world.desc.precision,
            iso: world.desc.iso as f64,
            last: Cell::new(([i32::MIN, i32::MIN], ChunkRef::Absent)),
            pool: RefCell::new(None),
            memo: RefCell::new(EvalMemo::default()),
            cells: RefCell::new(PointCells::default()),
            scratch: RefCell::new(EvalScratch::default()),
            partial_tests: true,
        }
    }

    /// A sampler that starts with what an earlier one learnt (`kept`) where that was on this
    /// world unchanged (its stamp and settings), from nothing otherwise.
    /// Its buffers are reused whatever the world.
    fn resume(world: &'w World, kept: Kept) -> Sampler<'w> {
        let s = Sampler::new(world);
        if kept.world == Some((world.stamp(), world.desc)) {
            *s.memo.borrow_mut() = kept.memo;
            *s.cells.borrow_mut() = kept.cells;
        }
        *s.pool.borrow_mut() = kept.pool;
        *s.scratch.borrow_mut() = kept.scratch;
        s
    }

    /// What this sampler learnt (and started with), for a later one on the same world, and its
    /// buffers.
    fn keep(self) -> Kept {
        Kept {
            world: Some((self.world.stamp(), self.world.desc)),
            memo: self.memo.into_inner(),
            cells: self.cells.into_inner(),
            pool: self.pool.into_inner(),
            scratch: self.scratch.into_inner(),
        }
    }

    pub fn world(&self) -> &'w World {
        self.world
    }

    pub fn iso(&self) -> f64 {
        self.iso
    }

    fn lookup(&self, c: ChunkCoord) -> ChunkRef<'w> {
        match self.world.chunk(c).map(|ch| &ch.data) {
            None => ChunkRef::Absent,
            Some(ChunkData::Uniform { value }) => ChunkRef::Uniform(*value),
            Some(ChunkData::Dense { samples, occupancy }) => ChunkRef::Dense(samples, occupancy),
        }
    }

    #[inline]
    fn chunk(&self, c: ChunkCoord) -> ChunkRef<'w> {
        let o = [c.x.wrapping_mul(self.n), c.z.wrapping_mul(self.n)];
        let (lo, lr) = self.last.get();
        if lo == o {
            return lr;
        }
        let r = self.lookup(c);
        self.last.set((o, r));
        r
    }

    /// The chunk holding the column of cells `(x, z)` and the column's chunk-local coordinates.
    #[inline]
    fn column(&self, x: i32, z: i32) -> (ChunkRef<'w>, usize, usize) {
        let n = self.n;
        let (o, r) = self.last.get();
        let (lx, lz) = (x.wrapping_sub(o[0]), z.wrapping_sub(o[1]));
        if (lx as u32) < n as u32 && (lz as u32) < n as u32 {
            return (r, lx as usize, lz as usize);
        }
        let c = ChunkCoord {
            x: x.div_euclid(n),
            z: z.div_euclid(n),
        };
        let r = self.chunk(c);
        (r, (x - c.x * n) as usize, (z - c.z * n) as usize)
    }

    /// The 8 corners of world cell `c` (corner `k` at offset `(k & 1, (k >> 1) & 1, k >> 2)`).
    #[inline]
    fn corners(&self, c: [i32; 3]) -> Option<[f32; 8]> {
        let n = self.n;
        if c[1] < 0 || c[1] >= n {
            return None;
        }
        match self.column(c[0], c[2]) {
            (ChunkRef::Absent, ..) => None,
            (ChunkRef::Uniform(v), ..) => Some([v; 8]),
            (ChunkRef::Dense(samples, _), lx, lz) => {
                let s = n as usize + 1;
                let base = lx + s * (c[1] as usize + s * lz);
                let idx = |k: usize| base + (k & 1) + s * ((k >> 1) & 1) + s * s * (k >> 2);
                let mut out = [0f32; 8];
                match self.precision {
                    Precision::F32 => {
                        for (k, v) in out.iter_mut().enumerate() {
                            *v = f32::from_bits(samples[idx(k)]);
                        }
                    }
                    p => {
                        for (k, v) in out.iter_mut().enumerate() {
                            *v = load_sample(p, samples, idx(k));
                        }
                    }
                }
                Some(out)
            }
        }
    }

    /// The stored density of world sample `v`, `None` outside the world.
    pub fn vertex(&self, v: [i32; 3]) -> Option<f32> {
        let n = self.n;
        if v[1] < 0 || v[1] > n {
            return None;
        }
        let owners = |a: i32| {
            let c = a.div_euclid(n);
            if a.rem_euclid(n) == 0 {
                [c, c - 1]
            } else {
                [c, c]
            }
        };
        for cx in owners(v[0]) {
            for cz in owners(v[2]) {
                let cc = ChunkCoord { x: cx, z: cz };
                match self.chunk(cc) {
                    ChunkRef::Absent => continue,
                    ChunkRef::Uniform(value) => return Some(value),
                    ChunkRef::Dense(samples, _) => {
                        let s = n as usize + 1;
                        let l = [
                            (v[0] - cx * n) as usize,
                            v[1] as usize,
                            (v[2] - cz * n) as usize,
                        ];
                        return Some(load_sample(
                            self.precision,
                            samples,
                            l[0] + s * (l[1] + s * l[2]),
                        ));
                    }
                }
            }
        }
        None
    }

    /// The corners of the cell holding `p` and the fractions of `p` in it.
    #[inline]
    fn locate(&self, p: DVec3) -> Option<([f32; 8], [f64; 3])> {
        if !p.is_finite() {
            return None;
        }
        let n = self.n;
        if p.y < 0.0 || p.y > n as f64 {
            return None;
        }
        let mut c = [ifloor(p.x), ifloor(p.y), ifloor(p.z)];
        let mut f = [p.x - c[0] as f64, p.y - c[1] as f64, p.z - c[2] as f64];
        if c[1] == n {
            c[1] = n - 1;
            f[1] = 1.0;
        }
        if let Some(k) = self.corners(c) {
            return Some((k, f));
        }
        // On the face of a resident chunk whose neighbour is absent: read the resident side.
        let xs: &[i32] = if f[0] == 0.0 { &[0, 1] } else { &[0] };
        let zs: &[i32] = if f[2] == 0.0 { &[0, 1] } else { &[0] };
        for &dx in xs {
            for &dz in zs {
                if dx == 0 && dz == 0 {
                    continue;
                }
                if let Some(k) = self.corners([c[0] - dx, c[1], c[2] - dz]) {
                    let g = [
                        if dx == 1 { 1.0 } else { f[0] },
                        f[1],
                        if dz == 1 { 1.0 } else { f[2] },
                    ];
                    return Some((k, g));
                }
            }
        }
        None
    }

    /// Trilinear density at world point `p` (f64 interpolation of the stored samples), `None`
    /// outside the world.
    pub fn density(&self, p: DVec3) -> Option<f64> {
        self.locate(p).map(|(k, f)| trilinear(&k, f))
    }

    /// Density and its exact gradient inside the cell holding `p` (the field is only continuous
    /// across cell faces; there the gradient is that of the cell `p` is assigned to).
    pub fn density_and_gradient(&self, p: DVec3) -> Option<(f64, DVec3)> {
        self.locate(p).map(|(k, f)| trilinear_grad(&k, f))
    }

    /// Whether `p` is solid (density ≥ iso); outside the world is air.
    pub fn is_solid(&self, p: DVec3) -> bool {
        self.density(p).is_some_and(|v| v >= self.iso)
    }

    /// Density gradient by central differences with offset [`NORMAL_EPS`] (one-sided where one
    /// side leaves the world); `None` where `p` itself is outside.
    pub fn gradient(&self, p: DVec3) -> Option<DVec3> {
        self.gradient_and_density(p).map(|(g, _)| g)
    }

    /// [`Sampler::gradient`] and the density at `p`, which it starts from.
    fn gradient_and_density(&self, p: DVec3) -> Option<(DVec3, f64)> {
        let f0 = self.density(p)?;
        let h = NORMAL_EPS;
        let mut g = DVec3::ZERO;
        for a in 0..3 {
            let mut e = DVec3::ZERO;
            e[a] = h;
            g[a] = match (self.density(p + e), self.density(p - e)) {
                (Some(u), Some(d)) => (u - d) / (2.0 * h),
                (Some(u), None) => (u - f0) / h,
                (None, Some(d)) => (f0 - d) / h,
                (None, None) => 0.0,
            };
        }
        Some((g, f0))
    }

    /// Outward unit surface normal at `p`: −∇/|∇| (density grows into the solid); `None` where
    /// the gradient vanishes or `p` is outside.
    pub fn normal(&self, p: DVec3) -> Option<DVec3> {
        let g = self.gradient(p)?;
        let l2 = g.length_squared();
        (l2 > 1e-24).then(|| -g / l2.sqrt())
    }

    /// Broad-phase class of world cell `c`.
    #[inline]
    fn cell_class(&self, c: [i32; 3]) -> u8 {
        let n = self.n;
        if c[1] < 0 || c[1] >= n {
            return CELL_ABSENT;
        }
        match self.column(c[0], c[2]) {
            (ChunkRef::Absent, ..) => CELL_ABSENT,
            (ChunkRef::Uniform(v), ..) => {
                if v as f64 >= self.iso {
                    CELL_MAYBE
                } else {
                    CELL_AIR
                }
            }
            (ChunkRef::Dense(samples, occ), lx, lz) => {
                if occ.bit(lx as u32, c[1] as u32, lz as u32) {
                    return CELL_MAYBE;
                }
                // A clear bit: all corners are below iso or all above; corner 0 tells which.
                let s = n as usize + 1;
                let i = lx + s * (c[1] as usize + s * lz);
                if load_sample(self.precision, samples, i) as f64 >= self.iso {
                    CELL_MAYBE
                } else {
                    CELL_AIR
                }
            }
        }
    }
}

/// Trilinear density at world point `p`, `None` outside the world.
pub fn density(world: &World, p: DVec3) -> Option<f32> {
    Sampler::new(world).density(p).map(|v| v as f32)
}

/// Density gradient at `p` by central differences ([`NORMAL_EPS`]).
pub fn gradient(world: &World, p: DVec3) -> Option<DVec3> {
    Sampler::new(world).gradient(p)
}

/// Outward unit surface normal at `p` (−∇/|∇|).
pub fn normal(world: &World, p: DVec3) -> Option<DVec3> {
    Sampler::new(world).normal(p)
}

/// Whether `p` is solid: trilinear density ≥ iso (outside the world is air).
pub fn is_solid(world: &World, p: DVec3) -> bool {
    Sampler::new(world).is_solid(p)
}

// ---------------------------------------------------------------------------------------------
// Ray casts
// ---------------------------------------------------------------------------------------------

/// A ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Distance along the unit direction.
    pub t: f64,
    /// `origin + t·dir`.
    pub point: DVec3,
    /// Outward unit normal at `point` ([`normal`]; `−dir` where the gradient vanishes).
    pub normal: DVec3,
}

/// The renderer's traversal on a world, set up once for many rays.
#[derive(Debug)]
pub struct RayCaster<'w> {
    sampler: Sampler<'w>,
    packed: PackedWorld,
    occupancy: Vec<u32>,
    pages: Vec<&'w [u32]>,
    method: Method,
    max_steps: u32,
}

impl<'w> RayCaster<'w> {
    /// `None` for a world without chunks. Builds the renderer's per-chunk layout (O(chunks)).
    pub fn new(world: &'w World) -> Option<RayCaster<'w>> {
        let packed = PackedWorld::layout(world, PagePolicy::PerChunk).ok()?;
        let occupancy = packed.occupancy(world);
        let pages = packed.per_chunk_pages(world);
        let n = world.chunk_size();
        let size = (packed.grid_dims[0] + packed.grid_dims[1] + 1) * n;
        Some(RayCaster {
            sampler: Sampler::new(world),
            packed,
            occupancy,
            pages,
            method: Method::Exact,
            max_steps: 3 * size + 64,
        })
    }

    /// The intersection method of the traversal (default `Exact`; the renderer's is a scene
    /// setting).
    pub fn with_method(mut self, method: Method) -> RayCaster<'w> {
        self.method = method;
        self
    }

    /// World box in voxels: (lo, hi).
    fn world_box(&self) -> (DVec3, DVec3) {
        let n = self.sampler.n as f64;
        let o = self.packed.grid_origin;
        let d = self.packed.grid_dims;
        let lo = DVec3::new(o.x as f64 * n, 0.0, o.z as f64 * n);
        (lo, lo + DVec3::new(d[0] as f64 * n, n, d[1] as f64 * n))
    }

    /// First hit of `origin + t·dir`, `0 ≤ t ≤ max_dist` (`dir` need not be unit; `t` is a
    /// distance). A ray starting in solid hits at `t = 0`. With `any_hit`, the renderer's shadow-ray
    /// mode: `t` is the entry into the first cell whose segment crosses iso (≤ the first hit).
    pub fn cast(&self, origin: DVec3, dir: DVec3, max_dist: f64, any_hit: bool) -> Option<RayHit> {
        let len = dir.length();
        if !origin.is_finite()
            || len.is_nan()
            || len <= 1e-12
            || !len.is_finite()
            || max_dist.is_nan()
            || max_dist < 0.0
        {
            return None;
        }
        let d = dir / len;
        let s = &self.sampler;
        let normal_at = |p: DVec3| s.normal(p).unwrap_or(-d);
        if s.is_solid(origin) {
            return Some(RayHit {
                t: 0.0,
                point: origin,
                normal: normal_at(origin),
            });
        }
        let (lo, hi) = self.world_box();
        let (t0, t1) = slab(origin, d, lo, hi, 0.0, max_dist);
        if t0 > t1 {
            return None;
        }
        // Clamped: rounding must not put the entry point outside the box it enters.
        let entry = (origin + d * t0).clamp(lo, hi);
        if t0 > 0.0 && s.is_solid(entry) {
            // Entering the world through a face cut through solid (the renderer would report where
            // the ray leaves the solid): the hit is the face, with its outward normal.
            let mut normal = -d;
            let eps = 1e-9 * (1.0 + entry.abs().max_element());
            for i in 0..3 {
                if (entry[i] - lo[i]).abs() <= eps {
                    normal = -DVec3::AXES[i];
                } else if (entry[i] - hi[i]).abs() <= eps {
                    normal = DVec3::AXES[i];
                }
            }
            return Some(RayHit {
                t: t0,
                point: entry,
                normal,
            });
        }
        let fo = entry.floor();
        let f = FrameUniform {
            frame_origin: [fo.x as i32, fo.y as i32, fo.z as i32, 0],
            grid: [
                self.packed.grid_origin.x,
                self.packed.grid_origin.z,
                self.packed.grid_dims[0] as i32,
                self.packed.grid_dims[1] as i32,
            ],
            chunk_size: s.n as u32,
            max_steps: self.max_steps,
            iso: s.world.desc.iso,
            method: self.method.code(),
            neubauer_iters: self.method.iterations(),
            flags: FLAG_OCCUPANCY | FLAG_TIGHT_BOX | FLAG_BRICKS,
            precision: s.precision.code(),
            normal_eps: NORMAL_EPS as f32,
            ..Default::default()
        };
        let view = SceneView {
            records: &self.packed.records,
            grid: &self.packed.grid,
            occupancy: &self.occupancy,
            pages: &self.pages,
        };
        let ray = Ray {
            o: (entry - fo).as_vec3(),
            d: normalize3(d.as_vec3()),
        };
        let mut steps = 0;
        let h = trace_world(&f, &view, &ray, 0.0, (t1 - t0) as f32, any_hit, &mut steps)?;
        let t = t0 + h.t as f64;
        let point = origin + d * t;
        Some(RayHit {
            t,
            point,
            normal: normal_at(point),
        })
    }
}

/// [`RayCaster::cast`] on a caster built for this one ray (build a [`RayCaster`] for many).
pub fn raycast(
    world: &World,
    origin: DVec3,
    dir: DVec3,
    max_dist: f64,
    any_hit: bool,
) -> Option<RayHit> {
    RayCaster::new(world)?.cast(origin, dir, max_dist, any_hit)
}

/// Slab test of `a + t·d`, `t ∈ [t_lo, t_hi]`, against the box `[lo, hi]`: `(t0, t1)`, empty when
/// `t0 > t1`.
fn slab(a: DVec3, d: DVec3, lo: DVec3, hi: DVec3, t_lo: f64, t_hi: f64) -> (f64, f64) {
    let (mut t0, mut t1) = (t_lo, t_hi);
    for i in 0..3 {
        if d[i].abs() < 1e-300 {
            if a[i] < lo[i] || a[i] > hi[i] {
                return (1.0, 0.0);
            }
        } else {
            let inv = 1.0 / d[i];
            let ta = (lo[i] - a[i]) * inv;
            let tb = (hi[i] - a[i]) * inv;
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    (t0, t1)
}

// ---------------------------------------------------------------------------------------------
// Shapes
// ---------------------------------------------------------------------------------------------

/// A vertical capsule: the points within `radius` of the segment from `base` to `base + axis·ŷ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    /// Centre of the lower sphere.
    pub base: DVec3,
    /// Length of the vertical axis (≥ 0; 0 is a sphere).
    pub axis: f64,
    /// Radius (> 0).
    pub radius: f64,
}

impl Capsule {
    pub fn sphere(center: DVec3, radius: f64) -> Capsule {
        Capsule {
            base: center,
            axis: 0.0,
            radius,
        }
    }

    /// A standing capsule with its lowest point at `feet` and total height `height` (≥ 2·radius).
    pub fn standing(feet: DVec3, height: f64, radius: f64) -> Capsule {
        Capsule {
            base: feet + DVec3::Y * radius,
            axis: (height - 2.0 * radius).max(0.0),
            radius,
        }
    }

    /// The lowest point.
    pub fn feet(&self) -> DVec3 {
        self.base - DVec3::Y * self.radius
    }

    fn valid(&self) -> bool {
        self.base.is_finite()
            && self.axis.is_finite()
            && self.axis >= 0.0
            && self.radius.is_finite()
            && self.radius > 0.0
    }

    /// Distance from `p` to the axis segment.
    pub fn axis_distance(&self, p: DVec3) -> f64 {
        let y = (p.y - self.base.y).clamp(0.0, self.axis);
        (p - (self.base + DVec3::Y * y)).length()
    }
}

/// Directions of the lower hemisphere pattern (y ≤ 0), ring by ring (computed once).
fn hemisphere() -> &'static [DVec3] {
    static DIRS: OnceLock<Vec<DVec3>> = OnceLock::new();
    DIRS.get_or_init(|| {
        let mut v = Vec::new();
        for (i, &(pol, count)) in HEMI_RINGS.iter().enumerate() {
            let th = pol.to_radians();
            for j in 0..count {
                let az = std::f64::consts::TAU * (j as f64 + 0.5 * (i % 2) as f64) / count as f64;
                v.push(DVec3::new(
                    th.sin() * az.cos(),
                    -th.cos(),
                    th.sin() * az.sin(),
                ));
            }
        }
        v
    })
}

/// Unit directions of a cylinder ring, `(cos, sin)` of its azimuths, straight and staggered by
/// half a step (computed once).
fn ring(staggered: bool) -> &'static [DVec2] {
    static RINGS: OnceLock<[Vec<DVec2>; 2]> = OnceLock::new();
    let r = RINGS.get_or_init(|| {
        [0.0, 0.5].map(|off| {
            (0..CYL_RING)
                .map(|j| {
                    let a = std::f64::consts::TAU * (j as f64 + off) / CYL_RING as f64;
                    DVec2::new(a.cos(), a.sin())
                })
                .collect()
        })
    });
    &r[staggered as usize]
}

/// The surface pattern of a capsule, relative to its base.
#[derive(Clone, Debug)]
struct Shape {
    radius: f64,
    axis: f64,
    /// Radius of the pattern points and of the grid-sample test: `radius · INFLATE`.
    reach: f64,
    /// Every point of the pattern's surface lies within this distance of a pattern point.
    cover: f64,
    /// The first `caps` points are on the hemispheres, the rest on the cylinder.
    caps: usize,
    /// `(sin, cos)` of the angular patch radius of a cap point and of a cylinder point.
    cap_sc: (f64, f64),
    cyl_sc: (f64, f64),
    /// Outward unit normal of the pattern's surface at each point.
    normals: Vec<DVec3>,
    points: Vec<DVec3>,
}

impl Shape {
    /// The shape of a capsule, reused from the last call with the same size on this thread (the
    /// controller asks for the same one every step).
    fn cached(radius: f64, axis: f64) -> Rc<Shape> {
        thread_local! {
            static LAST: RefCell<Option<Rc<Shape>>> = const { RefCell::new(None) };
        }
        LAST.with(|last| {
            let mut last = last.borrow_mut();
            match &*last {
                Some(sh) if sh.radius == radius && sh.axis == axis => sh.clone(),
                _ => {
                    let sh = Rc::new(Shape::new(radius, axis));
                    *last = Some(sh.clone());
                    sh
                }
            }
        })
    }

    fn new(radius: f64, axis: f64) -> Shape {
        let reach = radius * inflate();
        let hemi = hemisphere();
        let mut points = Vec::with_capacity(2 * hemi.len() + 8 * CYL_RING);
        let equator = hemi.len() - CYL_RING;
        for d in hemi {
            points.push(*d * reach);
        }
        for (i, d) in hemi.iter().enumerate() {
            // With no axis, the two equators coincide.
            if axis == 0.0 && i >= equator {
                continue;
            }
            points.push(DVec3::new(d.x, -d.y, d.z) * reach + DVec3::Y * axis);
        }
        let caps = points.len();
        let spacing = radius.min(0.4);
        let gaps = (axis / spacing).ceil() as usize;
        for k in 1..gaps {
            let y = axis * k as f64 / gaps as f64;
            for d in ring(k % 2 == 1) {
                points.push(DVec3::new(d.x * reach, y, d.y * reach));
            }
        }
        // Caps: the chord of the covering angle. Cylinder: half the azimuthal and axial spacings.
        let cap = 2.0 * reach * (0.5 * PATTERN_COVER_DEG.to_radians()).sin();
        let az = 2.0 * reach * (0.5 * std::f64::consts::PI / CYL_RING as f64).sin();
        let cyl = (az * az + 0.25 * (axis / gaps.max(1) as f64).powi(2)).sqrt();
        Shape {
            radius,
            axis,
            reach,
            cover: cap.max(cyl),
            caps,
            cap_sc: (cap / reach).sin_cos(),
            cyl_sc: (cyl / reach).sin_cos(),
            normals: points
                .iter()
                .map(|o| (*o - DVec3::Y * o.y.clamp(0.0, axis)) / reach)
                .collect(),
            points,
        }
    }

    /// Relative box of the shape's pattern and grid-sample test: (lo, hi).
    fn extent(&self) -> (DVec3, DVec3) {
        let r = self.reach;
        (DVec3::splat(-r), DVec3::new(r, self.axis + r, r))
    }

    /// March step of sweeps (voxels).
    fn march(&self) -> f64 {
        (0.5 * self.radius).max(0.01)
    }
}

// ---------------------------------------------------------------------------------------------
// Broad phase and the overlap test
// ---------------------------------------------------------------------------------------------

/// The cells around one sweep piece, classified, and the motion interval in which the shape is
/// within reach of a cell that may hold solid.
#[derive(Debug)]
struct Broad {
    lo: [i32; 3],
    dims: [i32; 3],
    /// Per cell: `CELL_AIR`, `CELL_MAYBE`, `CELL_ABSENT`, or `CELL_LOADED + k` for a cell that may
    /// hold solid whose corners are `corners[k]` (loaded on first use).
    class: Vec<u16>,
    corners: Vec<CellModel>,
    /// Box (world coordinates) of the cells not classified air: points of the box outside it are
    /// air without a look-up.
    solid_lo: DVec3,
    solid_hi: DVec3,
    /// The box of all its cells (world coordinates).
    box_lo: DVec3,
    box_hi: DVec3,
    t_first: f64,
    t_last: f64,
}

/// First `class` value of a loaded cell.
const CELL_LOADED: u16 = 3;

impl Broad {
    /// Cells of the box swept by the shape at `a + t·d`, `t ∈ [0, 1]`.
    fn build(s: &Sampler, sh: &Shape, a: DVec3, d: DVec3) -> Broad {
        let (elo, ehi) = sh.extent();
        let b = a + d;
        let mn = a.min(b) + elo;
        let mx = a.max(b) + ehi;
        let n = s.n;
        let lo = [ifloor(mn.x), ifloor(mn.y).clamp(-1, n), ifloor(mn.z)];
        let hi = [ifloor(mx.x), ifloor(mx.y).clamp(-1, n), ifloor(mx.z)];
        let dims = [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1];
        let cells = (dims[0] as i64 * dims[1] as i64 * dims[2] as i64).max(0) as usize;
        // The buffers of an earlier box of this sampler (no allocation per overlap test).
        let (mut class, mut corners) = s.pool.borrow_mut().take().unwrap_or_default();
        class.clear();
        class.resize(cells, CELL_AIR as u16);
        corners.clear();
        let (mut t_first, mut t_last) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut solid_lo, mut solid_hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        let r = sh.reach;
        let mut i = 0;
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    let c = s.cell_class([x, y, z]);
                    class[i] = c as u16;
                    i += 1;
                    if c == CELL_AIR {
                        continue;
                    }
                    let cell = DVec3::new(x as f64, y as f64, z as f64);
                    solid_lo = solid_lo.min(cell);
                    solid_hi = solid_hi.max(cell + DVec3::ONE);
                    if c != CELL_MAYBE {
                        continue;
                    }
                    // Positions of the base from which the shape reaches the cell (a superset).
                    let blo = DVec3::new(x as f64 - r, y as f64 - sh.axis - r, z as f64 - r);
                    let bhi =
                        DVec3::new(x as f64 + 1.0 + r, y as f64 + 1.0 + r, z as f64 + 1.0 + r);
                    let (t0, t1) = slab(a, d, blo, bhi, 0.0, 1.0);
                    if t0 <= t1 {
                        t_first = t_first.min(t0);
                        t_last = t_last.max(t1);
                    }
                }
            }
        }
        Broad {
            lo,
            dims,
            class,
            corners,
            solid_lo,
            solid_hi,
            box_lo: DVec3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64),
            box_hi: DVec3::new((hi[0] + 1) as f64, (hi[1] + 1) as f64, (hi[2] + 1) as f64),
            t_first,
            t_last,
        }
    }

    /// Hands the buffers back to the sampler for the next box.
    fn recycle(self, s: &Sampler) {
        *s.pool.borrow_mut() = Some((self.class, self.corners));
    }

    #[inline]
    fn index(&self, c: [i32; 3]) -> Option<usize> {
        let r = [c[0] - self.lo[0], c[1] - self.lo[1], c[2] - self.lo[2]];
        ((0..3).all(|k| r[k] >= 0 && r[k] < self.dims[k]))
            .then(|| (r[0] + self.dims[0] * (r[1] + self.dims[1] * r[2])) as usize)
    }

    /// The corners of cell `c` of the box: `Some(None)` for an air cell, `None` outside the box or
    /// the world.
    #[inline]
    fn cell_corners(&mut self, s: &Sampler, c: [i32; 3]) -> Option<Option<CellModel>> {
        let i = self.index(c)?;
        let k = self.class[i];
        if k == CELL_AIR as u16 {
            return Some(None);
        }
        if k >= CELL_LOADED {
            return Some(Some(self.corners[(k - CELL_LOADED) as usize]));
        }
        if k == CELL_MAYBE as u16 && self.corners.len() < (u16::MAX - CELL_LOADED) as usize {
            let v = CellModel::new(&s.corners(c)?);
            self.class[i] = CELL_LOADED + self.corners.len() as u16;
            self.corners.push(v);
            return Some(Some(v));
        }
        None
    }

    /// Whether `p` lies in the box but outside every cell that may hold solid (a few compares).
    #[inline(always)]
    fn quick_air(&self, p: DVec3) -> bool {
        let in_box = p.cmpge(self.box_lo) & p.cmplt(self.box_hi);
        let in_solid = p.cmpge(self.solid_lo) & p.cmplt(self.solid_hi);
        in_box.all() && !in_solid.all()
    }

    /// Density and gradient at `p`: `Err(())` where `p` provably lies in air (a resident cell
    /// classified air, whether in the box or not), `Ok(None)` outside the world.
    #[inline]
    fn field(&mut self, s: &Sampler, p: DVec3) -> Result<Option<(f64, DVec3)>, ()> {
        if self.quick_air(p) {
            return Err(());
        }
        self.field_past_quick_air(s, p)
    }

    /// [`Broad::field`] at a point that `quick_air` did not place in air.
    #[inline]
    fn field_past_quick_air(&mut self, s: &Sampler, p: DVec3) -> Result<Option<(f64, DVec3)>, ()> {
        match self.probe_past_quick_air(s, p) {
            Probe::Air => Err(()),
            Probe::Cell(cell) => Ok(Some(cell.field(p))),
            Probe::Other(v) => Ok(v),
        }
    }

    /// What [`Broad::field_past_quick_air`] finds at `p`: a cell of the box that may hold solid,
    /// with its corners, where the answer is that cell's trilinear field.
    #[inline]
    fn probe_past_quick_air(&mut self, s: &Sampler, p: DVec3) -> Probe {
        let c = [ifloor(p.x), ifloor(p.y), ifloor(p.z)];
        let Some(i) = self.index(c) else {
            // Outside the box: the same answer from the sampler, so that results do not depend
            // on the box a query came with.
            if s.cell_class(c) == CELL_AIR {
                return Probe::Air;
            }
            return Probe::Other(s.density_and_gradient(p));
        };
        let mut k = self.class[i];
        if k == CELL_MAYBE as u16 && self.corners.len() < (u16::MAX - CELL_LOADED) as usize {
            if let Some(v) = s.corners(c) {
                k = CELL_LOADED + self.corners.len() as u16;
                self.corners.push(CellModel::new(&v));
                self.class[i] = k;
            }
        }
        match k {
            k if k == CELL_AIR as u16 => Probe::Air,
            k if k >= CELL_LOADED => {
                Probe::Cell(PointCell::new(c, self.corners[(k - CELL_LOADED) as usize]))
            }
            _ => Probe::Other(s.density_and_gradient(p)),
        }
    }
}

/// What the broad phase finds at a point.
enum Probe {
    /// Provably air.
    Air,
    /// In a cell that may hold solid: the field is the cell's.
    Cell(PointCell),
    /// Elsewhere (absent cells, outside the world): the sampler's answer.
    Other(Option<(f64, DVec3)>),
}

/// A cell that may hold solid, with its corners: the box `[lo, hi)` of the cell in world
/// coordinates (integers, so `p − lo` is the fraction `p − ⌊p⌋` of [`Broad::field`], the same
/// to the last bit) and its model.
#[derive(Clone, Copy, Debug)]
struct PointCell {
    lo: DVec3,
    hi: DVec3,
    model: CellModel,
}

impl PointCell {
    /// No cell: contains no point.
    const NONE: PointCell = PointCell {
        lo: DVec3::INFINITY,
        hi: DVec3::NEG_INFINITY,
        model: CellModel {
            c: [0.0; 4],
            e: [0.0; 4],
        },
    };

    #[inline]
    fn new(c: [i32; 3], model: CellModel) -> PointCell {
        let lo = DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64);
        PointCell {
            lo,
            hi: lo + DVec3::ONE,
            model,
        }
    }

    #[inline(always)]
    fn contains(&self, p: DVec3) -> bool {
        (p.cmpge(self.lo) & p.cmplt(self.hi)).all()
    }

    /// Density and gradient at `p` in the cell (which holds it).
    #[inline(always)]
    fn field(&self, p: DVec3) -> (f64, DVec3) {
        cell_trilinear_grad(&self.model, (p - self.lo).to_array())
    }
}

/// The cell each pattern point of one shape was last found in (a [`PointCell`] per point), kept
/// by the sampler from one overlap test to the next: the controller's consecutive tests lie a few
/// hundredths of a voxel apart, so most points are still in the cell they were in, and two
/// compares replace the point's cell look-up (its floors, the box index, the class). A cell that
/// may hold solid has the same corners and the same answer whichever box finds it (module docs),
/// so the result is the same to the last bit.
///
/// It also keeps the pattern point whose field or patch search last blocked a test that asked
/// only whether its position is blocked (`hint`): the next such test looks there first.
#[derive(Clone, Debug, Default)]
struct PointCells {
    /// The shape's radius and axis (bits) the cells are for.
    shape: [u64; 2],
    cells: Vec<PointCell>,
    /// The pattern points that last blocked, the latest first (`None` before any did).
    hints: [Option<usize>; HINTS],
}

impl PointCells {
    /// The cells of the pattern of `sh` (forgotten when the shape changes, and the hint with
    /// them).
    fn of(&mut self, sh: &Shape) -> &mut PointCells {
        let shape = [sh.radius.to_bits(), sh.axis.to_bits()];
        if self.shape != shape || self.cells.len() != sh.points.len() {
            self.shape = shape;
            self.cells.clear();
            self.cells.resize(sh.points.len(), PointCell::NONE);
            self.hints = [None; HINTS];
        }
        self
    }

    /// Pattern point `i` blocked: the first hint from now on.
    fn blocked_at(&mut self, i: usize) {
        let k = self
            .hints
            .iter()
            .position(|&h| h == Some(i))
            .unwrap_or(HINTS - 1);
        self.hints[..=k].rotate_right(1);
        self.hints[0] = Some(i);
    }
}

/// Pattern points a test asked only whether it is blocked tries first.
const HINTS: usize = 2;

/// The overlap test's result at one position: the largest `density − iso` over the evaluated
/// points (`-∞` when every point is provably air) and where it was found. A test asked only
/// whether the position is blocked may stop at the first point that blocks it: then it is not
/// `full`, and `g` and `worst` are that point's (only [`Eval::blocked`] may be read). A free
/// position's test is always full.
#[derive(Clone, Copy, Debug)]
struct Eval {
    g: f64,
    worst: DVec3,
    full: bool,
}

impl Eval {
    fn blocked(&self) -> bool {
        self.g >= 0.0
    }
}

/// The largest `density − iso` of a run of points and the first point with it.
#[derive(Clone, Copy, Debug)]
struct Best {
    g: f64,
    worst: DVec3,
}

impl Best {
    fn none(base: DVec3) -> Best {
        Best {
            g: f64::NEG_INFINITY,
            worst: base,
        }
    }

    #[inline]
    fn see(&mut self, v: f64, q: DVec3) {
        if v > self.g {
            self.g = v;
            self.worst = q;
        }
    }

    /// The best of this run followed by `later` (the same as seeing their points in that order).
    fn then(self, later: Best) -> Best {
        if later.g > self.g {
            later
        } else {
            self
        }
    }

    fn eval(self, full: bool) -> Eval {
        Eval {
            g: self.g,
            worst: self.worst,
            full,
        }
    }
}

/// What a [`Sampler`] learnt about its world that a later sampler on the same world unchanged
/// may start with: its overlap tests and the cells of its pattern points; and its buffers, which
/// any later sampler may reuse (no allocation per step).
#[derive(Clone, Debug, Default)]
struct Kept {
    /// The world (stamp and settings) it was learnt on.
    world: Option<(u64, crate::world::WorldDesc)>,
    memo: EvalMemo,
    cells: PointCells,
    pool: Option<BroadBuffers>,
    scratch: EvalScratch,
}

/// Overlap tests run at most this many positions ago are remembered.
const MEMO_SIZE: usize = 32;

/// The last [`MEMO_SIZE`] overlap tests on one world with one shape: the base (its bits) and the
/// result. The test is a function of the world, the shape and the base alone (the broad-phase
/// box a position comes with only caches cells and never changes an answer; module docs), so a
/// base tested again gets the stored result, the same to the last bit. The controller tests the
/// same base again where it is held: a walker wedged against a wall repeats the sweeps of one
/// collide-and-slide pass in the next, and of one substep in the next.
#[derive(Clone, Default)]
struct EvalMemo {
    /// The shape's radius and axis (bits).
    shape: [u64; 2],
    /// A ring: `next` is overwritten next once it is full.
    entries: Vec<([u64; 3], Eval)>,
    next: usize,
}

impl std::fmt::Debug for EvalMemo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "EvalMemo({} entries)", self.entries.len())
    }
}

impl EvalMemo {
    fn clear(&mut self) {
        self.entries.clear();
        self.next = 0;
    }

    fn key(sh: &Shape, base: DVec3) -> ([u64; 2], [u64; 3]) {
        (
            [sh.radius.to_bits(), sh.axis.to_bits()],
            base.to_array().map(f64::to_bits),
        )
    }

    /// A stored test at `base`, a full one where `full` is asked for.
    #[inline]
    fn get(&self, sh: &Shape, base: DVec3, full: bool) -> Option<Eval> {
        let (shape, b) = EvalMemo::key(sh, base);
        if shape != self.shape {
            return None;
        }
        self.entries
            .iter()
            .find(|(k, e)| *k == b && (e.full || !full))
            .map(|(_, e)| *e)
    }

    fn put(&mut self, sh: &Shape, base: DVec3, e: Eval) {
        let (shape, b) = EvalMemo::key(sh, base);
        if shape != self.shape {
            self.clear();
            self.shape = shape;
        }
        if self.entries.len() < MEMO_SIZE {
            self.entries.push((b, e));
        } else {
            self.entries[self.next] = (b, e);
            self.next = (self.next + 1) % MEMO_SIZE;
        }
    }
}

/// One projected gradient ascent of [`ascend`] in progress: from a pattern point found in slot
/// `slot` of the test's [`EvalScratch::found`].
#[derive(Clone, Copy, Debug)]
struct Climb {
    slot: usize,
    /// The best point so far, its density and gradient.
    x: DVec3,
    f: f64,
    g: DVec3,
    /// The outward normal and the ascent direction at `x`, kept while steps are refused (`x` and
    /// `g` unchanged, so they would come out the same): valid where `dirs`.
    u: DVec3,
    t: DVec3,
    dirs: bool,
    /// The point this step tries.
    y: DVec3,
    /// The cell of the pattern point it starts from.
    cell: PointCell,
    done: bool,
}

impl Climb {
    fn new(slot: usize, (x, f, g): (DVec3, f64, DVec3), cell: PointCell) -> Climb {
        Climb {
            slot,
            x,
            f,
            g,
            u: DVec3::ZERO,
            t: DVec3::ZERO,
            dirs: false,
            y: x,
            cell,
            done: false,
        }
    }
}

/// The buffers of one overlap test: every pattern point evaluated, in the pattern's order (where
/// its patch search ended and the density there), and the patch searches.
#[derive(Clone, Debug, Default)]
struct EvalScratch {
    found: Vec<(DVec3, f64)>,
    /// The density gradient at each point of `found` and the point's index in the pattern.
    grads: Vec<(DVec3, usize)>,
    climbs: Vec<Climb>,
}

/// Projected gradient ascents of the density on the pattern's surface (radius `reach` around the
/// axis), each from its pattern point `x`, with steps `h/2, h/4, …`: the local maxima between
/// pattern points. Points in a climb's `cell` (the cell of its pattern point, as a rule) are
/// evaluated there without a look-up, the same field as [`Broad::field`]'s.
///
/// The climbs run side by side, one step of all of them at a time: each is a chain of square
/// roots and divisions, and independent chains overlap on the CPU. Each climb does the operations
/// of an ascent on its own, so it ends where that would, to the last bit.
///
/// With `stop`, the first climb to reach iso ends them all and is returned.
fn ascend(
    s: &Sampler,
    sh: &Shape,
    broad: &mut Broad,
    base: DVec3,
    climbs: &mut [Climb],
    h: f64,
    stop: bool,
) -> Option<Climb> {
    let axis_point = |p: DVec3| base + DVec3::Y * (p.y - base.y).clamp(0.0, sh.axis);
    let mut step = 0.5 * h;
    for _ in 0..ASCENT_STEPS {
        // Each stage for every climb before the next stage: the stages of one climb depend on
        // each other, those of different climbs do not.
        for c in climbs.iter_mut().filter(|c| !c.done && !c.dirs) {
            match (c.x - axis_point(c.x)).try_normalize() {
                Some(u) => c.u = u,
                None => c.done = true,
            }
        }
        for c in climbs.iter_mut().filter(|c| !c.done && !c.dirs) {
            match (c.g - c.u * c.g.dot(c.u)).try_normalize() {
                Some(t) => (c.t, c.dirs) = (t, true),
                None => c.done = true,
            }
        }
        let mut live = false;
        for c in climbs.iter_mut().filter(|c| !c.done) {
            let y0 = c.x + c.t * step;
            let a0 = axis_point(y0);
            c.y = a0 + (y0 - a0).try_normalize().unwrap_or(c.u) * sh.reach;
            live = true;
        }
        if !live {
            break;
        }
        for c in climbs.iter_mut().filter(|c| !c.done) {
            let field = if c.cell.contains(c.y) {
                Ok(Some(c.cell.field(c.y)))
            } else {
                broad.field(s, c.y)
            };
            if let Ok(Some((fy, gy))) = field {
                if fy > c.f {
                    (c.x, c.f, c.g) = (c.y, fy, gy);
                    c.dirs = false;
                    if c.f >= s.iso {
                        if stop {
                            return Some(*c);
                        }
                        c.done = true;
                    }
                }
            }
        }
        step *= 0.5;
    }
    None
}

/// How much a linear field with gradient `g` rises over the patch of a pattern point whose outward
/// normal is `u`: the patch as a cap of angular radius `α` (given as `(sin α, cos α)`) on the sphere
/// of radius `reach`,
/// whose highest point is where the cap comes nearest to the direction of `g`.
#[inline]
fn linear_rise(g: DVec3, u: DVec3, (st, ct): (f64, f64), reach: f64) -> f64 {
    let gl = g.length();
    if gl < 1e-300 {
        return 0.0;
    }
    let ca = (g.dot(u) / gl).clamp(-1.0, 1.0);
    let top = if ca >= ct {
        1.0
    } else {
        ca * ct + (1.0 - ca * ca).sqrt() * st
    };
    reach * gl * (top - ca)
}

/// Whether [`linear_rise`] is certainly below `gap` (> 0), without its square roots and division:
/// the rise is at most `reach·(|g| − g·u)` (the top of the cap is at most 1), so it is below `gap`
/// where `reach·|g| < gap + reach·g·u`. The margins (relative 1e-9, absolute 1e-12) are far above
/// the rounding of `linear_rise`, so the shortcut never decides otherwise than the full test.
#[inline]
fn rise_surely_below(g: DVec3, g2: f64, u: DVec3, reach: f64, gap: f64) -> bool {
    let b = gap - 1e-12 + reach * g.dot(u);
    b > 0.0 && reach * reach * g2 * (1.0 + 1e-9) < b * b
}

/// Whether [`linear_rise`]` ≥ gap` (gap > 0): decided without its square roots and division where
/// the answer is clear by a margin, by the full computation otherwise, so always the same answer.
///
/// With `G = reach·|g|` and `θ` the angle between `g` and `u`, the rise is
/// `G·(cos(max(θ − α, 0)) − cos θ)` and `rise − gap = X − Y`: `X = G`, `Y = gap + reach·g·u`
/// where `θ ≤ α`, `X = reach·sin α·√(|g|² − (g·u)²)`, `Y = gap + reach·(g·u)·(1 − cos α)`
/// elsewhere (the two agree on the edge `θ = α`), so `rise ≥ gap` is `X ≥ Y`, compared as
/// squares. `linear_rise`
/// computes the rise within `3e-8·G` of its exact value from the same `g·u` and `|g|²` (the worst
/// case: its `√(1 − cos²θ)` near `θ = π`, off by `√(6ε)`); the squares decide only where `X − Y`
/// is at least `1e-6·G` either way (`X² − Y² ≥ κ·Y² + λ·G²` implies `X − Y ≥ μ·G` for
/// `λ ≥ μ²/κ + μ²`: here `κ = μ = 1e-6`, `λ = 2e-6`), far beyond both roundings.
#[inline]
fn rise_reaches(g: DVec3, g2: f64, u: DVec3, sc: (f64, f64), reach: f64, gap: f64) -> bool {
    rise_reaches_clearly(g, g2, u, sc, reach, gap)
        .unwrap_or_else(|| linear_rise(g, u, sc, reach) >= gap)
}

/// The answer of [`rise_reaches`] where the squares decide it, `None` where they do not.
#[inline]
fn rise_reaches_clearly(
    g: DVec3,
    g2: f64,
    u: DVec3,
    (st, ct): (f64, f64),
    reach: f64,
    gap: f64,
) -> Option<bool> {
    const KAPPA: f64 = 1e-6;
    const LAMBDA: f64 = 2e-6;
    // `Y < 0`: the rise is at least `−Y`; decided where `−Y ≥ 2e-6·G`.
    const NEGATIVE: f64 = 4e-12;
    let d = g.dot(u);
    let s2 = reach * reach * g2;
    // Tiny or huge gradients (subnormal squares, overflow) go the long way.
    if (1e-200..1e200).contains(&g2) {
        let (x2, y) = if d >= 0.0 && d * d >= ct * ct * g2 {
            (s2, gap + reach * d)
        } else {
            (
                reach * reach * st * st * (g2 - d * d),
                gap + reach * d * (1.0 - ct),
            )
        };
        let y2 = y * y;
        if y >= 0.0 {
            if x2 >= y2 * (1.0 + KAPPA) + LAMBDA * s2 {
                return Some(true);
            }
            if y2 >= x2 * (1.0 + KAPPA) + LAMBDA * s2 {
                return Some(false);
            }
        } else if y2 >= NEGATIVE * s2 {
            return Some(true);
        }
    }
    None
}

/// The overlap test of the shape at `base`: the sampler's memo where it has run there, else
/// [`eval_points`]; with `full` false, only whether `base` is blocked is asked for.
fn eval(s: &Sampler, sh: &Shape, broad: &mut Broad, base: DVec3, full: bool) -> Eval {
    let full = full || !s.partial_tests;
    if let Some(e) = s.memo.borrow().get(sh, base, full) {
        return e;
    }
    let e = eval_points(s, sh, broad, base, full);
    s.memo.borrow_mut().put(sh, base, e);
    e
}

/// The overlap test proper (module docs): the pattern points and their patch searches, the
/// world's cut planes, and the grid samples within reach. With `full` false it stops at the
/// first value that blocks, looking at the cheap parts first (grid samples, cut planes, the
/// pattern points themselves, then their patch searches); where nothing blocks, the result is
/// the full test's.
fn eval_points(s: &Sampler, sh: &Shape, broad: &mut Broad, base: DVec3, full: bool) -> Eval {
    if full {
        // Without `stop` the pattern runs to its end (`Ok`).
        let points = match pattern_points(s, sh, broad, base, false) {
            Ok(b) | Err(b) => b,
        };
        let planes = cut_planes(s, sh, base);
        return points
            .then(planes)
            .then(grid_samples(s, sh, broad, base))
            .eval(true);
    }
    if let Some(blocking) = hinted_block(s, sh, broad, base) {
        return blocking.eval(false);
    }
    let grid = grid_samples(s, sh, broad, base);
    if grid.g >= 0.0 {
        return grid.eval(false);
    }
    let planes = cut_planes(s, sh, base);
    if planes.g >= 0.0 {
        return planes.eval(false);
    }
    match pattern_points(s, sh, broad, base, true) {
        Err(blocking) => blocking.eval(false),
        Ok(points) => points.then(planes).then(grid).eval(true),
    }
}

/// The field at pattern point `p`, kept in `cell`: `None` where the test skips the point (provably
/// air, or outside the world).
#[inline(always)]
fn point_field(
    s: &Sampler,
    broad: &mut Broad,
    cell: &mut PointCell,
    p: DVec3,
) -> Option<(f64, DVec3)> {
    // Still in the cell of the last test, or else looked up (and remembered if it may hold
    // solid): the same field either way.
    if cell.contains(p) {
        return Some(cell.field(p));
    }
    if broad.quick_air(p) {
        return None;
    }
    match broad.probe_past_quick_air(s, p) {
        Probe::Air | Probe::Other(None) => None,
        Probe::Other(Some(v)) => Some(v),
        Probe::Cell(c) => {
            *cell = c;
            Some(c.field(p))
        }
    }
}

/// Whether the patch of pattern point `i`, below iso by `gap` with density gradient `grad`
/// there, is searched (module docs).
#[inline(always)]
fn patch_searched(sh: &Shape, i: usize, gap: f64, grad: DVec3) -> bool {
    let u = &sh.normals[i];
    let g2 = grad.length_squared();
    // The rise over a patch is at most reach·|∇|·(1 − cos α) ≤ 2·reach·|∇|.
    let maybe = gap <= ASCENT_BAND || gap * gap <= 4.0 * sh.reach * sh.reach * g2;
    if !maybe {
        return false;
    }
    let sc = if i < sh.caps { sh.cap_sc } else { sh.cyl_sc };
    gap <= ASCENT_BAND
        || (!rise_surely_below(grad, g2, *u, sh.reach, gap)
            && rise_reaches(grad, g2, *u, sc, sh.reach, gap))
}

/// For a test asked only whether `base` is blocked: the pattern point that blocked the last
/// such test (`PointCells::hint`), alone, with its patch search where the full test runs one.
/// A wedged walker's consecutive tests are nearly always blocked by the same point, so one point
/// and one search replace the whole pattern's. The point's field and its search are those of
/// [`pattern_points`] (a search's steps depend on its own point alone), so a value that blocks
/// here blocks there too, and the answer is the same; where it does not block, the test goes on
/// as if it had not looked.
#[inline(never)]
fn hinted_block(s: &Sampler, sh: &Shape, broad: &mut Broad, base: DVec3) -> Option<Best> {
    let mut cells = s.cells.borrow_mut();
    let cells = cells.of(sh);
    for k in 0..HINTS {
        let Some(i) = cells.hints[k] else {
            break;
        };
        if let Some(b) = point_blocks(s, sh, broad, &mut cells.cells[i], i, base) {
            cells.blocked_at(i);
            return Some(b);
        }
    }
    None
}

/// What [`hinted_block`] finds at pattern point `i`.
fn point_blocks(
    s: &Sampler,
    sh: &Shape,
    broad: &mut Broad,
    cell: &mut PointCell,
    i: usize,
    base: DVec3,
) -> Option<Best> {
    let p = base + sh.points[i];
    let (f, grad) = point_field(s, broad, cell, p)?;
    if f >= s.iso {
        return Some(Best {
            g: f - s.iso,
            worst: p,
        });
    }
    if !patch_searched(sh, i, s.iso - f, grad) {
        return None;
    }
    let mut climb = [Climb::new(0, (p, f, grad), *cell)];
    ascend(s, sh, broad, base, &mut climb, sh.cover, true).map(|c| Best {
        g: c.f - s.iso,
        worst: c.x,
    })
}

/// The pattern points of the test and their patch searches. With `stop`, the first value that
/// blocks ends it (`Err`), and its pattern point becomes the hint of the next such test.
fn pattern_points(
    s: &Sampler,
    sh: &Shape,
    broad: &mut Broad,
    base: DVec3,
    stop: bool,
) -> Result<Best, Best> {
    let h = sh.cover;
    let mut kept = s.cells.borrow_mut();
    let kept = kept.of(sh);
    let cells = &mut kept.cells;
    let mut scratch = s.scratch.borrow_mut();
    let EvalScratch {
        found,
        grads,
        climbs,
    } = &mut *scratch;
    found.clear();
    grads.clear();
    climbs.clear();
    // First the field at every point, then which patches to search: the fields of successive
    // points are independent and overlap on the CPU, where a branch on each point's tests would
    // wait for its field (and be mispredicted, as which way it goes depends on the terrain).
    for (i, (o, cell)) in sh.points.iter().zip(cells.iter_mut()).enumerate() {
        let p = base + *o;
        let Some((f, grad)) = point_field(s, broad, cell, p) else {
            continue;
        };
        if stop && f >= s.iso {
            kept.blocked_at(i);
            return Err(Best {
                g: f - s.iso,
                worst: p,
            });
        }
        found.push((p, f));
        grads.push((grad, i));
    }
    for (slot, (&(p, f), &(grad, i))) in found.iter().zip(grads.iter()).enumerate() {
        // Could the surface cross this point's patch? Then search it (module docs).
        if f < s.iso && patch_searched(sh, i, s.iso - f, grad) {
            climbs.push(Climb::new(slot, (p, f, grad), cells[i]));
        }
    }
    // The patch searches, side by side; then the largest value, the first point with it.
    if !climbs.is_empty() {
        if let Some(c) = ascend(s, sh, broad, base, climbs, h, stop) {
            kept.blocked_at(grads[c.slot].1);
            return Err(Best {
                g: c.f - s.iso,
                worst: c.x,
            });
        }
        for c in climbs.iter() {
            found[c.slot] = (c.x, c.f);
        }
    }
    let mut best = Best::none(base);
    for &(q, f) in found.iter() {
        best.see(f - s.iso, q);
    }
    Ok(best)
}

/// The world's cut planes of the test: its top and bottom, and the chunk faces beside chunks
/// that are not resident.
fn cut_planes(s: &Sampler, sh: &Shape, base: DVec3) -> Best {
    let mut best = Best::none(base);
    // The world's top and bottom cut solid flat at y = n and y = 0; the rim where a cut meets a
    // terrain surface is a sharp convex edge the pattern can miss, so where the capsule crosses
    // either plane, its circle there is sampled.
    for plane in [0.0, s.n as f64] {
        let dy = (base.y - plane).max(plane - (base.y + sh.axis)).max(0.0);
        if dy >= sh.reach {
            continue;
        }
        let rho = (sh.reach * sh.reach - dy * dy).sqrt();
        for d in ring(false) {
            let p = DVec3::new(base.x + rho * d.x, plane, base.z + rho * d.y);
            if let Some(f) = s.density(p) {
                best.see(f - s.iso, p);
            }
        }
    }
    // The chunk faces x = k·n and z = k·n cut solid flat too where the chunk beyond is not
    // resident (the world's sides): the same sharp rim. Where the capsule crosses such a plane,
    // the outline of its section there (a flat capsule: two half circles and two vertical sides)
    // is sampled, a hair to each side of the plane so that the resident side answers.
    let nf = s.n as f64;
    for across in [0usize, 2] {
        let c = if across == 0 { base.x } else { base.z };
        let (k0, k1) = (
            ((c - sh.reach) / nf).ceil() as i64,
            ((c + sh.reach) / nf).floor() as i64,
        );
        for k in k0..=k1 {
            let plane = k as f64 * nf;
            let d = (plane - c).abs();
            if d >= sh.reach {
                continue;
            }
            let rho = (sh.reach * sh.reach - d * d).sqrt();
            let sides = (sh.axis / 0.4).ceil().max(1.0) as usize;
            let outline = ring(false)
                .iter()
                .map(|dir| {
                    let y = if dir.y < 0.0 {
                        base.y
                    } else {
                        base.y + sh.axis
                    };
                    (rho * dir.x, y + rho * dir.y)
                })
                .chain((0..=sides).flat_map(|i| {
                    let y = base.y + sh.axis * i as f64 / sides as f64;
                    [(-rho, y), (rho, y)]
                }));
            for (u, y) in outline {
                for side in [-1e-9, 1e-9] {
                    let p = if across == 0 {
                        DVec3::new(plane + side, y, base.z + u)
                    } else {
                        DVec3::new(base.x + u, y, plane + side)
                    };
                    if let Some(f) = s.density(p) {
                        best.see(f - s.iso, p);
                    }
                }
            }
        }
    }
    best
}

/// The grid samples within reach of the axis.
fn grid_samples(s: &Sampler, sh: &Shape, broad: &mut Broad, base: DVec3) -> Best {
    let mut best = Best::none(base);
    let r = sh.reach;
    let r2 = r * r;
    let n = s.n;
    let (x0, x1) = ((base.x - r).ceil() as i32, (base.x + r).floor() as i32);
    let (z0, z1) = ((base.z - r).ceil() as i32, (base.z + r).floor() as i32);
    let y0 = ((base.y - r).ceil() as i32).max(0);
    let y1 = ((base.y + sh.axis + r).floor() as i32).min(n);
    for y in y0..=y1 {
        let dy = y as f64 - (y as f64).clamp(base.y, base.y + sh.axis);
        for z in z0..=z1 {
            let dz = z as f64 - base.z;
            for x in x0..=x1 {
                let dx = x as f64 - base.x;
                if dx * dx + dy * dy + dz * dz > r2 {
                    continue;
                }
                // The sample is corner 0 (corner 2 at the top) of this cell: air proves it below
                // iso, and a loaded cell has its value.
                let cell = [x, y.min(n - 1), z];
                let value = match broad.cell_corners(s, cell) {
                    Some(None) => continue,
                    Some(Some(k)) => Some(k.c[if y == n { 1 } else { 0 }]),
                    None => s.vertex([x, y, z]).map(|v| v as f64),
                };
                if let Some(f) = value {
                    best.see(f - s.iso, DVec3::new(x as f64, y as f64, z as f64));
                }
            }
        }
    }
    best
}

/// The full overlap test at `base` with a box of its own.
fn eval_at(s: &Sampler, sh: &Shape, base: DVec3) -> Eval {
    if let Some(e) = s.memo.borrow().get(sh, base, true) {
        return e;
    }
    let mut broad = Broad::build(s, sh, base, DVec3::ZERO);
    let e = eval(s, sh, &mut broad, base, true);
    broad.recycle(s);
    e
}

/// Whether `capsule` overlaps solid (see the module docs for what the test detects).
pub fn overlaps(world: &World, capsule: &Capsule) -> bool {
    if !capsule.valid() {
        return false;
    }
    let s = Sampler::new(world);
    eval_at(
        &s,
        &Shape::cached(capsule.radius, capsule.axis),
        capsule.base,
    )
    .blocked()
}

/// Contact point and outward normal from the worst point of a blocked position.
fn contact(s: &Sampler, sh: &Shape, base: DVec3, e: &Eval) -> (DVec3, DVec3) {
    let q = e.worst;
    let axis_pt = base + DVec3::Y * (q.y - base.y).clamp(0.0, sh.axis);
    let fallback = (axis_pt - q).try_normalize().unwrap_or(DVec3::Y);
    match s.gradient_and_density(q) {
        Some((g, f)) if g.length_squared() > 1e-18 => {
            let l2 = g.length_squared();
            let step = g * ((f - s.iso) / l2);
            let p = if step.length() <= 1.0 { q - step } else { q };
            (p, -g / l2.sqrt())
        }
        _ => (q, fallback),
    }
}

// ---------------------------------------------------------------------------------------------
// Sweeps
// ---------------------------------------------------------------------------------------------

/// Where a swept shape stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepHit {
    /// Fraction of the motion completed, in [0, 1]: the shape at `start + toi·delta` passes the
    /// overlap test, and the first blocked position lies at most [`SWEEP_TOLERANCE`] voxels
    /// further along the motion.
    pub toi: f64,
    /// The shape's base (sphere centre) at `toi`.
    pub position: DVec3,
    /// Contact point: the deepest pattern point of the first blocked position, moved onto the
    /// surface by one Newton step along the gradient.
    pub point: DVec3,
    /// Outward unit surface normal at the contact.
    pub normal: DVec3,
    /// The shape already overlapped solid at the start (`toi` = 0; see [`push_out`]).
    pub started_inside: bool,
}

/// Where a sweep stops, before its contact is worked out (which not every caller needs).
#[derive(Clone, Copy, Debug)]
struct Stop {
    toi: f64,
    position: DVec3,
    /// The first blocked position's base and its overlap test.
    blocked: DVec3,
    e: Eval,
    started_inside: bool,
}

impl Stop {
    fn hit(&self, s: &Sampler, sh: &Shape) -> SweepHit {
        let e = if self.e.full {
            self.e
        } else {
            eval_at(s, sh, self.blocked)
        };
        let (point, normal) = contact(s, sh, self.blocked, &e);
        SweepHit {
            toi: self.toi,
            position: self.position,
            point,
            normal,
            started_inside: self.started_inside,
        }
    }
}

/// Sweeps `sh` from base `a` by `delta`. With `start_free`, the caller vouches that the start
/// passes the overlap test (the controller's invariant) and it is not re-evaluated.
fn sweep(s: &Sampler, sh: &Shape, a: DVec3, delta: DVec3, start_free: bool) -> Option<SweepHit> {
    sweep_stop(s, sh, a, delta, start_free, true).map(|stop| stop.hit(s, sh))
}

/// [`sweep`] up to where it stops, without the contact; with `contact` false its caller will not
/// ask for it (so the stop's test need not be full).
fn sweep_stop(
    s: &Sampler,
    sh: &Shape,
    a: DVec3,
    delta: DVec3,
    start_free: bool,
    contact: bool,
) -> Option<Stop> {
    if !start_free {
        let e = eval_at(s, sh, a);
        if e.blocked() {
            return Some(Stop {
                toi: 0.0,
                position: a,
                blocked: a,
                e,
                started_inside: true,
            });
        }
    }
    let len = delta.length();
    if len.is_nan() || len <= 1e-12 || !len.is_finite() {
        return None;
    }
    // Clip to the world box grown by the shape.
    let (wlo, whi) = match s.world.chunk_bounds() {
        Some((lo, hi)) => {
            let n = s.n as f64;
            (
                DVec3::new(lo.x as f64 * n, 0.0, lo.z as f64 * n),
                DVec3::new(hi.x as f64 * n, n, hi.z as f64 * n),
            )
        }
        None => return None,
    };
    let (elo, ehi) = sh.extent();
    let (c0, c1) = slab(
        a,
        delta,
        wlo - ehi - DVec3::ONE,
        whi - elo + DVec3::ONE,
        0.0,
        1.0,
    );
    if c0 > c1 {
        return None;
    }
    let pieces = (((c1 - c0) * len / MAX_SEGMENT).ceil() as usize).max(1);
    let march = sh.march();
    for k in 0..pieces {
        let u0 = c0 + (c1 - c0) * k as f64 / pieces as f64;
        let u1 = c0 + (c1 - c0) * (k + 1) as f64 / pieces as f64;
        let pa = a + delta * u0;
        let pd = delta * (u1 - u0);
        let plen = pd.length();
        let mut broad = Broad::build(s, sh, pa, pd);
        if broad.t_first > broad.t_last {
            broad.recycle(s);
            continue;
        }
        // Before t_first the shape reaches no cell that may hold solid: free.
        let mut ta = broad.t_first.max(0.0);
        let mut ga = f64::NEG_INFINITY;
        let t_end = broad.t_last.min(1.0);
        let du = if plen > 0.0 { march / plen } else { 1.0 };
        let steps = ((t_end - ta) / du).ceil().max(0.0) as usize + 1;
        for _ in 0..steps {
            let tb = (ta + du).min(t_end);
            // Whether it is blocked is all that matters of this test unless the refinement will
            // interpolate from it (from a finite `ga`) or it is the stop whose contact is asked.
            let full = ga.is_finite() || (contact && (tb - ta) * plen <= SWEEP_TOLERANCE);
            let eb = eval(s, sh, &mut broad, pa + pd * tb, full);
            if eb.blocked() {
                let (ta, tb, eb) = refine(
                    s,
                    sh,
                    &mut broad,
                    (pa, pd, plen),
                    (ta, ga),
                    (tb, eb),
                    contact,
                );
                broad.recycle(s);
                let toi = u0 + (u1 - u0) * ta;
                return Some(Stop {
                    toi,
                    position: a + delta * toi,
                    blocked: pa + pd * tb,
                    e: eb,
                    started_inside: false,
                });
            }
            ta = tb;
            ga = eb.g;
            if tb >= t_end {
                break;
            }
        }
        broad.recycle(s);
    }
    None
}

/// Shrinks `[ta, tb]` (free at `ta`, blocked at `tb`) to at most [`SWEEP_TOLERANCE`] voxels of
/// the piece `pa + t·pd` (length `plen`). The test at `tb` is full where `contact` (the caller
/// works out the contact from it) and where its value is needed; until then a blocked test may be
/// partial (while `ga` is not finite the interval is bisected, and only whether a test is blocked
/// steers it), and is run in full when its value is first needed: the steps are the same.
fn refine(
    s: &Sampler,
    sh: &Shape,
    broad: &mut Broad,
    (pa, pd, plen): (DVec3, DVec3, f64),
    (mut ta, mut ga): (f64, f64),
    (mut tb, mut eb): (f64, Eval),
    contact: bool,
) -> (f64, f64, Eval) {
    // `eb.g` as the Illinois steps scaled it; `None` while `eb` is partial, with the halvings
    // owed to it.
    let mut gb = eb.full.then_some(eb.g);
    let mut owed = 0u32;
    let mut side = 0i32;
    for it in 0..MAX_REFINE {
        let w = tb - ta;
        if w * plen <= SWEEP_TOLERANCE {
            break;
        }
        let falsi = it % 3 != 2 && ga.is_finite() && {
            let g = *gb.get_or_insert_with(|| {
                eb = eval(s, sh, broad, pa + pd * tb, true);
                let mut g = eb.g;
                for _ in 0..owed {
                    g *= 0.5;
                }
                g
            });
            g > ga
        };
        let tm = match gb {
            Some(gb) if falsi => (ta + w * (-ga / (gb - ga))).clamp(ta + w / 16.0, tb - w / 16.0),
            _ => ta + 0.5 * w,
        };
        // Full where its value will be needed: if blocked, as the new `tb` with a finite `ga`,
        // or as the last one where the contact is asked for.
        let last = (tm - ta) * plen <= SWEEP_TOLERANCE || it + 1 == MAX_REFINE;
        let em = eval(
            s,
            sh,
            broad,
            pa + pd * tm,
            ga.is_finite() || (contact && last),
        );
        if em.blocked() {
            tb = tm;
            eb = em;
            (gb, owed) = (em.full.then_some(em.g), 0);
            if side == 1 && ga.is_finite() {
                ga *= 0.5;
            }
            side = 1;
        } else {
            ta = tm;
            ga = em.g;
            if side == -1 {
                match &mut gb {
                    Some(g) => *g *= 0.5,
                    None => owed += 1,
                }
            }
            side = -1;
        }
    }
    if contact && !eb.full {
        eb = eval(s, sh, broad, pa + pd * tb, true);
    }
    (ta, tb, eb)
}

/// Sweeps `capsule` by `delta`. `None`: the whole motion is free. A capsule that starts in solid
/// returns `toi = 0` with `started_inside`.
pub fn capsule_cast(world: &World, capsule: &Capsule, delta: DVec3) -> Option<SweepHit> {
    if !capsule.valid() || !delta.is_finite() {
        return None;
    }
    let s = Sampler::new(world);
    sweep(
        &s,
        &Shape::cached(capsule.radius, capsule.axis),
        capsule.base,
        delta,
        false,
    )
}

/// Sweeps a sphere of `radius` from centre `from` to `to` ([`capsule_cast`] of a sphere).
pub fn sphere_cast(world: &World, from: DVec3, to: DVec3, radius: f64) -> Option<SweepHit> {
    capsule_cast(world, &Capsule::sphere(from, radius), to - from)
}

// ---------------------------------------------------------------------------------------------
// Push-out
// ---------------------------------------------------------------------------------------------

/// The 26 directions to a cube's faces, edges and corners, upward ones first.
fn search_directions() -> Vec<DVec3> {
    let mut v = Vec::with_capacity(26);
    for y in [1, 0, -1] {
        for z in -1..=1 {
            for x in -1..=1 {
                if x == 0 && y == 0 && z == 0 {
                    continue;
                }
                v.push(DVec3::new(x as f64, y as f64, z as f64).normalize());
            }
        }
    }
    // Straight up first, straight down last among its layer.
    v.sort_by(|a, b| b.y.total_cmp(&a.y));
    v
}

fn push_out_impl(s: &Sampler, sh: &Shape, base: DVec3) -> DVec3 {
    // Below the world is air, but leaving through its floor means falling forever: a capsule that
    // starts inside the world is not pushed below it.
    let floor = if base.y - sh.radius >= 0.0 {
        sh.radius
    } else {
        f64::NEG_INFINITY
    };
    let free = |b: DVec3| b.y >= floor && !eval_at(s, sh, b).blocked();
    if free(base) {
        return DVec3::ZERO;
    }
    // Shortest displacement from `base` to a free position along `d`, knowing `base + d` is free.
    let shrink = |d: DVec3| {
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..24 {
            if (hi - lo) * d.length() <= SWEEP_TOLERANCE {
                break;
            }
            let m = 0.5 * (lo + hi);
            if free(base + d * m) {
                hi = m;
            } else {
                lo = m;
            }
        }
        d * hi
    };
    // 1. Along the surface normal at the deepest point, by its first-order depth.
    let mut d = DVec3::ZERO;
    for _ in 0..PUSH_ITERS {
        let b = base + d;
        if b.y < floor {
            break;
        }
        let e = eval_at(s, sh, b);
        if !e.blocked() {
            return shrink(d);
        }
        let q = e.worst;
        let (dir, depth) = match s.gradient(q) {
            Some(g) if g.length_squared() > 1e-12 => {
                let l = g.length();
                (-g / l, (e.g / l).min(sh.radius))
            }
            _ => (DVec3::Y, sh.radius),
        };
        d += dir * (depth + SKIN);
    }
    if free(base + d) {
        return shrink(d);
    }
    // 2. The nearest free position along one of 26 directions, a quarter voxel at a time.
    let dirs = search_directions();
    for k in 1..=24 {
        let dist = 0.25 * k as f64;
        for dir in &dirs {
            if free(base + *dir * dist) {
                return shrink(*dir * dist);
            }
        }
    }
    // 3. Straight up: above the world's top everything is air, so this ends.
    let top = s.n as f64 + sh.reach + SKIN - base.y;
    let steps = (top / 0.5).ceil().max(1.0) as usize;
    for k in 1..=steps {
        let dy = (0.5 * k as f64).min(top);
        if free(base + DVec3::Y * dy) {
            return shrink(DVec3::Y * dy);
        }
    }
    DVec3::Y * top.max(0.0)
}

/// The displacement that moves `capsule` out of solid: zero when it is free; otherwise iterated
/// along the surface normal at the deepest point of the overlap (at most 16 times), then cut back
/// to the shortest free fraction (bisection to [`SWEEP_TOLERANCE`]). Where that fails (buried
/// deep), the nearest free position along one of 26 directions within 6 voxels (a quarter voxel
/// apart, upward ones first), and finally straight up, out of the world's top, which always ends.
/// A capsule inside the world is never pushed out through its floor. "Free" is the [`overlaps`]
/// test. `None` only for an invalid capsule (non-finite, radius ≤ 0, negative axis).
pub fn push_out(world: &World, capsule: &Capsule) -> Option<DVec3> {
    if !capsule.valid() {
        return None;
    }
    let s = Sampler::new(world);
    Some(push_out_impl(
        &s,
        &Shape::cached(capsule.radius, capsule.axis),
        capsule.base,
    ))
}

// ---------------------------------------------------------------------------------------------
// Character controller
// ---------------------------------------------------------------------------------------------

/// What the player asks for in one [`Walker::step`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WalkInput {
    /// Wished horizontal direction (x, z); clamped to length 1 (shorter walks slower).
    pub wish_dir_xz: DVec2,
    /// Jump (when on the ground) while held.
    pub jump: bool,
}

/// What happened during one [`Walker::step`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Substeps of [`SUBSTEP`] run.
    pub substeps: u32,
    /// The walker started the step in solid (an edit) and was pushed out.
    pub pushed_out: bool,
    /// Sweeps of collide-and-slide that ended in contact.
    pub contacts: u32,
    /// Ledges stepped up.
    pub stepped_up: u32,
}

/// A kinematic walker: a vertical capsule with its feet at `position` (voxels, seconds).
#[derive(Clone, Debug, PartialEq)]
pub struct Walker {
    /// Lowest point of the capsule.
    pub position: DVec3,
    pub velocity: DVec3,
    pub on_ground: bool,
    /// Normal of the ground stood on (valid while `on_ground`).
    pub ground_normal: DVec3,
    pub radius: f64,
    /// Total height (≥ 2·radius).
    pub height: f64,
    /// Highest ledge climbed without jumping.
    pub step_height: f64,
    /// Steepest slope stood on; steeper ones are slid down.
    pub max_slope_deg: f64,
    pub walk_speed: f64,
    /// Horizontal acceleration towards the wished velocity on the ground (also braking).
    pub ground_accel: f64,
    /// The same in the air (no braking without input).
    pub air_accel: f64,
    pub jump_speed: f64,
    pub gravity: f64,
    /// The speed is clamped to this.
    pub max_speed: f64,
    /// Time not yet simulated (< one substep).
    accumulator: f64,
    /// Substeps until a failed step-up is tried again (pushing into a wall costs one try per
    /// [`STEP_RETRY`] substeps, not one per substep).
    step_cooldown: u32,
    /// Where the last step ended, for the next one to skip the push-out there.
    rest: RestCache,
    /// What the last step's sampler learnt, for the next to start with.
    kept: KeptCache,
}

/// The walker's [`Kept`] between steps, a cache and not state: walkers compare equal whatever
/// it holds (and print without it).
#[derive(Clone, Default)]
struct KeptCache(Kept);

impl std::fmt::Debug for KeptCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("KeptCache")
    }
}

impl PartialEq for KeptCache {
    fn eq(&self, _: &KeptCache) -> bool {
        true
    }
}

/// Where a [`Walker::step`] ended: the world (by its stamp and settings) and the capsule.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rest {
    stamp: u64,
    desc: crate::world::WorldDesc,
    base: DVec3,
    radius: f64,
    axis: f64,
}

/// The last [`Rest`], a cache and not state: walkers compare equal whatever it holds.
#[derive(Clone, Debug, Default)]
struct RestCache(Option<Rest>);

impl PartialEq for RestCache {
    fn eq(&self, _: &RestCache) -> bool {
        true
    }
}

impl Rest {
    fn of(world: &World, c: &Capsule) -> Rest {
        Rest {
            stamp: world.stamp(),
            desc: world.desc,
            base: c.base,
            radius: c.radius,
            axis: c.axis,
        }
    }
}

fn follow_plane(d: DVec3, n: DVec3) -> DVec3 {
    if n.y > 1e-6 {
        DVec3::new(d.x, -(n.x * d.x + n.z * d.z) / n.y, d.z)
    } else {
        d
    }
}

fn clip(v: DVec3, n: DVec3) -> DVec3 {
    let vn = v.dot(n);
    if vn < 0.0 {
        v - n * vn
    } else {
        v
    }
}

/// Removes from `v` the components into every plane of `planes` (the crease between two; nothing
/// left against three or more).
fn clip_all(mut v: DVec3, planes: &[DVec3]) -> DVec3 {
    for (i, &n) in planes.iter().enumerate() {
        v = clip(v, n);
        for &m in &planes[..i] {
            if v.dot(m) < -1e-12 {
                let crease = n.cross(m);
                v = match crease.try_normalize() {
                    Some(c) => c * v.dot(c),
                    None => clip(v, m),
                };
            }
        }
    }
    if planes.iter().any(|n| v.dot(*n) < -1e-9) {
        DVec3::ZERO
    } else {
        v
    }
}

impl Walker {
    /// A walker standing at `feet` with default proportions: radius 0.4, height 1.8, step 0.6,
    /// slopes up to 45°, walking 6 voxels/s, jumping 8 voxels/s, gravity 25 voxels/s².
    pub fn new(feet: DVec3) -> Walker {
        Walker {
            position: feet,
            velocity: DVec3::ZERO,
            on_ground: false,
            ground_normal: DVec3::Y,
            radius: 0.4,
            height: 1.8,
            step_height: 0.6,
            max_slope_deg: 45.0,
            walk_speed: 6.0,
            ground_accel: 60.0,
            air_accel: 12.0,
            jump_speed: 8.0,
            gravity: 25.0,
            max_speed: 1000.0,
            accumulator: 0.0,
            step_cooldown: 0,
            rest: RestCache::default(),
            kept: KeptCache::default(),
        }
    }

    pub fn capsule(&self) -> Capsule {
        Capsule::standing(self.position, self.height, self.radius)
    }

    fn base(&self) -> DVec3 {
        self.position + DVec3::Y * self.radius
    }

    fn set_base(&mut self, b: DVec3) {
        self.position = b - DVec3::Y * self.radius;
    }

    /// Advances by `dt` seconds in substeps of [`SUBSTEP`] (at most [`MAX_SUBSTEPS`]; time short
    /// of a substep carries over to the next call, time beyond the cap is dropped), with `input`
    /// held throughout, after first pushing the walker out of solid if an edit buried it. The same
    /// inputs over the same substeps give the same result whatever the caller's rate.
    pub fn step(&mut self, world: &World, input: WalkInput, dt: f64) -> StepInfo {
        let mut info = StepInfo::default();
        let c = self.capsule();
        if !c.valid() || !self.velocity.is_finite() {
            return info;
        }
        // What the last steps learnt (their overlap tests, the cells of the pattern's points)
        // carries over while the world is unchanged.
        let s = Sampler::resume(world, std::mem::take(&mut self.kept.0));
        let sh = Shape::cached(c.radius, c.axis);
        let sh = &*sh;
        // Where the last step ended, in the same world unchanged since (its stamp and settings),
        // the walker is free: every substep ends where its sweeps found it free, the invariant the
        // substeps already rely on from one to the next. Only an edit or a move of the walker
        // between two calls (or a new world) can bury it.
        let rested = self.rest.0 == Some(Rest::of(world, &c));
        let d = if rested {
            DVec3::ZERO
        } else {
            push_out_impl(&s, sh, c.base)
        };
        if d != DVec3::ZERO {
            self.position += d;
            if let Some(n) = d.try_normalize() {
                self.velocity = clip(self.velocity, n);
            }
            self.on_ground = false;
            info.pushed_out = true;
        }
        if dt.is_finite() && dt > 0.0 {
            self.accumulator += dt;
        }
        let k = ((self.accumulator / SUBSTEP + 1e-9).floor() as u32).min(MAX_SUBSTEPS);
        self.accumulator = (self.accumulator - k as f64 * SUBSTEP).clamp(0.0, SUBSTEP);
        for _ in 0..k {
            self.substep(&s, sh, &input, &mut info);
        }
        info.substeps = k;
        self.rest = RestCache(Some(Rest::of(world, &self.capsule())));
        self.kept = KeptCache(s.keep());
        info
    }

    fn substep(&mut self, s: &Sampler, sh: &Shape, input: &WalkInput, info: &mut StepInfo) {
        self.step_cooldown = self.step_cooldown.saturating_sub(1);
        let dt = SUBSTEP;
        let cos_max = self.max_slope_deg.to_radians().cos();
        let mut wish = input.wish_dir_xz;
        if !wish.is_finite() {
            wish = DVec2::ZERO;
        }
        let wish = wish.clamp_length_max(1.0);
        let vh = DVec2::new(self.velocity.x, self.velocity.z);
        let vh = if self.on_ground {
            vh + (wish * self.walk_speed - vh).clamp_length_max(self.ground_accel * dt)
        } else if wish != DVec2::ZERO {
            vh + (wish * self.walk_speed - vh).clamp_length_max(self.air_accel * dt)
        } else {
            vh
        };
        self.velocity.x = vh.x;
        self.velocity.z = vh.y;
        if self.on_ground && input.jump {
            self.velocity.y = self.jump_speed;
            self.on_ground = false;
        }
        if self.on_ground {
            self.velocity.y = 0.0;
        } else {
            self.velocity.y -= self.gravity * dt;
        }
        self.velocity = self.velocity.clamp_length_max(self.max_speed);
        let mut disp = self.velocity * dt;
        if self.on_ground {
            disp = follow_plane(disp, self.ground_normal);
        }
        let horiz = DVec2::new(disp.x, disp.z).length();
        self.move_and_slide(s, sh, disp, cos_max, info);
        if self.velocity.y <= 0.0 {
            self.update_ground(s, sh, horiz, cos_max);
        } else {
            self.on_ground = false;
        }
    }

    /// Moves the base by `d`, or as far as it is free.
    fn nudge(&mut self, s: &Sampler, sh: &Shape, d: DVec3) {
        let b = self.base();
        match sweep_stop(s, sh, b, d, true, false) {
            None => self.set_base(b + d),
            Some(h) => self.set_base(h.position),
        }
    }

    fn move_and_slide(
        &mut self,
        s: &Sampler,
        sh: &Shape,
        disp: DVec3,
        cos_max: f64,
        info: &mut StepInfo,
    ) {
        let start = self.position;
        let mut rem = disp;
        let mut planes = [DVec3::ZERO; MAX_SLIDES];
        let mut stalled = 0;
        let mut wedged = false;
        for k in 0..MAX_SLIDES {
            if rem.length_squared() < 1e-18 {
                break;
            }
            let b = self.base();
            let Some(hit) = sweep(s, sh, b, rem, true) else {
                self.set_base(b + rem);
                break;
            };
            info.contacts += 1;
            // Two sweeps in a row without progress, or every sweep used: wedged.
            if hit.toi * rem.length() < SWEEP_TOLERANCE {
                stalled += 1;
            } else {
                stalled = 0;
            }
            if stalled >= 2 || k + 1 == MAX_SLIDES {
                wedged = true;
            }
            self.set_base(hit.position);
            let left = rem * (1.0 - hit.toi);
            let mut n = hit.normal;
            let walkable = n.y >= cos_max;
            if !walkable && self.on_ground && n.y > -cos_max {
                if self.step_cooldown == 0 {
                    if self.try_step_up(s, sh, left, cos_max) {
                        info.stepped_up += 1;
                        break;
                    }
                    self.step_cooldown = STEP_RETRY;
                }
                // On the ground, a slope too steep to stand on is a wall: walking into it must
                // not lift the walker off.
                if n.y > 0.0 {
                    n = DVec3::new(n.x, 0.0, n.z).try_normalize().unwrap_or(n);
                }
            }
            if walkable {
                self.nudge(s, sh, DVec3::Y * SKIN);
                if self.velocity.y < 0.0 {
                    self.velocity.y = 0.0;
                }
                self.on_ground = true;
                self.ground_normal = n;
                rem = follow_plane(left, n);
            } else {
                self.nudge(s, sh, n * SKIN);
                rem = left;
                self.velocity = clip(self.velocity, n);
            }
            // Every pass that gets here adds one plane, so pass `k` holds `k + 1`.
            planes[k] = n;
            let np = k + 1;
            rem = clip_all(rem, &planes[..np]);
            if !walkable {
                self.velocity = clip_all(self.velocity, &planes[..np]);
            }
            if wedged {
                break;
            }
        }
        if wedged {
            // Held between surfaces: keep no more velocity than the motion achieved, so gravity
            // does not build up while resting in a crevice.
            let achieved = (self.position - start) / SUBSTEP;
            let along = self
                .velocity
                .dot(achieved.normalize_or_zero())
                .clamp(0.0, achieved.length());
            self.velocity = achieved.normalize_or_zero() * along;
        }
    }

    /// Up by `step_height`, forward, down onto walkable ground. Forward is first what is left of
    /// the move; where that lands on the ledge's rounded (steep) edge, further, up to
    /// `radius + 1` voxels (the width of an interpolated edge), so a slow walker gets onto the top.
    fn try_step_up(&mut self, s: &Sampler, sh: &Shape, left: DVec3, cos_max: f64) -> bool {
        if self.step_height.is_nan() || self.step_height <= 0.0 {
            return false;
        }
        let fwd = DVec3::new(left.x, 0.0, left.z);
        let len = fwd.length();
        if len < 1e-9 {
            return false;
        }
        let dir = fwd / len;
        let b0 = self.base();
        let up = DVec3::Y * self.step_height;
        let b1 = sweep_stop(s, sh, b0, up, true, false).map_or(b0 + up, |h| h.position);
        let rise = b1.y - b0.y;
        if rise < SKIN {
            return false;
        }
        let reach = self.radius + 1.0;
        let mut last = 0.0;
        for k in 0..=STEP_PROBES {
            let dist = len.max(reach * k as f64 / STEP_PROBES as f64);
            if dist <= last {
                continue;
            }
            last = dist;
            let (b2, frac) = sweep_stop(s, sh, b1, dir * dist, true, false)
                .map_or((b1 + dir * dist, 1.0), |h| (h.position, h.toi));
            if frac < 0.5 {
                // Blocked at step height: a wall, not a ledge.
                return false;
            }
            let Some(down) = sweep(s, sh, b2, DVec3::NEG_Y * (rise + 2.0 * SKIN), true) else {
                continue;
            };
            if down.normal.y < cos_max || down.started_inside {
                continue;
            }
            self.set_base(down.position);
            self.nudge(s, sh, DVec3::Y * SKIN);
            self.on_ground = true;
            self.ground_normal = down.normal;
            if self.velocity.y < 0.0 {
                self.velocity.y = 0.0;
            }
            return true;
        }
        false
    }

    /// Ground probe: grounded when the walker, lowered by `2·SKIN`, would touch walkable ground;
    /// while walking, snaps down by as much as the slope limit allows for this substep's move.
    fn update_ground(&mut self, s: &Sampler, sh: &Shape, horiz: f64, cos_max: f64) {
        let b = self.base();
        let probe = b - DVec3::Y * (2.0 * SKIN);
        let e = eval_at(s, sh, probe);
        if e.blocked() {
            let (_, mut n) = contact(s, sh, probe, &e);
            if n.y < cos_max {
                // The deepest contact is steep (a wall or a ledge's edge beside the feet): still
                // standing if there is walkable ground right under the lowest point.
                let foot = probe - DVec3::Y * sh.reach;
                if s.is_solid(foot) {
                    n = s.normal(foot).unwrap_or(n);
                }
            }
            self.on_ground = n.y >= cos_max;
            if self.on_ground {
                self.ground_normal = n;
            }
            return;
        }
        if self.on_ground {
            let tan = self.max_slope_deg.to_radians().tan().max(0.0);
            let snap = (horiz * tan).min(self.step_height.max(0.0)) + 2.0 * SKIN;
            if let Some(h) = sweep(s, sh, b, DVec3::NEG_Y * snap, true) {
                if h.normal.y >= cos_max {
                    self.set_base(h.position);
                    self.nudge(s, sh, DVec3::Y * SKIN);
                    self.ground_normal = h.normal;
                    return;
                }
            }
        }
        self.on_ground = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sqrt-free decisions of the patch search agree with `linear_rise`: the rejection never
    /// says "below" where it reaches the gap, and the comparison of squares never answers
    /// otherwise than it. Random gradients, many near the cap's edge, along or against the normal
    /// (to within 1e-3 … 1e-15), and gaps at the rise itself (within rounding, 1e-9, 1e-6 and
    /// 1e-5 of it) and away from it.
    #[test]
    fn rise_shortcut_agrees_with_linear_rise() {
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let sh = Shape::new(0.4, 1.0);
        let (mut rejected, mut decided, mut cases) = (0, 0, 0);
        for k in 0..400_000 {
            let i = (next() * sh.points.len() as f64) as usize % sh.points.len();
            let u = sh.normals[i];
            let sc = if i < sh.caps { sh.cap_sc } else { sh.cyl_sc };
            let mag = 10f64.powf(next() * 8.0 - 4.0);
            let r = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
            let g = match k % 4 {
                // Anywhere.
                0 => r * mag,
                // Nearly along or against the normal.
                1 => {
                    let off = 10f64.powf(-3.0 - 12.0 * next());
                    (u * if next() < 0.5 { 1.0 } else { -1.0 } + r * off) * mag
                }
                // Near the edge of the cap: at angle α ± a little from u.
                _ => {
                    let t = (r - u * r.dot(u)).normalize_or_zero();
                    let a = sc.0.atan2(sc.1) * (1.0 + (next() - 0.5) * 1e-6 * next());
                    (u * a.cos() + t * a.sin()) * mag
                }
            };
            let rise = linear_rise(g, u, sc, sh.reach);
            let g2 = g.length_squared();
            for gap in [
                rise,
                rise * (1.0 + 1e-15),
                rise * (1.0 - 1e-15),
                rise * (1.0 + 1e-9),
                rise * (1.0 + 1e-6),
                rise + 1e-12,
                rise * (1.0 + next()),
                rise * (1.0 - 1e-6),
                rise * (1.0 + 1e-5),
                rise * (1.0 - 1e-5),
                rise * (1.0 - next()),
            ] {
                if gap.is_nan() || gap <= ASCENT_BAND {
                    continue;
                }
                cases += 1;
                let full = linear_rise(g, u, sc, sh.reach) >= gap;
                let below = rise_surely_below(g, g2, u, sh.reach, gap);
                assert!(
                    !(full && below),
                    "g {g:?}, u {u:?}, gap {gap}: rise {rise}, said below"
                );
                rejected += below as usize;
                let clearly = rise_reaches_clearly(g, g2, u, sc, sh.reach, gap);
                assert!(
                    clearly.is_none_or(|c| c == full),
                    "g {g:?}, u {u:?}, gap {gap}: rise {rise}, squares said {clearly:?}"
                );
                decided += clearly.is_some() as usize;
            }
        }
        // They do decide cases.
        assert!(rejected > cases / 10, "{rejected} of {cases}");
        assert!(decided > cases / 8, "{decided} of {cases}");
    }

    fn xorshift(mut state: u64) -> impl FnMut() -> f64 {
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// The collision property tests' terrains (f32, f16, u8 storage; `terrains` in
    /// tests/collide.rs) and bases near the surface of each: above the first solid sample from the
    /// top of a random column, by the radius ± `spread`.
    fn near_surface(next: &mut impl FnMut() -> f64, spread: f64) -> Vec<(World, Vec<DVec3>)> {
        [
            (11, 32, Precision::F32),
            (12, 32, Precision::F16),
            (13, 16, Precision::U8),
        ]
        .into_iter()
        .map(|(seed, n, precision)| {
            let world = course::generated_terrain(seed, n, precision);
            let s = Sampler::new(&world);
            let size = 2.0 * n as f64;
            let bases = (0..2000)
                .filter_map(|_| {
                    let (x, z) = (next() * size, next() * size);
                    let y = (0..=4 * n)
                        .rev()
                        .map(|k| k as f64 * 0.25)
                        .find(|&y| s.is_solid(DVec3::new(x, y, z)))?;
                    Some(DVec3::new(x, y + 0.4 + (2.0 * next() - 1.0) * spread, z))
                })
                .collect();
            (world, bases)
        })
        .collect()
    }

    /// The overlap test at `base` by a fresh sampler and box (no memo, cell or hint in common with
    /// any other test); `full` false asks only whether `base` is blocked.
    fn fresh_eval(world: &World, sh: &Shape, base: DVec3, full: bool) -> Eval {
        let s = Sampler::new(world);
        let mut broad = Broad::build(&s, sh, base, DVec3::ZERO);
        eval_points(&s, sh, &mut broad, base, full)
    }

    /// A test asked only whether a position is blocked answers as the full test does, and where
    /// the position is free it is the full test, to the last bit: bases near the surface of
    /// each terrain, each tested by fresh samplers (no memo or cell in common).
    #[test]
    fn partial_test_agrees_with_full() {
        let mut next = xorshift(0x51f1_5eed_2545_f491);
        let sh = Shape::new(0.4, 1.0);
        let (mut partial, mut free, mut cases) = (0, 0, 0);
        for (world, bases) in near_surface(&mut next, 0.6) {
            for base in bases {
                let (f, p) = (
                    fresh_eval(&world, &sh, base, true),
                    fresh_eval(&world, &sh, base, false),
                );
                cases += 1;
                assert!(f.full, "{base}");
                assert_eq!(p.blocked(), f.blocked(), "{base}: {p:?} against {f:?}");
                assert!(p.full || p.blocked(), "{base}: {p:?}");
                if p.full {
                    let bits = |e: Eval| (e.g.to_bits(), e.worst.to_array().map(f64::to_bits));
                    assert_eq!(bits(p), bits(f), "{base}");
                }
                partial += !p.full as usize;
                free += !f.blocked() as usize;
            }
        }
        // Both kinds of answer, and tests that stopped early, are among them.
        assert!(partial > cases / 10, "{partial} of {cases} partial");
        assert!(free > cases / 10, "{free} of {cases} free");
    }

    /// The hints answer as the full test does: runs of tests a few hundredths of a voxel apart
    /// near the surface of each terrain (as a wedged walker's are), by one sampler whose hints
    /// carry from test to test; wherever a hint blocks, a fresh sampler's full test is blocked, and
    /// every partial test answers as the full one. Most blocked tests of a run are answered by a
    /// hint.
    #[test]
    fn hinted_tests_agree_with_full() {
        let mut next = xorshift(0x6a09_e667_f3bc_c909);
        let sh = Shape::new(0.4, 1.0);
        let (mut hinted, mut blocked, mut cases) = (0, 0, 0);
        for (world, bases) in near_surface(&mut next, 0.4) {
            let lazy = Sampler::new(&world);
            for base in bases {
                for _ in 0..4 {
                    let q = base + DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 0.06;
                    let f = fresh_eval(&world, &sh, q, true);
                    let mut broad = Broad::build(&lazy, &sh, q, DVec3::ZERO);
                    if let Some(b) = hinted_block(&lazy, &sh, &mut broad, q) {
                        assert!(b.g >= 0.0 && f.blocked(), "{q}: hint {b:?} against {f:?}");
                        hinted += 1;
                    }
                    let p = eval_points(&lazy, &sh, &mut broad, q, false);
                    broad.recycle(&lazy);
                    assert_eq!(p.blocked(), f.blocked(), "{q}: {p:?} against {f:?}");
                    cases += 1;
                    blocked += f.blocked() as usize;
                }
            }
        }
        assert!(blocked > cases / 10, "{blocked} of {cases} blocked");
        assert!(
            hinted > blocked / 2,
            "{hinted} of {blocked} blocked by a hint"
        );
    }

    /// The partial tests change no sweep: random sweeps from free bases near the surface of each
    /// terrain (nudge-sized, substep-sized and long moves in any direction), with their contacts
    /// and without (the stop only), end the same to the last bit as with full tests alone.
    #[test]
    fn partial_tests_change_no_sweep() {
        let mut next = xorshift(0x2545_f491_4f6c_dd1d);
        let sh = Shape::new(0.4, 1.0);
        let (mut hits, mut cases) = (0, 0);
        for (world, bases) in near_surface(&mut next, 0.3) {
            let full_only = || Sampler {
                partial_tests: false,
                ..Sampler::new(&world)
            };
            let (lazy, eager) = (Sampler::new(&world), full_only());
            for base in bases {
                if eval_at(&eager, &sh, base).blocked() {
                    continue;
                }
                let len = [0.02, 0.1, 0.5, 3.0][cases % 4] * (0.5 + next());
                let dir = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize();
                let delta = dir * len;
                cases += 1;
                let bits = |h: SweepHit| {
                    [h.position, h.point, h.normal]
                        .map(|v| v.to_array().map(f64::to_bits))
                        .concat()
                        .into_iter()
                        .chain([h.toi.to_bits(), h.started_inside as u64])
                        .collect::<Vec<_>>()
                };
                let (a, b) = (
                    sweep(&lazy, &sh, base, delta, true),
                    sweep(&eager, &sh, base, delta, true),
                );
                assert_eq!(a.map(bits), b.map(bits), "{base} by {delta}");
                hits += a.is_some() as usize;
                let stop = |s: &Sampler| {
                    sweep_stop(s, &sh, base, delta, true, false)
                        .map(|st| (st.toi.to_bits(), st.position.to_array().map(f64::to_bits)))
                };
                assert_eq!(stop(&lazy), stop(&eager), "{base} by {delta}");
            }
        }
        // Sweeps that stop and sweeps that do not are among them.
        assert!(
            hits > cases / 8 && hits < cases,
            "{hits} of {cases} blocked"
        );
    }

    /// Every direction lies within `PATTERN_COVER_DEG` of a pattern direction (both hemispheres),
    /// checked on a dense Fibonacci sphere (spacing ≈ 0.3°, so the true bound is at most that
    /// much above the measured one).
    #[test]
    fn pattern_covers_the_sphere() {
        let shape = Shape::new(1.0, 0.0);
        let dirs: Vec<DVec3> = shape.points.iter().map(|p| p.normalize()).collect();
        let n = 200_000;
        let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let mut worst = 0.0f64;
        for i in 0..n {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).sqrt();
            let a = ga * i as f64;
            let d = DVec3::new(r * a.cos(), y, r * a.sin());
            let best = dirs.iter().map(|p| p.dot(d)).fold(-1.0, f64::max);
            worst = worst.max(best.min(1.0).acos().to_degrees());
        }
        assert!(worst + 0.3 <= PATTERN_COVER_DEG, "covering angle {worst}°");
        // The cylinder rings cover planes parallel to the axis as well.
        assert!(180.0 / CYL_RING as f64 <= PATTERN_COVER_DEG);
    }
}
