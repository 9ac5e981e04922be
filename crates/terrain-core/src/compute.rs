//! Host side of the generation and brush kernels, shared by both GPU backends
//! (`render_wgpu::compute`, `render_ocl::compute`): the kernels' uniform layout, their outputs and
//! errors. The kernels' CPU twins are `reference::generate` and `reference::brush`.

use crate::backend::BackendError;
use crate::config::Precision;
use crate::layout::MAX_OCTAVES;
use crate::reference::generate::{GeneratorParams, ParamError};
use crate::world::{load_sample, words_for, Chunk, WorldDesc, WorldError};

pub use crate::layout::{GenOctave, GenUniform};

impl GenUniform {
    /// The uniform of one dispatch; `params` must be valid (`GeneratorParams::validate`).
    pub fn new(
        params: &GeneratorParams,
        seed: u64,
        desc: &WorldDesc,
        chunk_count: u32,
    ) -> GenUniform {
        let edge = desc.chunk_size + 1;
        let mut octaves = [GenOctave::default(); MAX_OCTAVES as usize];
        for (o, p) in octaves.iter_mut().zip(&params.octaves) {
            *o = GenOctave {
                shift: p.shift,
                amplitude: p.amplitude,
                rotation: p.rotation,
                pad: 0,
            };
        }
        GenUniform {
            ground_level: params.ground_level,
            height_slope: params.height_slope,
            cave_width: params.cave_width,
            cave_depth: params.cave_depth,
            cave_ceiling: params.cave_ceiling,
            bedrock_level: params.bedrock_level,
            bedrock_slope: params.bedrock_slope,
            cave_shift: params.cave_shift,
            octave_count: params.octaves.len().min(MAX_OCTAVES as usize) as u32,
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            zero: 0,
            edge,
            prec: desc.precision.code(),
            words_per_chunk: words_for(desc.precision, (edge as usize).pow(3)) as u32,
            chunk_count,
            octaves,
        }
    }
}

/// What a compute call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ComputeError {
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error(transparent)]
    Params(#[from] ParamError),
    #[error(transparent)]
    World(#[from] WorldError),
    #[error("invalid compute input: {0}")]
    Invalid(String),
}

/// Packed samples of a batch of chunks: chunk `k`'s words are
/// `words[k * words_per_chunk..(k + 1) * words_per_chunk]`, laid out as `ChunkData::Dense::samples`.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedSamples {
    pub words_per_chunk: usize,
    pub words: Vec<u32>,
    /// Kernel time summed over the dispatches (timestamp queries / event profiling), if the device has them.
    pub gpu_ms: Option<f64>,
    /// Dispatches the batch needed (buffer and workgroup limits split large batches).
    pub dispatches: usize,
}

impl GeneratedSamples {
    pub fn chunk(&self, k: usize) -> &[u32] {
        &self.words[k * self.words_per_chunk..(k + 1) * self.words_per_chunk]
    }
}

/// Generated chunks, ready for `World::insert_chunk`.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedChunks {
    pub chunks: Vec<Chunk>,
    pub gpu_ms: Option<f64>,
}

/// The brush kernel's output: the new (unquantised) densities of the box, x fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct BrushOutput {
    pub samples: Vec<f32>,
    pub gpu_ms: Option<f64>,
}

/// The common value of `count` packed samples, if they are all equal (as `world::generate_chunk`
/// decides uniformity: on the quantised values).
pub fn uniform_value(precision: Precision, words: &[u32], count: usize) -> Option<f32> {
    let first = load_sample(precision, words, 0);
    (1..count)
        .all(|i| load_sample(precision, words, i) == first)
        .then_some(first)
}
