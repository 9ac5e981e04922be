//! What a frame renders with: intersection method, storage precision, feature set, and the
//! [`KernelConfig`] that turns a scene's needs into compile-time kernel specialisation.
//!
//! Contract: a feature a `KernelConfig` leaves out is compiled out of both GPU kernels (WGSL defines,
//! OpenCL `-D`), and the CPU reference treats it exactly like the run-time flag being off. The define
//! lists come from one exhaustive `match` per enum, so a new variant cannot be forgotten.

use serde::{Deserialize, Serialize};

use crate::layout::*;

/// Ray–isosurface intersection inside one trilinear cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Method {
    /// One linear root between the cell's entry and exit densities (thesis Alg. 4).
    Linear,
    /// `iterations` linear refinements on the sub-segment that keeps the sign change (Alg. 5).
    Neubauer { iterations: u32 },
    /// Marmitt et al.: split at the roots of the cubic's derivative, take the first sub-interval with
    /// a sign change, refine with Illinois regula falsi. Finds double crossings.
    Exact,
}

impl Method {
    pub const MAX_NEUBAUER_ITERATIONS: u32 = 16;

    pub fn code(self) -> u32 {
        match self {
            Method::Linear => METHOD_LINEAR,
            Method::Neubauer { .. } => METHOD_NEUBAUER,
            Method::Exact => METHOD_EXACT,
        }
    }
    pub fn iterations(self) -> u32 {
        match self {
            Method::Neubauer { iterations } => iterations,
            Method::Linear | Method::Exact => 0,
        }
    }
    pub fn label(self) -> String {
        match self {
            Method::Linear => "linear".into(),
            Method::Neubauer { iterations } => format!("neubauer-{iterations}"),
            Method::Exact => "exact".into(),
        }
    }
    /// Parses `linear`, `neubauer-N` / `neubauer` (2 iterations) or `exact`.
    pub fn parse(s: &str) -> Option<Method> {
        match s {
            "linear" => Some(Method::Linear),
            "exact" => Some(Method::Exact),
            "neubauer" => Some(Method::Neubauer { iterations: 2 }),
            _ => {
                let n: u32 = s.strip_prefix("neubauer-")?.parse().ok()?;
                (1..=Self::MAX_NEUBAUER_ITERATIONS)
                    .contains(&n)
                    .then_some(Method::Neubauer { iterations: n })
            }
        }
    }
}

/// How density samples are stored (on the CPU and on the GPU alike).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    #[default]
    F32,
    F16,
    /// Normalised: value = word / 65535.
    U16,
    /// Normalised: value = byte / 255.
    U8,
}

impl Precision {
    pub const ALL: [Precision; 4] = [
        Precision::F32,
        Precision::F16,
        Precision::U16,
        Precision::U8,
    ];

    pub fn code(self) -> u32 {
        match self {
            Precision::F32 => PRECISION_F32,
            Precision::F16 => PRECISION_F16,
            Precision::U16 => PRECISION_U16,
            Precision::U8 => PRECISION_U8,
        }
    }
    /// Samples packed into one u32 word.
    pub fn per_word(self) -> usize {
        match self {
            Precision::F32 => 1,
            Precision::F16 | Precision::U16 => 2,
            Precision::U8 => 4,
        }
    }
    pub fn label(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F16 => "f16",
            Precision::U16 => "u16",
            Precision::U8 => "u8",
        }
    }
    pub fn parse(s: &str) -> Option<Precision> {
        Self::ALL.into_iter().find(|p| p.label() == s)
    }
}

/// Switchable parts of the pipeline. Traversal accelerations and shading effects alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Features {
    pub occupancy: bool,
    /// Brick skipping over the occupancy bits (only with `occupancy`).
    pub bricks: bool,
    pub tight_box: bool,
    pub phong: bool,
    pub shadows: bool,
    pub triplanar: bool,
    pub bump: bool,
    pub water: bool,
    pub reflections: bool,
    pub cube: bool,
    /// Ambient occlusion from short any-hit rays (`RenderSpec::ao_rays`, `ao_length`).
    pub ao: bool,
    /// Shadows of a sun of finite size (`RenderSpec::sun_radius_deg`; only with `shadows`).
    pub soft_shadows: bool,
    /// A light at the camera (`RenderSpec::lamp`).
    pub lamp: bool,
    /// Far view: far chunks walked in coarser cells (`RenderSpec::lod_pixels`).
    pub lod: bool,
}

impl Default for Features {
    fn default() -> Self {
        Features {
            occupancy: true,
            bricks: true,
            tight_box: true,
            phong: true,
            shadows: true,
            triplanar: true,
            bump: true,
            water: true,
            reflections: true,
            cube: false,
            ao: false,
            soft_shadows: false,
            lamp: false,
            lod: false,
        }
    }
}

/// One switchable feature; used to enumerate flags and defines exhaustively.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Feature {
    Occupancy,
    Bricks,
    TightBox,
    Phong,
    Shadows,
    Triplanar,
    Bump,
    Water,
    Reflections,
    Cube,
    Ao,
    SoftShadows,
    Lamp,
    Lod,
}

impl Feature {
    pub const ALL: [Feature; 14] = [
        Feature::Occupancy,
        Feature::Bricks,
        Feature::TightBox,
        Feature::Phong,
        Feature::Shadows,
        Feature::Triplanar,
        Feature::Bump,
        Feature::Water,
        Feature::Reflections,
        Feature::Cube,
        Feature::Ao,
        Feature::SoftShadows,
        Feature::Lamp,
        Feature::Lod,
    ];
    pub fn flag(self) -> u32 {
        match self {
            Feature::Occupancy => FLAG_OCCUPANCY,
            Feature::Bricks => FLAG_BRICKS,
            Feature::TightBox => FLAG_TIGHT_BOX,
            Feature::Phong => FLAG_PHONG,
            Feature::Shadows => FLAG_SHADOWS,
            Feature::Triplanar => FLAG_TRIPLANAR,
            Feature::Bump => FLAG_BUMP,
            Feature::Water => FLAG_WATER,
            Feature::Reflections => FLAG_REFLECTIONS,
            Feature::Cube => FLAG_CUBE,
            Feature::Ao => FLAG_AO,
            Feature::SoftShadows => FLAG_SOFT_SHADOWS,
            Feature::Lamp => FLAG_LAMP,
            Feature::Lod => FLAG_LOD,
        }
    }
    /// The kernel define that compiles this feature in.
    pub fn define(self) -> &'static str {
        match self {
            Feature::Occupancy => "FEAT_OCCUPANCY",
            Feature::Bricks => "FEAT_BRICKS",
            Feature::TightBox => "FEAT_TIGHT_BOX",
            Feature::Phong => "FEAT_PHONG",
            Feature::Shadows => "FEAT_SHADOWS",
            Feature::Triplanar => "FEAT_TRIPLANAR",
            Feature::Bump => "FEAT_BUMP",
            Feature::Water => "FEAT_WATER",
            Feature::Reflections => "FEAT_REFLECTIONS",
            Feature::Cube => "FEAT_CUBE",
            Feature::Ao => "FEAT_AO",
            Feature::SoftShadows => "FEAT_SOFT_SHADOWS",
            Feature::Lamp => "FEAT_LAMP",
            Feature::Lod => "FEAT_LOD",
        }
    }
    pub fn get(self, f: &Features) -> bool {
        match self {
            Feature::Occupancy => f.occupancy,
            Feature::Bricks => f.bricks,
            Feature::TightBox => f.tight_box,
            Feature::Phong => f.phong,
            Feature::Shadows => f.shadows,
            Feature::Triplanar => f.triplanar,
            Feature::Bump => f.bump,
            Feature::Water => f.water,
            Feature::Reflections => f.reflections,
            Feature::Cube => f.cube,
            Feature::Ao => f.ao,
            Feature::SoftShadows => f.soft_shadows,
            Feature::Lamp => f.lamp,
            Feature::Lod => f.lod,
        }
    }
    pub fn set(self, f: &mut Features, on: bool) {
        match self {
            Feature::Occupancy => f.occupancy = on,
            Feature::Bricks => f.bricks = on,
            Feature::TightBox => f.tight_box = on,
            Feature::Phong => f.phong = on,
            Feature::Shadows => f.shadows = on,
            Feature::Triplanar => f.triplanar = on,
            Feature::Bump => f.bump = on,
            Feature::Water => f.water = on,
            Feature::Reflections => f.reflections = on,
            Feature::Cube => f.cube = on,
            Feature::Ao => f.ao = on,
            Feature::SoftShadows => f.soft_shadows = on,
            Feature::Lamp => f.lamp = on,
            Feature::Lod => f.lod = on,
        }
    }
}

impl Features {
    /// The run-time flag word of `FrameUniform::flags`.
    pub fn flags(&self) -> u32 {
        Feature::ALL
            .iter()
            .filter(|f| f.get(self))
            .map(|f| f.flag())
            .sum()
    }
    /// Every feature off: the bare flat walk with no acceleration and no shading effect.
    pub fn none() -> Features {
        let mut f = Features::default();
        for x in Feature::ALL {
            x.set(&mut f, false);
        }
        f
    }
    /// Every feature on.
    pub fn all() -> Features {
        let mut f = Features::default();
        for x in Feature::ALL {
            x.set(&mut f, true);
        }
        f
    }
}

/// What a kernel variant is compiled for.
///
/// `Specialised` compiles exactly the scene's method, precision and features; `Generic` compiles every
/// feature and method in and decides from `FrameUniform` at run time (the baseline that the
/// specialisation benchmark compares against, and what the viewer uses while a user toggles things).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KernelConfig {
    Specialised {
        method: Method,
        precision: Precision,
        features: Features,
    },
    Generic {
        precision: Precision,
    },
}

impl KernelConfig {
    /// The defines (name, value) of this variant, shared by WGSL and OpenCL C.
    ///
    /// Always defined: `PRECISION` (one of the `PRECISION_*` codes). Specialised variants define
    /// `METHOD` (a `METHOD_*` code), `NEUBAUER_ITERS`, and `FEAT_*` for each feature compiled in;
    /// generic variants define `GENERIC` and every `FEAT_*`.
    pub fn defines(&self) -> Vec<(String, String)> {
        let mut d = Vec::new();
        match *self {
            KernelConfig::Specialised {
                method,
                precision,
                features,
            } => {
                d.push(("PRECISION".into(), precision.code().to_string()));
                d.push(("METHOD".into(), method.code().to_string()));
                d.push(("NEUBAUER_ITERS".into(), method.iterations().to_string()));
                for f in Feature::ALL {
                    if f.get(&features) {
                        d.push((f.define().into(), "1".into()));
                    }
                }
            }
            KernelConfig::Generic { precision } => {
                d.push(("PRECISION".into(), precision.code().to_string()));
                d.push(("GENERIC".into(), "1".into()));
                for f in Feature::ALL {
                    d.push((f.define().into(), "1".into()));
                }
            }
        }
        d
    }

    /// Every define name a kernel source may test; anything else is an error in the preprocessors.
    /// `MULTI_PAGE` is not a scene feature: a backend sets it when the uploaded world needs more
    /// than one sample page (a single-page kernel reads its one page without a page switch);
    /// `SPARSE` neither: set when the world has sparsely stored chunks (`packed::WorldVariant`).
    /// `DISPLAY` neither: a backend sets it for the frames it presents, which write a colour and a
    /// hit distance per pixel instead of the 32-byte `PixelOut` that tests and tools read.
    /// `TRACE_NOINLINE` neither: a measurement build option of the OpenCL twin (one called copy of
    /// the traversal instead of one inlined per call site; `ISOTERRA_OCL_OPTIONS=-DTRACE_NOINLINE`).
    /// `QUERY_SPHERES_ONLY` neither: the query kernel of a batch of sphere casts alone
    /// (`query::QueryKinds`).
    pub fn known_defines() -> Vec<&'static str> {
        let mut v = vec![
            "PRECISION",
            "METHOD",
            "NEUBAUER_ITERS",
            "GENERIC",
            "MULTI_PAGE",
            "SPARSE",
            "CR_DIVIDE",
            "DISPLAY",
            "TRACE_NOINLINE",
            "QUERY_SPHERES_ONLY",
        ];
        v.extend(Feature::ALL.iter().map(|f| f.define()));
        v
    }

    pub fn precision(&self) -> Precision {
        match *self {
            KernelConfig::Specialised { precision, .. } | KernelConfig::Generic { precision } => {
                precision
            }
        }
    }

    /// Whether `frame` may be rendered by this variant (a specialised kernel has its method and
    /// feature set baked in, so the frame must ask for exactly those).
    pub fn accepts(&self, frame: &FrameUniform) -> bool {
        match *self {
            KernelConfig::Specialised {
                method,
                precision,
                features,
            } => {
                frame.method == method.code()
                    && frame.neubauer_iters == method.iterations()
                    && frame.precision == precision.code()
                    && frame.flags == features.flags()
            }
            KernelConfig::Generic { precision } => frame.precision == precision.code(),
        }
    }

    /// A short stable name for caches, file names and benchmark rows.
    pub fn label(&self) -> String {
        match *self {
            KernelConfig::Specialised {
                method,
                precision,
                features,
            } => {
                format!(
                    "spec-{}-{}-{:03x}",
                    method.label(),
                    precision.label(),
                    features.flags()
                )
            }
            KernelConfig::Generic { precision } => format!("generic-{}", precision.label()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_are_distinct_bits() {
        let mut seen = 0u32;
        for f in Feature::ALL {
            assert_eq!(f.flag().count_ones(), 1);
            assert_eq!(seen & f.flag(), 0);
            seen |= f.flag();
        }
        assert_eq!(Features::all().flags(), seen);
    }

    #[test]
    fn method_parse_round_trips() {
        for m in [
            Method::Linear,
            Method::Exact,
            Method::Neubauer { iterations: 3 },
        ] {
            assert_eq!(Method::parse(&m.label()), Some(m));
        }
        assert_eq!(Method::parse("neubauer-0"), None);
        assert_eq!(Method::parse("neubauer-99"), None);
        assert_eq!(Method::parse("cubic"), None);
    }

    #[test]
    fn specialised_defines_only_enabled_features() {
        let features = Features {
            water: false,
            ..Default::default()
        };
        let cfg = KernelConfig::Specialised {
            method: Method::Exact,
            precision: Precision::U8,
            features,
        };
        let d = cfg.defines();
        assert!(d.iter().any(|(k, v)| k == "PRECISION" && v == "3"));
        assert!(d.iter().any(|(k, _)| k == "FEAT_SHADOWS"));
        assert!(!d.iter().any(|(k, _)| k == "FEAT_WATER"));
        let known = KernelConfig::known_defines();
        assert!(d.iter().all(|(k, _)| known.contains(&k.as_str())));
    }
}
