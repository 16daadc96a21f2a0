//! `piezoctl record --signals …`: the data recorder's tool side. It
//! subscribes to the daemon's `record` service (on its host, or through
//! its bridge: the file is written where the tool runs), starts a recording
//! (`record-start`: the signals, the divider, the trigger), keeps the
//! pre-trigger part in a ring and hands the rows in the window to a
//! writer thread through a bounded queue ([`window`], [`sink`]). Nothing
//! is lost silently: each gap in k is located with its cause and written
//! into the file; a full disk ends the file cleanly, marked partial
//! ([`reserve`]). The run ends at the window's end, on Ctrl-C, on
//! `record-stop` from anyone, or when the daemon stops sending.

pub mod read;
mod report;
mod reserve;
pub mod sink;
pub mod window;

pub use report::RecordingReport;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant};

use self::window::{Cause, Phase, Window};
use super::{Feed, Link, status};
use crate::error::Error;
use protocol::Request;
use protocol::iox;
use protocol::messages::RecordBatch;
use protocol::signals::{Signal, StageShape, Trigger};

/// What to record, and where.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Comma-separated signal names (`e_nm,y.u_v,state`).
    pub signals: String,
    pub trigger: String,
    /// Seconds kept before the trigger.
    pub pre_s: f64,
    /// Seconds after the trigger (`None`: until stopped).
    pub duration_s: Option<f64>,
    pub divider: u32,
    pub out: PathBuf,
    /// MCAP chunks compressed with zstd.
    pub compress: bool,
}

/// Batches the writer's queue holds (≥ 2 s of a 20 kHz loop in the IPC
/// thread's ~20-row batches): beyond that the writer is too slow, and the
/// rows are counted lost to it.
const WRITER_QUEUE: usize = 2048;
/// No batch for this long: the daemon has stopped sending.
const SILENCE: Duration = Duration::from_secs(3);

/// The running daemon's stage, as its status says.
fn shape(link: &Link, instance: &str) -> Result<StageShape, Error> {
    let s = status(link, instance, Duration::from_secs(2))?;
    Ok(StageShape { walking: s.stage == 0, axes: (s.axes as usize).clamp(1, 3) })
}

/// What the running daemon says of itself (build, profile, design, host):
/// read on its host, asked of its bridge from elsewhere.
fn run_description(link: &Link, instance: &str) -> Result<Option<serde_json::Value>, Error> {
    match link {
        Link::Local => Ok(protocol::runtime::current_run(&protocol::runtime::runtime_dir(), instance)),
        Link::Remote(r) => r.run(instance, Duration::from_secs(2)),
    }
}

/// What the writer was handed: the first and last k, the rows, the first row's time.
#[derive(Debug, Default)]
struct Written {
    first_k: Option<u64>,
    last_k: Option<u64>,
    rows: u64,
    start_realtime_ns: i64,
}

impl Written {
    /// Hands `out` to the writer's queue; a full queue loses them, located
    /// in `w` with the writer as the cause. False: the writer has stopped.
    fn hand_over(&mut self, out: Vec<window::Row>, tx: &SyncSender<Vec<window::Row>>, w: &mut Window) -> bool {
        let (Some(first), Some(last)) = (out.first(), out.last()) else { return true };
        let (f, t, l, n) = (first.k, first.realtime_ns, last.k, out.len() as u64);
        match tx.try_send(out) {
            Ok(()) => {
                if self.first_k.is_none() {
                    (self.first_k, self.start_realtime_ns) = (Some(f), t);
                }
                self.last_k = Some(l);
                self.rows += n;
                true
            }
            Err(TrySendError::Full(_)) => {
                w.lose(f, l, Cause::Writer);
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        }
    }
}

/// Sends a recorder request; the session it concerns.
fn request(link: &Link, instance: &str, request: Request) -> Result<u32, Error> {
    super::ask(link, instance, request).map(|reply| reply.value)
}

/// `piezoctl trigger` / `piezoctl record-stop`: the running recording's.
pub fn control(link: &Link, instance: &str, r: Request) -> Result<u32, Error> {
    request(link, instance, r)
}

/// Records until the window is complete or the run is stopped, on the
/// daemon's host or through its bridge (the rows streamed to this host,
/// with the same accounting: a batch the bridge or the network dropped is
/// a located transport loss); the report of what the file holds.
pub fn record(link: &Link, instance: &str, o: &RecordOptions, stop: &AtomicBool) -> Result<RecordingReport, Error> {
    let shape = shape(link, instance)?;
    let signals = Signal::parse_list(&o.signals, shape).map_err(|e| Error::Invalid(e.0))?;
    let trigger = Trigger::parse(&o.trigger, shape).map_err(|e| Error::Invalid(e.0))?;
    let run = run_description(link, instance)?;
    let sink = sink::open(&o.out, &signals, o.compress)?;
    let full = sink.full();
    // Subscribed first: no row of the session comes before the subscriber.
    let mut feed = Feed::<RecordBatch>::open(link, instance, iox::RECORD)?;
    let start = Request::RecordStart { signals: signals.clone(), divider: o.divider, trigger };
    let session = request(link, instance, start)?;
    // On stderr, for whoever waits to trigger it (a person, a script): from
    // now on `piezoctl trigger` reaches this recording.
    piezod::console::error(&format!("piezoctl: recording {session} armed, trigger '{trigger}'"));
    let (tx, rx) = sync_channel::<Vec<window::Row>>(WRITER_QUEUE);
    let writer = std::thread::Builder::new()
        .name("piezoctl-writer".into())
        .spawn(move || {
            let mut sink = sink;
            let failed = rx.iter().find_map(|rows| sink.rows(&rows).err());
            (sink, failed)
        })
        .map_err(|e| Error::Invalid(format!("cannot start the writer: {e}")))?;

    let mut window: Option<Window> = None;
    let mut period_ns = 0i64;
    let mut written = Written::default();
    let mut trigger_at = (None, 0);
    let mut partial = None;
    let mut last_batch = Instant::now();
    let mut we_stop = true;
    loop {
        let Some(b) = feed.next()? else {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            if last_batch.elapsed() > SILENCE {
                partial = Some(format!("the daemon sent nothing for {SILENCE:?}: it stopped, or its recording ended"));
                we_stop = false;
                break;
            }
            continue;
        };
        if b.session != session {
            continue;
        }
        if b.count > 0 && b.signals as usize != signals.len() {
            partial =
                Some(format!("the daemon sent {} values per row, not the {} asked for", b.signals, signals.len()));
            break;
        }
        last_batch = Instant::now();
        let w = window.get_or_insert_with(|| {
            period_ns = b.period_ns.max(1);
            let cycles = |s: f64| (s * 1e9 / period_ns as f64).round() as u64;
            Window::new(o.divider, cycles(o.pre_s), o.duration_s.map(cycles))
        });
        let out = w.feed(&b);
        if let (None, Phase::Recording { trigger_k, .. }) = (trigger_at.0, w.phase) {
            let behind = (trigger_k as i64 - b.k[0] as i64) * period_ns;
            trigger_at = (Some(trigger_k), b.realtime_ns - b.monotonic_ns + b.t_ns[0] + behind);
        }
        if !written.hand_over(out, &tx, w) {
            break;
        }
        if b.ended != 0 {
            we_stop = false;
        }
        if w.phase == Phase::Done {
            break;
        }
        if full.load(Ordering::Relaxed) {
            partial = Some("the disk is full: the recording ended there".into());
            break;
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
    }
    if we_stop {
        let _ = request(link, instance, Request::RecordStop);
    }
    drop(tx);
    let (sink, failed) = writer.join().map_err(|_| Error::Invalid("the writer thread panicked".into()))?;
    if let Some(e) = failed {
        partial.get_or_insert(format!("writing stopped: {e}"));
    }
    let window = window.unwrap_or_else(|| Window::new(o.divider, 0, None));
    if trigger_at.0.is_none() {
        partial.get_or_insert(format!("the trigger '{trigger}' never fired"));
    }
    let mut report = RecordingReport {
        instance: instance.to_owned(),
        session,
        path: o.out.clone(),
        signals: signals.iter().map(|s| s.name()).collect(),
        units: signals.iter().map(|s| s.quantity.unit()).collect(),
        divider: o.divider,
        trigger: trigger.to_string(),
        pre_s: o.pre_s,
        duration_s: o.duration_s,
        period_ns,
        trigger_k: trigger_at.0,
        trigger_realtime_ns: trigger_at.1,
        first_k: written.first_k,
        last_k: written.last_k,
        start_realtime_ns: written.start_realtime_ns,
        rows: written.rows,
        lost: window.lost(),
        losses: window.losses.clone(),
        partial,
        bytes: 0,
        cpu_s: 0.0,
        // The daemon's host, as it names itself.
        host: run.as_ref().and_then(|r| r["host"].as_str()).unwrap_or_default().to_owned(),
        piezoctl: env!("CARGO_PKG_VERSION"),
        reserve_unsupported: sink.reserve_unsupported(),
    };
    report.cpu_s = cpu_s();
    report.bytes = sink.finish(&report, run.as_ref())?;
    Ok(report)
}

/// This process's CPU time so far (user + system), s.
fn cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(u.ru_utime) + s(u.ru_stime)
}

#[cfg(test)]
mod tests {
    use super::window::{Loss, Row, Window};
    use super::*;

    fn rows(ks: std::ops::Range<u64>) -> Vec<Row> {
        ks.map(|k| Row { k, realtime_ns: k as i64, values: vec![k as f64] }).collect()
    }

    #[test]
    fn a_writer_that_cannot_keep_up_loses_rows_counted_and_located() {
        // A queue of one batch that nobody empties: the writer is stalled.
        let (tx, rx) = sync_channel(1);
        let (mut w, mut written) = (Window::new(1, 0, None), Written::default());
        assert!(written.hand_over(rows(0..20), &tx, &mut w));
        assert!(written.hand_over(rows(20..40), &tx, &mut w));
        assert!(written.hand_over(rows(40..45), &tx, &mut w));
        assert_eq!((written.first_k, written.last_k, written.rows), (Some(0), Some(19), 20));
        let lost = |first_k, last_k, rows| Loss { first_k, last_k, rows, cause: Cause::Writer };
        assert_eq!(w.losses, [lost(20, 44, 25)], "one loss, however many batches it spans");
        assert_eq!(rx.recv().unwrap().len(), 20, "what was handed over is whole");
        drop(rx);
        assert!(!written.hand_over(rows(45..46), &tx, &mut w), "the writer is gone");
    }
}
