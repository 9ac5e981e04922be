//! The viewer's connection to terrain-core's editing and world files.

use std::path::Path;

use anyhow::{bail, Result};
use terrain_core::scene::Scene;
use terrain_core::world::{ChunkCoord, World};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BrushKind {
    Remove,
    Add,
    Smooth,
    Flatten,
}

impl BrushKind {
    pub const ALL: [BrushKind; 4] = [
        BrushKind::Remove,
        BrushKind::Add,
        BrushKind::Smooth,
        BrushKind::Flatten,
    ];
    pub fn label(self) -> &'static str {
        match self {
            BrushKind::Remove => "remove",
            BrushKind::Add => "add",
            BrushKind::Smooth => "smooth",
            BrushKind::Flatten => "flatten",
        }
    }
    pub fn parse(s: &str) -> Option<BrushKind> {
        Self::ALL.into_iter().find(|k| k.label() == s)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BrushSettings {
    pub kind: BrushKind,
    pub radius: f32,
    pub strength: f32,
}

impl Default for BrushSettings {
    fn default() -> Self {
        BrushSettings {
            kind: BrushKind::Remove,
            radius: 6.0,
            strength: 0.8,
        }
    }
}

pub fn apply_brush(world: &mut World, center: [f64; 3], b: &BrushSettings) -> Vec<ChunkCoord> {
    let r = b.radius as f64;
    let lo = [
        (center[0] - r).floor() as i32,
        (center[1] - r).floor() as i32,
        (center[2] - r).floor() as i32,
    ];
    let hi = [
        (center[0] + r).ceil() as i32,
        (center[1] + r).ceil() as i32,
        (center[2] + r).ceil() as i32,
    ];
    let kind = b.kind;
    let s = b.strength;
    world.modify_box(lo, hi, |p, old| {
        let d = ((p[0] as f64 - center[0]).powi(2)
            + (p[1] as f64 - center[1]).powi(2)
            + (p[2] as f64 - center[2]).powi(2))
        .sqrt();
        let w = (1.0 - d / r).clamp(0.0, 1.0) as f32 * s;
        match kind {
            BrushKind::Remove => old * (1.0 - w),
            BrushKind::Add => old + (1.0 - old) * w,
            BrushKind::Smooth | BrushKind::Flatten => old,
        }
    })
}

pub fn save_world(_world: &World, _scene: &Scene, path: &Path) -> Result<String> {
    bail!(
        "cannot save {}: world files are not wired into the viewer yet",
        path.display()
    )
}

pub fn load_world(path: &Path) -> Result<World> {
    bail!(
        "cannot load {}: world files are not wired into the viewer yet",
        path.display()
    )
}
