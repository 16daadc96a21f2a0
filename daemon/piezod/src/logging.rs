//! piezod's log: `tracing` on every thread but the RT one. Under systemd
//! (`JOURNAL_STREAM` set) events go to journald with their fields; in a
//! terminal to stderr, beside the live line on stdout. `RUST_LOG` filters
//! (default `info`). The RT thread's fixed-size records become events here
//! ([`RtEventLog`]), on the supervisor's thread.

use std::io::IsTerminal as _;
use std::path::PathBuf;

use protocol::State;
use tracing_subscriber::EnvFilter;
use tracing_subscriber::layer::SubscriberExt as _;
use tracing_subscriber::util::SubscriberInitExt as _;

use crate::config::Rate;
use crate::rt::{EventKind, EventRing, RtEvent};

/// Installs the subscriber: journald when started by systemd and its
/// socket answers, else formatted lines on stderr.
pub fn init() {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let journald = std::env::var_os("JOURNAL_STREAM")
        .and_then(|_| tracing_journald::layer().ok())
        .map(|l| l.with_syslog_identifier("piezod".into()));
    let colour = std::io::stderr().is_terminal();
    // No internal-error report: it is an `eprintln!`, which panics when
    // stderr is closed or full (see `console`).
    let stderr = journald.is_none().then(|| {
        tracing_subscriber::fmt::layer().with_ansi(colour).log_internal_errors(false).with_writer(std::io::stderr)
    });
    // A second init (tests) keeps the first subscriber.
    let _ = tracing_subscriber::registry().with(filter).with(journald).with(stderr).try_init();
}

/// Orders the flight recorder's dump of a fault (given its text) and names its path.
type FaultDump = Box<dyn FnMut(&str) -> Option<PathBuf>>;

/// Turns the RT thread's records into `tracing` events and reports the
/// records the ring dropped.
pub struct RtEventLog {
    instance: String,
    rate: Rate,
    dropped_reported: u64,
    on_fault: Option<FaultDump>,
}

impl std::fmt::Debug for RtEventLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RtEventLog").field("instance", &self.instance).finish_non_exhaustive()
    }
}

impl RtEventLog {
    pub fn new(instance: &str, rate: Rate) -> Self {
        Self { instance: instance.to_owned(), rate, dropped_reported: 0, on_fault: None }
    }

    /// Each fault orders a dump through `dump` (given the fault's text); its
    /// path goes into the fault's event and the reason returned.
    pub fn with_fault_dumps(mut self, dump: impl FnMut(&str) -> Option<PathBuf> + 'static) -> Self {
        self.on_fault = Some(Box::new(dump));
        self
    }

    /// Logs every record waiting in `ring`; returns the last fault's reason.
    pub fn drain(&mut self, ring: &EventRing, safe_v: f64) -> Option<String> {
        let mut fault = None;
        while let Some(e) = ring.pop() {
            if let Some(reason) = self.log(&e, safe_v) {
                fault = Some(reason);
            }
        }
        let dropped = ring.dropped();
        if dropped > self.dropped_reported {
            tracing::warn!(instance = %self.instance, dropped, "the RT thread's event ring was full: records lost");
            self.dropped_reported = dropped;
        }
        fault
    }

    fn log(&mut self, e: &RtEvent, safe_v: f64) -> Option<String> {
        let (instance, k, t_ns) = (self.instance.as_str(), e.k, e.t_ns);
        let t_s = self.rate.time_s(k);
        match e.kind {
            EventKind::State { from, to } => {
                tracing::info!(instance, k, t_ns, from = from.name(), state = to.name(), "state {from} → {to}");
            }
            EventKind::Fault { reason, safe_written } => {
                let reason = reason.to_string();
                let outputs = if safe_written {
                    format!("outputs driven to {safe_v} V")
                } else {
                    format!("the outputs could NOT be driven to {safe_v} V")
                };
                let dump = self.on_fault.as_mut().and_then(|f| f(&reason));
                let instance = self.instance.as_str();
                let Some(path) = dump else {
                    tracing::error!(
                        instance, k, t_ns, t_s, state = State::Fault.name(), reason = %reason, safe_v, safe_written,
                        "FAULT: {reason}; {outputs}"
                    );
                    return Some(reason);
                };
                let blackbox = path.display().to_string();
                tracing::error!(
                    instance, k, t_ns, t_s, state = State::Fault.name(), reason = %reason, safe_v, safe_written,
                    blackbox, "FAULT: {reason}; {outputs}; flight recorder: {blackbox}"
                );
                return Some(format!("{reason} (black box: {blackbox})"));
            }
            EventKind::SafeWriteRecovered { cycles } => {
                tracing::warn!(
                    instance,
                    k,
                    t_ns,
                    cycles,
                    safe_v,
                    "the safe outputs reached the device after {cycles} failed cycles"
                );
            }
            EventKind::LinkDead { cycles, reason } => {
                tracing::error!(
                    instance, k, t_ns, cycles, reason = %reason, safe_v,
                    "the device has not confirmed the safe outputs for {cycles} cycles ({reason}): the link is dead, \
                     piezod ends; what holds the outputs now is the device's own watchdog (EtherCAT: \
                     ethercat.watchdog_ms)"
                );
            }
            EventKind::SafeWriteFailed(reason) => {
                tracing::error!(instance, k, t_ns, reason = %reason, safe_v, "the safe outputs were NOT written: {reason}; retrying every cycle");
            }
            EventKind::Recovering => {
                tracing::info!(
                    instance,
                    k,
                    t_ns,
                    "clear-fault: the stage is on its way back; the loop resumes once it is there"
                );
            }
            EventKind::RecoveryGaveUp { cycles, reason } => {
                let why = reason.map_or("it was not ready".to_string(), |r| r.to_string());
                tracing::error!(
                    instance,
                    k,
                    t_ns,
                    cycles,
                    "clear-fault: the stage did not come back within {cycles} cycles ({why}); still in Fault, outputs safe"
                );
            }
            EventKind::Stalled { periods } => {
                tracing::warn!(
                    instance,
                    k,
                    t_ns,
                    periods,
                    "a wake-up {periods} periods late: the missed cycles were skipped, not replayed"
                );
            }
            EventKind::OverrunBurst { cycles } => {
                tracing::warn!(instance, k, t_ns, cycles, "{cycles} consecutive cycle overruns");
            }
            EventKind::ChangeApplied { what } => tracing::info!(instance, k, t_ns, change = what, "change applied"),
            EventKind::ChangeRefused { what, reason } => {
                tracing::error!(instance, k, t_ns, change = what, reason, "the RT thread refused a validated change");
            }
            EventKind::RcTripped(trip) => {
                tracing::warn!(instance, k, t_ns, reason = %trip, "repetitive-control supervisor: {trip}");
            }
        }
        None
    }
}
