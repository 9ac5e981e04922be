//! [`OclBackend`]: device selection, program building and caching, world upload, dispatch, readback.
//!
//! Design choices:
//! - Device by name substrings ([`OclOptions`]); with no device filter a GPU is preferred over other
//!   device types. The choice (platform, device, driver, OpenCL C version, build options) is printed
//!   on stderr, because which OpenCL driver ran a number is part of the number.
//! - Programs are built with `ocl::core` directly so that a failed build keeps the compiler's log
//!   verbatim in [`BackendError::Build`].
//! - The world is packed with `PagePolicy::Pooled` into at most `MAX_SAMPLE_PAGES` page buffers;
//!   unused pages are bound to a one-word dummy buffer (some drivers reject null buffer arguments).
//! - `render` poisons the output with 0xFF bytes before the kernel runs, so a pixel the kernel never
//!   wrote is caught by `compare` instead of passing as a stale result.

use std::collections::HashMap;
use std::ffi::CString;

use ocl::core::{
    self, DeviceFpConfig, DeviceInfo, DeviceInfoResult, DeviceType, KernelWorkGroupInfo,
    KernelWorkGroupInfoResult, ProfilingInfo, ProgramBuildInfo, ProgramBuildInfoResult,
};
use ocl::flags::{CommandQueueProperties, MemFlags};
use ocl::{Buffer, Context, Device, Event, Kernel, Platform, Program, Queue};

use terrain_core::backend::{Backend, BackendError, BackendInfo, RenderedFrame};
use terrain_core::config::KernelConfig;
use terrain_core::layout::{FrameUniform, PixelOut};
use terrain_core::packed::{PackedWorld, PagePolicy, MAX_SAMPLE_PAGES};
use terrain_core::world::{ChunkCoord, ChunkData, World};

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

/// Largest sample page, in bytes, whatever the device allows (keeps uploads and page sizes sane).
const MAX_PAGE_BYTES: u64 = 1 << 30;
/// Work-group edge: the NDRange is padded to multiples of this.
const GROUP: usize = 8;
/// Words of one `FrameUniform` and of one `PixelOut`.
const FRAME_WORDS: usize = std::mem::size_of::<FrameUniform>() / 4;
const PIXEL_WORDS: usize = std::mem::size_of::<PixelOut>() / 4;

fn dev_err(context: &str, e: impl std::fmt::Display) -> BackendError {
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

fn platforms() -> Vec<Platform> {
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

fn device_is_gpu(d: &Device) -> bool {
    matches!(d.info(DeviceInfo::Type), Ok(DeviceInfoResult::Type(t)) if t.contains(DeviceType::GPU))
}

/// Every OpenCL device on every platform (empty if there is no ICD or platform).
pub fn list_devices() -> Vec<DeviceListing> {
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
enum SampleStorage {
    /// Exactly `MAX_SAMPLE_PAGES` buffers; pages the layout does not use are one-word dummies.
    Buffers(Vec<Buffer<u32>>),
}

/// The world as the kernel binds it.
#[derive(Debug)]
struct DeviceWorld {
    packed: PackedWorld,
    chunk_size: u32,
    precision: u32,
    records: Buffer<u32>,
    grid: Buffer<u32>,
    occupancy: Buffer<u32>,
    samples: SampleStorage,
}

/// Counters for tests and logs: how edits reached the device.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UploadStats {
    pub full_uploads: u32,
    pub partial_updates: u32,
    /// Words written by the last upload or update (samples, occupancy, records and grid).
    pub last_words: usize,
}

/// The OpenCL renderer. See the module docs.
#[derive(Debug)]
pub struct OclBackend {
    device: Device,
    context: Context,
    queue: Queue,
    info: BackendInfo,
    max_page_words: usize,
    correctly_rounded_divide_sqrt: bool,
    kernels: HashMap<KernelConfig, Kernel>,
    world: Option<DeviceWorld>,
    frame_buf: Buffer<u32>,
    out: Option<Buffer<u32>>,
    stats: UploadStats,
}

impl OclBackend {
    /// Selects a platform and device by `opts`, creates a context and a profiling queue, and prints
    /// the choice on stderr.
    pub fn new(opts: &OclOptions) -> Result<OclBackend, BackendError> {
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
        let max_page_words = (max_alloc.min(MAX_PAGE_BYTES) / 4) as usize;
        let backend = OclBackend {
            device,
            context,
            queue,
            info: BackendInfo {
                backend: "ocl",
                device: dname.clone(),
                driver: format!("{pname} ({pver}); driver {driver}; {clc}"),
            },
            max_page_words,
            correctly_rounded_divide_sqrt,
            kernels: HashMap::new(),
            world: None,
            frame_buf,
            out: None,
            stats: UploadStats::default(),
        };
        eprintln!(
            "render-ocl: platform `{pname}` ({pver}), device `{dname}`, driver {driver}, {clc}; \
             sample pages of up to {} MiB; build options `{}`",
            (max_page_words * 4) >> 20,
            backend.base_build_options()
        );
        Ok(backend)
    }

    /// Options every variant gets: OpenCL C 1.2, and correctly rounded `/` and `sqrt` where the
    /// device supports it (the Rust reference rounds both correctly). Never fast-math options.
    pub fn base_build_options(&self) -> String {
        let mut s = String::from("-cl-std=CL1.2");
        if self.correctly_rounded_divide_sqrt {
            s += " -cl-fp32-correctly-rounded-divide-sqrt";
        }
        s
    }

    /// The full build options of a variant.
    pub fn build_options(&self, config: &KernelConfig) -> String {
        format!("{} {}", self.base_build_options(), define_options(config))
    }

    /// Whether the device rounds single-precision `/` and `sqrt` correctly (when asked to).
    pub fn correctly_rounded_divide_sqrt(&self) -> bool {
        self.correctly_rounded_divide_sqrt
    }

    /// Words of the largest sample page this backend packs (`min(max alloc, 1 GiB) / 4`).
    pub fn max_page_words(&self) -> usize {
        self.max_page_words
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

    pub fn upload_stats(&self) -> UploadStats {
        self.stats
    }

    /// Builds `source` with `options` for this backend's device. A failed build returns
    /// [`BackendError::Build`] with the compiler's whole log (locations mapped back to the original
    /// files where the driver ignores `#line`, see `source::map_build_log`); a successful build with
    /// warnings prints them on stderr.
    pub fn build_program(
        &self,
        label: &str,
        source: &str,
        options: &str,
    ) -> Result<Program, BackendError> {
        let src = CString::new(source).map_err(|e| BackendError::Build {
            kernel: label.into(),
            log: e.to_string(),
        })?;
        let opts = CString::new(options).map_err(|e| BackendError::Build {
            kernel: label.into(),
            log: e.to_string(),
        })?;
        let program = core::create_program_with_source(self.context.as_core(), &[src])
            .map_err(|e| dev_err("clCreateProgramWithSource", e))?;
        let devices = [self.device];
        let built = core::build_program(&program, Some(&devices[..]), &opts, None, None);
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
                    eprintln!(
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

    /// Builds (once) and caches the render kernel of `config`.
    pub fn prepare(&mut self, config: KernelConfig) -> Result<(), BackendError> {
        if self.kernels.contains_key(&config) {
            return Ok(());
        }
        let label = format!("{RENDER_KERNEL}[{}]", config.label());
        check_defines(&SOURCES).map_err(|errs| BackendError::Build {
            kernel: label.clone(),
            log: errs
                .iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("\n"),
        })?;
        let program = self.build_program(&label, &render_source(), &self.build_options(&config))?;
        let mut b = Kernel::builder();
        b.program(&program)
            .name(RENDER_KERNEL)
            .queue(self.queue.clone());
        for _ in 0..(5 + MAX_SAMPLE_PAGES) {
            b.arg(None::<&Buffer<u32>>);
        }
        let kernel = b
            .build()
            .map_err(|e| dev_err(&format!("creating kernel `{label}`"), e))?;
        self.kernels.insert(config, kernel);
        Ok(())
    }

    fn buffer(&self, len: usize, what: &str) -> Result<Buffer<u32>, BackendError> {
        Buffer::<u32>::builder()
            .queue(self.queue.clone())
            .flags(MemFlags::new().read_only())
            .len(len.max(1))
            .build()
            .map_err(|e| dev_err(&format!("allocating {what} ({} words)", len.max(1)), e))
    }

    fn write(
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

    fn buffer_with(&self, data: &[u32], what: &str) -> Result<Buffer<u32>, BackendError> {
        let b = self.buffer(data.len(), what)?;
        Self::write(&b, 0, data, what)?;
        Ok(b)
    }

    fn check_frame(&self, frame: &FrameUniform) -> Result<&DeviceWorld, BackendError> {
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
        if frame.grid != grid || frame.chunk_size != w.chunk_size || frame.precision != w.precision
        {
            return Err(dev_err(
                "frame does not match the uploaded world",
                format!(
                    "frame grid {:?}, chunk size {}, precision {}; world grid {grid:?}, chunk size {}, precision {}",
                    frame.grid, frame.chunk_size, frame.precision, w.chunk_size, w.precision
                ),
            ));
        }
        if frame.width == 0 || frame.height == 0 {
            return Err(dev_err("frame", "width and height must be positive"));
        }
        Ok(w)
    }
}

/// Whether two layouts place every chunk's data at the same offsets (tight boxes may differ).
fn same_placement(a: &PackedWorld, b: &PackedWorld) -> bool {
    a.grid_origin == b.grid_origin
        && a.grid_dims == b.grid_dims
        && a.grid == b.grid
        && a.coords == b.coords
        && a.occupancy_words == b.occupancy_words
        && a.page_words == b.page_words
        && a.records.iter().zip(&b.records).all(|(x, y)| {
            (
                x.origin_x,
                x.origin_z,
                x.occ_offset,
                x.sample_page,
                x.sample_offset,
                x.kind,
            ) == (
                y.origin_x,
                y.origin_z,
                y.occ_offset,
                y.sample_page,
                y.sample_offset,
                y.kind,
            )
        })
}

impl Backend for OclBackend {
    fn info(&self) -> BackendInfo {
        self.info.clone()
    }

    fn upload_world(&mut self, world: &World) -> Result<(), BackendError> {
        let packed = PackedWorld::layout(
            world,
            PagePolicy::Pooled {
                max_page_words: self.max_page_words,
            },
        )?;
        let mut words = 0;
        let records = self.buffer_with(bytemuck::cast_slice(&packed.records), "chunk records")?;
        let grid = self.buffer_with(&packed.grid, "chunk grid")?;
        let occ = packed.occupancy(world);
        let occupancy = self.buffer_with(&occ, "occupancy")?;
        words += packed.records.len() * 8 + packed.grid.len() + occ.len();
        let mut pages = Vec::with_capacity(MAX_SAMPLE_PAGES);
        for p in 0..MAX_SAMPLE_PAGES {
            let len = packed.page_words.get(p).copied().unwrap_or(0);
            pages.push(self.buffer(len, &format!("sample page {p}"))?);
        }
        // Chunk by chunk, straight from the world's words (no host-side copy of whole pages).
        for (i, s) in packed.placements(world) {
            let r = &packed.records[i];
            Self::write(
                &pages[r.sample_page as usize],
                r.sample_offset as usize,
                s,
                "samples",
            )?;
            words += s.len();
        }
        self.world = Some(DeviceWorld {
            chunk_size: world.chunk_size(),
            precision: world.desc.precision.code(),
            packed,
            records,
            grid,
            occupancy,
            samples: SampleStorage::Buffers(pages),
        });
        self.stats.full_uploads += 1;
        self.stats.last_words = words;
        Ok(())
    }

    fn update_chunks(&mut self, world: &World, touched: &[ChunkCoord]) -> Result<(), BackendError> {
        let Some(old) = self.world.as_ref() else {
            return self.upload_world(world);
        };
        let packed = PackedWorld::layout(
            world,
            PagePolicy::Pooled {
                max_page_words: self.max_page_words,
            },
        )?;
        if !same_placement(&old.packed, &packed)
            || old.chunk_size != world.chunk_size()
            || old.precision != world.desc.precision.code()
        {
            return self.upload_world(world);
        }
        let SampleStorage::Buffers(pages) = &old.samples;
        let mut words = 0;
        for &c in touched {
            let Some(i) = packed.record_of(c) else {
                continue;
            };
            let r = &packed.records[i];
            Self::write(
                &old.records,
                i * 8,
                bytemuck::cast_slice(std::slice::from_ref(r)),
                "chunk record",
            )?;
            words += 8;
            if let Some(ChunkData::Dense { samples, occupancy }) = world.chunk(c).map(|c| &c.data) {
                Self::write(
                    &pages[r.sample_page as usize],
                    r.sample_offset as usize,
                    samples,
                    "samples",
                )?;
                Self::write(
                    &old.occupancy,
                    r.occ_offset as usize,
                    &occupancy.words,
                    "occupancy",
                )?;
                words += samples.len() + occupancy.words.len();
            }
        }
        if let Some(w) = self.world.as_mut() {
            w.packed = packed;
        }
        self.stats.partial_updates += 1;
        self.stats.last_words = words;
        Ok(())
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
        Some(total)
    }

    fn render(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<RenderedFrame, BackendError> {
        if !kernel.accepts(frame) {
            return Err(BackendError::VariantMismatch(kernel.label()));
        }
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
        let (Some(world), Some(out), Some(k)) = (
            self.world.as_ref(),
            self.out.as_ref(),
            self.kernels.get(&kernel),
        ) else {
            return Err(BackendError::NoWorld);
        };
        Self::write(
            &self.frame_buf,
            0,
            bytemuck::cast_slice(std::slice::from_ref(frame)),
            "the frame uniform",
        )?;
        // Poison: every byte 0xFF, so unwritten pixels are detectable.
        out.cmd()
            .fill(0xFFFF_FFFFu32, None)
            .enq()
            .map_err(|e| dev_err("poisoning the output", e))?;

        let set = |i: u32, b: &Buffer<u32>| {
            k.set_arg(i, b)
                .map_err(|e| dev_err(&format!("kernel argument {i}"), e))
        };
        set(0, &self.frame_buf)?;
        set(1, &world.records)?;
        set(2, &world.grid)?;
        set(3, &world.occupancy)?;
        match &world.samples {
            SampleStorage::Buffers(pages) => {
                for (p, b) in pages.iter().enumerate() {
                    set(4 + p as u32, b)?;
                }
            }
        }
        set(4 + MAX_SAMPLE_PAGES as u32, out)?;

        let gws = [w.div_ceil(GROUP) * GROUP, h.div_ceil(GROUP) * GROUP];
        let wg = match core::get_kernel_work_group_info(
            k.as_core(),
            self.device,
            KernelWorkGroupInfo::WorkGroupSize,
        ) {
            Ok(KernelWorkGroupInfoResult::WorkGroupSize(s)) => s,
            _ => 0,
        };
        let mut event = Event::empty();
        let cmd = k.cmd().global_work_size(gws).enew(&mut event);
        // 8×8 groups where the kernel allows them (it always does on PoCL and NVIDIA); otherwise
        // let the driver choose (the padded global size stays a multiple of 8).
        let cmd = if wg >= GROUP * GROUP {
            cmd.local_work_size([GROUP, GROUP])
        } else {
            cmd
        };
        // SAFETY: every argument is set above to a live buffer of the size the kernel indexes
        // (frame validated against the uploaded world by `check_frame`).
        unsafe { cmd.enq() }.map_err(|e| dev_err("enqueueing the render kernel", e))?;

        let mut raw = vec![0u32; words];
        out.read(&mut raw)
            .enq()
            .map_err(|e| dev_err("reading back the output", e))?;
        let ns = |info| match event.profiling_info(info) {
            Ok(r) => r.time().ok(),
            Err(_) => None,
        };
        let gpu_ms = match (ns(ProfilingInfo::Start), ns(ProfilingInfo::End)) {
            (Some(s), Some(e)) if e >= s => Some((e - s) as f64 * 1e-6),
            _ => None,
        };
        let pixels: Vec<PixelOut> = bytemuck::cast_slice(&raw).to_vec();
        Ok(RenderedFrame { pixels, gpu_ms })
    }
}
