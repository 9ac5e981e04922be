//! [`WgpuBackend`]: the traversal kernel as a wgpu compute pipeline behind `terrain_core`'s
//! [`Backend`] trait.
//!
//! Design: one device, one explicit bind group layout shared by every kernel variant (so any variant
//! renders with the same bind group), and a cache of compiled pipelines per [`KernelConfig`]. The world
//! is uploaded with `PackedWorld::layout(world, PagePolicy::Pooled { max_page_words })` sized by the
//! adapter's own storage binding limit, into up to `MAX_SAMPLE_PAGES` page buffers (unused pages are
//! 4-byte dummies). `update_chunks` rewrites only the touched chunks' sample and occupancy words when
//! the placement (grid, record kinds, pages, offsets) is unchanged, else re-uploads everything.
//! `render` poisons the output (0xFF bytes, `compare::POISON`) before the dispatch, so a pixel the
//! kernel never wrote cannot pass as a result; kernel time comes from timestamp queries when the
//! adapter has `TIMESTAMP_QUERY`.
//!
//! Contract: every wgpu error inside a call (validation, out of memory) is caught with an error scope
//! and returned as a `BackendError`, never left to wgpu's panicking default handler.

use std::collections::HashMap;
use std::num::NonZeroU64;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

use terrain_core::backend::{
    check_variant, Backend, BackendError, BackendInfo, DisplayFrame, Pick, RenderedFrame,
};
use terrain_core::layout::{ChunkRecord, FrameUniform, PixelOut};
use terrain_core::packed::{PackedWorld, Storage, WorldVariant, MAX_SAMPLE_PAGES};
use terrain_core::resident::{record_for, resident_layout, GenSpec};
use terrain_core::world::{Chunk, ChunkCoord, ChunkData, World, WorldDesc};
use terrain_core::KernelConfig;

use crate::shaders::{self, ShaderError};

/// How to pick and drive the adapter.
#[derive(Clone, Debug)]
pub struct WgpuOptions {
    /// Case-insensitive substring of the adapter name (`llvmpipe`, `NVIDIA`, ...).
    pub adapter: Option<String>,
    /// Backends to consider, as in `WGPU_BACKEND` (`vulkan`, `metal`, `dx12`, `gl`, comma separated);
    /// `None`: `WGPU_BACKEND` if set, else every backend this build supports.
    pub backend: Option<String>,
    /// Measure kernel time with timestamp queries when the adapter supports them.
    pub timestamps: bool,
    /// Print the chosen adapter on stderr.
    pub verbose: bool,
    /// Cap on one sample page in bytes (below the device's binding limit), to exercise or tune paging.
    pub max_page_bytes: Option<u64>,
}

impl Default for WgpuOptions {
    fn default() -> Self {
        WgpuOptions {
            adapter: None,
            backend: None,
            timestamps: true,
            verbose: true,
            max_page_bytes: None,
        }
    }
}

pub use terrain_core::backend::UploadStats;

pub(crate) struct WorldBuffers {
    /// The resident layout. Kinds and boxes of its records are the host's view at upload time; after
    /// generation or an edit on the device only the device's records are current.
    pub(crate) packed: PackedWorld,
    pub(crate) desc: WorldDesc,
    pub(crate) records: wgpu::Buffer,
    pub(crate) grid: wgpu::Buffer,
    pub(crate) occupancy: wgpu::Buffer,
    pub(crate) pages: Vec<wgpu::Buffer>,
}

/// The display output: `DISPLAY_WORDS_PER_PIXEL` words a pixel (colours, then distances).
struct DisplayOut {
    width: u32,
    height: u32,
    buffer: wgpu::Buffer,
}

/// Display-frame timestamps, read back without waiting: `IDLE` → `MAPPING` (submitted, map
/// requested) → `READY` (mapped; read on the next frame) → `IDLE`.
const TIMER_IDLE: u8 = 0;
const TIMER_MAPPING: u8 = 1;
const TIMER_READY: u8 = 2;

struct Output {
    pixels: usize,
    storage: wgpu::Buffer,
    readback: wgpu::Buffer,
    poison: Vec<u8>,
}

/// Two timestamp queries around a pass, their resolve buffer and read-back (shared by the render,
/// compute and fetch kernels).
pub(crate) struct Timer {
    pub(crate) queries: wgpu::QuerySet,
    pub(crate) resolve: wgpu::Buffer,
    pub(crate) readback: wgpu::Buffer,
    pub(crate) period_ns: f64,
}

impl Timer {
    pub(crate) fn new(device: &wgpu::Device, queue: &wgpu::Queue, label: &str) -> Timer {
        Timer {
            queries: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some(label),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("{label} timestamps")),
                size: 16,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            readback: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("{label} timestamps readback")),
                size: 16,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            period_ns: queue.get_timestamp_period() as f64,
        }
    }

    /// Stamps `begin` and `end` (query indices 0 and 1, either left out) of a compute pass; `None`
    /// where the pass writes neither.
    pub(crate) fn writes_at(
        &self,
        begin: Option<u32>,
        end: Option<u32>,
    ) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        (begin.is_some() || end.is_some()).then_some(wgpu::ComputePassTimestampWrites {
            query_set: &self.queries,
            beginning_of_pass_write_index: begin,
            end_of_pass_write_index: end,
        })
    }

    /// A pass timed from its start (stamp 0) to its end (stamp 1).
    pub(crate) fn writes(&self) -> wgpu::ComputePassTimestampWrites<'_> {
        self.writes_at(Some(0), Some(1)).expect("both stamps")
    }

    /// Resolves both stamps and copies them (16 bytes) into `dst` at `offset`.
    pub(crate) fn resolve_to(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        dst: &wgpu::Buffer,
        offset: u64,
    ) {
        encoder.resolve_query_set(&self.queries, 0..2, &self.resolve, 0);
        encoder.copy_buffer_to_buffer(&self.resolve, 0, dst, offset, 16);
    }

    /// Resolves both stamps into the timer's own read-back buffer.
    pub(crate) fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        self.resolve_to(encoder, &self.readback, 0);
    }

    /// The interval between two stamps read back, in ms (`ticks_ms`).
    pub(crate) fn ms(&self, ticks: &[u64]) -> Option<f64> {
        ticks_ms(ticks, self.period_ns)
    }

    /// The interval in the mapped read-back buffer, which is unmapped after.
    pub(crate) fn read_mapped(&self) -> Result<Option<f64>, wgpu::MapRangeError> {
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&self.readback.get_mapped_range(..)?);
        self.readback.unmap();
        Ok(self.ms(&ticks))
    }
}

/// The interval between stamps `ticks[0]` and `ticks[1]` of a device whose ticks last `period_ns`,
/// in ms; `None` for a zero or backwards interval (the device did not write the stamps).
pub(crate) fn ticks_ms(ticks: &[u64], period_ns: f64) -> Option<f64> {
    (ticks[1] > ticks[0]).then(|| (ticks[1] - ticks[0]) as f64 * period_ns / 1.0e6)
}

/// The wgpu renderer.
pub struct WgpuBackend {
    adapter_info: wgpu::AdapterInfo,
    /// `cr_divide()`, decided once when the device opens.
    cr_divide: bool,
    /// How kernel modules are made (`shaders()`), decided once when the device opens.
    shaders: crate::spirv::ShaderFactory,
    /// The entries of `layout` (the render kernels' bindings).
    bindings: Vec<u32>,
    limits: wgpu::Limits,
    device: wgpu::Device,
    queue: wgpu::Queue,
    layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    /// Keyed by the variant, whether the world needs more than one sample page, and whether it is a
    /// display kernel.
    pipelines: HashMap<(KernelConfig, WorldVariant, bool), wgpu::ComputePipeline>,
    uniform: wgpu::Buffer,
    pub(crate) dummy_page: wgpu::Buffer,
    pub(crate) world: Option<WorldBuffers>,
    output: Option<Output>,
    bind_group: Option<wgpu::BindGroup>,
    display: Option<DisplayOut>,
    display_bind_group: Option<wgpu::BindGroup>,
    pub(crate) timer: Option<Timer>,
    /// Timestamps of display frames (a timer of their own, read back asynchronously).
    display_timer: Option<(Timer, Arc<AtomicU8>)>,
    display_gpu_ms: Option<f64>,
    pick_buffer: wgpu::Buffer,
    pub(crate) stats: UploadStats,
    /// The host side of the last `upload_world_as` (`Backend::last_pack`).
    pub(crate) last_pack: Option<terrain_core::backend::HostPack>,
    max_page_bytes: Option<u64>,
    pub(crate) resident: Option<crate::resident::ResidentKernels>,
    pub(crate) edit: Option<crate::resident::EditKernels>,
    pub(crate) generation: Option<crate::resident::Generation>,
    pub(crate) pending_undo: std::collections::BTreeMap<u64, crate::resident::PendingUndo>,
    pub(crate) next_ticket: u64,
    pub(crate) read_back: u64,
    frames: u64,
    /// The batched-query kernels and buffers, made on the first `query`.
    pub(crate) query: Option<crate::query::QueryState>,
    /// The sparse-packing pipelines, made on the first device packing, and its state.
    pub(crate) pack_kernels: Option<crate::pack::PackKernels>,
    pub(crate) pack: crate::pack::PackState,
}

impl std::fmt::Debug for WgpuBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WgpuBackend")
            .field("adapter", &self.adapter_info.name)
            .field("backend", &self.adapter_info.backend)
            .field("pipelines", &self.pipelines.len())
            .field("timestamps", &self.timer.is_some())
            .finish_non_exhaustive()
    }
}

fn whole(b: &wgpu::Buffer) -> wgpu::BindingResource<'_> {
    b.as_entire_binding()
}

pub(crate) fn device_error(message: impl Into<String>) -> BackendError {
    BackendError::Device {
        backend: "wgpu",
        message: message.into(),
    }
}

pub(crate) fn build_error(e: ShaderError) -> BackendError {
    BackendError::Build {
        kernel: e.kernel().to_string(),
        log: e.to_string(),
    }
}

/// Preference among device types: real GPUs first, then software (the viewer ranks the adapters
/// that can present to its window the same way).
pub fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, driver {} {})",
        info.name, info.backend, info.device_type, info.driver, info.driver_info
    )
}

/// Pops an error scope, turning a captured error into a `BackendError`.
pub(crate) fn pop_scope(scope: wgpu::ErrorScopeGuard, what: &str) -> Result<(), BackendError> {
    match pollster::block_on(scope.pop()) {
        None => Ok(()),
        Some(e) => Err(device_error(format!("{what}: {e}"))),
    }
}

/// The error scopes of one piece of device work that allocates: validation inside, out of memory
/// outside ([`push_error_scopes`]).
pub(crate) struct ErrorScopes {
    validation: wgpu::ErrorScopeGuard,
    out_of_memory: wgpu::ErrorScopeGuard,
}

/// Pushes the out-of-memory scope, then the validation scope, on `device`.
pub(crate) fn push_error_scopes(device: &wgpu::Device) -> ErrorScopes {
    let out_of_memory = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    ErrorScopes {
        validation: device.push_error_scope(wgpu::ErrorFilter::Validation),
        out_of_memory,
    }
}

impl ErrorScopes {
    /// Pops both (validation first); an error names `what` (`"{what} (out of memory)"` for the
    /// other scope).
    pub(crate) fn pop(self, what: &str) -> Result<(), BackendError> {
        pop_scope(self.validation, what)?;
        pop_scope(self.out_of_memory, &format!("{what} (out of memory)"))
    }
}

/// The size [`WgpuBackend::world_buffer`] gives a buffer of `bytes`: at least one word, whole words.
fn world_buffer_size(bytes: u64) -> u64 {
    bytes.max(4).next_multiple_of(4)
}

impl WgpuBackend {
    /// Picks an adapter (name substring and/or backend; among the matches discrete > integrated >
    /// virtual > CPU), prints it on stderr, and opens a device with the adapter's own limits.
    pub fn new(options: &WgpuOptions) -> Result<WgpuBackend, BackendError> {
        let backends = match &options.backend {
            Some(b) => {
                let parsed = wgpu::Backends::from_comma_list(b);
                if parsed.is_empty() {
                    return Err(BackendError::NoDevice(format!(
                        "`{b}` names no wgpu backend"
                    )));
                }
                parsed
            }
            None => wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all()),
        };
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        let seen: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
        let wanted = options.adapter.as_ref().map(|s| s.to_lowercase());
        let adapter = adapters
            .into_iter()
            .filter(|a| wanted.as_ref().is_none_or(|w| a.get_info().name.to_lowercase().contains(w)))
            // GL last: it lacks features (timestamps inside passes) and runs through a translation layer.
            .min_by_key(|a| (type_rank(a.get_info().device_type), a.get_info().backend == wgpu::Backend::Gl))
            .ok_or_else(|| {
                let filter = match &options.adapter {
                    Some(a) => format!(" matching `{a}`"),
                    None => String::new(),
                };
                if seen.is_empty() {
                    BackendError::NoDevice(format!(
                        "wgpu found no adapter (backends {backends:?}); install a Vulkan driver, e.g. \
                         mesa-vulkan-drivers for lavapipe"
                    ))
                } else {
                    BackendError::NoDevice(format!("no adapter{filter}; found: {}", seen.join("; ")))
                }
            })?;
        WgpuBackend::from_adapter(&adapter, options)
    }

    /// Opens the backend on `adapter` (the viewer passes the adapter its window surface uses, so
    /// frames are presented from the device that rendered them).
    pub fn from_adapter(
        adapter: &wgpu::Adapter,
        options: &WgpuOptions,
    ) -> Result<WgpuBackend, BackendError> {
        let adapter_info = adapter.get_info();
        let limits = adapter.limits();
        // records, grid, occupancy, pixels and every sample page are storage bindings.
        let needed = 4 + MAX_SAMPLE_PAGES as u32;
        if limits.max_storage_buffers_per_shader_stage < needed {
            return Err(BackendError::NoDevice(format!(
                "{}: {} storage buffers per shader stage, the kernel binds {needed}",
                adapter_info.name, limits.max_storage_buffers_per_shader_stage
            )));
        }
        let timestamps =
            options.timestamps && adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        if options.verbose {
            eprintln!(
                "wgpu: using {} (max storage binding {} MiB, timestamps {})",
                describe(&adapter_info),
                limits.max_storage_buffer_binding_size >> 20,
                if timestamps { "on" } else { "off" }
            );
        }
        let caps = crate::spirv::vulkan_caps(adapter);
        let (shaders, shader_features) = crate::spirv::ShaderFactory::decide(
            adapter.features(),
            caps,
            std::env::var("ISOTERRA_SPIRV").ok().as_deref(),
        );
        if options.verbose {
            let offered = caps.map_or("n/a (not Vulkan)", |c| c.controls().label());
            eprintln!(
                "wgpu: kernels as {} (the driver offers f32 float controls: {offered})",
                shaders.describe()
            );
        }
        let required_features = shader_features
            | if timestamps {
                wgpu::Features::TIMESTAMP_QUERY
            } else {
                wgpu::Features::empty()
            }
            // Lets the presenter write a Bgra8Unorm window from a compute pass (the app's blit).
            | (adapter.features() & wgpu::Features::BGRA8UNORM_STORAGE);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("isoterra"),
            required_features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| {
            BackendError::NoDevice(format!("{}: request_device failed: {e}", adapter_info.name))
        })?;

        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: shaders::BINDING_FRAME,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: NonZeroU64::new(std::mem::size_of::<FrameUniform>() as u64),
            },
            count: None,
        }];
        entries.push(storage(shaders::BINDING_RECORDS, true));
        entries.push(storage(shaders::BINDING_GRID, true));
        entries.push(storage(shaders::BINDING_OCCUPANCY, true));
        for p in 0..MAX_SAMPLE_PAGES as u32 {
            entries.push(storage(shaders::BINDING_PAGE0 + p, true));
        }
        entries.push(storage(shaders::BINDING_PIXELS, false));
        let bindings = entries.iter().map(|e| e.binding).collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("isoterra"),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("isoterra"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame"),
            size: std::mem::size_of::<FrameUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let dummy_page = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("unused sample page"),
            size: 4,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
        let timer = timestamps.then(|| Timer::new(&device, &queue, "render"));
        let display_timer = timestamps.then(|| {
            (
                Timer::new(&device, &queue, "display"),
                Arc::new(AtomicU8::new(TIMER_IDLE)),
            )
        });
        let pick_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pick readback"),
            size: 4,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        // `ISOTERRA_CR_DIVIDE=1` or `0` overrides the adapter's default (see `cr_divide`).
        let cr_divide = match std::env::var("ISOTERRA_CR_DIVIDE").as_deref() {
            Ok("1") => true,
            Ok("0") => false,
            _ => adapter_info.device_type != wgpu::DeviceType::Cpu,
        };
        Ok(WgpuBackend {
            adapter_info,
            cr_divide,
            shaders,
            bindings,
            limits,
            device,
            queue,
            layout,
            pipeline_layout,
            pipelines: HashMap::new(),
            uniform,
            dummy_page,
            world: None,
            output: None,
            bind_group: None,
            display: None,
            display_bind_group: None,
            timer,
            display_timer,
            display_gpu_ms: None,
            pick_buffer,
            stats: UploadStats::default(),
            last_pack: None,
            max_page_bytes: options.max_page_bytes,
            resident: None,
            edit: None,
            generation: None,
            pending_undo: Default::default(),
            next_ticket: 0,
            read_back: 0,
            frames: 0,
            query: None,
            pack_kernels: None,
            pack: Default::default(),
        })
    }

    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.adapter_info
    }

    /// The device limits (the adapter's own).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Whether `render` reports `gpu_ms`.
    pub fn has_timestamps(&self) -> bool {
        self.timer.is_some()
    }

    /// Compiled kernel variants in the cache.
    pub fn pipeline_count(&self) -> usize {
        self.pipelines.len()
    }

    /// The device, for callers that share it (the viewer presents with it; tests run probes on it).
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// The largest sample page in words: one storage binding, or less with a `max_page_bytes` cap.
    pub fn max_page_words(&self) -> usize {
        let mut bytes = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        if let Some(cap) = self.max_page_bytes {
            bytes = bytes.min(cap);
        }
        (bytes / 4) as usize
    }

    /// Changes the page cap of [`WgpuOptions::max_page_bytes`]; applies from the next upload.
    pub fn set_max_page_bytes(&mut self, cap: Option<u64>) {
        self.max_page_bytes = cap;
    }

    /// The layout the backend uploads `world` with (`resident::resident_layout`: a dense slot for
    /// every chunk).
    pub fn layout_for(&self, world: &World) -> Result<PackedWorld, BackendError> {
        let coords: Vec<ChunkCoord> = world.chunks().map(|c| c.coord).collect();
        Ok(resident_layout(
            &world.desc,
            &coords,
            self.max_page_words(),
        )?)
    }

    /// Compiles (or finds in the cache) the pipeline of `kernel`, so that a later `render` does not pay
    /// for compilation.
    pub fn prepare(&mut self, kernel: KernelConfig) -> Result<(), BackendError> {
        self.prepare_variant(kernel, false)
    }

    /// [`WgpuBackend::prepare`] for display frames (`display`) or `PixelOut` frames.
    pub fn prepare_variant(
        &mut self,
        kernel: KernelConfig,
        display: bool,
    ) -> Result<(), BackendError> {
        let key = (kernel, self.world_variant(), display);
        if self.pipelines.contains_key(&key) {
            return Ok(());
        }
        let label = if display {
            format!("{}-display", kernel.label())
        } else {
            kernel.label()
        };
        let composed =
            shaders::kernel_source_variant(&kernel, key.1, display).map_err(build_error)?;
        let pipeline = self.build_pipeline(
            &label,
            composed.text,
            &self.pipeline_layout,
            &self.bindings,
            shaders::ENTRY_POINT,
        )?;
        self.pipelines.insert(key, pipeline);
        Ok(())
    }

    /// `Err` for a sparsely stored world (`terrain_core::backend::refuse_sparse`).
    pub(crate) fn refuse_sparse(&self) -> Result<(), BackendError> {
        terrain_core::backend::refuse_sparse(
            terrain_core::resident::DeviceWorld::name(self),
            self.world_variant(),
        )
    }

    /// A compute pipeline of `entry` in the composed WGSL `text` on `layout` (whose bind group
    /// layout has the entries `bindings`); a validation error is a `Build` error naming `label`.
    pub(crate) fn build_pipeline(
        &self,
        label: &str,
        text: String,
        layout: &wgpu::PipelineLayout,
        bindings: &[u32],
        entry: &str,
    ) -> Result<wgpu::ComputePipeline, BackendError> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = self
            .shaders
            .compute_pipeline(&self.device, label, &text, layout, bindings, entry)
            .map_err(|log| BackendError::Build {
                kernel: label.to_string(),
                log,
            })?;
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(BackendError::Build {
                kernel: label.to_string(),
                log: e.to_string(),
            });
        }
        Ok(pipeline)
    }

    /// The layout of the uploaded world, if any.
    pub fn packed(&self) -> Option<&PackedWorld> {
        self.world.as_ref().map(|w| &w.packed)
    }

    /// The uploaded world's kernel variant (pages, sparse storage) on this device (`CR_DIVIDE`).
    pub(crate) fn world_variant(&self) -> WorldVariant {
        self.world
            .as_ref()
            .map(|w| WorldVariant::of(&w.packed))
            .unwrap_or_default()
            .on_device(self.cr_divide())
    }

    /// How this device's kernel modules are made: naga's SPIR-V with the float controls the driver
    /// offers (`DenormPreserve`) through the passthrough, or wgpu's WGSL path (`spirv`).
    pub fn shaders(&self) -> &crate::spirv::ShaderFactory {
        &self.shaders
    }

    /// Whether the kernels round `/` and `sqrt` themselves (`CR_DIVIDE`, sample.wgsl's `div_rn`):
    /// on every adapter but a CPU one, whose `/` and `sqrt` are IEEE (Vulkan allows 2.5 ULP, and
    /// NVIDIA's driver uses its fast approximations). `ISOTERRA_CR_DIVIDE=1` or `0` overrides it
    /// (read when the device opens).
    pub fn cr_divide(&self) -> bool {
        self.cr_divide
    }

    /// A zeroed world buffer of `bytes` (at least 4) that kernels read and write and copies read.
    pub(crate) fn world_buffer(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: world_buffer_size(bytes),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        })
    }

    /// Allocates the buffers of `packed` (records and grid written, samples and occupancy zero)
    /// and makes them the world; `records` overrides `packed.records` on the device.
    pub(crate) fn allocate_world(
        &mut self,
        desc: WorldDesc,
        packed: PackedWorld,
        records: &[ChunkRecord],
    ) -> Result<u64, BackendError> {
        self.allocate_world_as(desc, packed, records, false)
    }

    /// [`Self::allocate_world`]; with `reuse`, buffers of the old world of exactly the sizes
    /// needed are kept instead of made anew (their contents are stale, not zero: only for callers
    /// that write every word — the generation, whose kernels write every sample and occupancy
    /// word of every slot). A sparse world is generated in strips of one page each: allocating
    /// (and having the driver clear) a fresh 2 GiB page per strip is what this saves.
    pub(crate) fn allocate_world_as(
        &mut self,
        desc: WorldDesc,
        packed: PackedWorld,
        records: &[ChunkRecord],
        reuse: bool,
    ) -> Result<u64, BackendError> {
        self.allocate_world_from(desc, packed, records, reuse, Vec::new())
    }

    /// [`Self::allocate_world_as`] with `given` pages used as they are where present (each at
    /// least as large as its page of `packed`; what they hold is the caller's: the sparse
    /// packing's destination pages).
    pub(crate) fn allocate_world_from(
        &mut self,
        desc: WorldDesc,
        packed: PackedWorld,
        records: &[ChunkRecord],
        reuse: bool,
        given: Vec<Option<wgpu::Buffer>>,
    ) -> Result<u64, BackendError> {
        let scopes = push_error_scopes(&self.device);
        // Drop the old world (and a generation still making it) first, so that its memory is
        // free for the new one; with `reuse` its buffers of the right sizes are kept.
        let old = self.world.take().filter(|_| reuse);
        self.generation = None;
        self.bind_group = None;
        self.display_bind_group = None;
        // The old buffers of exactly the sizes needed; the others are dropped before anything
        // new is allocated.
        let fits = |b: &wgpu::Buffer, words: usize| b.size() == world_buffer_size(words as u64 * 4);
        let (old_occupancy, old_pages): (Option<wgpu::Buffer>, Vec<Option<wgpu::Buffer>>) =
            match old {
                Some(w) => {
                    let mut pages = w.pages.into_iter();
                    (
                        Some(w.occupancy).filter(|b| fits(b, packed.occupancy_words)),
                        packed
                            .page_words
                            .iter()
                            .map(|&pw| pages.next().filter(|b| fits(b, pw)))
                            .collect(),
                    )
                }
                None => (None, Vec::new()),
            };
        let rec: &[u8] = bytemuck::cast_slice(records);
        let records_buf = self.world_buffer("records", rec.len() as u64);
        self.queue.write_buffer(&records_buf, 0, rec);
        let grid = self.world_buffer("grid", packed.grid.len() as u64 * 4);
        self.queue
            .write_buffer(&grid, 0, bytemuck::cast_slice(&packed.grid));
        let occupancy = old_occupancy
            .unwrap_or_else(|| self.world_buffer("occupancy", packed.occupancy_words as u64 * 4));
        let mut old_pages = old_pages.into_iter();
        let mut given = given.into_iter();
        let pages: Vec<wgpu::Buffer> = packed
            .page_words
            .iter()
            .enumerate()
            .map(|(p, w)| {
                let old = old_pages.next().flatten();
                given.next().flatten().or(old).unwrap_or_else(|| {
                    self.world_buffer(&format!("sample page {p}"), *w as u64 * 4)
                })
            })
            .collect();
        scopes.pop("world buffers")?;
        let bytes = (rec.len() + packed.grid.len() * 4) as u64;
        self.world = Some(WorldBuffers {
            packed,
            desc,
            records: records_buf,
            grid,
            occupancy,
            pages,
        });
        Ok(bytes)
    }

    fn full_upload(&mut self, world: &World, packed: PackedWorld) -> Result<(), BackendError> {
        let records: Vec<ChunkRecord> = packed
            .records
            .iter()
            .zip(&packed.coords)
            .map(|(r, c)| match world.chunk(*c) {
                Some(chunk) => record_for(chunk, r, world.desc.iso),
                None => *r,
            })
            .collect();
        let mut bytes = self.allocate_world(world.desc, packed, &records)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let w = self.world.as_ref().expect("allocated");
        for (r, c) in w.packed.records.iter().zip(&w.packed.coords) {
            let Some(chunk) = world.chunk(*c) else {
                continue;
            };
            // Uniform chunks get their value in every sample too: an edit on the device reads it.
            let s = terrain_core::resident::slot_words(&world.desc, chunk);
            let s: &[u8] = bytemuck::cast_slice(&s);
            self.queue.write_buffer(
                &w.pages[r.sample_page as usize],
                r.sample_offset as u64 * 4,
                s,
            );
            bytes += s.len() as u64;
            if let ChunkData::Dense { occupancy, .. } = &chunk.data {
                let o: &[u8] = bytemuck::cast_slice(&occupancy.words);
                self.queue
                    .write_buffer(&w.occupancy, r.occ_offset as u64 * 4, o);
                bytes += o.len() as u64;
            }
        }
        pop_scope(scope, "world upload")?;
        self.stats.full_uploads += 1;
        self.stats.last_bytes = bytes;
        Ok(())
    }

    fn ensure_output(&mut self, pixels: usize) -> Result<(), BackendError> {
        if self.output.as_ref().is_some_and(|o| o.pixels == pixels) {
            return Ok(());
        }
        let size = (pixels * std::mem::size_of::<PixelOut>()) as u64;
        if size
            > self
                .limits
                .max_storage_buffer_binding_size
                .min(self.limits.max_buffer_size)
        {
            return Err(device_error(format!(
                "{pixels} pixels need a {size}-byte output buffer, more than this device binds ({} bytes)",
                self.limits.max_storage_buffer_binding_size
            )));
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let storage = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pixels"),
            size,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pixels readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        pop_scope(scope, "output buffers")?;
        let poison =
            bytemuck::cast_slice::<PixelOut, u8>(&vec![terrain_core::compare::POISON; pixels])
                .to_vec();
        self.output = Some(Output {
            pixels,
            storage,
            readback,
            poison,
        });
        self.bind_group = None;
        Ok(())
    }

    fn make_bind_group(&self, output: &wgpu::Buffer) -> Result<wgpu::BindGroup, BackendError> {
        let world = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        {
            let mut entries = vec![
                wgpu::BindGroupEntry {
                    binding: shaders::BINDING_FRAME,
                    resource: whole(&self.uniform),
                },
                wgpu::BindGroupEntry {
                    binding: shaders::BINDING_RECORDS,
                    resource: whole(&world.records),
                },
                wgpu::BindGroupEntry {
                    binding: shaders::BINDING_GRID,
                    resource: whole(&world.grid),
                },
                wgpu::BindGroupEntry {
                    binding: shaders::BINDING_OCCUPANCY,
                    resource: whole(&world.occupancy),
                },
            ];
            for p in 0..MAX_SAMPLE_PAGES {
                let buffer = world.pages.get(p).unwrap_or(&self.dummy_page);
                entries.push(wgpu::BindGroupEntry {
                    binding: shaders::BINDING_PAGE0 + p as u32,
                    resource: whole(buffer),
                });
            }
            entries.push(wgpu::BindGroupEntry {
                binding: shaders::BINDING_PIXELS,
                resource: whole(output),
            });
            Ok(self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("isoterra"),
                layout: &self.layout,
                entries: &entries,
            }))
        }
    }

    fn bind_group(&mut self) -> Result<&wgpu::BindGroup, BackendError> {
        if self.bind_group.is_none() {
            let output = self
                .output
                .as_ref()
                .expect("output buffers exist before binding");
            self.bind_group = Some(self.make_bind_group(&output.storage)?);
        }
        Ok(self.bind_group.as_ref().expect("just created"))
    }

    fn ensure_display(&mut self, width: u32, height: u32) -> Result<(), BackendError> {
        if self
            .display
            .as_ref()
            .is_some_and(|d| d.width == width && d.height == height)
        {
            return Ok(());
        }
        let size =
            width as u64 * height as u64 * terrain_core::layout::DISPLAY_WORDS_PER_PIXEL as u64 * 4;
        if size > self.max_binding() {
            return Err(device_error(format!(
                "{width}x{height} pixels need a {size}-byte display buffer, more than this device binds ({} bytes)",
                self.max_binding()
            )));
        }
        self.display = None;
        self.display_bind_group = None;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("display"),
            size,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        pop_scope(scope, "display buffer")?;
        self.display = Some(DisplayOut {
            width,
            height,
            buffer,
        });
        Ok(())
    }

    fn max_binding(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// The buffer the last display frame was written to (`width * height` RGBA8 words, then the
    /// distances) and its size: the viewer's blit binds it directly, so nothing is read back.
    pub fn display_output(&self) -> Option<(&wgpu::Buffer, u32, u32)> {
        self.display
            .as_ref()
            .map(|d| (&d.buffer, d.width, d.height))
    }

    /// Checks a frame against the device's workgroup limits and returns its dispatch size.
    fn groups_for(&self, frame: &FrameUniform) -> Result<[u32; 2], BackendError> {
        let groups = [
            frame.width.div_ceil(shaders::WORKGROUP_SIZE),
            frame.height.div_ceil(shaders::WORKGROUP_SIZE),
        ];
        if groups
            .iter()
            .any(|&g| g > self.limits.max_compute_workgroups_per_dimension)
        {
            return Err(device_error(format!(
                "{}x{} pixels need {groups:?} workgroups, more than {} per dimension",
                frame.width, frame.height, self.limits.max_compute_workgroups_per_dimension
            )));
        }
        Ok(groups)
    }

    /// Records the display kernel for `frame` into `encoder` (the viewer appends its blit to the
    /// same encoder). The frame must have been checked with `begin_display`.
    fn encode_display(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        kernel: KernelConfig,
        groups: [u32; 2],
        timed: bool,
    ) {
        let pipeline = &self.pipelines[&(kernel, self.world_variant(), true)];
        let bind_group = self.display_bind_group.as_ref().expect("created");
        let timer = self
            .display_timer
            .as_ref()
            .filter(|_| timed)
            .map(|(t, _)| t);
        let timestamp_writes = timer.map(|t| t.writes());
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("display"),
                timestamp_writes,
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            pass.dispatch_workgroups(groups[0], groups[1], 1);
        }
        if let Some(t) = timer {
            t.resolve(encoder);
        }
    }

    /// Collects the display timer's result if its read-back has arrived; returns whether the timer
    /// is free for this frame.
    fn poll_display_timer(&mut self) -> bool {
        let Some((t, state)) = &self.display_timer else {
            return false;
        };
        let _ = self.device.poll(wgpu::PollType::Poll);
        match state.load(Ordering::Acquire) {
            TIMER_READY => {
                if let Ok(view) = t.readback.get_mapped_range(..) {
                    let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&view);
                    drop(view);
                    if let Some(ms) = t.ms(&ticks) {
                        self.display_gpu_ms = Some(ms);
                    }
                }
                t.readback.unmap();
                state.store(TIMER_IDLE, Ordering::Release);
                true
            }
            TIMER_IDLE => true,
            _ => false,
        }
    }

    /// Renders a display frame into the display buffer and appends nothing else: for the viewer,
    /// which records its blit after it in `encoder` and submits once. Returns the frame's record.
    pub fn encode_display_frame(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<DisplayFrame, BackendError> {
        check_variant(kernel, frame)?;
        if self.world.is_none() {
            return Err(BackendError::NoWorld);
        }
        if frame.width == 0 || frame.height == 0 {
            return Err(BackendError::Invalid(format!(
                "a {}x{} frame has no pixels",
                frame.width, frame.height
            )));
        }
        let groups = self.groups_for(frame)?;
        self.prepare_variant(kernel, true)?;
        self.ensure_display(frame.width, frame.height)?;
        if self.display_bind_group.is_none() {
            let buffer = self.display.as_ref().expect("ensured").buffer.clone();
            self.display_bind_group = Some(self.make_bind_group(&buffer)?);
        }
        let timed = self.poll_display_timer();
        self.queue
            .write_buffer(&self.uniform, 0, bytemuck::bytes_of(frame));
        self.encode_display(encoder, kernel, groups, timed);
        self.frames += 1;
        let bytes = if timed { 16 } else { 0 };
        self.read_back += bytes;
        Ok(DisplayFrame {
            colors: None,
            gpu_ms: self.display_gpu_ms,
            bytes_read_back: bytes,
            frame_index: self.frames,
        })
    }

    /// Call after submitting an encoder that `encode_display_frame` recorded into: requests the
    /// timestamps' read-back without waiting for it.
    pub fn after_display_submit(&mut self, timed: bool) {
        if let (true, Some((t, state))) = (timed, &self.display_timer) {
            if state
                .compare_exchange(
                    TIMER_IDLE,
                    TIMER_MAPPING,
                    Ordering::AcqRel,
                    Ordering::Acquire,
                )
                .is_ok()
            {
                let state = state.clone();
                t.readback.map_async(wgpu::MapMode::Read, .., move |r| {
                    state.store(
                        if r.is_ok() { TIMER_READY } else { TIMER_IDLE },
                        Ordering::Release,
                    );
                });
            }
        }
    }

    /// The display words of a frame read back whole (colours, then distances), with the buffer
    /// poisoned first: for tests and tools that check the display kernel against the reference.
    pub fn render_display_words(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<Vec<u32>, BackendError> {
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("display words"),
            });
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        // Poison before the dispatch (the buffer exists after the first frame of this size).
        self.ensure_display(frame.width.max(1), frame.height.max(1))?;
        let poison = vec![0xFFu8; self.display.as_ref().expect("ensured").buffer.size() as usize];
        self.queue
            .write_buffer(&self.display.as_ref().expect("ensured").buffer, 0, &poison);
        let f = self.encode_display_frame(&mut encoder, frame, kernel)?;
        let d = self.display.as_ref().expect("ensured");
        let size = d.buffer.size();
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("display words readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        encoder.copy_buffer_to_buffer(&d.buffer, 0, &readback, 0, size);
        self.queue.submit([encoder.finish()]);
        self.after_display_submit(f.bytes_read_back > 0);
        pop_scope(scope, "display frame")?;
        let bytes = self.map_read(&readback)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Maps `buffer` (MAP_READ), waits, and returns its bytes.
    pub(crate) fn map_read(&self, buffer: &wgpu::Buffer) -> Result<Vec<u8>, BackendError> {
        let (tx, rx) = std::sync::mpsc::channel();
        buffer.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.try_recv()
            .map_err(|_| device_error("the read-back mapping did not complete"))?
            .map_err(|e| device_error(format!("mapping a read-back: {e}")))?;
        let bytes = buffer
            .get_mapped_range(..)
            .map_err(|e| device_error(format!("reading back: {e}")))?
            .to_vec();
        buffer.unmap();
        Ok(bytes)
    }

    pub(crate) fn wait(&self) -> Result<(), BackendError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| device_error(format!("waiting for the GPU: {e}")))
    }
}

/// Whether `new` places every chunk exactly where `old` did, so that only data words change.
fn same_placement(old: &PackedWorld, new: &PackedWorld) -> bool {
    old.grid_origin == new.grid_origin
        && old.grid_dims == new.grid_dims
        && old.grid == new.grid
        && old.coords == new.coords
        && old.page_words == new.page_words
        && old.occupancy_words == new.occupancy_words
        && old.records.len() == new.records.len()
        && old.records.iter().zip(&new.records).all(|(a, b)| {
            a.kind == b.kind
                && a.sample_page == b.sample_page
                && a.sample_offset == b.sample_offset
                && a.occ_offset == b.occ_offset
                && a.origin_x == b.origin_x
                && a.origin_z == b.origin_z
        })
}

impl Backend for WgpuBackend {
    fn upload_stats(&self) -> UploadStats {
        self.stats
    }

    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "wgpu",
            device: self.adapter_info.name.clone(),
            // How the kernels were made goes with the driver: it changes their arithmetic.
            driver: format!(
                "{} (kernels: {}, CR_DIVIDE {})",
                format!(
                    "{:?} {} {}",
                    self.adapter_info.backend,
                    self.adapter_info.driver,
                    self.adapter_info.driver_info
                )
                .trim(),
                self.shaders.describe(),
                if self.cr_divide { "on" } else { "off" }
            ),
        }
    }

    fn upload_world(&mut self, world: &World) -> Result<(), BackendError> {
        self.last_pack = None;
        let packed = self.layout_for(world)?;
        self.full_upload(world, packed)
    }

    fn upload_world_as(&mut self, world: &World, storage: Storage) -> Result<(), BackendError> {
        if storage == Storage::Dense {
            return self.upload_world(world);
        }
        let up = terrain_core::backend::WorldUpload::new(world, storage, self.max_page_words())?;
        self.last_pack = Some(up.pack);
        let host_words = up.words() as u64;
        let mut bytes = self.allocate_world(world.desc, up.packed, &up.records)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let w = self.world.as_ref().expect("allocated");
        self.queue
            .write_buffer(&w.occupancy, 0, bytemuck::cast_slice(&up.occupancy));
        for (buf, words) in w.pages.iter().zip(&up.pages) {
            self.queue.write_buffer(buf, 0, bytemuck::cast_slice(words));
        }
        bytes += host_words * 4;
        pop_scope(scope, "sparse world upload")?;
        self.stats.full_uploads += 1;
        self.stats.last_bytes = bytes;
        Ok(())
    }

    fn last_pack(&self) -> Option<terrain_core::backend::HostPack> {
        self.last_pack
    }

    fn update_chunks(&mut self, world: &World, touched: &[ChunkCoord]) -> Result<(), BackendError> {
        if self.world_variant().sparse {
            // A sparse world's regions change size with an edit: upload it again.
            return self.upload_world_as(world, Storage::Sparse);
        }
        let packed = self.layout_for(world)?;
        let Some(old) = self.world.as_ref() else {
            return self.full_upload(world, packed);
        };
        if !same_placement(&old.packed, &packed) || old.desc != world.desc {
            return self.full_upload(world, packed);
        }
        let chunks: Vec<&Chunk> = touched.iter().filter_map(|c| world.chunk(*c)).collect();
        self.write_chunks(&chunks)?;
        self.stats.partial_uploads += 1;
        Ok(())
    }

    fn generate_world(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
        self.generate_resident(spec)
    }

    fn fetch_chunks(&mut self, coords: &[ChunkCoord]) -> Result<Vec<Chunk>, BackendError> {
        self.refuse_sparse()?;
        self.fetch_resident(coords)
    }

    fn begin_generation(&mut self, spec: &GenSpec, near: [f64; 2]) -> Result<(), BackendError> {
        self.begin_generation_resident(spec, near)
    }

    fn device_stream(&mut self) -> Option<&mut dyn terrain_core::stream::StreamDevice> {
        Some(self)
    }

    fn pack_device(&mut self) -> Option<&mut dyn terrain_core::sparse::PackDevice> {
        Some(self)
    }

    fn step_generation(&mut self, max_chunks: usize) -> Result<(usize, usize), BackendError> {
        self.step_generation_resident(max_chunks)
    }

    fn write_chunks(&mut self, chunks: &[&Chunk]) -> Result<(), BackendError> {
        self.refuse_sparse()?;
        self.write_resident(chunks)
    }

    fn render_display(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<DisplayFrame, BackendError> {
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("display"),
            });
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let f = self.encode_display_frame(&mut encoder, frame, kernel)?;
        self.queue.submit([encoder.finish()]);
        self.after_display_submit(f.bytes_read_back > 0);
        pop_scope(scope, "display dispatch")?;
        Ok(f)
    }

    fn pick(&mut self, x: u32, y: u32) -> Result<Pick, BackendError> {
        let d = self.display.as_ref().ok_or(BackendError::NoWorld)?;
        let offset = terrain_core::resident::display_dist_word(d.width, d.height, x, y)? * 4;
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("pick"),
            });
        encoder.copy_buffer_to_buffer(&d.buffer, offset, &self.pick_buffer, 0, 4);
        self.queue.submit([encoder.finish()]);
        let bytes = self.map_read(&self.pick_buffer)?;
        self.read_back += 4;
        Ok(Pick::from_dist_bits(u32::from_le_bytes([
            bytes[0], bytes[1], bytes[2], bytes[3],
        ])))
    }

    fn bytes_read_back(&self) -> u64 {
        self.read_back
    }

    fn device_world(&mut self) -> Option<&mut dyn terrain_core::resident::DeviceWorld> {
        Some(self)
    }

    fn read_display(&mut self) -> Result<(u32, u32, Vec<u32>), BackendError> {
        let d = self.display.as_ref().ok_or(BackendError::NoWorld)?;
        let (w, h) = (d.width, d.height);
        let size = w as u64 * h as u64 * 4;
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("display readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("display readback"),
            });
        encoder.copy_buffer_to_buffer(&d.buffer, 0, &readback, 0, size);
        self.queue.submit([encoder.finish()]);
        let bytes = self.map_read(&readback)?;
        self.read_back += size;
        Ok((w, h, bytemuck::pod_collect_to_vec(&bytes)))
    }

    fn gpu_memory_bytes(&self) -> Option<u64> {
        let mut bytes = self.uniform.size() + self.dummy_page.size();
        if let Some(w) = &self.world {
            bytes += w.records.size() + w.grid.size() + w.occupancy.size();
            bytes += w.pages.iter().map(|p| p.size()).sum::<u64>();
        }
        if let Some(o) = &self.output {
            bytes += o.storage.size() + o.readback.size();
        }
        if let Some(d) = &self.display {
            bytes += d.buffer.size();
        }
        if let Some(t) = &self.timer {
            bytes += t.resolve.size() + t.readback.size();
        }
        Some(bytes)
    }

    fn render(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<RenderedFrame, BackendError> {
        check_variant(kernel, frame)?;
        if self.world.is_none() {
            return Err(BackendError::NoWorld);
        }
        let pixels = frame.width as usize * frame.height as usize;
        if pixels == 0 {
            return Ok(RenderedFrame {
                pixels: Vec::new(),
                gpu_ms: None,
            });
        }
        let groups = self.groups_for(frame)?;
        self.prepare(kernel)?;
        self.ensure_output(pixels)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.bind_group()?;
        let output = self.output.as_ref().expect("ensured");
        let pipeline = &self.pipelines[&(kernel, self.world_variant(), false)];
        let bind_group = self.bind_group.as_ref().expect("created");
        self.queue
            .write_buffer(&self.uniform, 0, bytemuck::bytes_of(frame));
        self.queue.write_buffer(&output.storage, 0, &output.poison);
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("render"),
            });
        {
            let timestamp_writes = self.timer.as_ref().map(|t| t.writes());
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("render"),
                timestamp_writes,
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            pass.dispatch_workgroups(groups[0], groups[1], 1);
        }
        if let Some(t) = &self.timer {
            t.resolve(&mut encoder);
        }
        let size = output.storage.size();
        encoder.copy_buffer_to_buffer(&output.storage, 0, &output.readback, 0, size);
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        let map = |buffer: &wgpu::Buffer, what: &'static str| {
            let tx = tx.clone();
            buffer.map_async(wgpu::MapMode::Read, .., move |r| {
                let _ = tx.send(r.map_err(|e| format!("mapping {what}: {e}")));
            });
        };
        map(&output.readback, "pixels");
        if let Some(t) = &self.timer {
            map(&t.readback, "timestamps");
        }
        drop(tx);
        pop_scope(scope, "render dispatch")?;
        self.wait()?;
        for r in rx.try_iter() {
            r.map_err(device_error)?;
        }
        let mapped_error = |e: wgpu::MapRangeError| device_error(format!("reading back: {e}"));
        let out: Vec<PixelOut> = bytemuck::pod_collect_to_vec(
            &output.readback.get_mapped_range(..).map_err(mapped_error)?,
        );
        output.readback.unmap();
        let gpu_ms = match &self.timer {
            None => None,
            Some(t) => t.read_mapped().map_err(mapped_error)?,
        };
        Ok(RenderedFrame {
            pixels: out,
            gpu_ms,
        })
    }
}
