//! Scenes: a world, a camera and render settings, as TOML (every parameter) or a named preset.
//!
//! Presets frame the world whatever its size: camera positions are fractions of the world box
//! (plus a lift proportional to its horizontal extent), the camera is kept above the ground, and
//! `cave` / `water` search the generated world for a cave and a lake. Presets (thesis Table 6.2
//! scenes first):
//! - `close-up`: low over the ground near the centre, looking across nearby terrain.
//! - `birds-eye`: high above one edge, looking down across the world to a sliver of sky.
//! - `overview`: from outside a corner, high up, the whole world in view.
//! - `cave`: inside a generated cave, looking along its longest free run (a tunnel is carved if the
//!   world has no cave).
//! - `water`: low over the deepest lake, looking towards the highest peak, reflections on.

use std::path::Path;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::config::{Features, KernelConfig, Method, Precision};
use crate::generator::GeneratorParams;
use crate::layout::*;
use crate::world::{ChunkCoord, Field, World, WorldDesc, WorldError};

pub const PRESETS: [&str; 5] = ["close-up", "birds-eye", "overview", "cave", "water"];

/// The largest seed a scene holds: scenes are TOML, whose integers are signed 64-bit, so larger
/// seeds could not be written out (`isoterra scene`) or read back.
pub const MAX_SEED: u64 = i64::MAX as u64;

/// Bound on the world's voxel coordinates (each axis, both signs): 2^30, half of what i32 voxel
/// coordinates hold. Chunk origins, sample positions (`origin · chunk_size + extent + 1`) and the
/// camera placed around the world (outside it by a fraction of its size) all stay well inside i32,
/// which is what the kernels use for voxel coordinates (positions are re-based on an i32 frame
/// origin).
pub const MAX_VOXEL_COORD: i64 = 1 << 30;

/// Fixed-size arrays that must have exactly their length in a scene file (serde's arrays accept
/// and silently drop extra values from TOML).
mod exact {
    use serde::de::{Deserialize, Deserializer, Error};

    fn exact<T, const N: usize, E: Error>(v: Vec<T>) -> Result<[T; N], E> {
        let len = v.len();
        v.try_into().map_err(|_| {
            E::custom(format!(
                "{len} value{} given, exactly {N} expected",
                if len == 1 { "" } else { "s" }
            ))
        })
    }

    pub fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
    where
        D: Deserializer<'de>,
        T: Deserialize<'de>,
    {
        exact(Vec::<T>::deserialize(d)?)
    }

    pub fn option_array<'de, D, T, const N: usize>(d: D) -> Result<Option<[T; N]>, D::Error>
    where
        D: Deserializer<'de>,
        T: Deserialize<'de>,
    {
        Option::<Vec<T>>::deserialize(d)?.map(exact).transpose()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    pub world: WorldSpec,
    pub camera: CameraSpec,
    pub render: RenderSpec,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldSpec {
    /// Chunks in x and z.
    #[serde(deserialize_with = "exact::array")]
    pub chunks: [u32; 2],
    /// Voxels per chunk edge (the world is one chunk high).
    pub chunk_size: u32,
    /// Chunk coordinate of the first chunk (worlds need not start at the origin).
    #[serde(deserialize_with = "exact::array")]
    pub origin: [i32; 2],
    /// At most [`MAX_SEED`]: TOML integers are signed 64-bit.
    pub seed: u64,
    pub precision: Precision,
    pub iso: f32,
    /// Generator parameters; `None` = defaults scaled to the world height.
    pub generator: Option<GeneratorParams>,
    /// Streamed (`stream.rs`): the world has no edges; chunks are made around the camera in a
    /// window of `radius` chunks (`chunks` and `origin` then only frame the start).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stream: Option<StreamSpec>,
}

/// `[world.stream]`: the streamed window, its pool and the chunks made per frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StreamSpec {
    pub radius: u32,
    /// Slots; `None` = the window plus one ring.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pool: Option<usize>,
    pub budget: usize,
}

impl Default for StreamSpec {
    fn default() -> Self {
        StreamSpec {
            radius: 6,
            pool: None,
            budget: 8,
        }
    }
}

impl StreamSpec {
    pub fn config(&self) -> crate::stream::StreamConfig {
        let mut c = crate::stream::StreamConfig::with_radius(self.radius, self.budget);
        if let Some(p) = self.pool {
            c.pool = p;
        }
        c
    }
}

impl Default for WorldSpec {
    fn default() -> Self {
        WorldSpec {
            chunks: [12, 12],
            chunk_size: 128,
            origin: [0, 0],
            seed: 1,
            precision: Precision::F32,
            iso: 0.5,
            generator: None,
            stream: None,
        }
    }
}

/// How the camera is placed once the world exists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Framing {
    /// `position` / `look_at` as given.
    #[default]
    Fixed,
    /// Inside the most open cave found.
    Cave,
    /// Over the deepest point below the water level, looking at the highest peak.
    Lake,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSpec {
    pub framing: Framing,
    /// Absolute world position (voxels); overrides `position_frac`.
    #[serde(deserialize_with = "exact::option_array")]
    pub position: Option<[f64; 3]>,
    /// Position as fractions of the world box (x of width, y of height, z of depth).
    #[serde(deserialize_with = "exact::array")]
    pub position_frac: [f64; 3],
    /// Added to y: this fraction of the larger horizontal extent (keeps wide worlds in view).
    pub lift_frac: f64,
    /// Absolute look-at point; overrides `look_at_frac`.
    #[serde(deserialize_with = "exact::option_array")]
    pub look_at: Option<[f64; 3]>,
    /// Look-at point as fractions of the world box; `None` uses yaw/pitch.
    #[serde(deserialize_with = "exact::option_array")]
    pub look_at_frac: Option<[f64; 3]>,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub fov_y_deg: f64,
    /// Lift the camera to at least this fraction of the height above the ground below it.
    pub min_clearance_frac: f64,
}

impl Default for CameraSpec {
    fn default() -> Self {
        CameraSpec {
            framing: Framing::Fixed,
            position: None,
            position_frac: [0.5, 0.8, 0.2],
            lift_frac: 0.0,
            look_at: None,
            look_at_frac: Some([0.5, 0.3, 0.5]),
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            fov_y_deg: 60.0,
            min_clearance_frac: 0.08,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderSpec {
    pub method: Method,
    pub features: Features,
    pub sun_azimuth_deg: f32,
    pub sun_elevation_deg: f32,
    /// Water plane height as a fraction of the world height (`water_level` overrides).
    pub water_level_frac: f32,
    pub water_level: Option<f32>,
    pub time: f32,
    pub normal_eps: f32,
    pub ambient: f32,
    pub diffuse: f32,
    pub specular: f32,
    pub bump_strength: f32,
    /// Haze distance in voxels; `None` = twice the world's diagonal.
    pub fog_distance: Option<f32>,
    /// Distance through water at which terrain fades to 1/e, as a fraction of the height.
    pub water_extinction_frac: f32,
    pub wave_amplitude: f32,
    #[serde(deserialize_with = "exact::array")]
    pub sky_zenith: [f32; 3],
    #[serde(deserialize_with = "exact::array")]
    pub sky_horizon: [f32; 3],
    #[serde(deserialize_with = "exact::array")]
    pub water_color: [f32; 3],
    /// Voxel DDA step bound per ray; `None` = 3 × (width + depth + height) + 64, enough for any ray.
    pub max_steps: Option<u32>,
    /// Ambient-occlusion rays per primary hit (`features.ao`), at most `MAX_AO_RAYS`. A resting
    /// viewer accumulates frames, so even 1–2 rays converge.
    pub ao_rays: u32,
    /// Length of an AO ray in voxels; `None` = an eighth of the chunk size.
    pub ao_length: Option<f32>,
    /// Fraction of the ambient light that full occlusion removes.
    pub ao_strength: f32,
    /// Angular radius of the sun in degrees: the soft-shadow cone (`features.soft_shadows`) and
    /// the disc drawn in the sky.
    pub sun_radius_deg: f32,
    /// Intensity of the light at the camera (`features.lamp`).
    pub lamp: f32,
    /// Distance at which the lamp has fallen to half, in voxels; `None` = half the chunk size.
    pub lamp_range: Option<f32>,
    /// Far view (`features.lod`): a chunk is walked in cells of 2³ voxels where a voxel covers at
    /// most `1 / lod_pixels` of a pixel's height (it is that far from the camera), in cells of 4³
    /// at twice that distance. 2: a far cell of 2 voxels spans at most a pixel where it starts.
    pub lod_pixels: f32,
}

impl Default for RenderSpec {
    fn default() -> Self {
        RenderSpec {
            method: Method::Neubauer { iterations: 2 },
            features: Features::default(),
            sun_azimuth_deg: 140.0,
            sun_elevation_deg: 38.0,
            water_level_frac: 0.3,
            water_level: None,
            time: 0.0,
            normal_eps: 1.0,
            ambient: 0.32,
            diffuse: 0.78,
            specular: 0.18,
            bump_strength: 0.35,
            fog_distance: None,
            water_extinction_frac: 0.1,
            wave_amplitude: 0.25,
            sky_zenith: [0.22, 0.42, 0.78],
            sky_horizon: [0.74, 0.84, 0.94],
            water_color: [0.05, 0.22, 0.30],
            max_steps: None,
            ao_rays: 2,
            ao_length: None,
            ao_strength: 0.85,
            sun_radius_deg: 1.5,
            lamp: 0.9,
            lamp_range: None,
            lod_pixels: 2.0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("unknown scene `{0}` (presets: close-up, birds-eye, overview, cave, water, or a .toml file)")]
    Unknown(String),
    #[error("cannot read scene file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("scene file {path} is not a valid scene: {message}")]
    Parse { path: String, message: String },
    #[error("invalid scene: {0}")]
    Invalid(String),
    #[error(transparent)]
    World(#[from] WorldError),
}

impl Scene {
    /// A named preset on the default world (12 × 12 chunks of 128³).
    pub fn preset(name: &str) -> Option<Scene> {
        let mut camera = CameraSpec::default();
        let mut render = RenderSpec::default();
        match name {
            "close-up" => {
                camera.position_frac = [0.42, 0.6, 0.30];
                camera.look_at_frac = Some([0.5, 0.3, 0.46]);
                camera.min_clearance_frac = 0.12;
                camera.fov_y_deg = 60.0;
            }
            "birds-eye" => {
                camera.position_frac = [0.5, 1.0, 0.02];
                camera.lift_frac = 0.2;
                camera.look_at_frac = Some([0.5, 0.0, 0.85]);
                camera.fov_y_deg = 62.0;
            }
            "overview" => {
                camera.position_frac = [-0.12, 1.0, -0.12];
                camera.lift_frac = 0.32;
                camera.look_at_frac = Some([0.55, 0.1, 0.55]);
                camera.fov_y_deg = 55.0;
            }
            "cave" => {
                camera.framing = Framing::Cave;
                camera.fov_y_deg = 75.0;
                render.features.water = false;
                // Little sunlight reaches a cave: a lamp at the camera lights it, and ambient
                // occlusion gives its walls their shape.
                render.features.ao = true;
                render.features.lamp = true;
                render.ambient = 0.3;
            }
            "water" => {
                camera.framing = Framing::Lake;
                camera.fov_y_deg = 60.0;
                render.time = 1.5;
            }
            _ => return None,
        }
        Some(Scene {
            name: name.into(),
            world: WorldSpec::default(),
            camera,
            render,
        })
    }

    /// A preset name or a path to a `.toml` scene file.
    pub fn load(name_or_path: &str) -> Result<Scene, SceneError> {
        if let Some(s) = Scene::preset(name_or_path) {
            return Ok(s);
        }
        if !name_or_path.ends_with(".toml") && !Path::new(name_or_path).exists() {
            return Err(SceneError::Unknown(name_or_path.into()));
        }
        let text = std::fs::read_to_string(name_or_path).map_err(|source| SceneError::Io {
            path: name_or_path.into(),
            source,
        })?;
        let scene: Scene = toml::from_str(&text).map_err(|e| SceneError::Parse {
            path: name_or_path.into(),
            message: e.to_string(),
        })?;
        scene.validate()?;
        Ok(scene)
    }

    /// The scene as hand-editable TOML: every key commented, floats with their shortest digits
    /// (`0.3`, not `0.30000001192092896`), vectors on one line, unset options as commented-out keys.
    /// It reads back to the same scene (`toml::from_str`, [`Scene::load`]); where the commented form would not
    /// (a value TOML cannot hold), the plain `toml` form is returned instead.
    pub fn to_toml(&self) -> String {
        let header = format!(
            "isoterra scene `{}`: edit freely, then pass this file to --scene.\n\
             Unknown keys are errors; a key left out takes its default.",
            self.name
        );
        if let Some(text) = crate::scene_toml::to_commented_toml(self, &header) {
            if toml::from_str::<Scene>(&text).is_ok_and(|back| back == *self) {
                return text;
            }
        }
        toml::to_string_pretty(self).expect("scenes always serialise")
    }

    pub fn set_world_size(&mut self, chunks: [u32; 2], chunk_size: u32) {
        self.world.chunks = chunks;
        self.world.chunk_size = chunk_size;
    }

    /// Rejects parameters no kernel should see.
    pub fn validate(&self) -> Result<(), SceneError> {
        let bad = |m: String| Err(SceneError::Invalid(m));
        let w = &self.world;
        if !(2..=256).contains(&w.chunk_size) {
            return bad(format!("chunk_size {} outside 2..=256", w.chunk_size));
        }
        if w.chunks.iter().any(|&c| !(1..=4096).contains(&c)) {
            return bad(format!("chunks {:?}: each side must be 1..=4096", w.chunks));
        }
        if w.seed > MAX_SEED {
            return bad(format!(
                "seed {} is too large: seeds must be 0..={MAX_SEED} (scenes are TOML, whose \
                 integers are signed 64-bit)",
                w.seed
            ));
        }
        let n = w.chunk_size as i64;
        for (axis, o, c) in [
            ("x", w.origin[0], w.chunks[0]),
            ("z", w.origin[1], w.chunks[1]),
        ] {
            let lo = o as i64 * n;
            let hi = (o as i64 + c as i64) * n;
            if lo < -MAX_VOXEL_COORD || hi > MAX_VOXEL_COORD {
                return bad(format!(
                    "origin {:?}: the world would span voxels {lo}..{hi} in {axis}, outside \
                     ±{MAX_VOXEL_COORD} (i32 voxel coordinates with headroom); with {c} chunks of \
                     {n} voxels the origin's {axis} must be in {}..={} (chunk coordinates)",
                    w.origin,
                    -MAX_VOXEL_COORD / n,
                    MAX_VOXEL_COORD / n - c as i64
                ));
            }
        }
        if !w.iso.is_finite() {
            return bad("iso is not finite".into());
        }
        if let Some(g) = &w.generator {
            g.validate()
                .map_err(|e| SceneError::Invalid(e.to_string()))?;
        }
        if let Some(st) = &w.stream {
            st.config()
                .validate()
                .map_err(|e| SceneError::Invalid(format!("[world.stream]: {e}")))?;
        }
        let c = &self.camera;
        if !(c.fov_y_deg > 0.0 && c.fov_y_deg < 180.0) {
            return bad(format!("fov_y_deg {} outside (0, 180)", c.fov_y_deg));
        }
        let finite3 = |v: [f64; 3]| v.iter().all(|x| x.is_finite());
        if !finite3(c.position_frac)
            || c.position.is_some_and(|p| !finite3(p))
            || !c.lift_frac.is_finite()
        {
            return bad("camera position is not finite".into());
        }
        let r = &self.render;
        if let Method::Neubauer { iterations } = r.method {
            if !(1..=Method::MAX_NEUBAUER_ITERATIONS).contains(&iterations) {
                return bad(format!(
                    "neubauer iterations {iterations} outside 1..={}",
                    Method::MAX_NEUBAUER_ITERATIONS
                ));
            }
        }
        let scalars = [
            ("normal_eps", r.normal_eps),
            ("ambient", r.ambient),
            ("diffuse", r.diffuse),
            ("specular", r.specular),
            ("bump_strength", r.bump_strength),
            ("water_extinction_frac", r.water_extinction_frac),
            ("wave_amplitude", r.wave_amplitude),
            ("time", r.time),
            ("sun_azimuth_deg", r.sun_azimuth_deg),
            ("sun_elevation_deg", r.sun_elevation_deg),
            ("water_level_frac", r.water_level_frac),
            ("ao_strength", r.ao_strength),
            ("sun_radius_deg", r.sun_radius_deg),
            ("lamp", r.lamp),
        ];
        for (name, v) in scalars {
            if !v.is_finite() {
                return bad(format!("{name} is not finite"));
            }
        }
        if !(r.normal_eps > 0.0 && r.normal_eps <= 4.0) {
            return bad(format!("normal_eps {} outside (0, 4]", r.normal_eps));
        }
        if r.water_extinction_frac <= 0.0 {
            return bad("water_extinction_frac must be positive".into());
        }
        if r.fog_distance.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
            return bad("fog_distance must be positive".into());
        }
        if r.ao_rays > MAX_AO_RAYS {
            return bad(format!("ao_rays {} outside 0..={MAX_AO_RAYS}", r.ao_rays));
        }
        for (name, v) in [("ao_length", r.ao_length), ("lamp_range", r.lamp_range)] {
            if v.is_some_and(|x| !(x.is_finite() && x > 0.0 && x <= 1.0e6)) {
                return bad(format!("{name} must be positive and at most 1e6 voxels"));
            }
        }
        if !(r.lod_pixels.is_finite() && r.lod_pixels > 0.0 && r.lod_pixels <= 1.0e3) {
            return bad(format!("lod_pixels {} outside (0, 1000]", r.lod_pixels));
        }
        if !(0.0..=1.0).contains(&r.ao_strength) {
            return bad(format!("ao_strength {} outside 0..=1", r.ao_strength));
        }
        if !(0.0..=10.0).contains(&r.sun_radius_deg) {
            return bad(format!(
                "sun_radius_deg {} outside 0..=10",
                r.sun_radius_deg
            ));
        }
        if !(0.0..=100.0).contains(&r.lamp) {
            return bad(format!("lamp {} outside 0..=100", r.lamp));
        }
        Ok(())
    }

    pub fn world_desc(&self) -> WorldDesc {
        WorldDesc {
            chunk_size: self.world.chunk_size,
            precision: self.world.precision,
            iso: self.world.iso,
        }
    }

    pub fn generator(&self) -> GeneratorParams {
        self.world
            .generator
            .clone()
            .unwrap_or_else(|| GeneratorParams::for_height(self.world.chunk_size))
    }

    /// The recipe of the scene's generated world (what a backend generates on its device; no
    /// check, see [`crate::resident::GenSpec::validate`]).
    pub fn gen_spec(&self) -> crate::resident::GenSpec {
        let w = &self.world;
        crate::resident::GenSpec {
            desc: self.world_desc(),
            params: self.generator(),
            seed: w.seed,
            origin: ChunkCoord {
                x: w.origin[0],
                z: w.origin[1],
            },
            extent: w.chunks,
        }
    }

    /// Generates the world (and, for `Framing::Cave` on a world without caves, carves a tunnel).
    pub fn build_world(&self) -> Result<World, SceneError> {
        self.build_world_with_progress(&std::sync::atomic::AtomicUsize::new(0))
    }

    /// [`Scene::build_world`], counting generated chunks in `progress` (for progress bars).
    pub fn build_world_with_progress(
        &self,
        progress: &std::sync::atomic::AtomicUsize,
    ) -> Result<World, SceneError> {
        self.validate()?;
        let w = &self.world;
        let origin = ChunkCoord {
            x: w.origin[0],
            z: w.origin[1],
        };
        let mut world = World::generate_with_progress(
            self.world_desc(),
            &self.generator(),
            w.seed,
            origin,
            w.chunks[0],
            w.chunks[1],
            progress,
        )?;
        if self.camera.framing == Framing::Cave && find_cave(&world).is_none() {
            carve_tunnel(&mut world);
        }
        Ok(world)
    }

    /// The world box in world voxels: (lo, hi).
    fn world_box(world: &dyn Field) -> (DVec3, DVec3) {
        let n = world.desc().chunk_size as f64;
        let (lo, hi) = world
            .chunk_bounds()
            .unwrap_or((ChunkCoord { x: 0, z: 0 }, ChunkCoord { x: 1, z: 1 }));
        (
            DVec3::new(lo.x as f64 * n, 0.0, lo.z as f64 * n),
            DVec3::new(hi.x as f64 * n, n, hi.z as f64 * n),
        )
    }

    /// The camera for this scene on `world`.
    pub fn camera_for(&self, world: &dyn Field) -> Camera {
        let c = &self.camera;
        let (lo, hi) = Scene::world_box(world);
        let size = hi - lo;
        let frac = |f: [f64; 3]| lo + size * DVec3::from(f);
        let mut cam = Camera {
            position: [0.0; 3],
            yaw_deg: c.yaw_deg,
            pitch_deg: c.pitch_deg,
            fov_y_deg: c.fov_y_deg,
        };
        match c.framing {
            Framing::Cave => {
                if let Some((p, dir)) = find_cave(world) {
                    cam.position = p.into();
                    cam.look_at((p + dir * 10.0 + DVec3::new(0.0, -1.0, 0.0)).into());
                    return cam;
                }
            }
            Framing::Lake => {
                // Stand back from the lake on the side away from the peak and look across the
                // water at it, so the peak is mirrored in the lake.
                let wl = self.water_level(world) as f64;
                let (low, peak) = lake_and_peak(world);
                let h = size.y;
                let mut dir = DVec3::new(peak.x - low.x, 0.0, peak.z - low.z);
                if dir.length() < 1e-6 {
                    dir = DVec3::Z;
                }
                let dir = dir.normalize();
                let back = low - dir * (0.6 * h);
                cam.position = [back.x, wl + 0.22 * h, back.z];
                cam.look_at([low.x + dir.x * 0.5 * h, wl, low.z + dir.z * 0.5 * h]);
                return cam;
            }
            Framing::Fixed => {}
        }
        let mut p = c
            .position
            .map(DVec3::from)
            .unwrap_or_else(|| frac(c.position_frac));
        if c.position.is_none() {
            p.y += c.lift_frac * size.x.max(size.z);
        }
        if c.min_clearance_frac > 0.0 {
            if let Some(g) = surface_height(world, p.x.floor() as i32, p.z.floor() as i32) {
                let min_y = g as f64 + c.min_clearance_frac * size.y;
                if p.y < min_y {
                    p.y = min_y.min(size.y * 1.5);
                }
            }
        }
        cam.position = p.into();
        let target = c.look_at.map(DVec3::from).or(c.look_at_frac.map(frac));
        if let Some(t) = target {
            cam.look_at(t.into());
        }
        cam
    }

    pub fn water_level(&self, world: &dyn Field) -> f32 {
        let level = self
            .render
            .water_level
            .unwrap_or(self.render.water_level_frac * world.desc().chunk_size as f32);
        if self.camera.framing == Framing::Lake {
            // The lake preset guarantees a lake: water stands at least 6% of the height above the
            // lowest ground.
            let low = lake_and_peak(world).0.y as f32;
            return level.max(low + 0.06 * world.desc().chunk_size as f32);
        }
        level
    }

    /// The kernel variant specialised to exactly what this scene uses.
    pub fn kernel_config(&self) -> KernelConfig {
        KernelConfig::Specialised {
            method: self.render.method,
            precision: self.world.precision,
            features: self.render.features,
        }
    }

    /// The frame uniform for the scene's own camera.
    pub fn frame(&self, world: &dyn Field, width: u32, height: u32) -> FrameUniform {
        self.frame_for_camera(world, &self.camera_for(world), width, height)
    }

    pub fn frame_for_camera(
        &self,
        world: &dyn Field,
        cam: &Camera,
        width: u32,
        height: u32,
    ) -> FrameUniform {
        self.frame_with_water(world, cam, width, height, self.water_level(world))
    }

    /// [`Scene::frame_for_camera`] with the water level given (`Scene::water_level` samples the
    /// world — for the lake preset a few thousand columns — so a caller drawing every frame keeps
    /// it until the world or the scene changes).
    pub fn frame_with_water(
        &self,
        world: &dyn Field,
        cam: &Camera,
        width: u32,
        height: u32,
        water_level: f32,
    ) -> FrameUniform {
        let r = &self.render;
        let (lo, hi) = Scene::world_box(world);
        let size = hi - lo;
        let n = world.desc().chunk_size;
        let (glo, ghi) = world
            .chunk_bounds()
            .unwrap_or((ChunkCoord { x: 0, z: 0 }, ChunkCoord { x: 1, z: 1 }));
        let (f, rt, up) = cam.basis();
        let ty = (cam.fov_y_deg.to_radians() * 0.5).tan();
        let aspect = width.max(1) as f64 / height.max(1) as f64;
        let v4 = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32, 0.0];
        let c4 = |c: [f32; 3]| [c[0], c[1], c[2], 1.0];
        let (az, el) = (
            r.sun_azimuth_deg.to_radians(),
            r.sun_elevation_deg.to_radians(),
        );
        let sun = [az.sin() * el.cos(), el.sin(), az.cos() * el.cos(), 0.0];
        let o = cam.frame_origin();
        let rel = cam.relative_position();
        let diag = size.length() as f32;
        FrameUniform {
            frame_origin: [o[0], o[1], o[2], 0],
            cam_pos: [rel.x, rel.y, rel.z, 0.0],
            cam_forward: v4(f),
            cam_right: v4(rt * (ty * aspect)),
            cam_up: v4(up * ty),
            sun_dir: sun,
            sky_zenith: c4(r.sky_zenith),
            sky_horizon: c4(r.sky_horizon),
            water_color: c4(r.water_color),
            grid: [glo.x, glo.z, ghi.x - glo.x, ghi.z - glo.z],
            width,
            height,
            chunk_size: n,
            max_steps: r
                .max_steps
                .unwrap_or(3 * (size.x + size.y + size.z) as u32 + 64),
            iso: world.desc().iso,
            water_level,
            time: r.time,
            normal_eps: r.normal_eps,
            method: r.method.code(),
            neubauer_iters: r.method.iterations(),
            flags: r.features.flags(),
            precision: world.desc().precision.code(),
            ambient: r.ambient,
            diffuse: r.diffuse,
            specular: r.specular,
            bump_strength: r.bump_strength,
            fog_distance: r.fog_distance.unwrap_or(2.0 * diag),
            water_extinction: r.water_extinction_frac * n as f32,
            wave_amplitude: r.wave_amplitude,
            zero: 0,
            frame_index: 0,
            ao_rays: r.ao_rays.min(MAX_AO_RAYS),
            ao_length: r.ao_length.unwrap_or(n as f32 / 8.0),
            ao_strength: r.ao_strength,
            sun_tan_radius: r.sun_radius_deg.to_radians().tan(),
            sun_cos_radius: r.sun_radius_deg.to_radians().cos(),
            lamp: r.lamp,
            lamp_range: r.lamp_range.unwrap_or(n as f32 / 2.0),
            // A voxel at distance d covers 2·d·tan(fov/2) / height of the image's height in
            // voxels per pixel: `1 / lod_pixels` of a pixel at d = lod_pixels · height / (2 tan).
            lod_distance: if r.features.lod {
                (r.lod_pixels as f64 * height.max(1) as f64 / (2.0 * ty)) as f32
            } else {
                0.0
            },
            _lod_pad0: 0,
            _lod_pad1: 0,
            _lod_pad2: 0,
        }
    }
}

/// Height of the topmost sample at or above iso in column (x, z), if any.
pub fn surface_height(world: &dyn Field, x: i32, z: i32) -> Option<i32> {
    let n = world.desc().chunk_size as i32;
    (0..=n).rev().find(|&y| {
        world
            .sample([x, y, z])
            .is_some_and(|v| v >= world.desc().iso)
    })
}

fn is_air(world: &dyn Field, p: DVec3) -> bool {
    let q = [p.x.floor() as i32, p.y.floor() as i32, p.z.floor() as i32];
    world.sample(q).is_some_and(|v| v < world.desc().iso)
}

/// The most open cave point in the central part of the world and its longest horizontal free run.
pub fn find_cave(world: &dyn Field) -> Option<(DVec3, DVec3)> {
    let (lo, hi) = Scene::world_box(world);
    let n = world.desc().chunk_size as f64;
    let step = (n / 8.0).max(2.0);
    let reach = (n * 0.4).max(6.0);
    let mut best: Option<(f64, DVec3, DVec3)> = None;
    let mut x = lo.x + (hi.x - lo.x) * 0.2;
    while x < lo.x + (hi.x - lo.x) * 0.8 {
        let mut z = lo.z + (hi.z - lo.z) * 0.2;
        while z < lo.z + (hi.z - lo.z) * 0.8 {
            let top = surface_height(world, x as i32, z as i32).unwrap_or(0) as f64;
            let mut y = n * 0.08;
            while y < top - n * 0.06 {
                let p = DVec3::new(x + 0.5, y + 0.5, z + 0.5);
                if is_air(world, p)
                    && is_air(world, p + DVec3::Y)
                    && !is_air(world, p - DVec3::Y * 3.0)
                {
                    for k in 0..8 {
                        let a = k as f64 * std::f64::consts::FRAC_PI_4;
                        let d = DVec3::new(a.sin(), 0.0, a.cos());
                        let mut run = 0.0;
                        while run < reach && is_air(world, p + d * run) {
                            run += 1.0;
                        }
                        if best.as_ref().is_none_or(|b| run > b.0) {
                            best = Some((run, p, d));
                        }
                    }
                }
                y += 2.0;
            }
            z += step;
        }
        x += step;
    }
    best.filter(|b| b.0 >= reach * 0.5).map(|(_, p, d)| (p, d))
}

/// Carves a horizontal tunnel into the hillside at the world centre (cave preset fallback).
pub fn carve_tunnel(world: &mut World) {
    let (lo, hi) = Scene::world_box(world);
    let n = world.desc().chunk_size as f64;
    let c = (lo + hi) * 0.5;
    let r = (n * 0.08).max(2.0);
    let y = n * 0.3;
    let (x0, x1) = (c.x - n * 0.5, c.x + n * 0.5);
    let iso = world.desc().iso;
    world.modify_box(
        [(x0 - r) as i32, (y - r) as i32, (c.z - r) as i32],
        [(x1 + r) as i32, (y + r) as i32 + 1, (c.z + r) as i32 + 1],
        |p, old| {
            let dy = p[1] as f64 - y;
            let dz = p[2] as f64 - c.z;
            let d = (dy * dy + dz * dz).sqrt();
            if d < r {
                old.min(iso * (d / r) as f32 * 0.9)
            } else {
                old
            }
        },
    );
}

/// The lowest ground column (the lake) and the highest (the peak) on a coarse central grid.
pub fn lake_and_peak(world: &dyn Field) -> (DVec3, DVec3) {
    let (lo, hi) = Scene::world_box(world);
    let step = (world.desc().chunk_size as f64 / 8.0).max(1.0);
    let mut low = (i32::MAX, (lo + hi) * 0.5);
    let mut high = (i32::MIN, (lo + hi) * 0.5);
    let mut x = lo.x + (hi.x - lo.x) * 0.15;
    while x < lo.x + (hi.x - lo.x) * 0.85 {
        let mut z = lo.z + (hi.z - lo.z) * 0.15;
        while z < lo.z + (hi.z - lo.z) * 0.85 {
            let g = surface_height(world, x as i32, z as i32).unwrap_or(0);
            let p = DVec3::new(x + 0.5, g as f64, z + 0.5);
            if g < low.0 {
                low = (g, p);
            }
            if g > high.0 {
                high = (g, p);
            }
            z += step;
        }
        x += step;
    }
    (low.1, high.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_round_trip_through_toml() {
        for name in PRESETS {
            let s = Scene::preset(name).unwrap();
            let back: Scene = toml::from_str(&s.to_toml()).unwrap();
            assert_eq!(back, s, "{name}");
            s.validate().unwrap();
        }
        assert!(Scene::preset("nope").is_none());
    }

    /// `isoterra scene` prints this: short floats, vectors on one line, a comment above every key,
    /// unset options shown commented out, and nothing from the plain `toml` writer's fallback.
    #[test]
    fn scene_toml_is_hand_editable() {
        for name in PRESETS {
            let mut s = Scene::preset(name).unwrap();
            s.world.generator = Some(s.generator());
            let text = s.to_toml();
            assert!(
                text.starts_with("# isoterra scene"),
                "fallback used:\n{text}"
            );
            assert_eq!(toml::from_str::<Scene>(&text).unwrap(), s, "{name}");
            for bad in [
                "0000001",
                "9999999",
                "\n[render.method]",
                "\n[world.generator.octaves]",
            ] {
                assert!(!text.contains(bad), "{name}: `{bad}` in\n{text}");
            }
            assert!(
                text.contains("\nsky_zenith = [0.22, 0.42, 0.78]\n"),
                "{text}"
            );
            assert!(text.contains("\nambient = "), "{text}");
            assert!(
                text.contains("\n# fog_distance =\n"),
                "unset option shown: {text}"
            );
            assert!(text.contains("\n[[world.generator.octaves]]\n"), "{text}");
            let lines: Vec<&str> = text.lines().collect();
            for (i, l) in lines.iter().enumerate() {
                let is_key = !l.is_empty() && !l.starts_with('#') && !l.starts_with('[');
                if is_key {
                    // A comment of its own, not an unset key commented out (`# key =`).
                    assert!(
                        i > 0 && lines[i - 1].starts_with("# ") && !lines[i - 1].ends_with(" ="),
                        "{name}: key without a comment: `{l}`"
                    );
                }
            }
        }
        // The shortest digits are the f32's: 0.3 stays 0.3 through f32 and TOML's f64.
        let mut s = Scene::preset("overview").unwrap();
        s.render.ambient = 0.3;
        s.render.sun_elevation_deg = 1.0 / 3.0;
        s.camera.yaw_deg = 0.1 + 0.2;
        let text = s.to_toml();
        assert!(text.contains("\nambient = 0.3\n"), "{text}");
        assert!(
            text.contains("\nsun_elevation_deg = 0.33333334\n"),
            "{text}"
        );
        assert!(
            text.contains("\nyaw_deg = 0.30000000000000004\n"),
            "f64 keeps its digits: {text}"
        );
        assert_eq!(toml::from_str::<Scene>(&text).unwrap(), s);
        // What TOML cannot hold in the commented form still prints (the plain writer).
        s.render.ambient = f32::NAN;
        assert!(!s.to_toml().starts_with("# isoterra scene"));
    }

    #[test]
    fn absurd_parameters_are_rejected() {
        let mut s = Scene::preset("overview").unwrap();
        s.camera.fov_y_deg = 180.0;
        assert!(s.validate().is_err());
        let mut s = Scene::preset("overview").unwrap();
        s.world.chunk_size = 100_000;
        assert!(s.validate().is_err());
        let mut s = Scene::preset("overview").unwrap();
        s.render.normal_eps = f32::NAN;
        assert!(s.validate().is_err());
    }

    #[test]
    fn origins_beyond_i32_voxel_coordinates_are_refused() {
        let mut s = Scene::preset("overview").unwrap();
        s.world.origin = [i32::MAX, i32::MAX];
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("2147483647") && e.contains("must be in"), "{e}");
        // 12 chunks of 128: the origin may reach ±2^30 / 128 = ±8388608, less the extent.
        assert!(e.contains("-8388608..=8388596"), "{e}");
        assert!(s.build_world().is_err(), "nothing is generated");
        for origin in [[-8388608, 0], [8388596, 8388596], [0, -8388608]] {
            s.world.origin = origin;
            s.validate().unwrap();
        }
        for origin in [[-8388609, 0], [8388597, 0], [0, i32::MIN]] {
            s.world.origin = origin;
            assert!(s.validate().is_err(), "{origin:?}");
        }
    }

    #[test]
    fn seeds_must_fit_a_toml_integer() {
        let mut s = Scene::preset("overview").unwrap();
        s.world.seed = MAX_SEED;
        s.validate().unwrap();
        let back: Scene = toml::from_str(&s.to_toml()).unwrap();
        assert_eq!(back.world.seed, MAX_SEED);
        s.world.seed = MAX_SEED + 1;
        let e = s.validate().unwrap_err().to_string();
        assert!(
            e.contains("9223372036854775808") && e.contains("0..=9223372036854775807"),
            "{e}"
        );
    }

    #[test]
    fn arrays_must_have_exactly_their_length() {
        let scene = |world: &str, camera: &str, render: &str| {
            toml::from_str::<Scene>(&format!(
                "name = \"t\"\n[world]\n{world}\n[camera]\n{camera}\n[render]\n{render}\n"
            ))
            .map_err(|e| e.to_string())
        };
        let s = scene(
            "chunks = [4, 5]\norigin = [3, -2]",
            "position = [1.0, 2.0, 3.0]",
            "",
        )
        .unwrap();
        assert_eq!((s.world.chunks, s.world.origin), ([4, 5], [3, -2]));
        assert_eq!(s.camera.position, Some([1.0, 2.0, 3.0]));
        for (w, c, r) in [
            ("chunks = [4, 4, 4]", "", ""),
            ("chunks = [4]", "", ""),
            ("origin = [0, 0, 0]", "", ""),
            ("", "position = [1.0, 2.0, 3.0, 4.0]", ""),
            ("", "look_at_frac = [0.5, 0.5]", ""),
            ("", "", "sky_zenith = [0.1, 0.2]"),
        ] {
            let e = scene(w, c, r).unwrap_err();
            assert!(e.contains("exactly"), "{w}{c}{r}: {e}");
        }
        let e = scene("chunks = [4, 4, 4]", "", "").unwrap_err();
        assert!(
            e.contains("chunks") && e.contains("3 values given, exactly 2 expected"),
            "{e}"
        );
    }
}
