//! The hand-editable TOML of a scene (`isoterra scene`, [`crate::scene::Scene::to_toml`]).
//!
//! Design: the scene goes through `serde_json` first, because its writer prints every `f32` with
//! the shortest digits that read back to the same `f32` (`0.3`, not `0.30000001192092896` as the
//! `toml` writer gives after widening to `f64`). That tree is then written as TOML by hand: one
//! table per section, a comment above every key (what it means, its unit), arrays of numbers and
//! small tables (the method) on one line, unset options as commented-out lines. The caller checks
//! that the text parses back to the same scene and falls back to the plain `toml` writer if not,
//! so the contract "prints what reads back identically" never depends on this formatter.

use serde::de::{Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};

/// A serialised value with its tables' keys in the order the struct declares them (serde_json's
/// own `Value` sorts them).
#[derive(Debug)]
enum Value {
    Null,
    Bool(bool),
    Int(i128),
    Float(f64),
    String(String),
    Array(Vec<Value>),
    Object(Vec<(String, Value)>),
}

impl Value {
    fn is_null(&self) -> bool {
        matches!(self, Value::Null)
    }
    fn is_object(&self) -> bool {
        matches!(self, Value::Object(_))
    }
}

impl<'de> Deserialize<'de> for Value {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Value, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Value;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON value")
            }
            fn visit_unit<E>(self) -> Result<Value, E> {
                Ok(Value::Null)
            }
            fn visit_none<E>(self) -> Result<Value, E> {
                Ok(Value::Null)
            }
            fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
                Value::deserialize(d)
            }
            fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
                Ok(Value::Bool(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
                Ok(Value::Int(v.into()))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
                Ok(Value::Int(v.into()))
            }
            fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
                Ok(Value::Float(v))
            }
            fn visit_str<E>(self, v: &str) -> Result<Value, E> {
                Ok(Value::String(v.into()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<Value, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = a.next_element()? {
                    v.push(x);
                }
                Ok(Value::Array(v))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<Value, A::Error> {
                let mut v = Vec::new();
                while let Some((k, x)) = a.next_entry::<String, Value>()? {
                    v.push((k, x));
                }
                Ok(Value::Object(v))
            }
        }
        d.deserialize_any(V)
    }
}

/// The comment above a key, by dotted path (`render.features.water`). Arrays of tables
/// (`world.generator.octaves`) use the array's path for their own keys' prefix.
fn comment(path: &str) -> Option<&'static str> {
    Some(match path {
        "name" => "Scene name (shown in logs; a preset's name if printed from one).",
        "world" => "The world: its size, seed, storage and generator.",
        "world.chunks" => "Chunks in x and z.",
        "world.chunk_size" => "Voxels per chunk edge, 2..=256 (the world is one chunk high).",
        "world.origin" => "Chunk coordinate (x, z) of the first chunk.",
        "world.seed" => "Generator seed, 0..=9223372036854775807.",
        "world.precision" => "Sample storage: \"f32\", \"f16\", \"u16\" or \"u8\".",
        "world.iso" => "Density of the surface: solid where density >= iso (0..1).",
        "world.stream" => {
            "Streamed: no edges; chunks are made on the device around the camera (chunks/origin frame the start)."
        }
        "world.stream.radius" => "Window radius in chunks (the window is 2r+1 chunks a side), 0..=128.",
        "world.stream.pool" => "Chunk slots on the device; absent = the window plus one ring.",
        "world.stream.budget" => "Chunks made per frame at most (nearest in view first).",
        "world.generator" => {
            "Generator parameters (voxels and density units); absent = defaults scaled to the height."
        }
        "world.generator.ground_level" => "Height (voxels) of the ground plane before noise.",
        "world.generator.height_slope" => "Raw density change per voxel of height.",
        "world.generator.octaves" => "Noise octaves, coarsest first.",
        "world.generator.octaves.shift" => "log2 of the lattice spacing in voxels.",
        "world.generator.octaves.amplitude" => "Amplitude in density units.",
        "world.generator.octaves.rotation" => "0 = axis-aligned, 1 or 2 = a rotated lattice.",
        "world.generator.cave_shift" => "log2 of the cave noise's lattice spacing.",
        "world.generator.cave_width" => "Tunnels where |noise| < cave_width.",
        "world.generator.cave_depth" => "How far the density drops inside a tunnel.",
        "world.generator.cave_ceiling" => "Caves only below this height (voxels).",
        "world.generator.bedrock_level" => "Solid floor below this height (voxels).",
        "world.generator.bedrock_slope" => "Raw density rise per voxel below bedrock_level.",
        "camera" => "Where the camera is once the world exists.",
        "camera.framing" => {
            "\"fixed\" (the positions below), \"cave\" (inside the most open cave) or \"lake\" (over the deepest lake)."
        }
        "camera.position" => "Absolute position [x, y, z] in voxels; overrides position_frac.",
        "camera.position_frac" => "Position as fractions of the world box [x, y, z].",
        "camera.lift_frac" => "Added to y: this fraction of the larger horizontal extent.",
        "camera.look_at" => "Absolute look-at point [x, y, z] in voxels; overrides look_at_frac.",
        "camera.look_at_frac" => {
            "Look-at point as fractions of the world box; absent = yaw_deg / pitch_deg."
        }
        "camera.yaw_deg" => "Heading in degrees (when no look-at point is set).",
        "camera.pitch_deg" => "Pitch in degrees, -89..89 (when no look-at point is set).",
        "camera.fov_y_deg" => "Vertical field of view in degrees.",
        "camera.min_clearance_frac" => {
            "The camera stays at least this fraction of the height above the ground."
        }
        "render" => "How the frame is rendered.",
        "render.method" => {
            "Root refinement: { kind = \"linear\" }, { kind = \"neubauer\", iterations = 1..16 } or { kind = \"exact\" }."
        }
        "render.features" => "Switchable parts of the pipeline (true / false).",
        "render.features.occupancy" => "Skip empty cells with the occupancy bits.",
        "render.features.bricks" => "Skip empty 4^3 bricks whole (needs occupancy).",
        "render.features.tight_box" => "Clip rays to each chunk's tight bounding box.",
        "render.features.phong" => "Phong shading (else flat colour).",
        "render.features.shadows" => "Shadow rays towards the sun.",
        "render.features.triplanar" => "Triplanar texturing.",
        "render.features.bump" => "Bump mapping.",
        "render.features.water" => "The water plane.",
        "render.features.reflections" => "Reflections on the water.",
        "render.features.cube" => "Cube mode: every solid cell drawn as a block (face normals).",
        "render.features.ao" => "Ambient occlusion from ao_rays short rays per hit.",
        "render.features.soft_shadows" => "Soft shadows of a sun of sun_radius_deg (with shadows).",
        "render.features.lamp" => "A light at the camera (caves).",
        "render.features.lod" => "Far view: far chunks walked in cells of 2^3 and 4^3 voxels (render.lod_pixels).",
        "render.ao_rays" => "AO rays per hit, 0..=16 (a resting viewer averages frames).",
        "render.ao_length" => "Length of an AO ray in voxels; absent = an eighth of the chunk size.",
        "render.ao_strength" => "Fraction of the ambient light full occlusion removes, 0..1.",
        "render.sun_radius_deg" => "Angular radius of the sun in degrees (soft shadows, the disc).",
        "render.lamp" => "Intensity of the lamp at the camera.",
        "render.lamp_range" => "Distance (voxels) where the lamp falls to half; absent = half a chunk.",
        "render.lod_pixels" => "Far view: 2^3 cells where a voxel is at most 1/lod_pixels of a pixel, 4^3 at twice that distance.",
        "render.sun_azimuth_deg" => "Sun direction: azimuth in degrees.",
        "render.sun_elevation_deg" => "Sun direction: elevation above the horizon in degrees.",
        "render.water_level_frac" => "Water plane height as a fraction of the world height.",
        "render.water_level" => "Water plane height in voxels; overrides water_level_frac.",
        "render.time" => "Animation time in seconds (waves).",
        "render.normal_eps" => "Step (voxels) of the central differences for normals.",
        "render.ambient" => "Ambient light, 0..1.",
        "render.diffuse" => "Diffuse light, 0..1.",
        "render.specular" => "Specular light, 0..1.",
        "render.bump_strength" => "Strength of the bump mapping.",
        "render.fog_distance" => "Haze distance in voxels; absent = twice the world's diagonal.",
        "render.water_extinction_frac" => {
            "Distance through water at which terrain fades to 1/e, as a fraction of the height."
        }
        "render.wave_amplitude" => "Wave height in voxels.",
        "render.sky_zenith" => "Sky colour overhead, linear RGB 0..1.",
        "render.sky_horizon" => "Sky colour at the horizon, linear RGB 0..1.",
        "render.water_color" => "Water colour, linear RGB 0..1.",
        "render.max_steps" => {
            "DDA step bound per ray; absent = 3 x (width + depth + height) + 64, enough for any ray."
        }
        _ => return None,
    })
}

fn key(k: &str) -> String {
    if !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        k.to_string()
    } else {
        serde_json::to_string(k).expect("strings serialise")
    }
}

/// A float as TOML: the shortest digits (and always a point or an exponent, so it reads back as a
/// float). `None` for what TOML cannot hold here (NaN, infinity).
fn float(v: f64) -> Option<String> {
    if !v.is_finite() {
        return None;
    }
    let s = format!("{v}");
    Some(if s.contains(['.', 'e', 'E']) {
        s
    } else {
        format!("{s}.0")
    })
}

/// A value on one line (scalars, arrays, small tables as inline tables).
fn inline(v: &Value) -> Option<String> {
    Some(match v {
        Value::Null => return None,
        Value::Bool(b) => b.to_string(),
        Value::Int(i) => i.to_string(),
        Value::Float(f) => float(*f)?,
        Value::String(s) => serde_json::to_string(s).ok()?,
        Value::Array(a) => {
            let items: Option<Vec<String>> = a.iter().map(inline).collect();
            format!("[{}]", items?.join(", "))
        }
        Value::Object(m) => {
            let items: Option<Vec<String>> = m
                .iter()
                .filter(|(_, v)| !v.is_null())
                .map(|(k, v)| Some(format!("{} = {}", key(k), inline(v)?)))
                .collect();
            format!("{{ {} }}", items?.join(", "))
        }
    })
}

/// Whether a value is written as its own `[table]` / `[[array of tables]]` rather than inline.
fn is_table(path: &str, v: &Value) -> bool {
    match v {
        // The method is a small tagged table; on one line it reads like the CLI's `--method`.
        Value::Object(_) => path != "render.method",
        Value::Array(a) => !a.is_empty() && a.iter().all(Value::is_object),
        _ => false,
    }
}

fn write_comment(out: &mut String, path: &str) {
    if let Some(c) = comment(path) {
        out.push_str("# ");
        out.push_str(c);
        out.push('\n');
    }
}

fn write_table(out: &mut String, path: &str, map: &[(String, Value)]) -> Option<()> {
    let join = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    for (k, v) in map {
        let p = join(k);
        if is_table(&p, v) {
            continue;
        }
        write_comment(out, &p);
        match v {
            Value::Null => out.push_str(&format!("# {} =\n", key(k))),
            _ => out.push_str(&format!("{} = {}\n", key(k), inline(v)?)),
        }
    }
    for (k, v) in map {
        let p = join(k);
        if !is_table(&p, v) {
            continue;
        }
        out.push('\n');
        write_comment(out, &p);
        match v {
            Value::Object(m) => {
                out.push_str(&format!("[{p}]\n"));
                write_table(out, &p, m)?;
            }
            Value::Array(a) => {
                for (i, item) in a.iter().enumerate() {
                    if i > 0 {
                        out.push('\n');
                    }
                    out.push_str(&format!("[[{p}]]\n"));
                    let Value::Object(m) = item else {
                        return None;
                    };
                    write_table(out, &p, m)?;
                }
            }
            _ => unreachable!("is_table"),
        }
    }
    Some(())
}

/// The commented TOML of any serialisable value whose top level is a table; `None` when it holds
/// what this writer does not handle (non-finite floats, a top level that is not a table).
pub(crate) fn to_commented_toml<T: serde::Serialize>(value: &T, header: &str) -> Option<String> {
    // Through text, not `serde_json::to_value`: only the writer keeps an `f32`'s short digits.
    let text = serde_json::to_string(value).ok()?;
    let tree: Value = serde_json::from_str(&text).ok()?;
    let mut out = String::new();
    for l in header.lines() {
        out.push_str("# ");
        out.push_str(l);
        out.push('\n');
    }
    out.push('\n');
    let Value::Object(top) = tree else {
        return None;
    };
    write_table(&mut out, "", &top)?;
    Some(out)
}
