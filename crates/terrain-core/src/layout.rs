//! Structs and constants shared by the CPU reference, the WGSL kernels and the OpenCL kernels.
//!
//! They are defined **once**, here, through [`shared_struct!`] and [`shared_consts!`]; the WGSL and
//! OpenCL C headers (`shaders/wgsl/shared.wgsl`, `shaders/cl/shared.h`) are generated from these
//! definitions by [`wgsl_header`] and [`cl_header`] and checked for drift by a test. Every struct is
//! `#[repr(C)]`, made only of 4-byte scalars and 16-byte vectors, with vectors at 16-byte offsets and
//! sizes rounded to 16 bytes, so the Rust, WGSL (storage/uniform) and OpenCL C layouts coincide. The
//! generator checks that rule at test time and a layout-probe kernel per backend checks it on a device.

use bytemuck::{Pod, Zeroable};

/// A field type that exists with the same size and alignment in Rust, WGSL and OpenCL C.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldType {
    U32,
    I32,
    F32,
    Vec4F,
    Vec4I,
    Vec4U,
}

impl FieldType {
    pub const fn size(self) -> usize {
        match self {
            FieldType::U32 | FieldType::I32 | FieldType::F32 => 4,
            FieldType::Vec4F | FieldType::Vec4I | FieldType::Vec4U => 16,
        }
    }
    pub const fn align(self) -> usize {
        self.size()
    }
    pub const fn wgsl(self) -> &'static str {
        match self {
            FieldType::U32 => "u32",
            FieldType::I32 => "i32",
            FieldType::F32 => "f32",
            FieldType::Vec4F => "vec4<f32>",
            FieldType::Vec4I => "vec4<i32>",
            FieldType::Vec4U => "vec4<u32>",
        }
    }
    pub const fn cl(self) -> &'static str {
        match self {
            FieldType::U32 => "uint",
            FieldType::I32 => "int",
            FieldType::F32 => "float",
            FieldType::Vec4F => "float4",
            FieldType::Vec4I => "int4",
            FieldType::Vec4U => "uint4",
        }
    }
}

/// Maps a Rust field type of a shared struct to its [`FieldType`].
pub trait SharedField {
    const TYPE: FieldType;
}
impl SharedField for u32 {
    const TYPE: FieldType = FieldType::U32;
}
impl SharedField for i32 {
    const TYPE: FieldType = FieldType::I32;
}
impl SharedField for f32 {
    const TYPE: FieldType = FieldType::F32;
}
impl SharedField for [f32; 4] {
    const TYPE: FieldType = FieldType::Vec4F;
}
impl SharedField for [i32; 4] {
    const TYPE: FieldType = FieldType::Vec4I;
}
impl SharedField for [u32; 4] {
    const TYPE: FieldType = FieldType::Vec4U;
}

/// One field of a shared struct, with its Rust offset (`offset_of!`).
#[derive(Clone, Copy, Debug)]
pub struct FieldInfo {
    pub name: &'static str,
    pub ty: FieldType,
    pub offset: usize,
}

/// A struct shared with the kernels.
pub trait SharedStruct: Pod {
    const NAME: &'static str;
    fn fields() -> Vec<FieldInfo>;
}

macro_rules! shared_struct {
    ($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* pub $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
        pub struct $name { $($(#[$fm])* pub $field: $ty),* }
        impl SharedStruct for $name {
            const NAME: &'static str = stringify!($name);
            fn fields() -> Vec<FieldInfo> {
                vec![$(FieldInfo {
                    name: stringify!($field),
                    ty: <$ty as SharedField>::TYPE,
                    offset: core::mem::offset_of!($name, $field),
                }),*]
            }
        }
    };
}

/// A constant shared with the kernels.
#[derive(Clone, Copy, Debug)]
pub enum ConstValue {
    U32(u32),
    F32(f32),
}

macro_rules! shared_consts {
    ($($(#[$m:meta])* pub const $name:ident : $ty:ident = $val:expr;)*) => {
        $($(#[$m])* pub const $name: $ty = $val;)*
        /// Every shared constant, for the header generators.
        pub fn shared_constants() -> Vec<(&'static str, ConstValue)> {
            vec![$((stringify!($name), shared_consts!(@v $ty $name))),*]
        }
    };
    (@v u32 $name:ident) => { ConstValue::U32($name) };
    (@v f32 $name:ident) => { ConstValue::F32($name) };
}

shared_consts! {
    /// Chunk kinds (`ChunkRecord::kind`).
    pub const CHUNK_DENSE: u32 = 0;
    /// Every sample below iso: no surface, no stored samples.
    pub const CHUNK_AIR: u32 = 1;
    /// Every sample at or above iso: no surface, no stored samples.
    pub const CHUNK_SOLID: u32 = 2;
    /// Grid cell without a resident chunk.
    pub const NO_CHUNK: u32 = 0xFFFF_FFFF;
    /// `PixelOut::chunk` / `voxel` of a miss.
    pub const NO_HIT: u32 = 0xFFFF_FFFF;
    /// `PixelOut::dist` of a miss (finite on purpose: WGSL may assume no Inf/NaN).
    pub const MISS_DISTANCE: f32 = -1.0;
    /// Finite stand-in for 1/0 in the DDA (never compared against anything larger).
    pub const BIG: f32 = 1.0e30;
    /// Direction components with |d| below this are treated as zero by the DDA.
    pub const DIR_EPS: f32 = 1.0e-12;

    /// Intersection methods (`FrameUniform::method`).
    pub const METHOD_LINEAR: u32 = 0;
    pub const METHOD_NEUBAUER: u32 = 1;
    pub const METHOD_EXACT: u32 = 2;
    /// Illinois regula-falsi steps `Exact` spends on its monotone sub-interval.
    pub const EXACT_REFINE_STEPS: u32 = 10;

    /// Storage precisions (`FrameUniform::precision`).
    pub const PRECISION_F32: u32 = 0;
    pub const PRECISION_F16: u32 = 1;
    pub const PRECISION_U16: u32 = 2;
    pub const PRECISION_U8: u32 = 3;

    /// Run-time feature flags (`FrameUniform::flags`).
    pub const FLAG_OCCUPANCY: u32 = 1;
    pub const FLAG_TIGHT_BOX: u32 = 2;
    pub const FLAG_SHADOWS: u32 = 4;
    pub const FLAG_TRIPLANAR: u32 = 8;
    pub const FLAG_BUMP: u32 = 16;
    pub const FLAG_WATER: u32 = 32;
    pub const FLAG_REFLECTIONS: u32 = 64;
    pub const FLAG_CUBE: u32 = 128;
    pub const FLAG_PHONG: u32 = 256;
    /// Brick skipping over the occupancy bits (needs `FLAG_OCCUPANCY`): the traversal steps over
    /// empty `4³` bricks instead of their cells.
    pub const FLAG_BRICKS: u32 = 512;
    /// Ambient occlusion: `FrameUniform::ao_rays` cosine-weighted any-hit rays of length
    /// `ao_length` per primary hit scale the ambient term.
    pub const FLAG_AO: u32 = 1024;
    /// Soft sun shadows: the shadow ray aims at a point of the sun's disc (angular radius
    /// `atan(sun_tan_radius)`), one point per pixel and frame.
    pub const FLAG_SOFT_SHADOWS: u32 = 2048;
    /// A point light at the camera (`lamp`, `lamp_range`), unshadowed (its shadows fall behind
    /// what the camera sees).
    pub const FLAG_LAMP: u32 = 4096;
    /// Most AO rays one hit traces (`FrameUniform::ao_rays` is clamped to it).
    pub const MAX_AO_RAYS: u32 = 16;

    /// Height colour ramp (normalised height 0, 0.25, 0.5, 0.75, 1), display-space RGB.
    pub const RAMP0_R: f32 = 0.76;
    pub const RAMP0_G: f32 = 0.70;
    pub const RAMP0_B: f32 = 0.50;
    pub const RAMP1_R: f32 = 0.36;
    pub const RAMP1_G: f32 = 0.58;
    pub const RAMP1_B: f32 = 0.25;
    pub const RAMP2_R: f32 = 0.22;
    pub const RAMP2_G: f32 = 0.42;
    pub const RAMP2_B: f32 = 0.18;
    pub const RAMP3_R: f32 = 0.47;
    pub const RAMP3_G: f32 = 0.43;
    pub const RAMP3_B: f32 = 0.40;
    pub const RAMP4_R: f32 = 0.95;
    pub const RAMP4_G: f32 = 0.95;
    pub const RAMP4_B: f32 = 0.97;
    /// Triplanar rock colour of steep faces.
    pub const ROCK_R: f32 = 0.45;
    pub const ROCK_G: f32 = 0.44;
    pub const ROCK_B: f32 = 0.42;

    /// Workgroup size of the occupancy kernel (`occupancy_words`: one invocation per word).
    pub const OCC_GROUP: u32 = 64;
    /// Edge of an occupancy brick in cells: the bits are stored brick by brick, one brick's
    /// `4³ = 64` bits in `OCC_BRICK_WORDS` consecutive words (layout: `occupancy.rs`), so the
    /// traversal tests a whole brick with two words before it walks its cells.
    pub const OCC_BRICK: u32 = 4;
    pub const OCC_BRICK_WORDS: u32 = 2;
    /// Workgroup size of the chunk-box kernel (`chunk_box`: one workgroup per chunk).
    pub const BOX_GROUP: u32 = 256;
    /// Display kernels (`DISPLAY` defined) write `width * height` RGBA8 colours, then the same
    /// number of hit distances (f32 bits, `MISS_DISTANCE` for a miss), into one word buffer.
    pub const DISPLAY_WORDS_PER_PIXEL: u32 = 2;
    /// Workgroup size of the edit kernels (`fill_absent`, `gather_box`, `scatter_box`).
    pub const EDIT_GROUP: u32 = 64;
}

shared_struct! {
    /// Everything one frame's kernels read besides the data buffers. Positions are relative to the
    /// integer `frame_origin` (world voxels) so that f32 stays precise far from the world origin.
    pub struct FrameUniform {
        /// Integer world voxel the frame's coordinates are relative to (xyz; w unused).
        pub frame_origin: [i32; 4],
        /// Camera position relative to `frame_origin`.
        pub cam_pos: [f32; 4],
        /// Unit view direction.
        pub cam_forward: [f32; 4],
        /// Right vector scaled by tan(fov/2)·aspect.
        pub cam_right: [f32; 4],
        /// Up vector scaled by tan(fov/2).
        pub cam_up: [f32; 4],
        /// Unit direction towards the sun.
        pub sun_dir: [f32; 4],
        pub sky_zenith: [f32; 4],
        pub sky_horizon: [f32; 4],
        pub water_color: [f32; 4],
        /// Grid origin in chunk coordinates (x, z), grid size in chunks (w, d).
        pub grid: [i32; 4],
        pub width: u32,
        pub height: u32,
        /// Voxels per chunk edge (n); samples per edge are n + 1.
        pub chunk_size: u32,
        /// Upper bound on voxel DDA steps of one ray (all chunks together).
        pub max_steps: u32,
        pub iso: f32,
        /// Water plane height in world voxels.
        pub water_level: f32,
        pub time: f32,
        /// Central-difference offset for normals, in voxels.
        pub normal_eps: f32,
        pub method: u32,
        pub neubauer_iters: u32,
        pub flags: u32,
        pub precision: u32,
        pub ambient: f32,
        pub diffuse: f32,
        pub specular: f32,
        pub bump_strength: f32,
        /// Distance at which colour has faded fully into the horizon haze, in voxels.
        pub fog_distance: f32,
        /// Distance-through-water at which the terrain colour has fallen to 1/e.
        pub water_extinction: f32,
        pub wave_amplitude: f32,
        /// Always 0: the operand of the WGSL kernels' `exact()` contraction barrier (an integer OR
        /// that the compiler cannot see through, so a product is rounded before the sum it feeds).
        /// The host never sets it.
        pub zero: u32,
        /// Index of the frame in a progressive sequence: per-pixel sample sequences (AO and soft
        /// shadow directions) are a hash of pixel, `frame_index` and ray index.
        pub frame_index: u32,
        /// AO rays per primary hit (`FLAG_AO`; at most `MAX_AO_RAYS`).
        pub ao_rays: u32,
        /// Length of an AO ray in voxels.
        pub ao_length: f32,
        /// Fraction of the ambient light that full occlusion removes (0..1).
        pub ao_strength: f32,
        /// Tangent of the sun's angular radius (the soft-shadow cone and the sun disc).
        pub sun_tan_radius: f32,
        /// Cosine of the sun's angular radius (the sun disc in the sky).
        pub sun_cos_radius: f32,
        /// Intensity of the lamp at the camera (`FLAG_LAMP`).
        pub lamp: f32,
        /// Distance in voxels at which the lamp's light has fallen to half.
        pub lamp_range: f32,
    }
}

shared_struct! {
    /// One resident chunk. Indexed by the grid (`grid[z * grid_w + x]`).
    pub struct ChunkRecord {
        /// World voxel coordinate of the chunk's sample (0, 0, 0) (y is always 0).
        pub origin_x: i32,
        pub origin_z: i32,
        /// Tight box: cells `y_min..y_max` hold every set occupancy bit (`y_min == y_max`: none).
        pub y_min: u32,
        pub y_max: u32,
        /// Word offset of the chunk's occupancy bits.
        pub occ_offset: u32,
        /// Sample page (binding) and word offset of the chunk's samples.
        pub sample_page: u32,
        pub sample_offset: u32,
        /// `CHUNK_DENSE`, `CHUNK_AIR` or `CHUNK_SOLID`.
        pub kind: u32,
    }
}

shared_struct! {
    /// Per-pixel output of the traversal kernel.
    pub struct PixelOut {
        /// RGBA8, red in the low byte.
        pub color: u32,
        /// Distance along the unit primary ray to the terrain hit, `MISS_DISTANCE` for a miss.
        pub dist: f32,
        /// Grid-slot index (`grid` entry) of the hit chunk, `NO_HIT` for a miss.
        pub chunk: u32,
        /// Cell index `x + n * (y + n * z)` within the hit chunk, `NO_HIT` for a miss.
        pub voxel: u32,
        /// Traversal steps (cell visits and brick skips) of the primary ray.
        pub steps: u32,
        /// Steps of the pixel's shadow rays, summed.
        pub shadow_steps: u32,
        /// Steps of the pixel's reflected ray.
        pub reflect_steps: u32,
        /// Shadow rays traced (low 16 bits) and reflected rays (high 16 bits).
        pub secondary_rays: u32,
    }
}

shared_struct! {
    /// Parameters of the occupancy kernels (`occupancy_words`, `chunk_box` in `occupancy.wgsl`,
    /// `occupancy.cl`; CPU twin `reference::occupancy`). One dispatch covers the jobs of one sample
    /// page; a job is `(record, sample word offset, occupancy word offset, 0)`.
    pub struct OccParams {
        /// Inclusive cell box whose bits are recomputed (cells outside keep their bits).
        pub cell_lo: [u32; 4],
        pub cell_hi: [u32; 4],
        /// Voxels per chunk edge (n).
        pub chunk_size: u32,
        /// `PRECISION_*` code (`precision` is a WGSL reserved word).
        pub prec: u32,
        pub iso: f32,
        pub job_count: u32,
        /// Occupancy words per chunk (`OCC_BRICK_WORDS · ceil(n / OCC_BRICK)³`).
        pub occ_words: u32,
        /// 1: `chunk_box` also sets `kind` from whether the chunk's samples are all equal (fresh
        /// generation, as `world::generate_chunk` elides uniform chunks); 0: the chunk stays dense.
        pub classify: u32,
        pub _pad0: u32,
        pub _pad1: u32,
    }
}

shared_struct! {
    /// Parameters of the resident-edit kernels (`fill_absent`, `gather_box`, `scatter_box` in
    /// `edit.wgsl`, `edit.cl`; CPU twin `reference::edit`). One dispatch covers the jobs of one
    /// sample page; a job is `(record, sample word offset, chunk origin x, chunk origin z)`.
    pub struct EditParams {
        /// World sample box the kernel covers (inclusive lower corner, size): gather reads it into
        /// `values`, scatter writes it into the chunks.
        pub region_lo: [i32; 4],
        pub region_dims: [u32; 4],
        /// World sample of `values[0]` and the size of the `values` box (x fastest).
        pub src_lo: [i32; 4],
        pub src_dims: [u32; 4],
        pub chunk_size: u32,
        /// `PRECISION_*` code.
        pub prec: u32,
        pub job_count: u32,
        /// Scatter: words of the largest per-job word range (the dispatch's extent).
        pub job_words: u32,
    }
}

/// Every shared struct, in header order.
pub fn shared_structs() -> Vec<(&'static str, Vec<FieldInfo>, usize)> {
    vec![
        (
            FrameUniform::NAME,
            FrameUniform::fields(),
            std::mem::size_of::<FrameUniform>(),
        ),
        (
            ChunkRecord::NAME,
            ChunkRecord::fields(),
            std::mem::size_of::<ChunkRecord>(),
        ),
        (
            PixelOut::NAME,
            PixelOut::fields(),
            std::mem::size_of::<PixelOut>(),
        ),
        (
            OccParams::NAME,
            OccParams::fields(),
            std::mem::size_of::<OccParams>(),
        ),
        (
            EditParams::NAME,
            EditParams::fields(),
            std::mem::size_of::<EditParams>(),
        ),
    ]
}

/// Checks the layout rule (no implicit padding, natural alignment, size a multiple of 16) so that
/// Rust, WGSL and OpenCL C agree. Returns a description of the first violation.
pub fn check_layout_rules() -> Result<(), String> {
    for (name, fields, size) in shared_structs() {
        let mut expect = 0;
        for f in &fields {
            if f.offset != expect {
                return Err(format!(
                    "{name}.{}: offset {} but packed offset {expect}",
                    f.name, f.offset
                ));
            }
            if f.offset % f.ty.align() != 0 {
                return Err(format!(
                    "{name}.{}: offset {} not aligned",
                    f.name, f.offset
                ));
            }
            expect += f.ty.size();
        }
        if expect != size || size % 16 != 0 {
            return Err(format!(
                "{name}: size {size}, fields {expect}; must be equal and a multiple of 16"
            ));
        }
    }
    Ok(())
}

fn fmt_f32(v: f32) -> String {
    // `{:?}` prints the shortest string that round-trips, always with a '.' or exponent.
    let s = format!("{v:?}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

const BANNER: &str = "GENERATED - DO NOT EDIT. Source: crates/terrain-core/src/layout.rs; \
regenerate with `cargo run -p isoterra -- gen-headers`.";

/// The WGSL header with every shared struct and constant.
pub fn wgsl_header() -> String {
    let mut s = format!("// {BANNER}\n\n");
    for (name, v) in shared_constants() {
        match v {
            ConstValue::U32(x) => s += &format!("const {name}: u32 = {x}u;\n"),
            ConstValue::F32(x) => s += &format!("const {name}: f32 = {};\n", fmt_f32(x)),
        }
    }
    for (name, fields, _) in shared_structs() {
        s += &format!("\nstruct {name} {{\n");
        for f in fields {
            s += &format!("    {}: {},\n", f.name, f.ty.wgsl());
        }
        s += "}\n";
    }
    s
}

/// The OpenCL C header with every shared struct and constant.
pub fn cl_header() -> String {
    let mut s = format!("// {BANNER}\n#ifndef ISOTERRA_SHARED_H\n#define ISOTERRA_SHARED_H\n\n");
    for (name, v) in shared_constants() {
        match v {
            ConstValue::U32(x) => s += &format!("#define {name} {x}u\n"),
            ConstValue::F32(x) => s += &format!("#define {name} {}f\n", fmt_f32(x)),
        }
    }
    for (name, fields, _) in shared_structs() {
        s += &format!("\ntypedef struct {name} {{\n");
        for f in fields {
            s += &format!("    {} {};\n", f.ty.cl(), f.name);
        }
        s += &format!("}} {name};\n");
    }
    s += "\n#endif\n";
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_rules_hold() {
        check_layout_rules().unwrap();
    }

    #[test]
    fn headers_name_every_field() {
        let w = wgsl_header();
        let c = cl_header();
        for (_, fields, _) in shared_structs() {
            for f in fields {
                assert!(w.contains(&format!("    {}: ", f.name)), "{}", f.name);
                assert!(c.contains(&format!(" {};", f.name)), "{}", f.name);
            }
        }
        assert!(w.contains("const NO_HIT: u32 = 4294967295u;"));
        assert!(c.contains("#define BIG 1e30f"));
    }
}
