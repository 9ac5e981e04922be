//! Host side of the generation and brush kernels, shared by both GPU backends
//! (`render_wgpu::compute`, `render_ocl::compute`): the kernels' uniform layout, their outputs and
//! errors. The kernels' CPU twins are `reference::generate` and `reference::brush`.

use crate::config::Precision;
use crate::error::BackendError;
use crate::generator::{GeneratorParams, ParamError};
use crate::layout::MAX_OCTAVES;
use crate::layout::{BrushUniform, BRUSH_MAX_POINTS};
use crate::world::{
    chunk_from_samples, load_sample, words_for, Chunk, ChunkCoord, World, WorldDesc, WorldError,
};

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

/// A device's generation and brush kernels (what its API forces: buffers, dispatch, read-back),
/// with the host logic around them written once: chunks from samples, worlds from chunks, and the
/// brush's input checks. `render_wgpu::GpuCompute` and `render_ocl::OclCompute` implement it.
pub trait ComputeDevice {
    /// Generates the packed samples of one chunk per entry of `origins` (world sample of the
    /// chunk's sample (0, 0, 0)): sample `(x, y, z)` is `quantize(density(params, seed, origin +
    /// (x, y, z)))` for `0 ≤ x, y, z ≤ desc.chunk_size`, packed at `desc.precision`; batches are
    /// split as the device's limits require.
    fn generate_samples(
        &self,
        desc: &WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        origins: &[[i32; 3]],
    ) -> Result<GeneratedSamples, ComputeError>;

    /// The brush kernel on a box of `count > 0` samples whose input [`ComputeDevice::brush`] has
    /// checked: `uniform` with `zero` and `_pad1` cleared, exactly `point_count` points.
    fn brush_kernel(
        &self,
        uniform: &BrushUniform,
        points: &[[f32; 4]],
        input: &[f32],
        count: usize,
    ) -> Result<BrushOutput, ComputeError>;

    /// 32-bit words of the largest buffer a kernel binds.
    fn max_buffer_words(&self) -> u64;

    /// `world::generate_chunk` for every coordinate of `coords`, on the device: the same chunks
    /// (packed samples, uniform elision, occupancy computed on the host).
    fn generate_chunks(
        &self,
        desc: &WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        coords: &[ChunkCoord],
    ) -> Result<GeneratedChunks, ComputeError> {
        let n = desc.chunk_size as i32;
        let origins: Vec<[i32; 3]> = coords.iter().map(|c| [c.x * n, 0, c.z * n]).collect();
        let g = self.generate_samples(desc, params, seed, &origins)?;
        let count = (desc.chunk_size as usize + 1).pow(3);
        let chunks = coords
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let words = g.chunk(k).to_vec();
                let uniform = uniform_value(desc.precision, &words, count);
                chunk_from_samples(desc, *c, words, uniform)
            })
            .collect();
        Ok(GeneratedChunks {
            chunks,
            gpu_ms: g.gpu_ms,
        })
    }

    /// `World::generate` on the device: `w × d` chunks from chunk `origin`.
    fn generate_world(
        &self,
        desc: WorldDesc,
        params: &GeneratorParams,
        seed: u64,
        origin: ChunkCoord,
        w: u32,
        d: u32,
    ) -> Result<(World, Option<f64>), ComputeError> {
        if !(1..=4096).contains(&w) || !(1..=4096).contains(&d) {
            return Err(WorldError::Extent(w, d).into());
        }
        let mut world = World::new(desc)?;
        let coords = crate::world::rect_coords(origin, [w, d]);
        let g = self.generate_chunks(&desc, params, seed, &coords)?;
        for c in g.chunks {
            world.insert_chunk(c);
        }
        Ok((world, g.gpu_ms))
    }

    /// `run_brush(uniform, points, input)` on the device: the new (unquantised) density of every
    /// sample of the box, x fastest. `input` is the snapshot of the box grown by one sample per
    /// side (`(box_dims + 2)` per axis); `points` needs at least `point_count` entries (1..=256).
    /// The uniform's `zero` and `_pad1` are uploaded as zeros whatever they hold (`zero` is the
    /// kernel's contraction barrier).
    fn brush(
        &self,
        uniform: &BrushUniform,
        points: &[[f32; 4]],
        input: &[f32],
    ) -> Result<BrushOutput, ComputeError> {
        let [dx, dy, dz, _] = uniform.box_dims;
        let pc = uniform.point_count as usize;
        if !(1..=BRUSH_MAX_POINTS as usize).contains(&pc) || pc > points.len() {
            return Err(ComputeError::Invalid(format!(
                "point_count {pc} with {} points (1..={BRUSH_MAX_POINTS})",
                points.len()
            )));
        }
        let want = (dx as u64 + 2) * (dy as u64 + 2) * (dz as u64 + 2);
        if input.len() as u64 != want {
            return Err(ComputeError::Invalid(format!(
                "input has {} samples, box {dx}x{dy}x{dz} needs {want}",
                input.len()
            )));
        }
        let count = dx as u64 * dy as u64 * dz as u64;
        if count == 0 {
            return Ok(BrushOutput {
                samples: Vec::new(),
                gpu_ms: None,
            });
        }
        if want > self.max_buffer_words() {
            return Err(ComputeError::Invalid(format!(
                "box {dx}x{dy}x{dz} is larger than this device binds"
            )));
        }
        let mut u = *uniform;
        (u.zero, u._pad1) = (0, 0);
        self.brush_kernel(&u, &points[..pc], input, count as usize)
    }
}
