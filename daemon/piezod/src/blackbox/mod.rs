//! The flight recorder above the RT thread: its writer thread
//! ([`Recorder`], [`spawn`]), the dump format ([`dump`], [`npy`],
//! [`header`]) and deterministic replay ([`replay`]). The RT thread's half
//! is `rt::blackbox`: one fixed-size record per cycle into a ring of its own.

pub mod design;
pub mod dump;
pub mod header;
pub mod npy;
mod recorder;
pub mod replay;
mod retention;

pub use retention::Retention;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use dump::Dump;
pub use recorder::{Context, Recorder, utc_stamp};

use crate::rt::RtShared;

/// How often the writer drains the RT ring (a quarter second of room).
const DRAIN_EVERY: Duration = Duration::from_millis(5);
/// A fault's dump waits this long, so it shows the safe hold that followed.
const AFTER_FAULT: Duration = Duration::from_millis(250);

/// What the writer is asked.
#[derive(Debug)]
pub enum Order {
    /// Write the window to `path`, giving `reason` in the header, after
    /// waiting `after` for the cycles that follow.
    Dump { path: PathBuf, reason: String, after: Duration },
    /// Drain what is left, write a last dump if asked, and end.
    Finish { dump: Option<(PathBuf, String)> },
}

impl Order {
    /// A fault's dump.
    pub fn fault(path: PathBuf, reason: &str) -> Self {
        Order::Dump { path, reason: reason.into(), after: AFTER_FAULT }
    }
}

/// Runs the writer on its own thread until [`Order::Finish`] (or every
/// sender is gone); the thread returns the dumps it wrote. Dumps are
/// written on a thread of their own, so the writer keeps draining;
/// `throttle` (tests only) slows its drain.
pub fn spawn<C: Send + 'static>(
    mut recorder: Recorder,
    shared: Arc<RtShared<C>>,
    orders: Receiver<Order>,
    throttle: Duration,
) -> std::io::Result<JoinHandle<Vec<PathBuf>>> {
    let retention = recorder.retention();
    std::thread::Builder::new().name("piezod-blackbox".into()).spawn(move || {
        let mut due: Vec<(Instant, PathBuf, String)> = Vec::new();
        let mut writers: Vec<JoinHandle<Option<PathBuf>>> = Vec::new();
        let mut written = Vec::new();
        let write = |path, dump| write_in_background(path, dump, retention.clone());
        loop {
            // A finished writer is joined at once: its stack (locked, with
            // the process's memory) goes with it, so saves keep no memory.
            let (done, running): (Vec<_>, Vec<_>) = writers.into_iter().partition(JoinHandle::is_finished);
            writers = running;
            written.extend(done.into_iter().filter_map(|w| w.join().ok().flatten()));
            let order = orders.recv_timeout(DRAIN_EVERY.max(throttle));
            recorder.drain(&shared);
            let now = Instant::now();
            let ready;
            (ready, due) = due.into_iter().partition(|(at, ..)| *at <= now);
            for (_, path, reason) in ready {
                writers.push(write(path, recorder.snapshot(&reason, shared.blackbox.incomplete_from())));
            }
            let last = match order {
                Ok(Order::Dump { path, reason, after }) => {
                    due.push((now + after, path, reason));
                    continue;
                }
                Err(RecvTimeoutError::Timeout) => continue,
                Ok(Order::Finish { dump }) => dump,
                Err(RecvTimeoutError::Disconnected) => None,
            };
            // The loop has ended: what it recorded last, and every dump still due.
            recorder.drain(&shared);
            for (path, reason) in due.drain(..).map(|(_, p, r)| (p, r)).chain(last) {
                writers.push(write(path, recorder.snapshot(&reason, shared.blackbox.incomplete_from())));
            }
            break;
        }
        written.extend(writers.into_iter().filter_map(|w| w.join().ok().flatten()));
        written
    })
}

/// Writes `dump` to `path` on a new thread and logs the outcome; the
/// thread gives the path back when the dump is written.
fn write_in_background(path: PathBuf, dump: Dump, retention: Retention) -> JoinHandle<Option<PathBuf>> {
    std::thread::spawn(move || {
        let started = Instant::now();
        match dump::write(&path, &dump) {
            Ok(()) => {
                for old in path.parent().map(|d| retention.apply(d)).unwrap_or_default() {
                    tracing::info!(path = %old.display(), "flight recorder dump removed (blackbox.max_dumps, max_bytes)");
                }
                tracing::info!(
                path = %path.display(),
                cycles = dump.header.cycles,
                changes = dump.header.changes,
                incomplete_from = dump.header.incomplete_from,
                    seconds = started.elapsed().as_secs_f64(),
                    "flight recorder dump written"
                );
                Some(path)
            }
            Err(e) => {
                tracing::error!(path = %path.display(), error = %e, "flight recorder dump failed");
                None
            }
        }
    })
}
