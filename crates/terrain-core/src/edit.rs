//! Brush strokes on a [`World`], and undo/redo of them within a bounded memory budget.
//!
//! A stroke (remove, add, smooth or flatten; radius, strength, falloff; a point or a polyline, e.g.
//! a tunnel) is applied in three steps, the same on every backend:
//! 1. gather: the stroke's box plus a one-sample halo is read into a snapshot of decoded densities;
//! 2. dispatch: [`crate::reference::brush::brush_sample`] computes every sample of the box from the
//!    snapshot (smoothing reads its neighbours there, never half-written results);
//! 3. write: only the sub-box of samples whose *stored* value changes goes through
//!    [`World::modify_box`], which writes every chunk holding a sample (shared borders stay equal)
//!    and recomputes occupancy and tight boxes for the touched cells only.
//!
//! Undo restores the old stored values of that sub-box bit for bit (and re-elides chunks that were
//! uniform before the stroke), so an undone world equals the world before the stroke exactly. Redo
//! re-runs the stroke: the kernel is a pure function of the snapshot, and the snapshot is bit-exact
//! after an undo, so redo reproduces the stroke's result exactly without storing it.
//!
//! Memory budget of [`History`] (default [`History::DEFAULT_BUDGET_BYTES`] = 256 MiB): an undo entry
//! costs the samples of its changed sub-box × the bytes of one stored sample (4 for f32, 2 for
//! f16/u16, 1 for u8) plus 12 bytes per chunk that was uniform before plus its stroke (about 100
//! bytes + 24 per path point); a redo entry costs its stroke. When the total exceeds the budget the
//! oldest undo entries are dropped first; a single stroke larger than the whole budget is applied
//! but cannot be undone ([`Applied::undoable`] is false). A radius-8 sphere costs about 20 KiB in
//! f32, a 128-voxel tunnel of radius 6 about 95 KiB.
//!
//! Assumption: every edit of the world between two history operations goes through the same
//! [`History`]; an edit made behind its back makes later undos restore stale values.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::config::Precision;
use crate::reference::brush::*;
use crate::world::{
    decode, encode, load_sample, quantize, Chunk, ChunkCoord, ChunkData, World, WorldDesc,
};

/// Largest brush radius accepted (voxels).
pub const MAX_RADIUS: f32 = 1024.0;

/// What a brush does to the density field.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BrushKind {
    /// Dig: pull the density towards `air` (never adds material).
    Remove,
    /// Build: pull the density towards `solid` (never removes material).
    Add,
    /// Blend towards the local 3×3×3 mean.
    Smooth,
    /// Blend towards a level ground plane at `height` (default: the centre's height).
    Flatten,
}

impl BrushKind {
    pub const ALL: [BrushKind; 4] = [
        BrushKind::Remove,
        BrushKind::Add,
        BrushKind::Smooth,
        BrushKind::Flatten,
    ];
    /// The kernel's `BRUSH_*` code.
    pub fn code(self) -> u32 {
        match self {
            BrushKind::Remove => BRUSH_REMOVE,
            BrushKind::Add => BRUSH_ADD,
            BrushKind::Smooth => BRUSH_SMOOTH,
            BrushKind::Flatten => BRUSH_FLATTEN,
        }
    }
}

fn default_strength() -> f32 {
    1.0
}
fn default_falloff() -> f32 {
    0.5
}

/// One brush stroke in world sample coordinates (voxels; y up, 0 at the world's floor).
///
/// The brush sweeps the polyline `center → to → path[0] → path[1] …` (`to` and `path` are both
/// optional; a stroke with neither is a sphere), so a tunnel is one stroke with a `to` or a `path`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stroke {
    pub kind: BrushKind,
    pub center: [f64; 3],
    /// Voxels, in (0, [`MAX_RADIUS`]].
    pub radius: f32,
    /// Fraction of the way to the target at the centre, in [0, 1].
    #[serde(default = "default_strength")]
    pub strength: f32,
    /// Fraction of the radius over which the weight fades to zero, in [0, 1] (0 = hard edge).
    #[serde(default = "default_falloff")]
    pub falloff: f32,
    /// End of a straight stroke (a line).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<[f64; 3]>,
    /// Further polyline points after `center` (and `to`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub path: Vec<[f64; 3]>,
    /// Flatten: the plane's height; default `center[1]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<f64>,
    /// Value remove pulls towards; default `iso − 0.5` (clamped to [0, 1] for u8/u16 worlds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub air: Option<f32>,
    /// Value add pulls towards; default `iso + 0.5` (clamped to [0, 1] for u8/u16 worlds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solid: Option<f32>,
}

impl Stroke {
    /// A sphere stroke with strength 1 and falloff 0.5.
    pub fn sphere(kind: BrushKind, center: [f64; 3], radius: f32) -> Stroke {
        Stroke {
            kind,
            center,
            radius,
            strength: default_strength(),
            falloff: default_falloff(),
            to: None,
            path: Vec::new(),
            height: None,
            air: None,
            solid: None,
        }
    }

    /// A straight stroke from `from` to `to` (a tunnel when `kind` is remove).
    pub fn line(kind: BrushKind, from: [f64; 3], to: [f64; 3], radius: f32) -> Stroke {
        Stroke {
            to: Some(to),
            ..Stroke::sphere(kind, from, radius)
        }
    }

    /// The polyline the brush sweeps.
    pub fn points(&self) -> Vec<[f64; 3]> {
        let mut v = vec![self.center];
        v.extend(self.to);
        v.extend(self.path.iter().copied());
        v
    }

    pub fn validate(&self) -> Result<(), StrokeError> {
        let finite3 = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        if !self.points().iter().all(finite3) || self.height.is_some_and(|h| !h.is_finite()) {
            return Err(StrokeError::NotFinite("center, to, path or height"));
        }
        if !(self.radius > 0.0 && self.radius <= MAX_RADIUS) {
            return Err(StrokeError::Radius(self.radius));
        }
        if !(0.0..=1.0).contains(&self.strength) {
            return Err(StrokeError::Strength(self.strength));
        }
        if !(0.0..=1.0).contains(&self.falloff) {
            return Err(StrokeError::Falloff(self.falloff));
        }
        let n = self.points().len();
        if n > BRUSH_MAX_POINTS as usize {
            return Err(StrokeError::TooManyPoints(n));
        }
        if self.air.is_some_and(|v| !v.is_finite()) || self.solid.is_some_and(|v| !v.is_finite()) {
            return Err(StrokeError::NotFinite("air or solid"));
        }
        Ok(())
    }

    /// Memory this stroke occupies in a history (its share of the budget).
    pub fn cost_bytes(&self) -> usize {
        std::mem::size_of::<Stroke>() + self.path.len() * std::mem::size_of::<[f64; 3]>()
    }
}

/// The values remove and add pull towards when a stroke does not say: `iso ∓ 0.5`, clamped to the
/// storable [0, 1] for the normalised precisions (0 and 1 for generated worlds).
pub fn default_air_solid(desc: &WorldDesc) -> (f32, f32) {
    let (a, s) = (desc.iso - 0.5, desc.iso + 0.5);
    match desc.precision {
        Precision::U8 | Precision::U16 => (a.clamp(0.0, 1.0), s.clamp(0.0, 1.0)),
        Precision::F32 | Precision::F16 => (a, s),
    }
}

/// A stroke that cannot be applied, with the reason.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StrokeError {
    #[error("radius {0} must be in (0, {MAX_RADIUS}] voxels")]
    Radius(f32),
    #[error("strength {0} must be in [0, 1]")]
    Strength(f32),
    #[error("falloff {0} must be in [0, 1]")]
    Falloff(f32),
    #[error("{0} must be finite")]
    NotFinite(&'static str),
    #[error("the stroke has {0} points; at most {BRUSH_MAX_POINTS} are supported")]
    TooManyPoints(usize),
    #[error(
        "the stroke's result at sample {0:?} would be {1}, which {2} storage cannot hold \
         (air or solid out of range)"
    )]
    Unstorable([i32; 3], f32, &'static str),
}

/// A brush file: `[[stroke]]` tables of [`Stroke`] fields, applied in order.
///
/// ```toml
/// [[stroke]]
/// kind = "remove"          # remove | add | smooth | flatten
/// center = [40.0, 30.0, 64.0]
/// to = [200.0, 30.0, 64.0] # optional: a line (tunnel); or path = [[..], [..]]
/// radius = 6.0
/// strength = 1.0           # default 1
/// falloff = 0.5            # default 0.5
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrushFile {
    pub stroke: Vec<Stroke>,
}

#[derive(Debug, thiserror::Error)]
pub enum BrushFileError {
    #[error("cannot read brush file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("brush file {path} is not valid: {message}")]
    Parse { path: String, message: String },
    #[error("brush file {path} has no [[stroke]]")]
    Empty { path: String },
    #[error("brush file {path}, stroke {index}: {source}")]
    Stroke {
        path: String,
        index: usize,
        source: StrokeError,
    },
}

impl BrushFile {
    pub fn parse(text: &str, path: &str) -> Result<BrushFile, BrushFileError> {
        let f: BrushFile = toml::from_str(text).map_err(|e| BrushFileError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        if f.stroke.is_empty() {
            return Err(BrushFileError::Empty { path: path.into() });
        }
        for (index, s) in f.stroke.iter().enumerate() {
            s.validate().map_err(|source| BrushFileError::Stroke {
                path: path.into(),
                index,
                source,
            })?;
        }
        Ok(f)
    }

    pub fn load(path: &std::path::Path) -> Result<BrushFile, BrushFileError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| BrushFileError::Io {
            path: p.clone(),
            source,
        })?;
        BrushFile::parse(&text, &p)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("brush files always serialise")
    }
}

/// The kernel's inputs for one stroke on one world: uniform, polyline and the output box.
#[derive(Clone, Debug, PartialEq)]
pub struct BrushDispatch {
    pub uniform: BrushUniform,
    /// Relative to `box_lo`; `w` = 1 / |segment to the next point|² (0 for the last point).
    pub points: Vec<[f32; 4]>,
}

impl BrushDispatch {
    /// The dispatch for `stroke` on `world`, or `None` when its box misses the world.
    pub fn new(world: &World, stroke: &Stroke) -> Result<Option<BrushDispatch>, StrokeError> {
        match world.chunk_bounds() {
            Some(bounds) => BrushDispatch::for_bounds(&world.desc, bounds, stroke),
            None => {
                stroke.validate()?;
                Ok(None)
            }
        }
    }

    /// [`BrushDispatch::new`] for a world described by its settings and chunk rectangle
    /// (`(lowest chunk, one past the highest)`), e.g. one that lives on a device.
    pub fn for_bounds(
        desc: &WorldDesc,
        (clo, chi): (ChunkCoord, ChunkCoord),
        stroke: &Stroke,
    ) -> Result<Option<BrushDispatch>, StrokeError> {
        stroke.validate()?;
        let n = desc.chunk_size as i32;
        let pts = stroke.points();
        let r = stroke.radius as f64;
        let mut lo = [i32::MAX; 3];
        let mut hi = [i32::MIN; 3];
        for p in &pts {
            for a in 0..3 {
                lo[a] = lo[a].min((p[a] - r).floor().max(i32::MIN as f64 / 2.0) as i32);
                hi[a] = hi[a].max((p[a] + r).ceil().min(i32::MAX as f64 / 2.0) as i32);
            }
        }
        // Clip to the world's samples: x, z to the resident chunk rectangle, y to 0..=n.
        let wlo = [clo.x * n, 0, clo.z * n];
        let whi = [chi.x * n, n, chi.z * n];
        for a in 0..3 {
            lo[a] = lo[a].max(wlo[a]);
            hi[a] = hi[a].min(whi[a]);
            if lo[a] > hi[a] {
                return Ok(None);
            }
        }
        let (dair, dsolid) = default_air_solid(desc);
        let air = stroke.air.unwrap_or(dair);
        let solid = stroke.solid.unwrap_or(dsolid);
        let rel = |p: &[f64; 3]| {
            [
                (p[0] - lo[0] as f64) as f32,
                (p[1] - lo[1] as f64) as f32,
                (p[2] - lo[2] as f64) as f32,
            ]
        };
        let rp: Vec<[f32; 3]> = pts.iter().map(rel).collect();
        let points = rp
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let inv = rp.get(i + 1).map_or(0.0, |q| {
                    let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                    let l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    if l2 > 0.0 {
                        1.0 / l2
                    } else {
                        0.0
                    }
                });
                [p[0], p[1], p[2], inv]
            })
            .collect();
        let rf = stroke.radius;
        let core = rf * (1.0 - stroke.falloff);
        let fall = rf * rf - core * core;
        let uniform = BrushUniform {
            box_lo: [lo[0], lo[1], lo[2], 0],
            box_dims: [
                (hi[0] - lo[0] + 1) as u32,
                (hi[1] - lo[1] + 1) as u32,
                (hi[2] - lo[2] + 1) as u32,
                0,
            ],
            kind: stroke.kind.code(),
            point_count: pts.len() as u32,
            r2: rf * rf,
            fall_scale: if fall > 0.0 {
                1.0 / fall
            } else {
                BRUSH_HARD_EDGE
            },
            strength: stroke.strength,
            air: air.min(solid),
            solid: solid.max(air),
            iso: desc.iso,
            plane_y: (stroke.height.unwrap_or(stroke.center[1]) - lo[1] as f64) as f32,
            ramp: (solid - air).abs() * 0.25,
            zero: 0,
            _pad1: 0,
        };
        Ok(Some(BrushDispatch { uniform, points }))
    }

    pub fn box_lo(&self) -> [i32; 3] {
        let b = self.uniform.box_lo;
        [b[0], b[1], b[2]]
    }
    pub fn box_dims(&self) -> [u32; 3] {
        let d = self.uniform.box_dims;
        [d[0], d[1], d[2]]
    }

    /// The inclusive world box the brush reads: its box grown by one sample per side (the halo of
    /// `run_brush`'s `input`).
    pub fn input_box(&self) -> ([i32; 3], [i32; 3]) {
        let lo = self.box_lo();
        let dims = self.box_dims();
        (
            [lo[0] - 1, lo[1] - 1, lo[2] - 1],
            [
                lo[0] + dims[0] as i32,
                lo[1] + dims[1] as i32,
                lo[2] + dims[2] as i32,
            ],
        )
    }

    /// The brush's input snapshot of `world`: [`gather`] of [`BrushDispatch::input_box`].
    pub fn gather_input(&self, world: &World) -> Vec<f32> {
        let (lo, hi) = self.input_box();
        gather(world, lo, hi)
    }
}

/// The decoded densities of the inclusive world box `lo..=hi`, x fastest, [`BRUSH_ABSENT`] where no
/// resident chunk holds a sample (the brush snapshot).
pub fn gather(world: &World, lo: [i32; 3], hi: [i32; 3]) -> Vec<f32> {
    let d = [
        (hi[0] - lo[0] + 1).max(0) as usize,
        (hi[1] - lo[1] + 1).max(0) as usize,
        (hi[2] - lo[2] + 1).max(0) as usize,
    ];
    let mut out = vec![BRUSH_ABSENT; d[0] * d[1] * d[2]];
    let n = world.chunk_size() as i32;
    let s = world.samples_per_edge();
    let p = world.desc.precision;
    let owners = |v: i32| {
        let c = v.div_euclid(n);
        if v.rem_euclid(n) == 0 {
            [c, c - 1]
        } else {
            [c, c]
        }
    };
    for z in lo[2]..=hi[2] {
        for x in lo[0]..=hi[0] {
            // One chunk lookup per column; a face sample comes from whichever owner is resident.
            let found = owners(x)
                .into_iter()
                .flat_map(|cx| {
                    owners(z)
                        .into_iter()
                        .map(move |cz| ChunkCoord { x: cx, z: cz })
                })
                .find_map(|c| world.chunk(c));
            let Some(chunk) = found else { continue };
            let lx = (x - chunk.coord.x * n) as usize;
            let lz = (z - chunk.coord.z * n) as usize;
            let row = (x - lo[0]) as usize + d[0] * d[1] * (z - lo[2]) as usize;
            for y in lo[1].max(0)..=hi[1].min(n) {
                let v = match &chunk.data {
                    ChunkData::Uniform { value } => *value,
                    ChunkData::Dense { samples, .. } => {
                        load_sample(p, samples, lx + s * (y as usize + s * lz))
                    }
                };
                out[row + d[0] * (y - lo[1]) as usize] = v;
            }
        }
    }
    out
}

/// What undoing one stroke needs: the old stored values of the sub-box it changed and the chunks
/// it re-expanded from uniform.
#[derive(Clone, Debug, PartialEq)]
pub struct UndoRecord {
    /// Inclusive world sample box.
    pub lo: [i32; 3],
    pub hi: [i32; 3],
    pub precision: Precision,
    /// Encoded old samples of the box, x fastest, little-endian, bytes per sample of `precision`.
    old: Vec<u8>,
    /// Chunks that were uniform before the stroke, with their value.
    pub uniform_before: Vec<(ChunkCoord, f32)>,
}

fn sample_bytes(p: Precision) -> usize {
    match p {
        Precision::F32 => 4,
        Precision::F16 | Precision::U16 => 2,
        Precision::U8 => 1,
    }
}

impl UndoRecord {
    /// Memory this record occupies (its share of a history's budget).
    pub fn cost_bytes(&self) -> usize {
        std::mem::size_of::<UndoRecord>()
            + self.old.len()
            + self.uniform_before.len() * std::mem::size_of::<(ChunkCoord, f32)>()
    }

    fn old_value(&self, i: usize) -> f32 {
        let w = sample_bytes(self.precision);
        let mut b = [0u8; 4];
        b[..w].copy_from_slice(&self.old[i * w..i * w + w]);
        decode(self.precision, u32::from_le_bytes(b))
    }

    /// Puts the old values back; returns the chunks touched.
    pub fn restore(&self, world: &mut World) -> Vec<ChunkCoord> {
        let dx = (self.hi[0] - self.lo[0] + 1) as usize;
        let dy = (self.hi[1] - self.lo[1] + 1) as usize;
        let lo = self.lo;
        let mut touched = world.modify_box(self.lo, self.hi, |p, _| {
            let i = (p[0] - lo[0]) as usize
                + dx * ((p[1] - lo[1]) as usize + dy * (p[2] - lo[2]) as usize);
            self.old_value(i)
        });
        for &(coord, value) in &self.uniform_before {
            world.insert_chunk(Chunk {
                coord,
                data: ChunkData::Uniform { value },
            });
            if !touched.contains(&coord) {
                touched.push(coord);
            }
        }
        touched
    }
}

/// The result of applying one stroke.
#[derive(Clone, Debug, PartialEq)]
pub struct StrokeEdit {
    /// Chunks whose data changed (to re-upload and to mark edited).
    pub touched: Vec<ChunkCoord>,
    /// `None` when the stroke changed no stored sample.
    pub undo: Option<UndoRecord>,
}

/// Applies one stroke to `world` (gather, kernel, write of the changed sub-box).
pub fn apply_stroke(world: &mut World, stroke: &Stroke) -> Result<StrokeEdit, StrokeError> {
    let none = StrokeEdit {
        touched: Vec::new(),
        undo: None,
    };
    let Some(dispatch) = BrushDispatch::new(world, stroke)? else {
        return Ok(none);
    };
    let blo = dispatch.box_lo();
    let dims = dispatch.box_dims();
    let input = dispatch.gather_input(world);
    let out = run_brush(&dispatch.uniform, &dispatch.points, &input);
    let p = world.desc.precision;
    let u = &dispatch.uniform;
    let (dx, dy, dz) = (dims[0] as usize, dims[1] as usize, dims[2] as usize);
    // Tight box of samples whose stored value changes.
    let mut lo = [usize::MAX; 3];
    let mut hi = [0usize; 3];
    for k in 0..dz {
        for j in 0..dy {
            for i in 0..dx {
                let old = input[input_index(u, i as u32 + 1, j as u32 + 1, k as u32 + 1)];
                if old == BRUSH_ABSENT {
                    continue;
                }
                let new = quantize(p, out[i + dx * (j + dy * k)]);
                if !new.is_finite() {
                    let at = [blo[0] + i as i32, blo[1] + j as i32, blo[2] + k as i32];
                    return Err(StrokeError::Unstorable(at, new, p.label()));
                }
                if new.to_bits() != old.to_bits() {
                    for (a, v) in [i, j, k].into_iter().enumerate() {
                        lo[a] = lo[a].min(v);
                        hi[a] = hi[a].max(v);
                    }
                }
            }
        }
    }
    if lo[0] == usize::MAX {
        return Ok(none);
    }
    let wlo = [
        blo[0] + lo[0] as i32,
        blo[1] + lo[1] as i32,
        blo[2] + lo[2] as i32,
    ];
    let whi = [
        blo[0] + hi[0] as i32,
        blo[1] + hi[1] as i32,
        blo[2] + hi[2] as i32,
    ];
    let w = sample_bytes(p);
    let mut old =
        Vec::with_capacity((hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1) * w);
    for k in lo[2]..=hi[2] {
        for j in lo[1]..=hi[1] {
            for i in lo[0]..=hi[0] {
                let v = input[input_index(u, i as u32 + 1, j as u32 + 1, k as u32 + 1)];
                let e = if v == BRUSH_ABSENT { 0 } else { encode(p, v) };
                old.extend_from_slice(&e.to_le_bytes()[..w]);
            }
        }
    }
    let n = world.chunk_size() as i32;
    let mut uniform_before = Vec::new();
    for cx in (wlo[0] - 1).div_euclid(n)..=whi[0].div_euclid(n) {
        for cz in (wlo[2] - 1).div_euclid(n)..=whi[2].div_euclid(n) {
            let c = ChunkCoord { x: cx, z: cz };
            if let Some(Chunk {
                data: ChunkData::Uniform { value },
                ..
            }) = world.chunk(c)
            {
                uniform_before.push((c, *value));
            }
        }
    }
    let touched = world.modify_box(wlo, whi, |q, _| {
        let i = (q[0] - blo[0]) as usize;
        let j = (q[1] - blo[1]) as usize;
        let k = (q[2] - blo[2]) as usize;
        out[i + dx * (j + dy * k)]
    });
    uniform_before.retain(|(c, _)| touched.contains(c));
    Ok(StrokeEdit {
        touched,
        undo: Some(UndoRecord {
            lo: wlo,
            hi: whi,
            precision: p,
            old,
            uniform_before,
        }),
    })
}

/// The outcome of [`History::apply`].
#[derive(Clone, Debug, PartialEq)]
pub struct Applied {
    pub touched: Vec<ChunkCoord>,
    /// False when the stroke alone exceeds the budget (it was applied, but cannot be undone).
    pub undoable: bool,
}

/// Undo/redo of strokes on one world, within a memory budget (see the module docs).
#[derive(Clone, Debug)]
pub struct History {
    budget_bytes: usize,
    used_bytes: usize,
    undo: VecDeque<(Stroke, UndoRecord)>,
    redo: Vec<Stroke>,
}

impl Default for History {
    fn default() -> Self {
        History::new(History::DEFAULT_BUDGET_BYTES)
    }
}

impl History {
    pub const DEFAULT_BUDGET_BYTES: usize = 256 << 20;

    pub fn new(budget_bytes: usize) -> History {
        History {
            budget_bytes,
            used_bytes: 0,
            undo: VecDeque::new(),
            redo: Vec::new(),
        }
    }

    pub fn budget_bytes(&self) -> usize {
        self.budget_bytes
    }
    /// Bytes the history holds now (always ≤ the budget).
    pub fn used_bytes(&self) -> usize {
        self.used_bytes
    }
    pub fn undo_len(&self) -> usize {
        self.undo.len()
    }
    /// The stroke `redo` would re-apply.
    pub fn peek_redo(&self) -> Option<&Stroke> {
        self.redo.last()
    }
    pub fn redo_len(&self) -> usize {
        self.redo.len()
    }

    fn push(&mut self, stroke: Stroke, record: UndoRecord) -> bool {
        self.used_bytes += stroke.cost_bytes() + record.cost_bytes();
        self.undo.push_back((stroke, record));
        while self.used_bytes > self.budget_bytes {
            let Some((s, r)) = self.undo.pop_front() else {
                break;
            };
            self.used_bytes -= s.cost_bytes() + r.cost_bytes();
        }
        !self.undo.is_empty()
    }

    /// Applies a stroke and records it; clears the redo stack.
    pub fn apply(&mut self, world: &mut World, stroke: &Stroke) -> Result<Applied, StrokeError> {
        let edit = apply_stroke(world, stroke)?;
        for s in self.redo.drain(..) {
            self.used_bytes -= s.cost_bytes();
        }
        let undoable = match edit.undo {
            Some(record) => self.push(stroke.clone(), record),
            // Nothing changed: nothing to undo, and nothing recorded.
            None => true,
        };
        Ok(Applied {
            touched: edit.touched,
            undoable,
        })
    }

    /// Undoes the newest stroke; `None` when there is none. Returns the chunks touched.
    pub fn undo(&mut self, world: &mut World) -> Option<Vec<ChunkCoord>> {
        let (stroke, record) = self.undo.pop_back()?;
        self.used_bytes -= record.cost_bytes();
        let touched = record.restore(world);
        self.redo.push(stroke);
        Some(touched)
    }

    /// Re-applies the newest undone stroke; `None` when there is none.
    pub fn redo(&mut self, world: &mut World) -> Option<Vec<ChunkCoord>> {
        let stroke = self.redo.pop()?;
        self.used_bytes -= stroke.cost_bytes();
        // The stroke was validated when first applied, so this cannot fail.
        let edit = apply_stroke(world, &stroke).ok()?;
        if let Some(record) = edit.undo {
            self.push(stroke, record);
        }
        Some(edit.touched)
    }
}
