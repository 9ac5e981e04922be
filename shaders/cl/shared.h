// GENERATED - DO NOT EDIT. Source: crates/terrain-core/src/layout.rs; regenerate with `cargo run -p isoterra -- gen-headers`.
#ifndef ISOTERRA_SHARED_H
#define ISOTERRA_SHARED_H

#define CHUNK_DENSE 0u
#define CHUNK_AIR 1u
#define CHUNK_SOLID 2u
#define NO_CHUNK 4294967295u
#define NO_HIT 4294967295u
#define MISS_DISTANCE -1.0f
#define BIG 1e30f
#define DIR_EPS 1e-12f
#define METHOD_LINEAR 0u
#define METHOD_NEUBAUER 1u
#define METHOD_EXACT 2u
#define EXACT_REFINE_STEPS 10u
#define PRECISION_F32 0u
#define PRECISION_F16 1u
#define PRECISION_U16 2u
#define PRECISION_U8 3u
#define FLAG_OCCUPANCY 1u
#define FLAG_TIGHT_BOX 2u
#define FLAG_SHADOWS 4u
#define FLAG_TRIPLANAR 8u
#define FLAG_BUMP 16u
#define FLAG_WATER 32u
#define FLAG_REFLECTIONS 64u
#define FLAG_CUBE 128u
#define FLAG_PHONG 256u
#define FLAG_BRICKS 512u
#define FLAG_AO 1024u
#define FLAG_SOFT_SHADOWS 2048u
#define FLAG_LAMP 4096u
#define FLAG_LOD 8192u
#define MAX_AO_RAYS 16u
#define RAMP0_R 0.76f
#define RAMP0_G 0.7f
#define RAMP0_B 0.5f
#define RAMP1_R 0.36f
#define RAMP1_G 0.58f
#define RAMP1_B 0.25f
#define RAMP2_R 0.22f
#define RAMP2_G 0.42f
#define RAMP2_B 0.18f
#define RAMP3_R 0.47f
#define RAMP3_G 0.43f
#define RAMP3_B 0.4f
#define RAMP4_R 0.95f
#define RAMP4_G 0.95f
#define RAMP4_B 0.97f
#define ROCK_R 0.45f
#define ROCK_G 0.44f
#define ROCK_B 0.42f
#define OCC_GROUP 64u
#define OCC_BRICK 4u
#define OCC_BRICK_WORDS 2u
#define STORAGE_DENSE 0u
#define STORAGE_SPARSE 1u
#define SPARSE_BRICK 4u
#define SPARSE_BRICK_SAMPLES 125u
#define PACK_GROUP 256u
#define PACK_BRICKS_GROUP 64u
#define PACK_HEADER_WORDS 8u
#define PACK_H_WORDS 0u
#define PACK_H_STORED 1u
#define PACK_H_KIND 2u
#define PACK_H_Y_MIN 3u
#define PACK_H_Y_MAX 4u
#define PACK_H_FLAGS 5u
#define PACK_H_AIR_BITS 6u
#define PACK_H_SOLID_BITS 7u
#define BOX_GROUP 256u
#define BOX_ITEM_WORDS 4u
#define OCC_FLAG_WORDS 4u
#define DISPLAY_WORDS_PER_PIXEL 2u
#define EDIT_GROUP 64u
#define MAX_OCTAVES 8u
#define GENERATE_GROUP 64u
#define NOISE_BOUND 1.0625f
#define SATURATION_MARGIN 0.015625f
#define BRUSH_REMOVE 0u
#define BRUSH_ADD 1u
#define BRUSH_SMOOTH 2u
#define BRUSH_FLATTEN 3u
#define BRUSH_MAX_POINTS 256u
#define BRUSH_GROUP 4u
#define QUERY_RAY_FIRST 0u
#define QUERY_RAY_ANY 1u
#define QUERY_SPHERE 2u
#define QUERY_MISS 0u
#define QUERY_HIT 1u
#define QUERY_STARTED_INSIDE 2u
#define QUERY_GROUP 64u
#define QUERY_MIN_RADIUS 0.125f
#define QUERY_MAX_RADIUS 2.0f
#define QUERY_MAX_MARCH 64u
#define QUERY_BISECT_STEPS 10u
#define QUERY_TOLERANCE 0.015625f
#define QUERY_INV_SQRT2 0.70710677f
#define QUERY_INV_SQRT3 0.57735026f

typedef struct FrameUniform {
    int4 frame_origin;
    float4 cam_pos;
    float4 cam_forward;
    float4 cam_right;
    float4 cam_up;
    float4 sun_dir;
    float4 sky_zenith;
    float4 sky_horizon;
    float4 water_color;
    int4 grid;
    uint width;
    uint height;
    uint chunk_size;
    uint max_steps;
    float iso;
    float water_level;
    float time;
    float normal_eps;
    uint method;
    uint neubauer_iters;
    uint flags;
    uint precision;
    float ambient;
    float diffuse;
    float specular;
    float bump_strength;
    float fog_distance;
    float water_extinction;
    float wave_amplitude;
    uint zero;
    uint frame_index;
    uint ao_rays;
    float ao_length;
    float ao_strength;
    float sun_tan_radius;
    float sun_cos_radius;
    float lamp;
    float lamp_range;
    float lod_distance;
    uint _lod_pad0;
    uint _lod_pad1;
    uint _lod_pad2;
} FrameUniform;

typedef struct ChunkRecord {
    int origin_x;
    int origin_z;
    uint y_min;
    uint y_max;
    uint occ_offset;
    uint sample_page;
    uint sample_offset;
    uint kind;
    uint storage;
    uint _pad0;
    uint _pad1;
    uint _pad2;
} ChunkRecord;

typedef struct PixelOut {
    uint color;
    float dist;
    uint chunk;
    uint voxel;
    uint steps;
    uint shadow_steps;
    uint reflect_steps;
    uint secondary_rays;
} PixelOut;

typedef struct OccParams {
    uint4 cell_lo;
    uint4 cell_hi;
    uint chunk_size;
    uint prec;
    float iso;
    uint job_count;
    uint occ_words;
    uint classify;
    uint _pad0;
    uint _pad1;
} OccParams;

typedef struct EditParams {
    int4 region_lo;
    uint4 region_dims;
    int4 src_lo;
    uint4 src_dims;
    uint chunk_size;
    uint prec;
    uint job_count;
    uint job_words;
} EditParams;

typedef struct GenOctave {
    uint shift;
    float amplitude;
    uint rotation;
    uint pad;
} GenOctave;

typedef struct GenUniform {
    float ground_level;
    float height_slope;
    float cave_width;
    float cave_depth;
    float cave_ceiling;
    float bedrock_level;
    float bedrock_slope;
    uint cave_shift;
    uint octave_count;
    uint seed_lo;
    uint seed_hi;
    uint zero;
    uint edge;
    uint prec;
    uint words_per_chunk;
    uint chunk_count;
    GenOctave octaves[8];
} GenUniform;

typedef struct BrushUniform {
    int4 box_lo;
    uint4 box_dims;
    uint kind;
    uint point_count;
    float r2;
    float fall_scale;
    float strength;
    float air;
    float solid;
    float iso;
    float plane_y;
    float ramp;
    uint zero;
    uint _pad1;
} BrushUniform;

typedef struct QueryIn {
    float4 origin;
    float4 dir;
    uint kind;
    uint _pad0;
    uint _pad1;
    uint _pad2;
} QueryIn;

typedef struct QueryOut {
    float4 pos;
    float4 normal;
    float t;
    uint hit;
    uint steps;
    uint slot;
    uint voxel;
    uint _pad0;
    uint _pad1;
    uint _pad2;
} QueryOut;

typedef struct PackParams {
    uint chunk_size;
    uint prec;
    float iso;
    uint job_count;
    uint bricks_per_edge;
    uint brick_words;
    uint brick_space;
    uint _pad0;
} PackParams;

typedef struct QueryParams {
    uint count;
    uint _pad0;
    uint _pad1;
    uint _pad2;
} QueryParams;

// The 12 sample pages (MAX_SAMPLE_PAGES) of the render kernel.
#define SCENE_VIEW_PAGES \
    __global const uint* page0; \
    __global const uint* page1; \
    __global const uint* page2; \
    __global const uint* page3; \
    __global const uint* page4; \
    __global const uint* page5; \
    __global const uint* page6; \
    __global const uint* page7; \
    __global const uint* page8; \
    __global const uint* page9; \
    __global const uint* page10; \
    __global const uint* page11;
#define PAGE_PARAMS \
    __global const uint* page0, \
    __global const uint* page1, \
    __global const uint* page2, \
    __global const uint* page3, \
    __global const uint* page4, \
    __global const uint* page5, \
    __global const uint* page6, \
    __global const uint* page7, \
    __global const uint* page8, \
    __global const uint* page9, \
    __global const uint* page10, \
    __global const uint* page11
#define COPY_PAGES(v) \
    (v).page0 = page0; \
    (v).page1 = page1; \
    (v).page2 = page2; \
    (v).page3 = page3; \
    (v).page4 = page4; \
    (v).page5 = page5; \
    (v).page6 = page6; \
    (v).page7 = page7; \
    (v).page8 = page8; \
    (v).page9 = page9; \
    (v).page10 = page10; \
    (v).page11 = page11;
#define SAMPLE_PAGE_CASES(v) \
    case 0u: return (v)->page0; \
    case 1u: return (v)->page1; \
    case 2u: return (v)->page2; \
    case 3u: return (v)->page3; \
    case 4u: return (v)->page4; \
    case 5u: return (v)->page5; \
    case 6u: return (v)->page6; \
    case 7u: return (v)->page7; \
    case 8u: return (v)->page8; \
    case 9u: return (v)->page9; \
    case 10u: return (v)->page10; \
    default: return (v)->page11;

#endif
