//! The backends every command can open ([`BackendKind`], [`open`]), and the header generator.

use std::path::Path;

use anyhow::{Context, Result};
use clap::ValueEnum;
use terrain_core::backend::{Backend, CpuBackend};

/// A rendering backend, as `--backend` and `--backends` name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, ValueEnum)]
pub enum BackendKind {
    /// WGSL compute through wgpu (Vulkan; lavapipe on a machine without a GPU).
    Wgpu,
    /// OpenCL C through `ocl` (any OpenCL 1.2 device; PoCL on a machine without a GPU).
    Ocl,
    /// The CPU reference in Rust (every core; slow, but always there).
    Cpu,
}

impl BackendKind {
    pub const ALL: [BackendKind; 3] = [BackendKind::Wgpu, BackendKind::Ocl, BackendKind::Cpu];

    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Wgpu => "wgpu",
            BackendKind::Ocl => "ocl",
            BackendKind::Cpu => "cpu",
        }
    }
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // `pad`, so that `{:5}` lines up the bench's and accuracy's log lines.
        f.pad(self.name())
    }
}

/// `--backend` where `auto` is allowed: `None` is auto (wgpu if a Vulkan device opens, else the
/// CPU), the other values are [`BackendKind`]'s.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BackendChoice(pub Option<BackendKind>);

impl ValueEnum for BackendChoice {
    fn value_variants<'a>() -> &'a [Self] {
        &[
            BackendChoice(None),
            BackendChoice(Some(BackendKind::Wgpu)),
            BackendChoice(Some(BackendKind::Ocl)),
            BackendChoice(Some(BackendKind::Cpu)),
        ]
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        match self.0 {
            None => Some(
                clap::builder::PossibleValue::new("auto")
                    .help("wgpu if a Vulkan device opens, else cpu (with a warning)"),
            ),
            Some(k) => k.to_possible_value(),
        }
    }
}

/// Opens backend `kind`, or for [`BackendChoice`] `auto` wgpu with the CPU as the fallback (not
/// when `--device` names a device: then that device is what was asked for).
pub fn open_choice(choice: BackendChoice, device: Option<&str>) -> Result<Box<dyn Backend>> {
    match choice.0 {
        Some(kind) => open(kind, device),
        None if device.is_some() => open(BackendKind::Wgpu, device),
        None => open(BackendKind::Wgpu, device).or_else(|e| {
            log::warn!("no wgpu device ({e:#}); using the CPU backend");
            open(BackendKind::Cpu, None)
        }),
    }
}

/// Environment variable: `0` keeps a wgpu process on an NVIDIA card from holding an OpenCL context.
pub const HOLD_CLOCKS_ENV: &str = "ISOTERRA_HOLD_CLOCKS";

/// Called once a wgpu device is open on `adapter`: on an NVIDIA card, holds an OpenCL context on
/// the same card for the rest of the process, because the driver runs a Vulkan-only process at
/// the card's idle clock (`render_ocl::clocks`; 345 MHz instead of 1980 on the H100). Nothing
/// happens elsewhere, with `ISOTERRA_HOLD_CLOCKS=0`, or where OpenCL has no such device. The cost:
/// a CUDA context (device memory, a card kept awake) for the process's life, and on the H100 other
/// processes' OpenCL kernels ran far slower while contexts like it were held (docs/BENCHMARKS.md,
/// 2026-12-25); adapters are matched by name (an NVIDIA adapter named without "NVIDIA" is left
/// alone) and the first OpenCL device of that name is taken.
///
/// The context is made on a thread of its own (a CUDA context takes a few hundred milliseconds to
/// make, which the launch to the first frame should not wait for); [`wait_for_clock_hold`] waits
/// for it where timings need the clocks from the start.
pub fn hold_clocks_for(adapter: &str) {
    static DONE: std::sync::Once = std::sync::Once::new();
    if !adapter.to_lowercase().contains("nvidia")
        || std::env::var(HOLD_CLOCKS_ENV).is_ok_and(|v| v == "0")
    {
        return;
    }
    DONE.call_once(|| {
        // The OpenCL device is named like the Vulkan adapter on NVIDIA ("NVIDIA H100 80GB HBM3").
        let name = adapter.trim_start_matches("NVIDIA").trim().to_string();
        let adapter = adapter.to_string();
        let spawned = std::thread::Builder::new()
            .name("hold-clocks".into())
            .spawn(move || {
                match render_ocl::hold_clocks(if name.is_empty() { "nvidia" } else { &name }) {
                    Some(h) => {
                        log::info!(
                            "holding an OpenCL context on {} so that the card runs at its clocks ({HOLD_CLOCKS_ENV}=0: off)",
                            h.device
                        );
                        // Held for the life of the process.
                        std::mem::forget(h);
                    }
                    None => log::debug!("no OpenCL device like {adapter} to hold the clocks with"),
                }
            });
        match spawned {
            Ok(handle) => *CLOCK_HOLD.lock().unwrap_or_else(|e| e.into_inner()) = Some(handle),
            Err(e) => log::debug!("no thread to hold the clocks with: {e}"),
        }
    });
}

/// The thread making the clock-holding context ([`hold_clocks_for`]), until someone waits for it.
static CLOCK_HOLD: std::sync::Mutex<Option<std::thread::JoinHandle<()>>> =
    std::sync::Mutex::new(None);

/// Waits until the context of [`hold_clocks_for`] is held (or failed); returns at once where none
/// is being made. The bench calls it before timing anything.
pub fn wait_for_clock_hold() {
    let handle = CLOCK_HOLD.lock().unwrap_or_else(|e| e.into_inner()).take();
    if let Some(h) = handle {
        let _ = h.join();
    }
}

/// What `--device` means, for every command's help.
pub const DEVICE_HELP: &str = "Device to use, a case-insensitive substring of its name: the wgpu \
    adapter name (e.g. `llvmpipe`, `NVIDIA`) or, for OpenCL, the device name or `PLATFORM/DEVICE` \
    (e.g. `Portable/cpu`, `NVIDIA/H100`; `clinfo -l` lists them). Default: the first GPU, else the \
    first device.";

/// Opens backend `kind`. `device` is a case-insensitive substring of the adapter (wgpu) or device
/// (OpenCL) name; for OpenCL it may be `PLATFORM/DEVICE` (see [`DEVICE_HELP`]).
pub fn open(kind: BackendKind, device: Option<&str>) -> Result<Box<dyn Backend>> {
    let be = open_for_launch(kind, device)?;
    wait_for_clock_hold();
    Ok(be)
}

/// [`open`] without waiting for the clock-holding context ([`hold_clocks_for`]): what the viewer's
/// launch does (`first-frame` times it).
pub fn open_for_launch(kind: BackendKind, device: Option<&str>) -> Result<Box<dyn Backend>> {
    log::debug!(
        "opening the {kind} backend (device filter: {})",
        device.unwrap_or("none")
    );
    match kind {
        BackendKind::Cpu => Ok(Box::new(CpuBackend::new())),
        BackendKind::Wgpu => {
            let opts = render_wgpu::WgpuOptions {
                adapter: device.map(str::to_string),
                verbose: log::log_enabled!(log::Level::Info),
                ..Default::default()
            };
            let be = render_wgpu::WgpuBackend::new(&opts).context("starting the wgpu backend")?;
            hold_clocks_for(&be.info().device);
            Ok(Box::new(be))
        }
        BackendKind::Ocl => {
            let opts = ocl_options(device);
            Ok(Box::new(
                render_ocl::OclBackend::new(&opts).context("starting the OpenCL backend")?,
            ))
        }
    }
}

/// Keeps a command that opens no window off the window system.
///
/// wgpu 30 enables every surface extension the Vulkan driver offers on every instance, even a
/// headless one (`InstanceDescriptor::new_without_display_handle`); Mesa's implicit
/// `VK_LAYER_MESA_device_select` layer then connects to Wayland and X11 while it lists the devices,
/// to find the one the desktop runs on, and libwayland prints `error: XDG_RUNTIME_DIR is invalid or
/// not set in the environment.` wherever there is no session (ssh, CI, containers). isoterra
/// picks its device itself (`--device`, else discrete > integrated > CPU), so for headless commands
/// the layer is switched off with its own variable, `NODEVICE_SELECT=1`, unless the user set it
/// or asked the layer for a device (`MESA_VK_DEVICE_SELECT`). The viewer does not call this: its
/// instance presents to a window.
///
/// Call it first in `main`, before any thread exists (it sets a variable of this process).
/// Returns whether it set the variable.
pub fn headless_vulkan() -> bool {
    let asked = |v: &str| std::env::var_os(v).is_some();
    if asked("NODEVICE_SELECT") || asked("MESA_VK_DEVICE_SELECT") {
        return false;
    }
    // Sound: no other thread runs yet, so nothing reads the environment concurrently.
    std::env::set_var("NODEVICE_SELECT", "1");
    true
}

/// Regenerates `shaders/wgsl/shared.wgsl` and `shaders/cl/shared.h` below `root`.
pub fn gen_headers(root: &Path) -> Result<()> {
    let w = render_wgpu::write_generated_header(root).context("writing the WGSL header")?;
    let c = render_ocl::write_generated_header(root).context("writing the OpenCL header")?;
    log::info!(
        "wrote {} and {} (rebuild to embed them)",
        w.display(),
        c.display()
    );
    Ok(())
}

/// The OpenCL options of `--device` (`PLATFORM/DEVICE` or `DEVICE`, substrings).
pub fn ocl_options(device: Option<&str>) -> render_ocl::OclOptions {
    let (platform, device) = match device {
        Some(d) => match d.split_once('/') {
            Some((p, d)) => (Some(p.to_string()), Some(d.to_string())),
            None => (None, Some(d.to_string())),
        },
        None => (None, None),
    };
    render_ocl::OclOptions { platform, device }
}
