//! Display frames on OpenCL (`Backend::render_display`, `Backend::pick`): `DISPLAY` kernels, two
//! output buffers, and colour read-backs that overlap the next frame's kernel.
//!
//! Design:
//! - A display kernel (`render.cl` built with `-D DISPLAY=1`) writes `DISPLAY_WORDS_PER_PIXEL`
//!   words a pixel into a slot's output buffer: the RGBA8 colours, then the hit distances. Only the
//!   colours come back (4 bytes a pixel); the distances stay on the device for `pick`.
//! - Two slots, each with its output buffer, its frame uniform buffer and its host colour buffer.
//!   Call n writes frame n's uniform (non-blocking), enqueues its kernel on the backend's compute
//!   queue and a non-blocking read of its colours on the transfer queue (waiting on the kernel's
//!   event), flushes both, and then hands over frame n − 1: it waits only for that frame's read,
//!   which ran while frame n's kernel did. The very first call waits for its own frame, so there is
//!   always something to show; the second hands over that first frame again.
//! - `pick` reads 4 bytes (one distance) of the slot whose colours were handed over last, on a
//!   queue of its own, so it waits for neither the kernel nor the transfer in flight. A slot is
//!   rendered into again only after its frame has been handed over and replaced, so the distances
//!   `pick` reads always belong to the displayed frame.
//!
//! Contract: the colours of a handed-over frame, and the distances `pick` returns, are exactly what
//! `reference::render::display_words` makes of `render_reference` on a conforming device (the
//! `DISPLAY` kernel stores the same `render_pixel` result as the `PixelOut` kernel).
//! `DisplayFrame::frame_index` names the frame (1 for the first); `bytes_read_back` counts what was
//! read: `width * height * 4` a frame, 4 a pick.
//!
//! Safety of the non-blocking transfers: each slot owns the host memory its pending commands use
//! (`frame_words`, `colors`) and keeps their events; it touches that memory again, or frees it
//! ([`Drop`]), only after waiting for them.

use std::sync::Arc;

use ocl::{Buffer, Event};

use terrain_core::backend::{check_variant, BackendError, DisplayFrame, Pick};
use terrain_core::config::KernelConfig;
use terrain_core::layout::{FrameUniform, DISPLAY_WORDS_PER_PIXEL};

use crate::backend::{dev_err, OclBackend, FRAME_WORDS};
use crate::compute::event_ms;

/// One display frame's buffers and the commands in flight on them.
#[derive(Debug)]
struct DisplaySlot {
    /// Colours, then distances (`DISPLAY_WORDS_PER_PIXEL` words a pixel).
    out: Buffer<u32>,
    /// The frame's uniform, written without blocking from `frame_words`.
    frame_buf: Buffer<u32>,
    frame_words: Vec<u32>,
    /// Host destination of the colour read, handed over by reference count (a 4K frame is 33 MB:
    /// copying it for every handover cost milliseconds). Written only while this slot holds the
    /// sole reference (`Arc::get_mut`); if the caller still holds the last frame's, the next read
    /// goes to a fresh buffer.
    colors: Arc<[u32]>,
    write: Option<Event>,
    kernel: Option<Event>,
    read: Option<Event>,
    /// The frame this slot holds (0: none yet).
    index: u64,
}

impl DisplaySlot {
    /// Waits for every command of this slot that uses its host memory.
    fn wait(&mut self) -> Result<(), BackendError> {
        for e in [self.write.as_ref(), self.read.as_ref()]
            .into_iter()
            .flatten()
        {
            e.wait_for()
                .map_err(|e| dev_err("waiting for a display transfer", e))?;
        }
        Ok(())
    }
}

impl Drop for DisplaySlot {
    fn drop(&mut self) {
        // The device may still be writing `colors` or reading `frame_words`: they must outlive it.
        for e in [self.write.as_ref(), self.read.as_ref()]
            .into_iter()
            .flatten()
        {
            let _ = e.wait_for();
        }
    }
}

/// The display buffers of one frame size and the frames in flight.
#[derive(Debug)]
pub(crate) struct DisplayState {
    width: u32,
    height: u32,
    slots: [DisplaySlot; 2],
    /// The slot with a frame whose colours are in flight and not yet handed over.
    pending: Option<usize>,
    /// The slot whose colours were handed over last (`pick` reads its distances).
    shown: Option<usize>,
    /// Display frames rendered since the backend was made (the last frame's index).
    frames: u64,
}

impl DisplayState {
    /// Device memory of the display buffers.
    pub(crate) fn device_bytes(&self) -> u64 {
        self.slots
            .iter()
            .map(|s| (s.out.len() + s.frame_buf.len()) as u64 * 4)
            .sum()
    }
}

impl OclBackend {
    fn display_slot(&self, width: u32, height: u32) -> Result<DisplaySlot, BackendError> {
        let pixels = width as usize * height as usize;
        let out = self.buffer(
            pixels * DISPLAY_WORDS_PER_PIXEL as usize,
            "the display output",
        )?;
        let frame_buf = self.buffer(FRAME_WORDS, "a display frame uniform")?;
        Ok(DisplaySlot {
            out,
            frame_buf,
            frame_words: vec![0; FRAME_WORDS],
            colors: vec![0; pixels].into(),
            write: None,
            kernel: None,
            read: None,
            index: 0,
        })
    }

    /// Display buffers for `width × height` frames; a new size starts afresh (the old buffers wait
    /// for their transfers as they drop).
    fn ensure_display(&mut self, width: u32, height: u32) -> Result<(), BackendError> {
        if self
            .display
            .as_ref()
            .is_some_and(|d| (d.width, d.height) == (width, height))
        {
            return Ok(());
        }
        let frames = self.display.take().map_or(0, |d| d.frames);
        let slots = [
            self.display_slot(width, height)?,
            self.display_slot(width, height)?,
        ];
        self.display = Some(DisplayState {
            width,
            height,
            slots,
            pending: None,
            shown: None,
            frames,
        });
        Ok(())
    }

    /// `Backend::render_display`: see the module docs.
    pub(crate) fn display_frame(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<DisplayFrame, BackendError> {
        check_variant(kernel, frame)?;
        self.check_frame(frame)?;
        self.prepare_variant(kernel, true)?;
        self.ensure_display(frame.width, frame.height)?;
        let mut d = self.display.take().expect("ensured above");
        let r = self.display_step(&mut d, frame, kernel);
        self.display = Some(d);
        r
    }

    fn display_step(
        &mut self,
        d: &mut DisplayState,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<DisplayFrame, BackendError> {
        // Never the slot in flight; after the first frame, never the one on show either (its
        // colours may be handed over again and its distances picked).
        let s = match (d.pending, d.shown) {
            (Some(p), _) => 1 - p,
            (None, Some(q)) => 1 - q,
            (None, None) => 0,
        };
        // Slot `s` is about to be overwritten: until this call hands a frame over, nothing is on
        // show (so that an error below cannot leave `read_display` or `pick` on a slot in use).
        if d.shown == Some(s) {
            d.shown = None;
        }
        let pixels = frame.width as usize * frame.height as usize;
        {
            let slot = &mut d.slots[s];
            // Normally long done (the slot's frame was handed over); required before its memory
            // is reused.
            slot.wait()?;
            slot.write = None;
            slot.kernel = None;
            slot.read = None;
            slot.index = 0;
            slot.frame_words
                .copy_from_slice(bytemuck::cast_slice(std::slice::from_ref(frame)));
            let mut write = Event::empty();
            // SAFETY: non-blocking write from `slot.frame_words`, which the slot keeps unchanged
            // and alive until it has waited for `write` (`DisplaySlot::wait` / `Drop`).
            unsafe {
                slot.frame_buf
                    .write(&slot.frame_words[..])
                    .queue(&self.queue)
                    .block(false)
                    .enew(&mut write)
                    .enq()
            }
            .map_err(|e| dev_err("writing a display frame uniform", e))?;
            slot.write = Some(write);
            let k = self.enqueue_render(
                kernel,
                true,
                &slot.frame_buf,
                &slot.out,
                frame.width,
                frame.height,
            )?;
            let mut read = Event::empty();
            if Arc::get_mut(&mut slot.colors).is_none() {
                // The caller still holds the frame this slot handed over last.
                slot.colors = vec![0; pixels].into();
            }
            let colors = Arc::get_mut(&mut slot.colors).expect("the only reference");
            // SAFETY: non-blocking read into `slot.colors` (exactly `pixels` words, the colour part
            // of `slot.out`), which the slot keeps alive and to itself (no clone is handed over)
            // until it has waited for `read`. The read waits for the kernel that writes them.
            unsafe {
                slot.out
                    .read(&mut colors[..])
                    .queue(&self.transfer)
                    .ewait(&k)
                    .block(false)
                    .enew(&mut read)
                    .enq()
            }
            .map_err(|e| dev_err("reading back display colours", e))?;
            slot.kernel = Some(k);
            slot.read = Some(read);
            d.frames += 1;
            slot.index = d.frames;
        }
        // Submit both now: the caller does not wait for this frame.
        self.queue
            .flush()
            .map_err(|e| dev_err("flushing the compute queue", e))?;
        self.transfer
            .flush()
            .map_err(|e| dev_err("flushing the transfer queue", e))?;
        let bytes = pixels as u64 * 4;
        self.read_back += bytes;
        let show = match (d.pending, d.shown) {
            (Some(p), _) => {
                d.slots[p].wait()?;
                d.pending = Some(s);
                p
            }
            // The second frame: hand over the first one again, keep this one in flight.
            (None, Some(q)) => {
                d.pending = Some(s);
                q
            }
            // The first frame: wait for it.
            (None, None) => {
                d.slots[s].wait()?;
                d.pending = None;
                s
            }
        };
        d.shown = Some(show);
        let slot = &d.slots[show];
        Ok(DisplayFrame {
            colors: Some(slot.colors.clone()),
            gpu_ms: slot.kernel.as_ref().and_then(event_ms),
            bytes_read_back: bytes,
            frame_index: slot.index,
        })
    }

    /// `Backend::pick`: the distance at `(x, y)` of the frame whose colours were handed over last.
    pub(crate) fn display_pick(&mut self, x: u32, y: u32) -> Result<Pick, BackendError> {
        let d = self.display.as_ref().ok_or(BackendError::NoWorld)?;
        let q = d.shown.ok_or(BackendError::NoWorld)?;
        let offset = terrain_core::resident::display_dist_word(d.width, d.height, x, y)? as usize;
        let slot = &d.slots[q];
        let mut word = [0u32; 1];
        let mut cmd = slot
            .out
            .read(&mut word[..])
            .queue(&self.pick_queue)
            .offset(offset);
        // Already complete (its colours were handed over); the wait orders it across queues anyway.
        if let Some(k) = slot.kernel.as_ref() {
            cmd = cmd.ewait(k);
        }
        cmd.enq()
            .map_err(|e| dev_err("reading back a picked distance", e))?;
        self.read_back += 4;
        Ok(Pick::from_dist_bits(word[0]))
    }

    /// The colours of the display frame handed over last, with its size, without reading anything
    /// from the device (they are already on the host).
    pub fn displayed_colors(&self) -> Option<(u32, u32, &[u32])> {
        let d = self.display.as_ref()?;
        let q = d.shown?;
        Some((d.width, d.height, &d.slots[q].colors[..]))
    }

    /// The display words of one frame read back whole (colours, then distances), rendered
    /// synchronously into a buffer of its own poisoned with 0xFF bytes first: for tests and tools
    /// that check the display kernel against `reference::render::display_words`. The
    /// double-buffered display state is left alone.
    pub fn render_display_words(
        &mut self,
        frame: &FrameUniform,
        kernel: KernelConfig,
    ) -> Result<Vec<u32>, BackendError> {
        check_variant(kernel, frame)?;
        self.check_frame(frame)?;
        self.prepare_variant(kernel, true)?;
        let words = frame.width as usize * frame.height as usize * DISPLAY_WORDS_PER_PIXEL as usize;
        let out = self.buffer(words, "display words")?;
        Self::fill(&out, 0, words, 0xFFFF_FFFF, "display words (poison)")?;
        let frame_buf = self.buffer_with(
            bytemuck::cast_slice(std::slice::from_ref(frame)),
            "a display frame uniform",
        )?;
        let _kernel =
            self.enqueue_render(kernel, true, &frame_buf, &out, frame.width, frame.height)?;
        let mut raw = vec![0u32; words];
        out.read(&mut raw)
            .enq()
            .map_err(|e| dev_err("reading back display words", e))?;
        self.read_back += words as u64 * 4;
        Ok(raw)
    }
}
