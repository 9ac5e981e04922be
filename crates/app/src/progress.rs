//! Progress of long commands on stderr: a bar on a terminal (`indicatif`), a plain line every few
//! seconds otherwise (logs, CI), nothing with `-q`.
//!
//! Design: the work reports into an [`AtomicUsize`] counter (the hook terrain-core's generators
//! take, e.g. `World::generate_with_progress`), and [`counted`] runs it on a scoped thread while
//! this thread draws; so a library never depends on how progress is shown. [`Progress`] is the
//! same display for loops that can call [`Progress::set`] themselves.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// How often a plain (non-terminal) progress line may be printed.
const PLAIN_EVERY: Duration = Duration::from_secs(2);

/// The bar on screen, if any: log lines are written above it ([`LogWriter`]) instead of through it.
static ACTIVE: Mutex<Option<ProgressBar>> = Mutex::new(None);

fn set_active(bar: Option<ProgressBar>) {
    *ACTIVE.lock().unwrap_or_else(|e| e.into_inner()) = bar;
}

/// Where the logger writes: stderr, with the progress bar on screen (if any) lifted out of the way.
#[derive(Debug)]
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let bar = ACTIVE.lock().unwrap_or_else(|e| e.into_inner()).clone();
        match bar {
            Some(b) => b.suspend(|| std::io::stderr().write_all(buf))?,
            None => std::io::stderr().write_all(buf)?,
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// One progress display: `label` with `done / total`.
#[derive(Debug)]
pub struct Progress {
    label: String,
    total: u64,
    bar: Option<ProgressBar>,
    plain: bool,
    last_line: Instant,
    last_tenth: u64,
    start: Instant,
}

impl Progress {
    /// A progress display for `total` units of `label` (e.g. "generating 144 chunks").
    pub fn new(label: impl Into<String>, total: u64) -> Progress {
        let label = label.into();
        let shown = log::log_enabled!(log::Level::Info);
        let tty = std::io::stderr().is_terminal();
        let bar = (shown && tty).then(|| {
            let b = ProgressBar::new(total);
            b.set_style(
                ProgressStyle::with_template("{msg} [{wide_bar}] {pos}/{len} (eta {eta})")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            b.set_message(label.clone());
            set_active(Some(b.clone()));
            b
        });
        let plain = shown && !tty;
        if plain {
            eprintln!("{label}: 0 / {total}");
        }
        Progress {
            label,
            total,
            bar,
            plain,
            last_line: Instant::now(),
            last_tenth: 0,
            start: Instant::now(),
        }
    }

    /// `done` of the total are finished.
    pub fn set(&mut self, done: u64) {
        if let Some(b) = &self.bar {
            b.set_position(done);
        } else if self.plain && done < self.total {
            // A line per tenth at most, and not more often than PLAIN_EVERY: a log stays short.
            let tenth = done * 10 / self.total.max(1);
            if tenth > self.last_tenth && self.last_line.elapsed() >= PLAIN_EVERY {
                self.last_tenth = tenth;
                self.last_line = Instant::now();
                eprintln!("{}: {done} / {}", self.label, self.total);
            }
        }
    }

    /// All done: the bar is cleared (the command's own summary line follows); a plain display
    /// prints its last line.
    pub fn finish(self) {
        if self.plain {
            eprintln!(
                "{}: {} / {} in {:.1} s",
                self.label,
                self.total,
                self.total,
                self.start.elapsed().as_secs_f64()
            );
        }
    }
}

impl Drop for Progress {
    /// Finished or not (an error on the way), the bar leaves the screen.
    fn drop(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
            set_active(None);
        }
    }
}

/// Runs `work` with a fresh counter of finished units, showing its progress towards `total`
/// while it runs (on a scoped thread; the result comes back here).
pub fn counted<T: Send>(
    label: impl Into<String>,
    total: usize,
    work: impl FnOnce(&AtomicUsize) -> T + Send,
) -> T {
    let counter = AtomicUsize::new(0);
    let mut p = Progress::new(label, total as u64);
    let out = std::thread::scope(|s| {
        let h = s.spawn(|| work(&counter));
        while !h.is_finished() {
            p.set(counter.load(Ordering::Relaxed) as u64);
            std::thread::sleep(Duration::from_millis(50));
        }
        h.join()
    });
    match out {
        Ok(v) => {
            p.finish();
            v
        }
        Err(panic) => std::panic::resume_unwind(panic),
    }
}

/// Runs `work`, whose progress cannot be counted (a device generating a world), with a spinner on
/// a terminal and a start line otherwise.
pub fn spinner<T>(label: impl Into<String>, work: impl FnOnce() -> T) -> T {
    let label = label.into();
    let shown = log::log_enabled!(log::Level::Info);
    let bar = (shown && std::io::stderr().is_terminal()).then(|| {
        let b = ProgressBar::new_spinner();
        b.set_message(label.clone());
        b.enable_steady_tick(Duration::from_millis(100));
        set_active(Some(b.clone()));
        b
    });
    if shown && bar.is_none() {
        eprintln!("{label} ...");
    }
    let out = work();
    if let Some(b) = bar {
        b.finish_and_clear();
        set_active(None);
    }
    out
}
