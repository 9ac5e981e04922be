//! An OpenCL context held open so that an NVIDIA card runs a Vulkan-only process at its clocks.
//!
//! Why: on the H100 (driver 580.178.04, no display) a process that uses the card only through
//! Vulkan runs it at 345 MHz, its idle clock, however long it keeps the card busy; a process that
//! also holds an OpenCL context (NVIDIA's OpenCL is a CUDA context) runs the same Vulkan kernels at
//! 1980 MHz, 5.7× faster (docs/BENCHMARKS.md, 2026-12-24 and -25). The viewer renders through wgpu
//! and opens OpenCL only when asked to, so it holds one of these while it runs on such a card.
//!
//! Contract: [`hold_clocks`] opens a context, a queue and a one-word buffer on the first OpenCL GPU
//! whose name contains the given name and returns them; dropping the [`ClockHold`] releases them.
//! No kernel is built or run. Where there is no such device it returns `None` and changes nothing.

use ocl::{Buffer, Context, Device, Platform, Queue};

/// The held context (see the module docs). Dropping it lets the card's clocks fall again.
#[derive(Debug)]
pub struct ClockHold {
    pub device: String,
    _buffer: Buffer<u32>,
    _queue: Queue,
    _context: Context,
}

/// Holds an OpenCL context on the GPU whose device name contains `name` (case-insensitive), or
/// returns `None` where no OpenCL GPU matches or it cannot be opened.
pub fn hold_clocks(name: &str) -> Option<ClockHold> {
    let want = name.to_lowercase();
    let _one = crate::backend::LISTING
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    for p in crate::backend::platforms() {
        for d in Device::list_all(p).unwrap_or_default() {
            let dname = d.name().unwrap_or_default();
            if !crate::backend::device_is_gpu(&d) || !dname.to_lowercase().contains(&want) {
                continue;
            }
            match open(p, d) {
                Ok((context, queue, buffer)) => {
                    return Some(ClockHold {
                        device: dname,
                        _buffer: buffer,
                        _queue: queue,
                        _context: context,
                    })
                }
                Err(e) => log::debug!("clock hold on {dname}: {e}"),
            }
        }
    }
    None
}

fn open(p: Platform, d: Device) -> ocl::Result<(Context, Queue, Buffer<u32>)> {
    let context = Context::builder().platform(p).devices(d).build()?;
    let queue = Queue::new(&context, d, None)?;
    let buffer = Buffer::<u32>::builder()
        .queue(queue.clone())
        .len(1)
        .build()?;
    Ok((context, queue, buffer))
}
