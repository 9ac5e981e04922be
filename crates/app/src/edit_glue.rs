//! The viewer's brush settings, mapped onto terrain-core's strokes ([`terrain_core::edit`]). The
//! world, its edits and its undo history live in the viewer's document (`viewer::document`).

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
    pub fn core(self) -> terrain_core::edit::BrushKind {
        use terrain_core::edit::BrushKind as K;
        match self {
            BrushKind::Remove => K::Remove,
            BrushKind::Add => K::Add,
            BrushKind::Smooth => K::Smooth,
            BrushKind::Flatten => K::Flatten,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BrushSettings {
    pub kind: BrushKind,
    pub radius: f32,
    pub strength: f32,
    /// Fraction of the radius over which the brush fades out.
    pub falloff: f32,
}

impl Default for BrushSettings {
    fn default() -> Self {
        BrushSettings {
            kind: BrushKind::Remove,
            radius: 6.0,
            strength: 0.8,
            falloff: 0.5,
        }
    }
}
