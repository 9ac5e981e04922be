//! Generator parameters: the domain type a scene, a world file and the GPU generator's uniform are
//! made from (the density function itself is the CPU twin `reference::generate`).

use serde::{Deserialize, Serialize};

/// One noise octave.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Octave {
    /// log2 of the lattice spacing in (rotated) voxels.
    pub shift: u32,
    /// Amplitude in density units before the final `0.5 + 0.5 * raw` mapping.
    pub amplitude: f32,
    /// 0 = axis-aligned, 1 or 2 = one of the integer rotations (scale 3 or 7 folded into `shift`).
    pub rotation: u32,
}

/// Generator parameters. Defaults are for a 128-voxel-high world; [`GeneratorParams::for_height`]
/// scales them for other heights (presets use it so that small test worlds still show terrain).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeneratorParams {
    /// Height (voxels) of the −y ground plane before noise.
    pub ground_level: f32,
    /// Raw density change per voxel of height (the −y term's slope).
    pub height_slope: f32,
    pub octaves: Vec<Octave>,
    /// Tunnels: where |noise| < `cave_width` the density drops by up to `cave_depth`.
    pub cave_shift: u32,
    pub cave_width: f32,
    pub cave_depth: f32,
    /// Caves only below this height (voxels).
    pub cave_ceiling: f32,
    /// Solid floor: raw density rises by `bedrock_slope` per voxel below `bedrock_level`.
    pub bedrock_level: f32,
    pub bedrock_slope: f32,
}

impl Default for GeneratorParams {
    fn default() -> Self {
        GeneratorParams {
            ground_level: 48.0,
            height_slope: 1.0 / 40.0,
            octaves: vec![
                Octave {
                    shift: 8,
                    amplitude: 1.10,
                    rotation: 0,
                },
                Octave {
                    shift: 7,
                    amplitude: 0.55,
                    rotation: 1,
                },
                Octave {
                    shift: 6,
                    amplitude: 0.30,
                    rotation: 2,
                },
                Octave {
                    shift: 5,
                    amplitude: 0.16,
                    rotation: 1,
                },
                Octave {
                    shift: 4,
                    amplitude: 0.08,
                    rotation: 0,
                },
                Octave {
                    shift: 3,
                    amplitude: 0.04,
                    rotation: 2,
                },
            ],
            cave_shift: 5,
            cave_width: 0.07,
            cave_depth: 1.4,
            cave_ceiling: 40.0,
            bedrock_level: 3.0,
            bedrock_slope: 0.5,
        }
    }
}

/// A parameter set that cannot be generated from, with the reason.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ParamError {
    #[error("generator parameter `{0}` is not finite")]
    NotFinite(&'static str),
    #[error("octave {index}: shift {shift} outside 1..=20")]
    OctaveShift { index: usize, shift: u32 },
    #[error("octave {index}: rotation {rotation} is not 0, 1 or 2")]
    OctaveRotation { index: usize, rotation: u32 },
    #[error("{0} octaves; at most {MAX_OCTAVES} are supported")]
    TooManyOctaves(usize),
    #[error("cave_shift {0} outside 1..=20")]
    CaveShift(u32),
}

/// The GPU generators hold octaves in a fixed array (defined with the kernels' uniform).
pub use crate::layout::MAX_OCTAVES;

impl GeneratorParams {
    /// Defaults scaled to a world `height` voxels high: heights and the slope scale linearly, the
    /// noise periods by the nearest power of two.
    pub fn for_height(height: u32) -> GeneratorParams {
        let d = GeneratorParams::default();
        let k = height as f32 / 128.0;
        // Shift change: round(log2(k)).
        let ds = (k.log2()).round() as i32;
        let sh = |s: u32| (s as i32 + ds).clamp(1, 20) as u32;
        GeneratorParams {
            ground_level: d.ground_level * k,
            height_slope: d.height_slope / k,
            octaves: d
                .octaves
                .iter()
                .map(|o| Octave {
                    shift: sh(o.shift),
                    ..*o
                })
                .collect(),
            cave_shift: sh(d.cave_shift),
            cave_ceiling: d.cave_ceiling * k,
            bedrock_level: (d.bedrock_level * k).max(1.0),
            bedrock_slope: d.bedrock_slope / k,
            ..d
        }
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        let scalars = [
            ("ground_level", self.ground_level),
            ("height_slope", self.height_slope),
            ("cave_width", self.cave_width),
            ("cave_depth", self.cave_depth),
            ("cave_ceiling", self.cave_ceiling),
            ("bedrock_level", self.bedrock_level),
            ("bedrock_slope", self.bedrock_slope),
        ];
        for (name, v) in scalars {
            if !v.is_finite() {
                return Err(ParamError::NotFinite(name));
            }
        }
        if self.octaves.len() > MAX_OCTAVES as usize {
            return Err(ParamError::TooManyOctaves(self.octaves.len()));
        }
        for (index, o) in self.octaves.iter().enumerate() {
            if !(1..=20).contains(&o.shift) {
                return Err(ParamError::OctaveShift {
                    index,
                    shift: o.shift,
                });
            }
            if o.rotation > 2 {
                return Err(ParamError::OctaveRotation {
                    index,
                    rotation: o.rotation,
                });
            }
            if !o.amplitude.is_finite() {
                return Err(ParamError::NotFinite("octave amplitude"));
            }
        }
        if !(1..=20).contains(&self.cave_shift) {
            return Err(ParamError::CaveShift(self.cave_shift));
        }
        Ok(())
    }
}
