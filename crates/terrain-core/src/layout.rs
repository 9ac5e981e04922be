//! Structs and constants shared by the CPU reference, the WGSL kernels and the OpenCL kernels.
//!
//! They are defined **once**, here, through [`shared_struct!`] and [`shared_consts!`]; the WGSL and
//! OpenCL C headers (`shaders/wgsl/shared.wgsl`, `shaders/cl/shared.h`) are generated from these
//! definitions by [`wgsl_header`] and [`cl_header`] and checked for drift by a test. Every struct is
//! `#[repr(C)]`, made only of 4-byte scalars, 16-byte vectors and fixed-size arrays of another shared
//! struct (`octaves: [GenOctave; MAX_OCTAVES]`), with vectors and arrays at 16-byte offsets, array
//! elements a multiple of 16 bytes (so the WGSL uniform array stride is the Rust size) and sizes
//! rounded to 16 bytes, so the Rust, WGSL (storage/uniform) and OpenCL C layouts coincide. The
//! generator checks that rule at test time and a layout-probe kernel per backend checks it on a device
//! (array fields element by element, through [`flat_fields`]).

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
    /// `[elem; len]` of the shared struct `elem`, `stride` bytes (its size) per element.
    Array {
        elem: &'static str,
        len: usize,
        stride: usize,
    },
}

impl FieldType {
    pub const fn size(self) -> usize {
        match self {
            FieldType::U32 | FieldType::I32 | FieldType::F32 => 4,
            FieldType::Vec4F | FieldType::Vec4I | FieldType::Vec4U => 16,
            FieldType::Array { len, stride, .. } => len * stride,
        }
    }
    pub const fn align(self) -> usize {
        match self {
            // WGSL aligns a struct (and an array of it) in a uniform buffer to 16 bytes.
            FieldType::Array { .. } => 16,
            t => t.size(),
        }
    }
    /// The WGSL type (an array spells its element struct and length).
    pub fn wgsl(self) -> String {
        match self {
            FieldType::U32 => "u32".into(),
            FieldType::I32 => "i32".into(),
            FieldType::F32 => "f32".into(),
            FieldType::Vec4F => "vec4<f32>".into(),
            FieldType::Vec4I => "vec4<i32>".into(),
            FieldType::Vec4U => "vec4<u32>".into(),
            FieldType::Array { elem, len, .. } => format!("array<{elem}, {len}>"),
        }
    }
    /// The OpenCL C declaration of a field `name` of this type (`uint4 name`, `GenOctave name[8]`).
    pub fn cl_decl(self, name: &str) -> String {
        let ty = match self {
            FieldType::U32 => "uint",
            FieldType::I32 => "int",
            FieldType::F32 => "float",
            FieldType::Vec4F => "float4",
            FieldType::Vec4I => "int4",
            FieldType::Vec4U => "uint4",
            FieldType::Array { elem, len, .. } => return format!("{elem} {name}[{len}]"),
        };
        format!("{ty} {name}")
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
impl<T: SharedStruct, const N: usize> SharedField for [T; N] {
    const TYPE: FieldType = FieldType::Array {
        elem: T::NAME,
        len: N,
        stride: core::mem::size_of::<T>(),
    };
}

/// One field of a shared struct, with its Rust offset (`offset_of!`).
#[derive(Clone, Debug)]
pub struct FieldInfo {
    /// The Rust and OpenCL C name.
    pub name: &'static str,
    /// The WGSL name: `name`, unless the field says `#[wgsl = "..."]` (a WGSL reserved word such
    /// as `precision` cannot name a member).
    pub wgsl_name: &'static str,
    pub ty: FieldType,
    pub offset: usize,
}

/// A struct shared with the kernels.
pub trait SharedStruct: Pod {
    const NAME: &'static str;
    fn fields() -> Vec<FieldInfo>;
}

/// Defines a `#[repr(C)]` Pod struct and its [`SharedStruct`] description. A field may carry
/// `#[wgsl = "name"]` (before its doc comment) for a different WGSL member name.
macro_rules! shared_struct {
    ($(#[$m:meta])* pub struct $name:ident {
        $($(#[wgsl = $wgsl:literal])? $(#[doc = $doc:literal])* pub $field:ident : $ty:ty),* $(,)?
    }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
        pub struct $name { $($(#[doc = $doc])* pub $field: $ty),* }
        impl SharedStruct for $name {
            const NAME: &'static str = stringify!($name);
            fn fields() -> Vec<FieldInfo> {
                vec![$(FieldInfo {
                    name: stringify!($field),
                    wgsl_name: shared_struct!(@wgsl $field $($wgsl)?),
                    ty: <$ty as SharedField>::TYPE,
                    offset: core::mem::offset_of!($name, $field),
                }),*]
            }
        }
    };
    (@wgsl $field:ident) => { stringify!($field) };
    (@wgsl $field:ident $wgsl:literal) => { $wgsl };
}

/// A constant shared with the kernels.
#[derive(Clone, Copy, Debug)]
pub enum ConstValue {
    U32(u32),
    F32(f32),
}

/// Sample pages a kernel binds (the WGSL kernel has this many bindings; OpenCL the same arguments;
/// both emitted from this constant by [`wgsl_pages`] and [`cl_pages`]). `packed` lays worlds out
/// into at most this many pages.
pub const MAX_SAMPLE_PAGES: usize = 12;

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
    /// Far view: far chunks walked in coarser cells of the same samples (`FrameUniform::
    /// lod_distance`, `reference::traverse::chunk_level`).
    pub const FLAG_LOD: u32 = 8192;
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
    /// Sample storage of a chunk record (`ChunkRecord::storage`): every sample in index order, or
    /// a table of `SPARSE_BRICK³`-cell bricks of which only those with surface are stored
    /// (layout: `sparse.rs`). A sparse brick is an occupancy brick (`OCC_BRICK` cells per edge).
    pub const STORAGE_DENSE: u32 = 0;
    pub const STORAGE_SPARSE: u32 = 1;
    pub const SPARSE_BRICK: u32 = 4;
    /// Samples per stored brick: `(SPARSE_BRICK + 1)³`, the brick's cells and their far corners.
    pub const SPARSE_BRICK_SAMPLES: u32 = 125;
    /// Workgroup size of `pack_table` (one workgroup per chunk; `reference::pack`).
    pub const PACK_GROUP: u32 = 256;
    /// Workgroup size of `pack_bricks` (one invocation per word of a chunk's brick space).
    pub const PACK_BRICKS_GROUP: u32 = 64;
    /// Words of a chunk's header after its table in `pack_table`'s scratch, and their meaning:
    /// region words, stored bricks, the record's kind and box, which constant bricks the region
    /// has (bit 0 air, bit 1 solid) and their stored sample bits.
    pub const PACK_HEADER_WORDS: u32 = 8;
    pub const PACK_H_WORDS: u32 = 0;
    pub const PACK_H_STORED: u32 = 1;
    pub const PACK_H_KIND: u32 = 2;
    pub const PACK_H_Y_MIN: u32 = 3;
    pub const PACK_H_Y_MAX: u32 = 4;
    pub const PACK_H_FLAGS: u32 = 5;
    pub const PACK_H_AIR_BITS: u32 = 6;
    pub const PACK_H_SOLID_BITS: u32 = 7;
    /// Workgroup size of the box reduction (`box_words`: many workgroups per chunk, each over
    /// `BOX_GROUP * BOX_ITEM_WORDS` occupancy words; `chunk_box` then finishes one job per
    /// invocation in workgroups of `OCC_GROUP`).
    pub const BOX_GROUP: u32 = 256;
    /// Occupancy words one `box_words` invocation reduces (strided by `BOX_GROUP`).
    pub const BOX_ITEM_WORDS: u32 = 4;
    /// Words of an occupancy job's scratch in the `flags` buffer: "some sample differs" (atomic
    /// OR, starts 0), the box's lowest layer (atomic min, starts `0xFFFFFFFF`) and its end (atomic
    /// max, starts 0), one unused (`resident::occ_flags`).
    pub const OCC_FLAG_WORDS: u32 = 4;
    /// Display kernels (`DISPLAY` defined) write `width * height` RGBA8 colours, then the same
    /// number of hit distances (f32 bits, `MISS_DISTANCE` for a miss), into one word buffer.
    pub const DISPLAY_WORDS_PER_PIXEL: u32 = 2;
    /// Workgroup size of the edit kernels (`fill_absent`, `gather_box`, `scatter_box`).
    pub const EDIT_GROUP: u32 = 64;

    /// The generator kernels hold octaves in a fixed array (`GenUniform::octaves`).
    pub const MAX_OCTAVES: u32 = 8;
    /// Workgroup size of `generate_chunk` (one invocation per packed output word).
    pub const GENERATE_GROUP: u32 = 64;
    /// A bound on `|gradient_noise|` (`reference::generate::saturation`): the noise is a convex
    /// blend of corner dot products `g·(f − d)`, each at most the two largest `|f − d|`
    /// components, whose blend peaks at 1.0364 in the cell; rounded up.
    pub const NOISE_BOUND: f32 = 1.0625;
    /// Absolute room for f32 rounding in the generator's saturation test (plus 2⁻¹⁶ of the
    /// magnitudes involved).
    pub const SATURATION_MARGIN: f32 = 0.015625;

    /// Brush kinds (`BrushUniform::kind`): pull towards `air` (never adds material).
    pub const BRUSH_REMOVE: u32 = 0;
    /// Pull towards `solid` (never removes material).
    pub const BRUSH_ADD: u32 = 1;
    /// Blend towards the 3×3×3 mean.
    pub const BRUSH_SMOOTH: u32 = 2;
    /// Blend towards a horizontal ground plane at `plane_y`.
    pub const BRUSH_FLATTEN: u32 = 3;
    /// Most points a stroke's polyline may have (the GPU twins bind them as a small storage buffer).
    pub const BRUSH_MAX_POINTS: u32 = 256;
    /// Workgroup size of `brush` per axis (`BRUSH_GROUP³` invocations per workgroup).
    pub const BRUSH_GROUP: u32 = 4;

    /// Batched queries (`QueryIn::kind`; `query.wgsl`, `query.cl`, CPU twin `reference::query`):
    /// a first-hit ray, an any-hit ray, a sphere cast.
    pub const QUERY_RAY_FIRST: u32 = 0;
    pub const QUERY_RAY_ANY: u32 = 1;
    pub const QUERY_SPHERE: u32 = 2;
    /// `QueryOut::hit`: nothing hit; a hit (ray) or contact (sphere); the sphere overlapped solid
    /// where it started (it does not move).
    pub const QUERY_MISS: u32 = 0;
    pub const QUERY_HIT: u32 = 1;
    pub const QUERY_STARTED_INSIDE: u32 = 2;
    /// Workgroup size of `query` (one invocation per query).
    pub const QUERY_GROUP: u32 = 64;
    /// Sphere radii are clamped to `[QUERY_MIN_RADIUS, QUERY_MAX_RADIUS]` voxels (the lattice probes
    /// of `sphere_overlaps` cover at most `2 * QUERY_MAX_RADIUS + 1` samples per axis).
    pub const QUERY_MIN_RADIUS: f32 = 0.125;
    pub const QUERY_MAX_RADIUS: f32 = 2.0;
    /// Most march steps (each at most half the radius) of one sphere cast; a longer displacement
    /// is cut short (`QueryOut::t` < 1 without a contact).
    pub const QUERY_MAX_MARCH: u32 = 64;
    /// Most bisection steps between the last free and the first overlapping march position.
    pub const QUERY_BISECT_STEPS: u32 = 10;
    /// The bisection stops once the free and the overlapping position are at most this far apart
    /// (voxels): the contact's tolerance along the motion. A march step of a radius-1 sphere (half a
    /// voxel) takes 5 steps, the largest radius' (one voxel) 6; `QUERY_BISECT_STEPS` bounds it.
    pub const QUERY_TOLERANCE: f32 = 1.0 / 64.0;
    /// `1 / sqrt(2)` and `1 / sqrt(3)` (the probe directions' normalisation, as f32 literals).
    pub const QUERY_INV_SQRT2: f32 = std::f32::consts::FRAC_1_SQRT_2;
    pub const QUERY_INV_SQRT3: f32 = 0.577_350_26;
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
        #[wgsl = "precision_"]
        /// `PRECISION_*` code (`precision` is a WGSL reserved word: `precision_` there).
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
        /// Far view (`FLAG_LOD`): chunks farther than this (voxels, in x/z) are walked in cells
        /// of 2³ voxels, farther than twice this in cells of 4³ (`reference::traverse::
        /// chunk_level`); 0: every chunk at full resolution.
        pub lod_distance: f32,
        pub _lod_pad0: u32,
        pub _lod_pad1: u32,
        pub _lod_pad2: u32,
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
        /// How the samples at `sample_offset` are stored: `STORAGE_DENSE` (`(n+1)³` samples in
        /// index order) or `STORAGE_SPARSE` (a brick table and bricks, layout: `sparse.rs`).
        pub storage: u32,
        pub _pad0: u32,
        pub _pad1: u32,
        pub _pad2: u32,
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

shared_struct! {
    /// One noise octave as the generator kernels read it (`generator::Octave`, padded to
    /// 16 bytes: the element of `GenUniform::octaves`).
    pub struct GenOctave {
        pub shift: u32,
        pub amplitude: f32,
        pub rotation: u32,
        pub pad: u32,
    }
}

shared_struct! {
    /// `GeneratorParams` plus the dispatch: the uniform of `generate_chunk` (`generate.wgsl`,
    /// `generate.cl`; CPU twin `reference::generate`). The host fills it with `GenUniform::new`.
    pub struct GenUniform {
        pub ground_level: f32,
        pub height_slope: f32,
        pub cave_width: f32,
        pub cave_depth: f32,
        pub cave_ceiling: f32,
        pub bedrock_level: f32,
        pub bedrock_slope: f32,
        pub cave_shift: u32,
        pub octave_count: u32,
        pub seed_lo: u32,
        pub seed_hi: u32,
        /// Always 0 (the WGSL contraction barrier's operand; unused in OpenCL).
        pub zero: u32,
        /// Samples per chunk edge (n + 1).
        pub edge: u32,
        /// `Precision::code()`.
        pub prec: u32,
        pub words_per_chunk: u32,
        pub chunk_count: u32,
        /// The first `octave_count` are used.
        pub octaves: [GenOctave; MAX_OCTAVES as usize],
    }
}

shared_struct! {
    /// The stroke's parameters as the brush kernels bind them (`brush.wgsl`, `brush.cl`; CPU twin
    /// `reference::brush`, whose module docs hold the contract).
    pub struct BrushUniform {
        /// World sample of output `(0, 0, 0)`; `w` unused.
        pub box_lo: [i32; 4],
        /// Output box size in samples; `w` unused. The input snapshot is `box_dims + 2` per axis.
        pub box_dims: [u32; 4],
        /// `BRUSH_*` code.
        pub kind: u32,
        pub point_count: u32,
        /// Radius squared (voxels²).
        pub r2: f32,
        /// `1 / (r² − r_core²)`, or `reference::brush::BRUSH_HARD_EDGE`.
        pub fall_scale: f32,
        pub strength: f32,
        /// Values remove / add pull towards (also the clamp range of flatten's target).
        pub air: f32,
        pub solid: f32,
        pub iso: f32,
        /// Flatten: the plane's height relative to `box_lo.y`.
        pub plane_y: f32,
        /// Flatten: density change per voxel of height across the plane.
        pub ramp: f32,
        /// Always 0: the operand of the WGSL kernel's `exact()` contraction barrier (the hosts
        /// upload 0 whatever it holds; the CPU twin and OpenCL ignore it).
        pub zero: u32,
        pub _pad1: u32,
    }
}

shared_struct! {
    /// One batched query (`query.wgsl`, `query.cl`; CPU twin `reference::query`). Positions are
    /// relative to `FrameUniform::frame_origin`, like the frame's rays.
    pub struct QueryIn {
        /// Ray origin or sphere centre (xyz); `w`: the sphere's radius in voxels.
        pub origin: [f32; 4],
        /// Ray: unit direction (xyz) and largest hit distance (`w`). Sphere: the displacement
        /// (xyz, voxels); `w` unused.
        pub dir: [f32; 4],
        /// `QUERY_RAY_FIRST`, `QUERY_RAY_ANY` or `QUERY_SPHERE`.
        pub kind: u32,
        pub _pad0: u32,
        pub _pad1: u32,
        pub _pad2: u32,
    }
}

shared_struct! {
    /// The result of one batched query.
    pub struct QueryOut {
        /// Ray: the hit point. Sphere: the centre where the cast ends (a position the twin tested
        /// free, or the start when it overlapped there). `w` is 0.
        pub pos: [f32; 4],
        /// Ray: the renderer's surface normal at the hit. Sphere: the contact normal (pointing
        /// away from the solid) at the first overlapping position. Zero without a hit.
        pub normal: [f32; 4],
        /// Ray: hit distance (`MISS_DISTANCE` for a miss). Sphere: the fraction of the
        /// displacement travelled free, in `[0, 1]`.
        pub t: f32,
        /// `QUERY_MISS`, `QUERY_HIT` or `QUERY_STARTED_INSIDE`.
        pub hit: u32,
        /// Ray: traversal steps. Sphere: overlap tests made.
        pub steps: u32,
        /// Ray: grid slot of the hit chunk and cell index `x + n * (y + n * z)` in it (`NO_HIT`
        /// for a miss). Sphere: `NO_HIT`.
        pub slot: u32,
        pub voxel: u32,
        pub _pad0: u32,
        pub _pad1: u32,
        pub _pad2: u32,
    }
}

shared_struct! {
    /// Parameters of the device packing kernels (`pack_table`, `pack_bricks` in `pack.wgsl`,
    /// `pack.cl`; CPU twin `reference::pack`): dense resident chunks into sparse regions
    /// (`sparse.rs`). One dispatch covers the jobs of one source (and destination) page.
    pub struct PackParams {
        pub chunk_size: u32,
        /// `PRECISION_*` code.
        pub prec: u32,
        pub iso: f32,
        pub job_count: u32,
        /// Bricks per chunk edge (`nb`) and words of one stored brick.
        pub bricks_per_edge: u32,
        pub brick_words: u32,
        /// Invocations of `pack_bricks` per job: `nb³ · (OCC_BRICK_WORDS + brick_words)` (a
        /// brick's block: its occupancy words, then its samples).
        pub brick_space: u32,
        pub _pad0: u32,
    }
}

shared_struct! {
    /// The dispatch of `query`: how many queries the buffers hold.
    pub struct QueryParams {
        pub count: u32,
        pub _pad0: u32,
        pub _pad1: u32,
        pub _pad2: u32,
    }
}

/// Every shared struct, in header order (an array field's element struct comes before it).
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
        (
            GenOctave::NAME,
            GenOctave::fields(),
            std::mem::size_of::<GenOctave>(),
        ),
        (
            GenUniform::NAME,
            GenUniform::fields(),
            std::mem::size_of::<GenUniform>(),
        ),
        (
            BrushUniform::NAME,
            BrushUniform::fields(),
            std::mem::size_of::<BrushUniform>(),
        ),
        (
            QueryIn::NAME,
            QueryIn::fields(),
            std::mem::size_of::<QueryIn>(),
        ),
        (
            QueryOut::NAME,
            QueryOut::fields(),
            std::mem::size_of::<QueryOut>(),
        ),
        (
            PackParams::NAME,
            PackParams::fields(),
            std::mem::size_of::<PackParams>(),
        ),
        (
            QueryParams::NAME,
            QueryParams::fields(),
            std::mem::size_of::<QueryParams>(),
        ),
    ]
}

/// A scalar or vector leaf of a shared struct: a field, or a field of an array element.
#[derive(Clone, Debug, PartialEq)]
pub struct FlatField {
    /// The access path below the struct (`iso`, `octaves[3].amplitude`).
    pub name: String,
    pub ty: FieldType,
    /// Byte offset in the outer struct.
    pub offset: usize,
}

/// The scalar and vector leaves of `fields`, array fields expanded element by element (the field
/// `octaves[3].amplitude` at its byte offset), for the layout probes. `wgsl` picks the WGSL names.
pub fn flat_fields(fields: &[FieldInfo], wgsl: bool) -> Vec<FlatField> {
    let mut out = Vec::new();
    for f in fields {
        let name = if wgsl { f.wgsl_name } else { f.name };
        match f.ty {
            FieldType::Array { elem, len, stride } => {
                let inner = shared_structs()
                    .into_iter()
                    .find(|(n, _, _)| *n == elem)
                    .map(|(_, fields, _)| fields)
                    .unwrap_or_default();
                for k in 0..len {
                    for leaf in flat_fields(&inner, wgsl) {
                        out.push(FlatField {
                            name: format!("{name}[{k}].{}", leaf.name),
                            offset: f.offset + k * stride + leaf.offset,
                            ..leaf
                        });
                    }
                }
            }
            ty => out.push(FlatField {
                name: name.to_string(),
                ty,
                offset: f.offset,
            }),
        }
    }
    out
}

/// Checks the layout rule (no implicit padding, natural alignment, size a multiple of 16) so that
/// Rust, WGSL and OpenCL C agree. Returns a description of the first violation.
pub fn check_layout_rules() -> Result<(), String> {
    check_structs(&shared_structs())
}

/// [`check_layout_rules`] for any list of struct descriptions (header order).
pub fn check_structs(structs: &[(&'static str, Vec<FieldInfo>, usize)]) -> Result<(), String> {
    for (i, (name, fields, size)) in structs.iter().enumerate() {
        let size = *size;
        let mut expect = 0;
        for f in fields {
            if let FieldType::Array { elem, stride, .. } = f.ty {
                // The element must be a shared struct declared earlier (OpenCL C needs it first)
                // whose size is the stride, a multiple of 16 (WGSL's uniform array stride).
                match structs[..i].iter().find(|(n, _, _)| *n == elem) {
                    Some((_, _, esize)) if *esize == stride && stride % 16 == 0 => {}
                    Some((_, _, esize)) => {
                        return Err(format!(
                            "{name}.{}: element {elem} of {esize} bytes, stride {stride}; \
                             must be equal and a multiple of 16",
                            f.name
                        ))
                    }
                    None => {
                        return Err(format!(
                        "{name}.{}: element {elem} is not a shared struct declared before {name}",
                        f.name
                    ))
                    }
                }
            }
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
            s += &format!("    {}: {},", f.wgsl_name, f.ty.wgsl());
            if f.wgsl_name != f.name {
                s += &format!(" // `{}` in Rust and OpenCL C", f.name);
            }
            s += "\n";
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
            s += &format!("    {};\n", f.ty.cl_decl(f.name));
        }
        s += &format!("}} {name};\n");
    }
    s += &cl_pages();
    s += "\n#endif\n";
    s
}

/// The render kernel's sample-page plumbing in OpenCL C (part of `shared.h`), from
/// `MAX_SAMPLE_PAGES`: OpenCL C has no arrays of buffers as kernel arguments, so each page is an
/// argument of its own. `SCENE_VIEW_PAGES` declares `SceneView`'s page fields, `PAGE_PARAMS` the
/// kernel parameters, `COPY_PAGES(v)` copies the parameters into the view, and
/// `SAMPLE_PAGE_CASES(v)` are the cases of `sample_page`'s switch (the last page is `default`).
pub fn cl_pages() -> String {
    let n = MAX_SAMPLE_PAGES;
    let join = |f: &dyn Fn(usize) -> String, sep: &str| (0..n).map(f).collect::<Vec<_>>().join(sep);
    let mut s = format!("\n// The {n} sample pages (MAX_SAMPLE_PAGES) of the render kernel.\n");
    s += &format!(
        "#define SCENE_VIEW_PAGES \\\n    {}\n",
        join(&|k| format!("__global const uint* page{k};"), " \\\n    ")
    );
    s += &format!(
        "#define PAGE_PARAMS \\\n    {}\n",
        join(&|k| format!("__global const uint* page{k}"), ", \\\n    ")
    );
    s += &format!(
        "#define COPY_PAGES(v) \\\n    {}\n",
        join(&|k| format!("(v).page{k} = page{k};"), " \\\n    ")
    );
    s += &format!(
        "#define SAMPLE_PAGE_CASES(v) \\\n    {}\n",
        join(
            &|k| if k + 1 < n {
                format!("case {k}u: return (v)->page{k};")
            } else {
                format!("default: return (v)->page{k};")
            },
            " \\\n    "
        )
    );
    s
}

/// The render kernel's sample pages in WGSL (`shaders/wgsl/pages.wgsl`, composed after the shared
/// header), from `MAX_SAMPLE_PAGES`: WGSL cannot index bindings dynamically, so each page is a
/// binding of its own, `binding0 + k` (render-wgpu's layout), and `page_word` switches over them
/// (`MULTI_PAGE` off, set by the backend for a world in one page, reads page 0 without the switch:
/// it costs lavapipe 10×).
pub fn wgsl_pages(binding0: u32) -> String {
    let n = MAX_SAMPLE_PAGES;
    let mut s = format!(
        "// {BANNER}\n\n// The {n} sample pages (MAX_SAMPLE_PAGES) of the render kernel.\n"
    );
    for k in 0..n {
        s += &format!(
            "@group(0) @binding({}) var<storage, read> page{k}: array<u32>;\n",
            binding0 as usize + k
        );
    }
    s += "\n// Word `i` of sample page `page` (a binding cannot be indexed dynamically).\n";
    s += "fn page_word(page: u32, i: u32) -> u32 {\n#if MULTI_PAGE\n    switch page {\n";
    for k in 0..n {
        if k + 1 < n {
            s += &format!("        case {k}u: {{ return page{k}[i]; }}\n");
        } else {
            s += &format!("        default: {{ return page{k}[i]; }}\n");
        }
    }
    s += "    }\n#else\n    return page0[i];\n#endif\n}\n";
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
                assert!(
                    w.contains(&format!("    {}: ", f.wgsl_name)),
                    "{}",
                    f.wgsl_name
                );
                let decl = format!("    {};", f.ty.cl_decl(f.name));
                assert!(c.contains(&decl), "{decl}");
            }
        }
        assert!(w.contains("const NO_HIT: u32 = 4294967295u;"));
        assert!(c.contains("#define BIG 1e30f"));
        assert!(w.contains("    octaves: array<GenOctave, 8>,\n"), "{w}");
        assert!(c.contains("    GenOctave octaves[8];\n"), "{c}");
        // The reserved word is renamed by the field's own `#[wgsl]`, not by patching the text.
        assert!(w.contains("    precision_: u32, // `precision` in Rust and OpenCL C\n"));
        assert!(!w.contains("    precision: "));
        assert!(c.contains("    uint precision;\n"));
    }

    #[test]
    fn the_generator_uniform_is_the_kernels_192_bytes() {
        assert_eq!(std::mem::size_of::<GenOctave>(), 16);
        assert_eq!(
            std::mem::size_of::<GenUniform>(),
            64 + 16 * MAX_OCTAVES as usize
        );
        assert_eq!(core::mem::offset_of!(GenUniform, octaves), 64);
        assert_eq!(std::mem::size_of::<BrushUniform>(), 80);
        let (_, fields, _) = shared_structs()
            .into_iter()
            .find(|s| s.0 == "GenUniform")
            .unwrap();
        let flat = flat_fields(&fields, true);
        // 16 scalars, then 4 words per octave.
        assert_eq!(flat.len(), 16 + 4 * MAX_OCTAVES as usize);
        assert_eq!(
            flat[16 + 4 * 3 + 1],
            FlatField {
                name: "octaves[3].amplitude".into(),
                ty: FieldType::F32,
                offset: 64 + 3 * 16 + 4
            }
        );
    }

    /// Negative controls of the array rules: an element struct declared after its user, and one
    /// whose size is not a multiple of 16, are both rejected.
    #[test]
    fn array_rules_reject_bad_elements() {
        let mut structs = shared_structs();
        let gen = structs.iter().position(|s| s.0 == "GenUniform").unwrap();
        let oct = structs.iter().position(|s| s.0 == "GenOctave").unwrap();
        assert!(check_structs(&structs).is_ok());
        structs.swap(gen, oct);
        let e = check_structs(&structs).unwrap_err();
        assert!(e.contains("not a shared struct declared before"), "{e}");
        structs.swap(gen, oct);
        let octaves = structs[gen]
            .1
            .iter_mut()
            .find(|f| f.name == "octaves")
            .unwrap();
        octaves.ty = FieldType::Array {
            elem: "GenOctave",
            len: MAX_OCTAVES as usize,
            stride: 20,
        };
        let e = check_structs(&structs).unwrap_err();
        assert!(
            e.starts_with("GenUniform.octaves: element GenOctave of 16 bytes, stride 20"),
            "{e}"
        );
    }
}
