// GENERATED - DO NOT EDIT. Source: crates/terrain-core/src/layout.rs; regenerate with `cargo run -p isoterra -- gen-headers`.

const CHUNK_DENSE: u32 = 0u;
const CHUNK_AIR: u32 = 1u;
const CHUNK_SOLID: u32 = 2u;
const NO_CHUNK: u32 = 4294967295u;
const NO_HIT: u32 = 4294967295u;
const MISS_DISTANCE: f32 = -1.0;
const BIG: f32 = 1e30;
const DIR_EPS: f32 = 1e-12;
const METHOD_LINEAR: u32 = 0u;
const METHOD_NEUBAUER: u32 = 1u;
const METHOD_EXACT: u32 = 2u;
const EXACT_REFINE_STEPS: u32 = 10u;
const PRECISION_F32: u32 = 0u;
const PRECISION_F16: u32 = 1u;
const PRECISION_U16: u32 = 2u;
const PRECISION_U8: u32 = 3u;
const FLAG_OCCUPANCY: u32 = 1u;
const FLAG_TIGHT_BOX: u32 = 2u;
const FLAG_SHADOWS: u32 = 4u;
const FLAG_TRIPLANAR: u32 = 8u;
const FLAG_BUMP: u32 = 16u;
const FLAG_WATER: u32 = 32u;
const FLAG_REFLECTIONS: u32 = 64u;
const FLAG_CUBE: u32 = 128u;
const FLAG_PHONG: u32 = 256u;
const FLAG_BRICKS: u32 = 512u;
const FLAG_AO: u32 = 1024u;
const FLAG_SOFT_SHADOWS: u32 = 2048u;
const FLAG_LAMP: u32 = 4096u;
const FLAG_LOD: u32 = 8192u;
const MAX_AO_RAYS: u32 = 16u;
const RAMP0_R: f32 = 0.76;
const RAMP0_G: f32 = 0.7;
const RAMP0_B: f32 = 0.5;
const RAMP1_R: f32 = 0.36;
const RAMP1_G: f32 = 0.58;
const RAMP1_B: f32 = 0.25;
const RAMP2_R: f32 = 0.22;
const RAMP2_G: f32 = 0.42;
const RAMP2_B: f32 = 0.18;
const RAMP3_R: f32 = 0.47;
const RAMP3_G: f32 = 0.43;
const RAMP3_B: f32 = 0.4;
const RAMP4_R: f32 = 0.95;
const RAMP4_G: f32 = 0.95;
const RAMP4_B: f32 = 0.97;
const ROCK_R: f32 = 0.45;
const ROCK_G: f32 = 0.44;
const ROCK_B: f32 = 0.42;
const OCC_GROUP: u32 = 64u;
const OCC_BRICK: u32 = 4u;
const OCC_BRICK_WORDS: u32 = 2u;
const STORAGE_DENSE: u32 = 0u;
const STORAGE_SPARSE: u32 = 1u;
const SPARSE_BRICK: u32 = 4u;
const SPARSE_BRICK_SAMPLES: u32 = 125u;
const PACK_GROUP: u32 = 256u;
const PACK_BRICKS_GROUP: u32 = 64u;
const PACK_HEADER_WORDS: u32 = 8u;
const PACK_H_WORDS: u32 = 0u;
const PACK_H_STORED: u32 = 1u;
const PACK_H_KIND: u32 = 2u;
const PACK_H_Y_MIN: u32 = 3u;
const PACK_H_Y_MAX: u32 = 4u;
const PACK_H_FLAGS: u32 = 5u;
const PACK_H_AIR_BITS: u32 = 6u;
const PACK_H_SOLID_BITS: u32 = 7u;
const BOX_GROUP: u32 = 256u;
const BOX_ITEM_WORDS: u32 = 4u;
const OCC_FLAG_WORDS: u32 = 4u;
const DISPLAY_WORDS_PER_PIXEL: u32 = 2u;
const EDIT_GROUP: u32 = 64u;
const MAX_OCTAVES: u32 = 8u;
const GENERATE_GROUP: u32 = 64u;
const NOISE_BOUND: f32 = 1.0625;
const SATURATION_MARGIN: f32 = 0.015625;
const BRUSH_REMOVE: u32 = 0u;
const BRUSH_ADD: u32 = 1u;
const BRUSH_SMOOTH: u32 = 2u;
const BRUSH_FLATTEN: u32 = 3u;
const BRUSH_MAX_POINTS: u32 = 256u;
const BRUSH_GROUP: u32 = 4u;
const QUERY_RAY_FIRST: u32 = 0u;
const QUERY_RAY_ANY: u32 = 1u;
const QUERY_SPHERE: u32 = 2u;
const QUERY_MISS: u32 = 0u;
const QUERY_HIT: u32 = 1u;
const QUERY_STARTED_INSIDE: u32 = 2u;
const QUERY_GROUP: u32 = 64u;
const QUERY_MIN_RADIUS: f32 = 0.125;
const QUERY_MAX_RADIUS: f32 = 2.0;
const QUERY_MAX_MARCH: u32 = 64u;
const QUERY_BISECT_STEPS: u32 = 10u;
const QUERY_TOLERANCE: f32 = 0.015625;
const QUERY_INV_SQRT2: f32 = 0.70710677;
const QUERY_INV_SQRT3: f32 = 0.57735026;

struct FrameUniform {
    frame_origin: vec4<i32>,
    cam_pos: vec4<f32>,
    cam_forward: vec4<f32>,
    cam_right: vec4<f32>,
    cam_up: vec4<f32>,
    sun_dir: vec4<f32>,
    sky_zenith: vec4<f32>,
    sky_horizon: vec4<f32>,
    water_color: vec4<f32>,
    grid: vec4<i32>,
    width: u32,
    height: u32,
    chunk_size: u32,
    max_steps: u32,
    iso: f32,
    water_level: f32,
    time: f32,
    normal_eps: f32,
    method: u32,
    neubauer_iters: u32,
    flags: u32,
    precision_: u32, // `precision` in Rust and OpenCL C
    ambient: f32,
    diffuse: f32,
    specular: f32,
    bump_strength: f32,
    fog_distance: f32,
    water_extinction: f32,
    wave_amplitude: f32,
    zero: u32,
    frame_index: u32,
    ao_rays: u32,
    ao_length: f32,
    ao_strength: f32,
    sun_tan_radius: f32,
    sun_cos_radius: f32,
    lamp: f32,
    lamp_range: f32,
    lod_distance: f32,
    _lod_pad0: u32,
    _lod_pad1: u32,
    _lod_pad2: u32,
}

struct ChunkRecord {
    origin_x: i32,
    origin_z: i32,
    y_min: u32,
    y_max: u32,
    occ_offset: u32,
    sample_page: u32,
    sample_offset: u32,
    kind: u32,
    storage: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct PixelOut {
    color: u32,
    dist: f32,
    chunk: u32,
    voxel: u32,
    steps: u32,
    shadow_steps: u32,
    reflect_steps: u32,
    secondary_rays: u32,
}

struct OccParams {
    cell_lo: vec4<u32>,
    cell_hi: vec4<u32>,
    chunk_size: u32,
    prec: u32,
    iso: f32,
    job_count: u32,
    occ_words: u32,
    classify: u32,
    _pad0: u32,
    _pad1: u32,
}

struct EditParams {
    region_lo: vec4<i32>,
    region_dims: vec4<u32>,
    src_lo: vec4<i32>,
    src_dims: vec4<u32>,
    chunk_size: u32,
    prec: u32,
    job_count: u32,
    job_words: u32,
}

struct GenOctave {
    shift: u32,
    amplitude: f32,
    rotation: u32,
    pad: u32,
}

struct GenUniform {
    ground_level: f32,
    height_slope: f32,
    cave_width: f32,
    cave_depth: f32,
    cave_ceiling: f32,
    bedrock_level: f32,
    bedrock_slope: f32,
    cave_shift: u32,
    octave_count: u32,
    seed_lo: u32,
    seed_hi: u32,
    zero: u32,
    edge: u32,
    prec: u32,
    words_per_chunk: u32,
    chunk_count: u32,
    octaves: array<GenOctave, 8>,
}

struct BrushUniform {
    box_lo: vec4<i32>,
    box_dims: vec4<u32>,
    kind: u32,
    point_count: u32,
    r2: f32,
    fall_scale: f32,
    strength: f32,
    air: f32,
    solid: f32,
    iso: f32,
    plane_y: f32,
    ramp: f32,
    zero: u32,
    _pad1: u32,
}

struct QueryIn {
    origin: vec4<f32>,
    dir: vec4<f32>,
    kind: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct QueryOut {
    pos: vec4<f32>,
    normal: vec4<f32>,
    t: f32,
    hit: u32,
    steps: u32,
    slot: u32,
    voxel: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct PackParams {
    chunk_size: u32,
    prec: u32,
    iso: f32,
    job_count: u32,
    bricks_per_edge: u32,
    brick_words: u32,
    brick_space: u32,
    _pad0: u32,
}

struct QueryParams {
    count: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}
