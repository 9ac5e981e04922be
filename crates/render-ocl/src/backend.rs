//! [`OclBackend`]: device selection, program building and caching, the world on the device,
//! dispatch, readback.
//!
//! Design choices:
//! - Device by name substrings ([`OclOptions`]); with no device filter a GPU is preferred over other
//!   device types. The choice (platform, device, driver, OpenCL C version, build options) is printed
//!   on stderr, because which OpenCL driver ran a number is part of the number.
//! - Programs are built with `ocl::core` directly so that a failed build keeps the compiler's log
//!   verbatim in [`BackendError::Build`]. Render kernels are cached per variant and per output kind
//!   (`PixelOut` frames, or `DISPLAY` frames built with `-D DISPLAY=1`). Across processes the
//!   device binaries are cached on disk ([`crate::program_cache`]: a driver such as NVIDIA's
//!   compiles for seconds per program), and every build is timed ([`OclBackend::build_stats`]).
//! - The world is kept in the resident layout (`terrain_core::resident`, shared with wgpu): every
//!   chunk owns a dense slot in one of at most `MAX_SAMPLE_PAGES` page buffers, so `generate_world`
//!   writes straight into the pages and `write_chunks` / `update_chunks` replace any chunk in place
//!   (a uniform chunk that becomes dense included); unused pages are bound to one-word dummy buffers
//!   (some drivers reject null buffer arguments). The device's records are authoritative for kinds
//!   and boxes (the device computes them after generation). The host side is [`crate::resident`].
//! - `render` poisons the output with 0xFF bytes before the kernel runs, so a pixel the kernel never
//!   wrote is caught by `compare` instead of passing as a stale result.
//! - Display frames ([`crate::display`]) are double-buffered: the kernel of frame n runs while the
//!   colours of frame n − 1 travel on a second queue, and only the colours (4 bytes a pixel) come
//!   back; distances stay on the device for `pick`.
//! - Brush strokes run on the device ([`crate::edit`]): gather, brush, scatter, occupancy and boxes
//!   enqueued back to back, the replaced values read back without blocking for undo.
//!
//! Contract: every `Backend` method means what `CpuBackend`'s does (`terrain_core::backend`): the
//! device world equals the host world it was uploaded or generated from, bit for bit.

use std::collections::HashMap;
use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use ocl::core::{
    self, DeviceFpConfig, DeviceInfo, DeviceInfoResult, DeviceType, ProgramBuildInfo,
    ProgramBuildInfoResult,
};
use ocl::flags::{CommandQueueProperties, MemFlags};
use ocl::{Buffer, Context, Device, Event, Kernel, Platform, Program, Queue};

use terrain_core::backend::{
    check_variant, Backend, BackendError, BackendInfo, DisplayFrame, Pick, RenderedFrame,
};
use terrain_core::config::KernelConfig;
use terrain_core::layout::{FrameUniform, PixelOut};
use terrain_core::packed::{PackedWorld, Storage, WorldVariant, MAX_SAMPLE_PAGES};
use terrain_core::resident::{record_for, resident_layout, GenSpec};
use terrain_core::world::{Chunk, ChunkCoord, World, WorldDesc};

use crate::compute::{event_ms, kernel_group_size, OclCompute};
use crate::display::DisplayState;
use crate::program_cache::{
    BuildOrigin, BuildStats, CacheKey, EntryError, Lookup, ProgramBuild, ProgramCache,
};
use crate::source::{
    check_defines, define_options, map_build_log, render_source, RENDER_KERNEL, SOURCES,
};

/// Which OpenCL platform and device to use: case-insensitive substrings of their names; `None`
/// accepts any.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct OclOptions {
    pub platform: Option<String>,
    pub device: Option<String>,
}

/// One OpenCL device as [`list_devices`] reports it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceListing {
    pub platform: String,
    pub device: String,
    pub is_gpu: bool,
}

/// Largest sample page, in bytes, whatever the device allows: 4 GiB. Word offsets stay inside
/// `uint` (2^30 words; an f16 page's half index 2^31). A world in one page skips the kernels' page
/// switch: at 1 GiB the default 12×12 world of f32 (1179 MiB) took two pages and its kernel the
/// switch (1.78 ms against 1.29 ms for the one-page f16 world at 768² on the H100); at 2 GiB (wgpu's
/// storage-binding limit, which OpenCL does not have) the 64×64 world of u8 (2974 MiB) took two.
/// `ISOTERRA_OCL_PAGE_MIB=N` lowers it (an A/B knob: 2048 is the page of wgpu and of earlier
/// builds).
const MAX_PAGE_BYTES: u64 = 1 << 32;

/// [`MAX_PAGE_BYTES`], or `ISOTERRA_OCL_PAGE_MIB` below it.
fn max_page_bytes() -> u64 {
    match std::env::var("ISOTERRA_OCL_PAGE_MIB") {
        Ok(v) => match v.trim().parse::<u64>() {
            Ok(mib) if mib > 0 => mib.saturating_mul(1 << 20).min(MAX_PAGE_BYTES),
            _ => {
                log::warn!("ISOTERRA_OCL_PAGE_MIB={v:?} is not a positive number of MiB: ignored");
                MAX_PAGE_BYTES
            }
        },
        Err(_) => MAX_PAGE_BYTES,
    }
}
/// Work-group edge: the NDRange is padded to multiples of this.
pub(crate) const GROUP: usize = 8;

/// The render kernel's work-group shape: `GROUP × GROUP`, or `ISOTERRA_OCL_GROUP=WxH` (an A/B
/// knob for measurements), read once per process.
fn render_group() -> (usize, usize) {
    static SHAPE: std::sync::OnceLock<(usize, usize)> = std::sync::OnceLock::new();
    *SHAPE.get_or_init(|| {
        std::env::var("ISOTERRA_OCL_GROUP")
            .ok()
            .and_then(|v| {
                let (a, b) = v.split_once('x')?;
                Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
            })
            .filter(|&(a, b): &(usize, usize)| a > 0 && b > 0)
            .unwrap_or((GROUP, GROUP))
    })
}
/// Words of one `FrameUniform` and of one `PixelOut`.
pub(crate) const FRAME_WORDS: usize = std::mem::size_of::<FrameUniform>() / 4;
const PIXEL_WORDS: usize = std::mem::size_of::<PixelOut>() / 4;

pub(crate) fn dev_err(context: &str, e: impl std::fmt::Display) -> BackendError {
    BackendError::Device {
        backend: "ocl",
        message: format!("{context}: {e}"),
    }
}

fn matches(name: &str, filter: &Option<String>) -> bool {
    filter
        .as_ref()
        .is_none_or(|f| name.to_lowercase().contains(&f.to_lowercase()))
}

/// Held while platforms and devices are listed: listing them from two threads at once is not safe
/// (two test threads opening backends together: one of them listed no device in most runs, PoCL
/// 3.1 through ocl-icd).
pub(crate) static LISTING: Mutex<()> = Mutex::new(());

pub(crate) fn platforms() -> Vec<Platform> {
    // Count first, directly: `Platform::list` panics without an ICD, and `core::get_platform_ids`
    // sleeps and retries for seconds on CL_PLATFORM_NOT_FOUND_KHR (the usual answer of an ICD loader
    // with no vendors), which would make every "no device" skip slow.
    let mut count: ocl::ffi::cl_uint = 0;
    // SAFETY: a count query: no output array, one valid out-pointer.
    let status = unsafe { ocl::ffi::clGetPlatformIDs(0, std::ptr::null_mut(), &mut count) };
    if status != 0 || count == 0 {
        return Vec::new();
    }
    core::get_platform_ids()
        .map(|v| v.into_iter().map(Platform::new).collect())
        .unwrap_or_default()
}

pub(crate) fn device_is_gpu(d: &Device) -> bool {
    matches!(d.info(DeviceInfo::Type), Ok(DeviceInfoResult::Type(t)) if t.contains(DeviceType::GPU))
}

/// Every OpenCL device on every platform (empty if there is no ICD or platform).
pub fn list_devices() -> Vec<DeviceListing> {
    let _one = LISTING.lock().unwrap_or_else(|e| e.into_inner());
    let mut out = Vec::new();
    for p in platforms() {
        let pname = p
            .name()
            .unwrap_or_else(|e| format!("<unnamed platform: {e}>"));
        for d in Device::list_all(p).unwrap_or_default() {
            out.push(DeviceListing {
                platform: pname.clone(),
                device: d
                    .name()
                    .unwrap_or_else(|e| format!("<unnamed device: {e}>")),
                is_gpu: device_is_gpu(&d),
            });
        }
    }
    out
}

/// Samples on the device. Only buffer pages exist today; a 3D-image variant would be a second arm
/// here plus a second `decode_sample` path in `sample.cl`.
#[derive(Debug)]
pub(crate) enum SampleStorage {
    /// Exactly `MAX_SAMPLE_PAGES` buffers; pages the layout does not use are one-word dummies.
    Buffers(Vec<Buffer<u32>>),
}

impl SampleStorage {
    pub(crate) fn page(&self, p: usize) -> &Buffer<u32> {
        match self {
            SampleStorage::Buffers(pages) => &pages[p],
        }
    }
}

/// The world as the kernel binds it, in the resident layout.
#[derive(Debug)]
pub(crate) struct DeviceWorld {
    /// The resident layout (`resident::resident_layout`). Its records' kinds and boxes are not
    /// maintained: the device's records are (generation and `write_chunks` write them there).
    pub(crate) packed: PackedWorld,
    pub(crate) desc: WorldDesc,
    pub(crate) records: Buffer<u32>,
    pub(crate) grid: Buffer<u32>,
    pub(crate) occupancy: Buffer<u32>,
    pub(crate) samples: SampleStorage,
}

pub use terrain_core::backend::UploadStats;

/// The OpenCL renderer. See the module docs.
#[derive(Debug)]
pub struct OclBackend {
    pub(crate) device: Device,
    context: Context,
    /// In-order, profiling: uploads, kernels, fetches.
    pub(crate) queue: Queue,
    /// In-order: display colour read-backs, which wait on their kernel's event, so that they
    /// overlap the next frame's kernel on `queue`.
    pub(crate) transfer: Queue,
    /// In-order: `pick`'s 4-byte reads, so that they wait for neither queue's work in flight.
    pub(crate) pick_queue: Queue,
    info: BackendInfo,
    max_page_words: usize,
    /// `min(max alloc, 2 GiB) / 4`.
    device_page_words: usize,
    correctly_rounded_divide_sqrt: bool,
    /// NVIDIA's compiler options are accepted (`cl_nv_compiler_options`): the render kernels get a
    /// register cap ([`NV_MAX_REGISTERS`]).
    nv_options: bool,
    /// Keyed by the variant and whether it is a `DISPLAY` kernel.
    /// Render kernels by (variant, display frames, multi-page world).
    kernels: HashMap<(KernelConfig, bool, WorldVariant), Kernel>,
    pub(crate) world: Option<DeviceWorld>,
    frame_buf: Buffer<u32>,
    out: Option<Buffer<u32>>,
    pub(crate) stats: UploadStats,
    /// The host side of the last `upload_world_as` (`Backend::last_pack`).
    pub(crate) last_pack: Option<terrain_core::backend::HostPack>,
    /// A sparse packing on the device in progress (`crate::pack`).
    pub(crate) pack: Option<crate::pack::PackState>,
    /// The compute program (generation and occupancy), built on the first `generate_world`.
    pub(crate) compute: Option<OclCompute>,
    /// Display buffers and the frames in flight (dropped before the queues: it waits for its reads).
    pub(crate) display: Option<DisplayState>,
    /// Bytes read back from the device since the backend was made.
    pub(crate) read_back: u64,
    /// Device edits: pending undo read-backs and the buffers of edits in flight.
    pub(crate) edit: crate::edit::EditState,
    /// The batched-query kernels and buffers, made on the first `query`.
    pub(crate) query: crate::query::QueryState,
    /// What a program cache key says of the driver: platform name and version, device name and
    /// version, driver version.
    identity: Vec<String>,
    program_cache: ProgramCache,
    /// Every program built, in order (`build_program` takes `&self`).
    builds: Mutex<BuildStats>,
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The device binary of a built `program` (`CL_PROGRAM_BINARIES`; the program has one device).
fn program_binary(program: &Program, device: Device) -> Result<Vec<u8>, String> {
    // Through `ffi` rather than `core::get_program_info`, which hands the driver pointers taken
    // with `Vec::as_ptr` to write through.
    let raw = program.as_core().as_ptr();
    let mut devices: ocl::ffi::cl_uint = 0;
    // SAFETY: `raw` is a live program; one cl_uint out-parameter of its size.
    let status = unsafe {
        ocl::ffi::clGetProgramInfo(
            raw,
            ocl::ffi::CL_PROGRAM_NUM_DEVICES,
            std::mem::size_of::<ocl::ffi::cl_uint>(),
            (&mut devices as *mut ocl::ffi::cl_uint).cast(),
            std::ptr::null_mut(),
        )
    };
    if status != 0 || devices != 1 {
        return Err(format!(
            "CL_PROGRAM_NUM_DEVICES: status {status}, {devices} devices (expected 1: {})",
            device.name().unwrap_or_default()
        ));
    }
    let mut size: usize = 0;
    // SAFETY: one size_t out-parameter per device (one device).
    let status = unsafe {
        ocl::ffi::clGetProgramInfo(
            raw,
            ocl::ffi::CL_PROGRAM_BINARY_SIZES,
            std::mem::size_of::<usize>(),
            (&mut size as *mut usize).cast(),
            std::ptr::null_mut(),
        )
    };
    if status != 0 {
        return Err(format!("CL_PROGRAM_BINARY_SIZES: status {status}"));
    }
    if size == 0 {
        return Ok(Vec::new());
    }
    let mut binary = vec![0u8; size];
    let mut ptr = binary.as_mut_ptr();
    // SAFETY: an array of one pointer (one device) to `size` writable bytes, as the sizes query
    // said; `binary` outlives the call.
    let status = unsafe {
        ocl::ffi::clGetProgramInfo(
            raw,
            ocl::ffi::CL_PROGRAM_BINARIES,
            std::mem::size_of::<*mut u8>(),
            (&mut ptr as *mut *mut u8).cast(),
            std::ptr::null_mut(),
        )
    };
    if status != 0 {
        return Err(format!("CL_PROGRAM_BINARIES: status {status}"));
    }
    Ok(binary)
}

/// The register cap of kernels on NVIDIA's OpenCL (`-cl-nv-maxrregcount`). The render kernel with
/// every effect takes 145 registers uncapped (ptxas, H100, 2026-12-24), which leaves few warps to
/// hide its sample loads; capped at 64 the 4K overview ran 1.08x (both extensions) to 1.51x (tight
/// boxes only) faster, and 1.26x with bricks, in one run (docs/BENCHMARKS.md).
pub const NV_MAX_REGISTERS: u32 = 64;

/// A program's register cap from the A/B knob `var` (measurement): its number, `0` for none;
/// [`NV_MAX_REGISTERS`] where unset or unreadable.
pub fn env_register_cap(var: &str) -> Option<u32> {
    match std::env::var(var)
        .ok()
        .and_then(|v| v.trim().parse::<u32>().ok())
    {
        Some(0) => None,
        Some(r) => Some(r),
        None => Some(NV_MAX_REGISTERS),
    }
}

impl OclBackend {
    /// Selects a platform and device by `opts`, creates a context and a profiling queue, and prints
    /// the choice on stderr.
    pub fn new(opts: &OclOptions) -> Result<OclBackend, BackendError> {
        let listing = LISTING.lock().unwrap_or_else(|e| e.into_inner());
        let all = platforms();
        if all.is_empty() {
            return Err(BackendError::NoDevice(
                "no OpenCL platform (is an ICD such as pocl-opencl-icd installed and registered?)"
                    .into(),
            ));
        }
        let mut candidates: Vec<(Platform, Device)> = Vec::new();
        for p in &all {
            let pname = p.name().unwrap_or_default();
            if !matches(&pname, &opts.platform) {
                continue;
            }
            for d in Device::list_all(p).unwrap_or_default() {
                if matches(&d.name().unwrap_or_default(), &opts.device) {
                    candidates.push((*p, d));
                }
            }
        }
        // Without a device filter prefer a GPU; otherwise the first match.
        let chosen = candidates
            .iter()
            .position(|(_, d)| opts.device.is_some() || device_is_gpu(d))
            .or(if candidates.is_empty() { None } else { Some(0) });
        drop(listing);
        let Some(i) = chosen else {
            let seen: Vec<String> = list_devices()
                .iter()
                .map(|l| format!("`{}` / `{}`", l.platform, l.device))
                .collect();
            return Err(BackendError::NoDevice(format!(
                "no OpenCL device matches platform {:?}, device {:?}; available: [{}]",
                opts.platform,
                opts.device,
                seen.join(", ")
            )));
        };
        let (platform, device) = candidates[i];

        let str_info = |k: DeviceInfo| device.info(k).map(|r| r.to_string()).unwrap_or_default();
        let little = matches!(
            device.info(DeviceInfo::EndianLittle),
            Ok(DeviceInfoResult::EndianLittle(true))
        );
        if !little {
            return Err(BackendError::NoDevice(format!(
                "device `{}` is big-endian; the packed sample words assume a little-endian device",
                device.name().unwrap_or_default()
            )));
        }
        let max_alloc = match device.info(DeviceInfo::MaxMemAllocSize) {
            Ok(DeviceInfoResult::MaxMemAllocSize(s)) => s,
            other => {
                return Err(dev_err(
                    "CL_DEVICE_MAX_MEM_ALLOC_SIZE",
                    format!("{other:?}"),
                ))
            }
        };
        let correctly_rounded_divide_sqrt = matches!(
            device.info(DeviceInfo::SingleFpConfig),
            Ok(DeviceInfoResult::SingleFpConfig(c)) if c.contains(DeviceFpConfig::CORRECTLY_ROUNDED_DIVIDE_SQRT)
        );
        let nv_options = matches!(
            device.info(DeviceInfo::Extensions),
            Ok(DeviceInfoResult::Extensions(e)) if e.split_whitespace().any(|x| x == "cl_nv_compiler_options")
        );
        let context = Context::builder()
            .platform(platform)
            .devices(device)
            .build()
            .map_err(|e| dev_err("creating the context", e))?;
        let queue = Queue::new(
            &context,
            device,
            Some(CommandQueueProperties::PROFILING_ENABLE),
        )
        .map_err(|e| dev_err("creating the queue", e))?;
        let transfer = Queue::new(&context, device, None)
            .map_err(|e| dev_err("creating the transfer queue", e))?;
        let pick_queue = Queue::new(&context, device, None)
            .map_err(|e| dev_err("creating the pick queue", e))?;
        let frame_buf = Buffer::<u32>::builder()
            .queue(queue.clone())
            .flags(MemFlags::new().read_only())
            .len(FRAME_WORDS)
            .build()
            .map_err(|e| dev_err("allocating the frame buffer", e))?;

        let pname = platform.name().unwrap_or_default();
        let pver = platform.version().unwrap_or_default();
        let dname = device.name().unwrap_or_default();
        let driver = str_info(DeviceInfo::DriverVersion);
        let clc = str_info(DeviceInfo::OpenclCVersion);
        let max_page_words = (max_alloc.min(max_page_bytes()) / 4) as usize;
        let backend = OclBackend {
            device,
            context,
            queue,
            transfer,
            pick_queue,
            info: BackendInfo {
                backend: "ocl",
                device: dname.clone(),
                driver: format!("{pname} ({pver}); driver {driver}; {clc}"),
            },
            max_page_words,
            device_page_words: max_page_words,
            correctly_rounded_divide_sqrt,
            nv_options,
            kernels: HashMap::new(),
            world: None,
            frame_buf,
            out: None,
            stats: UploadStats::default(),
            last_pack: None,
            pack: None,
            compute: None,
            display: None,
            read_back: 0,
            edit: Default::default(),
            query: Default::default(),
            identity: vec![
                pname.clone(),
                pver.clone(),
                dname.clone(),
                str_info(DeviceInfo::Version),
                driver.clone(),
            ],
            program_cache: ProgramCache::new(crate::program_cache::default_dir()),
            builds: Mutex::new(BuildStats::default()),
        };
        // Through `log` (info): the app shows it by default and hides it with `-q`.
        log::info!(
            "render-ocl: platform `{pname}` ({pver}), device `{dname}`, driver {driver}, {clc}; \
             sample pages of up to {} MiB; build options `{}`; program cache {}",
            (max_page_words * 4) >> 20,
            backend.base_build_options(),
            backend
                .program_cache_dir()
                .map_or("off".to_string(), |d| d.display().to_string())
        );
        Ok(backend)
    }

    /// Options every variant gets: OpenCL C 1.2, NVIDIA's register cap where offered, and correctly
    /// rounded `/` and `sqrt` where the device supports it (the Rust reference rounds both
    /// correctly). Never fast-math options.
    /// `ISOTERRA_OCL_OPTIONS` appends its text for profiling (e.g. NVIDIA's `-cl-nv-verbose`, whose
    /// register and spill counts the build log then shows at `-v`, or `-cl-nv-maxrregcount=64`).
    pub fn base_build_options(&self) -> String {
        self.base_build_options_capped(Some(NV_MAX_REGISTERS))
    }

    /// [`Self::base_build_options`] with NVIDIA's register cap `max_registers` (`None`: no cap).
    pub fn base_build_options_capped(&self, max_registers: Option<u32>) -> String {
        let mut s = String::from("-cl-std=CL1.2");
        if self.correctly_rounded_divide_sqrt {
            s += " -cl-fp32-correctly-rounded-divide-sqrt";
        }
        if self.nv_options {
            if let Some(r) = max_registers {
                s += &format!(" -cl-nv-maxrregcount={r}");
            }
            // The traversal is inlined at each call site: with today's kernels that is faster
            // than one called copy (`-DTRACE_NOINLINE`, the default from 2026-12-24 until
            // 2026-12-25): 4K overview with every effect 4.44 -> 4.21 ms, the thesis scenes at 768²
            // 5-14 % faster, in two H200 runs (docs/BENCHMARKS.md, session 6 of 2026-12-25).
            // `ISOTERRA_OCL_OPTIONS=-DTRACE_NOINLINE` builds the called copy, for A/B rows.
        }
        if let Ok(extra) = std::env::var("ISOTERRA_OCL_OPTIONS") {
            s += " ";
            s += extra.trim();
        }
        s
    }

    /// The full build options of a variant.
    pub fn build_options(&self, config: &KernelConfig) -> String {
        self.build_options_capped(config, Some(NV_MAX_REGISTERS))
    }

    /// [`Self::build_options`] with NVIDIA's register cap `max_registers` (`None`: no cap).
    pub fn build_options_capped(
        &self,
        config: &KernelConfig,
        max_registers: Option<u32>,
    ) -> String {
        format!(
            "{} {}",
            self.base_build_options_capped(max_registers),
            define_options(config)
        )
    }

    /// Whether the device rounds single-precision `/` and `sqrt` correctly (when asked to).
    pub fn correctly_rounded_divide_sqrt(&self) -> bool {
        self.correctly_rounded_divide_sqrt
    }

    /// Words of the largest sample page this backend packs (`min(max alloc, 2 GiB) / 4` unless
    /// capped by [`OclBackend::set_max_page_words`]).
    pub fn max_page_words(&self) -> usize {
        self.max_page_words
    }

    /// Words of the largest buffer this backend allocates (`min(max alloc, 2 GiB) / 4`), whatever
    /// the page cap.
    pub(crate) fn device_page_words(&self) -> usize {
        self.device_page_words
    }

    /// Caps sample pages at `words` (at most the device's size), or restores the device's size with
    /// `None`; applies from the next upload or generation. Tests use it to spread a small world
    /// over several pages (and generation over several batches).
    pub fn set_max_page_words(&mut self, words: Option<usize>) {
        self.max_page_words = words.map_or(self.device_page_words, |w| {
            w.clamp(1, self.device_page_words)
        });
    }

    pub fn context(&self) -> &Context {
        &self.context
    }
    pub fn queue(&self) -> &Queue {
        &self.queue
    }
    pub fn device(&self) -> Device {
        self.device
    }

    /// The layout of the uploaded world, if any.
    pub fn packed(&self) -> Option<&PackedWorld> {
        self.world.as_ref().map(|w| &w.packed)
    }

    /// Builds `source` with `options` for this backend's device, from the program cache's binary
    /// where there is a valid one ([`crate::program_cache`]), and saves the binary of a build from
    /// source. A failed build returns [`BackendError::Build`] with the compiler's whole log
    /// (locations mapped back to the original files where the driver ignores `#line`, see
    /// `source::map_build_log`); a successful build with warnings logs them. Every successful build
    /// is tallied ([`OclBackend::build_stats`]).
    pub fn build_program(
        &self,
        label: &str,
        source: &str,
        options: &str,
    ) -> Result<Program, BackendError> {
        let opts = CString::new(options).map_err(|e| BackendError::Build {
            kernel: label.into(),
            log: e.to_string(),
        })?;
        let key = self.program_key(source, options);
        let mut build_ms = 0.0;
        let t = Instant::now();
        let origin = match self.program_cache.load(&key, label) {
            Lookup::Found(binary) => {
                let cache_ms = ms_since(t);
                let t = Instant::now();
                match self.build_from_binary(&binary, &opts) {
                    Ok(program) => {
                        self.record(ProgramBuild {
                            label: label.into(),
                            origin: BuildOrigin::Hit,
                            build_ms: ms_since(t),
                            cache_ms,
                            binary_bytes: binary.len(),
                        });
                        return Ok(program);
                    }
                    Err(why) => {
                        build_ms += ms_since(t);
                        self.program_cache
                            .reject(&key, label, &EntryError::Driver(why));
                        BuildOrigin::Rejected
                    }
                }
            }
            Lookup::Rejected => BuildOrigin::Rejected,
            Lookup::Missing if self.program_cache.dir().is_some() => BuildOrigin::Miss,
            Lookup::Missing => BuildOrigin::Source,
        };
        let mut cache_ms = ms_since(t) - build_ms;
        let t = Instant::now();
        let program = self.build_from_source(label, source, options, &opts)?;
        build_ms += ms_since(t);
        let mut binary_bytes = 0;
        if self.program_cache.dir().is_some() {
            let t = Instant::now();
            match program_binary(&program, self.device) {
                Ok(binary) => {
                    binary_bytes = binary.len();
                    self.program_cache.store(&key, label, &binary);
                }
                Err(e) => {
                    // Not fatal: this program is built; the next process builds it again.
                    log::warn!("render-ocl: no binary of `{label}` to cache: {e}");
                }
            }
            cache_ms += ms_since(t);
        }
        self.record(ProgramBuild {
            label: label.into(),
            origin,
            build_ms,
            cache_ms,
            binary_bytes,
        });
        Ok(program)
    }

    /// The cache key of `source` built with `options` on this backend's device and driver.
    fn program_key(&self, source: &str, options: &str) -> CacheKey {
        let mut parts: Vec<&[u8]> = vec![source.as_bytes(), options.as_bytes()];
        parts.extend(self.identity.iter().map(|s| s.as_bytes()));
        CacheKey::new(&parts)
    }

    fn record(&self, build: ProgramBuild) {
        log::debug!(
            "render-ocl: program `{}` built ({}) in {:.1} ms (+{:.1} ms cache, {} binary bytes)",
            build.label,
            build.origin.label(),
            build.build_ms,
            build.cache_ms,
            build.binary_bytes
        );
        self.builds
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .programs
            .push(build);
    }

    /// A program created from a cached `binary` and built; `Err` with the driver's words.
    fn build_from_binary(&self, binary: &[u8], opts: &CString) -> Result<Program, String> {
        let devices = [self.device];
        let program = core::create_program_with_binary(self.context.as_core(), &devices, &[binary])
            .map_err(|e| format!("clCreateProgramWithBinary: {e}"))?;
        match core::build_program(&program, Some(&devices[..]), opts, None, None) {
            Ok(()) => Ok(Program::from(program)),
            Err(e) => {
                let log = match core::get_program_build_info(
                    &program,
                    self.device,
                    ProgramBuildInfo::BuildLog,
                ) {
                    Ok(ProgramBuildInfoResult::BuildLog(l)) => l,
                    _ => String::new(),
                };
                Err(format!("clBuildProgram: {e} {}", log.trim()))
            }
        }
    }

    /// `source` built from source (the compiler's log kept on failure, its notes logged).
    fn build_from_source(
        &self,
        label: &str,
        source: &str,
        options: &str,
        opts: &CString,
    ) -> Result<Program, BackendError> {
        let src = CString::new(source).map_err(|e| BackendError::Build {
            kernel: label.into(),
            log: e.to_string(),
        })?;
        let program = core::create_program_with_source(self.context.as_core(), &[src])
            .map_err(|e| dev_err("clCreateProgramWithSource", e))?;
        let devices = [self.device];
        let built = core::build_program(&program, Some(&devices[..]), opts, None, None);
        let log =
            match core::get_program_build_info(&program, self.device, ProgramBuildInfo::BuildLog) {
                Ok(ProgramBuildInfoResult::BuildLog(l)) => l,
                Ok(other) => other.to_string(),
                Err(e) => format!("<no build log: {e}>"),
            };
        let log = map_build_log(source, &log);
        match built {
            Ok(()) => {
                // NVIDIA notes on every build that a kernel's `noinline` is overridden: not news.
                let notes: Vec<&str> = log
                    .lines()
                    .filter(|l| {
                        !l.trim().is_empty() && !l.contains("overriding noinline attribute")
                    })
                    .collect();
                if !notes.is_empty() {
                    log::info!(
                        "render-ocl: build log of `{label}` (built fine):\n{}",
                        notes.join("\n")
                    );
                }
                Ok(Program::from(program))
            }
            Err(e) => Err(BackendError::Build {
                kernel: label.into(),
                log: if log.trim().is_empty() {
                    e.to_string()
                } else {
                    format!("options: {options}\n{log}")
                },
            }),
        }
    }

    /// The programs this backend has built so far: how (source, cache hit or miss), and how long
    /// each took. The benchmarks print it with their phases.
    pub fn build_stats(&self) -> BuildStats {
        self.builds
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Uses `dir` as the program cache from the next build on, or no cache with `None`. The
    /// default is [`crate::program_cache::default_dir`] (environment); tests set a directory of
    /// their own instead of changing the environment.
    pub fn set_program_cache(&mut self, dir: Option<PathBuf>) {
        self.program_cache = ProgramCache::new(dir);
    }

    /// The program cache's directory, `None` if the cache is off.
    pub fn program_cache_dir(&self) -> Option<&Path> {
        self.program_cache.dir()
    }

    /// Builds (once) and caches the render kernel of `config` (`PixelOut` frames).
    pub fn prepare(&mut self, config: KernelConfig) -> Result<(), BackendError> {
        self.prepare_variant(config, false)
    }

    /// The full build options of a variant for `PixelOut` frames or, with `display`, for display
    /// frames (`-D DISPLAY=1`).
    /// A world in one page reads it without the page switch, a dense world without the brick
    /// table (`WorldVariant`), as the WGSL twin.
    pub fn variant_build_options(
        &self,
        config: &KernelConfig,
        display: bool,
        world: WorldVariant,
    ) -> String {
        self.variant_build_options_capped(config, display, world, Some(NV_MAX_REGISTERS))
    }

    /// [`Self::variant_build_options`] with NVIDIA's register cap `max_registers` (`None`: none).
    pub fn variant_build_options_capped(
        &self,
        config: &KernelConfig,
        display: bool,
        world: WorldVariant,
        max_registers: Option<u32>,
    ) -> String {
        let mut o = self.build_options_capped(config, max_registers);
        if display {
            o += " -D DISPLAY=1";
        }
        for d in world.defines() {
            o += &format!(" -D {d}=1");
        }
        o
    }

    /// `Err` for a sparsely stored world (`terrain_core::backend::refuse_sparse`).
    fn refuse_sparse(&self) -> Result<(), BackendError> {
        terrain_core::backend::refuse_sparse(
            terrain_core::resident::DeviceWorld::name(self),
            self.world_variant(),
        )
    }

    /// The uploaded world's kernel variant (pages, sparse storage).
    pub fn world_variant(&self) -> WorldVariant {
        self.world
            .as_ref()
            .map(|w| WorldVariant::of(&w.packed))
            .unwrap_or_default()
    }

    /// [`OclBackend::prepare`] for display frames (`display`) or `PixelOut` frames.
    pub fn prepare_variant(
        &mut self,
        config: KernelConfig,
        display: bool,
    ) -> Result<(), BackendError> {
        let world = self.world_variant();
        if self.kernels.contains_key(&(config, display, world)) {
            return Ok(());
        }
        let label = format!(
            "{RENDER_KERNEL}[{}{}{}]",
            config.label(),
            if display { ", display" } else { "" },
            world.label()
        );
        let options = self.variant_build_options(&config, display, world);
        let kernel = self.build_kernel(
            &label,
            &SOURCES,
            &render_source(),
            &options,
            RENDER_KERNEL,
            5 + MAX_SAMPLE_PAGES,
            0,
        )?;
        self.kernels.insert((config, display, world), kernel);
        Ok(())
    }

    /// Checks the defines of `files`, builds `source` (their concatenation) with `options` and
    /// makes kernel `name` of it, with `buffers` buffer arguments and then `scalars` u32 arguments,
    /// all set per dispatch. `label` names the program in errors.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn build_kernel(
        &self,
        label: &str,
        files: &[crate::SourceFile],
        source: &str,
        options: &str,
        name: &str,
        buffers: usize,
        scalars: usize,
    ) -> Result<Kernel, BackendError> {
        check_defines(files).map_err(|errs| BackendError::Build {
            kernel: label.to_string(),
            log: errs
                .iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("\n"),
        })?;
        let program = self.build_program(label, source, options)?;
        let mut b = Kernel::builder();
        b.program(&program).name(name).queue(self.queue.clone());
        for _ in 0..buffers {
            b.arg(None::<&Buffer<u32>>);
        }
        for _ in 0..scalars {
            b.arg(0u32);
        }
        b.build()
            .map_err(|e| dev_err(&format!("creating kernel `{label}`"), e))
    }

    /// The cached kernel of a prepared variant.
    pub(crate) fn kernel(&self, config: KernelConfig, display: bool) -> Option<&Kernel> {
        self.kernels.get(&(config, display, self.world_variant()))
    }

    /// The compute program's kernels, built on first use.
    pub(crate) fn ensure_compute(&mut self) -> Result<(), BackendError> {
        if self.compute.is_none() {
            self.compute = Some(OclCompute::new(self).map_err(|e| match e {
                crate::ComputeError::Backend(e) => e,
                other => dev_err("building the compute program", other),
            })?);
        }
        Ok(())
    }

    /// A world buffer of `len` words (at least one) that kernels read and write; uninitialised.
    pub(crate) fn buffer(&self, len: usize, what: &str) -> Result<Buffer<u32>, BackendError> {
        Buffer::<u32>::builder()
            .queue(self.queue.clone())
            .flags(MemFlags::new().read_write())
            .len(len.max(1))
            .build()
            .map_err(|e| dev_err(&format!("allocating {what} ({} words)", len.max(1)), e))
    }

    /// Blocking write of `data` at word `offset`.
    pub(crate) fn write(
        buf: &Buffer<u32>,
        offset: usize,
        data: &[u32],
        what: &str,
    ) -> Result<(), BackendError> {
        if data.is_empty() {
            return Ok(());
        }
        buf.write(data)
            .offset(offset)
            .enq()
            .map_err(|e| dev_err(&format!("writing {what}"), e))
    }

    /// Fills `len` words from word `offset` with `value` on the device (nothing crosses the bus).
    pub(crate) fn fill(
        buf: &Buffer<u32>,
        offset: usize,
        len: usize,
        value: u32,
        what: &str,
    ) -> Result<(), BackendError> {
        if len == 0 {
            return Ok(());
        }
        buf.cmd()
            .fill(value, Some(len))
            .offset(offset)
            .enq()
            .map_err(|e| dev_err(&format!("filling {what}"), e))
    }

    pub(crate) fn buffer_with(
        &self,
        data: &[u32],
        what: &str,
    ) -> Result<Buffer<u32>, BackendError> {
        let b = self.buffer(data.len(), what)?;
        Self::write(&b, 0, data, what)?;
        Ok(b)
    }

    pub(crate) fn check_frame(&self, frame: &FrameUniform) -> Result<&DeviceWorld, BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let p = &w.packed;
        let grid = [
            p.grid_origin.x,
            p.grid_origin.z,
            p.grid_dims[0] as i32,
            p.grid_dims[1] as i32,
        ];
        // The kernel indexes the grid with the frame's dimensions and decodes with its chunk size and
        // precision: a frame for another world would read out of bounds on the device.
        let (chunk_size, precision) = (w.desc.chunk_size, w.desc.precision.code());
        if frame.grid != grid || frame.chunk_size != chunk_size || frame.precision != precision {
            return Err(dev_err(
                "frame does not match the uploaded world",
                format!(
                    "frame grid {:?}, chunk size {}, precision {}; world grid {grid:?}, chunk size {}, precision {}",
                    frame.grid, frame.chunk_size, frame.precision, chunk_size, precision
                ),
            ));
        }
        if frame.width == 0 || frame.height == 0 {
            return Err(dev_err("frame", "width and height must be positive"));
        }
        Ok(w)
    }
}

impl OclBackend {
    /// Enqueues the prepared render kernel of `(config, display)` for a `width × height` frame whose
    /// uniform is in `frame_buf`, writing `out` (`PixelOut`s, or display words). Returns the kernel's
    /// event (profiled).
    pub(crate) fn enqueue_render(
        &self,
        config: KernelConfig,
        display: bool,
        frame_buf: &Buffer<u32>,
        out: &Buffer<u32>,
        width: u32,
        height: u32,
    ) -> Result<Event, BackendError> {
        let (Some(world), Some(k)) = (self.world.as_ref(), self.kernel(config, display)) else {
            return Err(BackendError::NoWorld);
        };
        let set = |i: u32, b: &Buffer<u32>| {
            k.set_arg(i, b)
                .map_err(|e| dev_err(&format!("kernel argument {i}"), e))
        };
        set(0, frame_buf)?;
        set(1, &world.records)?;
        set(2, &world.grid)?;
        set(3, &world.occupancy)?;
        for p in 0..MAX_SAMPLE_PAGES {
            set(4 + p as u32, world.samples.page(p))?;
        }
        set(4 + MAX_SAMPLE_PAGES as u32, out)?;
        let (w, h) = (width as usize, height as usize);
        let (gx, gy) = render_group();
        let gws = [w.div_ceil(gx) * gx, h.div_ceil(gy) * gy];
        let mut event = Event::empty();
        let cmd = k.cmd().global_work_size(gws).enew(&mut event);
        // 8×8 groups where the kernel allows them (it always does on PoCL and NVIDIA); otherwise
        // let the driver choose (the padded global size stays a multiple of 8).
        let cmd = if kernel_group_size(k, self.device) >= gx * gy {
            cmd.local_work_size([gx, gy])
        } else {
            cmd
        };
        // SAFETY: every argument is set above to a live buffer of the size the kernel indexes: the
        // caller checked the frame against the uploaded world (`check_frame`) and sized `out` for
        // `width × height` pixels of its output kind.
        unsafe { cmd.enq() }.map_err(|e| dev_err("enqueueing the render kernel", e))?;
        Ok(event)
    }

    /// Writes the frame uniform (blocking).
    pub(crate) fn write_frame(buf: &Buffer<u32>, frame: &FrameUniform) -> Result<(), BackendError> {
        Self::write(
            buf,
            0,
            bytemuck::cast_slice(std::slice::from_ref(frame)),
            "the frame uniform",
        )
    }
}

impl Backend for OclBackend {
    fn upload_stats(&self) -> UploadStats {
        self.stats
    }

    fn info(&self) -> BackendInfo {
        self.info.clone()
    }

    fn upload_world(&mut self, world: &World) -> Result<(), BackendError> {
        self.last_pack = None;
        let coords: Vec<ChunkCoord> = world.chunks().map(|c| c.coord).collect();
        let packed = resident_layout(&world.desc, &coords, self.max_page_words)?;
        let records: Vec<_> = packed
            .records
            .iter()
            .zip(world.chunks())
            .map(|(r, c)| record_for(c, r, world.desc.iso))
            .collect();
        let mut words = self.allocate_world(world.desc, packed, &records)?;
        for (i, c) in world.chunks().enumerate() {
            words += self.write_slot(i, c)?;
        }
        self.stats.full_uploads += 1;
        self.stats.last_bytes = words as u64 * 4;
        Ok(())
    }

    fn upload_world_as(&mut self, world: &World, storage: Storage) -> Result<(), BackendError> {
        if storage == Storage::Dense {
            return self.upload_world(world);
        }
        let up = terrain_core::backend::WorldUpload::new(world, storage, self.max_page_words)?;
        self.last_pack = Some(up.pack);
        let host_words = up.words();
        let words = self.allocate_world(world.desc, up.packed, &up.records)? + host_words;
        let w = self.world.as_ref().expect("allocated");
        Self::write(&w.occupancy, 0, &up.occupancy, "occupancy")?;
        for (p, page) in up.pages.iter().enumerate() {
            Self::write(w.samples.page(p), 0, page, "sparse sample page")?;
        }
        self.stats.full_uploads += 1;
        self.stats.last_bytes = words as u64 * 4;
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
        let Some(old) = self.world.as_ref() else {
            return self.upload_world(world);
        };
        // The resident layout is a function of (desc, coordinates, page size): the same chunk set
        // means the same slots, whatever the chunks' kinds.
        let same = old.desc == world.desc
            && old.packed.coords.len() == world.chunk_count()
            && old
                .packed
                .coords
                .iter()
                .zip(world.chunks())
                .all(|(a, c)| *a == c.coord);
        if !same {
            return self.upload_world(world);
        }
        let chunks: Vec<&Chunk> = touched.iter().filter_map(|c| world.chunk(*c)).collect();
        self.write_resident(&chunks)?;
        self.stats.partial_uploads += 1;
        Ok(())
    }

    fn generate_world(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
        self.generate_resident(spec)
    }

    fn device_stream(&mut self) -> Option<&mut dyn terrain_core::stream::StreamDevice> {
        Some(self)
    }

    /// Sparse worlds are packed on the device (`crate::pack`).
    fn pack_device(&mut self) -> Option<&mut dyn terrain_core::sparse::PackDevice> {
        Some(self)
    }

    fn fetch_chunks(&mut self, coords: &[ChunkCoord]) -> Result<Vec<Chunk>, BackendError> {
        self.refuse_sparse()?;
        self.fetch_resident(coords)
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
        self.display_frame(frame, kernel)
    }

    fn pick(&mut self, x: u32, y: u32) -> Result<Pick, BackendError> {
        self.display_pick(x, y)
    }

    /// Call n hands over frame n − 1 (the first call its own frame).
    fn display_lag(&self) -> u64 {
        1
    }

    fn bytes_read_back(&self) -> u64 {
        self.read_back
    }

    fn device_world(&mut self) -> Option<&mut dyn terrain_core::resident::DeviceWorld> {
        Some(self)
    }

    /// The handed-over colours are on the host already: nothing is read from the device.
    fn read_display(&mut self) -> Result<(u32, u32, Vec<u32>), BackendError> {
        let (w, h, colors) = self.displayed_colors().ok_or(BackendError::NoWorld)?;
        Ok((w, h, colors.to_vec()))
    }

    fn gpu_memory_bytes(&self) -> Option<u64> {
        let words = |b: &Buffer<u32>| b.len() as u64 * 4;
        let mut total = words(&self.frame_buf) + self.out.as_ref().map_or(0, words);
        if let Some(w) = &self.world {
            total += words(&w.records) + words(&w.grid) + words(&w.occupancy);
            match &w.samples {
                SampleStorage::Buffers(pages) => total += pages.iter().map(words).sum::<u64>(),
            }
        }
        if let Some(d) = &self.display {
            total += d.device_bytes();
        }
        if let Some(p) = &self.pack {
            total += p.device_bytes();
        }
        Some(total)
    }

    fn render(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<RenderedFrame, BackendError> {
        check_variant(kernel, frame)?;
        self.check_frame(frame)?;
        self.prepare(kernel)?;
        let (w, h) = (frame.width as usize, frame.height as usize);
        let words = w * h * PIXEL_WORDS;
        if self.out.as_ref().is_none_or(|b| b.len() != words) {
            let out = Buffer::<u32>::builder()
                .queue(self.queue.clone())
                .flags(MemFlags::new().write_only())
                .len(words)
                .build()
                .map_err(|e| dev_err("allocating the output", e))?;
            self.out = Some(out);
        }
        let out = self.out.as_ref().expect("allocated above");
        Self::write_frame(&self.frame_buf, frame)?;
        // Poison: every byte 0xFF, so unwritten pixels are detectable.
        Self::fill(out, 0, words, 0xFFFF_FFFF, "the output (poison)")?;
        let event = self.enqueue_render(
            kernel,
            false,
            &self.frame_buf,
            out,
            frame.width,
            frame.height,
        )?;
        let mut raw = vec![0u32; words];
        out.read(&mut raw)
            .enq()
            .map_err(|e| dev_err("reading back the output", e))?;
        self.read_back += words as u64 * 4;
        let pixels: Vec<PixelOut> = bytemuck::cast_slice(&raw).to_vec();
        Ok(RenderedFrame {
            pixels,
            gpu_ms: event_ms(&event),
        })
    }
}
