//! What the RT thread shares with the rest of the process: atomics and
//! bounded lock-free queues only ([`RtShared`]), so neither side can block
//! the other; the change log is the one lock, and only producers and the
//! recorder's writer take it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

use crossbeam_queue::ArrayQueue;
use protocol::State;
use protocol::messages::TelemetrySample;

use super::blackbox::BlackboxRing;
use super::change_log::{CLEAR_FAULT, ChangeLog, ChangeRecord, Recorded};
use super::events::EventRing;
use super::on_target::OnTargetShared;
use super::recording::RecorderShared;
use super::station::LoopCommand;

/// One interval's figures, handed to the supervisor.
#[derive(Debug, Clone, Copy)]
pub struct Interval {
    pub cycles: u64,
    pub state: State,
    pub rms_error_nm: f64,
    /// Range of the memory-loop delay in the interval (`None`: no RC delay).
    pub delay_range: Option<(usize, usize)>,
    pub overruns_total: u64,
    pub wake_p99_us: f64,
    pub wake_max_us: f64,
    pub exec_max_us: f64,
}

/// State the RT thread shares with the supervisor: atomics and bounded
/// lock-free queues only, so neither side can block the other. `C` is the
/// station's change type.
#[derive(Debug)]
pub struct RtShared<C> {
    state: AtomicU32,
    pub cycles: AtomicU64,
    pub stop: AtomicBool,
    pub intervals: ArrayQueue<Interval>,
    pub intervals_dropped: AtomicU64,
    /// What the RT thread has to say (state changes, faults, overrun
    /// bursts, changes applied), for the logger.
    pub events: EventRing,
    /// Every Active cycle, for the IPC thread; full: the sample is counted, not waited for.
    pub telemetry: ArrayQueue<TelemetrySample>,
    pub telemetry_dropped: AtomicU64,
    /// Validated changes, applied before the next cycle.
    pub changes: ArrayQueue<LoopCommand<C>>,
    pub changes_applied: AtomicU64,
    /// Every cycle, in every state, for the flight recorder.
    pub blackbox: BlackboxRing,
    /// What was queued in `changes`, for the flight recorder (kept only
    /// when it records).
    pub change_log: ChangeLog,
    /// The data recorder's orders and rows (a ring as long as telemetry's).
    pub recorder: RecorderShared,
    /// Each axis's on-target window and settling time, and the latest bits.
    pub on_target: OnTargetShared,
}

impl<C> RtShared<C> {
    /// `telemetry_capacity`: samples the ring holds (and rows the data
    /// recorder's); `blackbox_capacity`:
    /// cycle records the recorder's ring holds (0: no recorder).
    pub fn new(telemetry_capacity: usize, blackbox_capacity: usize) -> Arc<Self> {
        Arc::new(Self {
            state: AtomicU32::new(State::Inactive as u32),
            cycles: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            intervals: ArrayQueue::new(64),
            intervals_dropped: AtomicU64::new(0),
            events: EventRing::new(256),
            telemetry: ArrayQueue::new(telemetry_capacity.max(1)),
            telemetry_dropped: AtomicU64::new(0),
            changes: ArrayQueue::new(16),
            changes_applied: AtomicU64::new(0),
            blackbox: BlackboxRing::new(blackbox_capacity),
            change_log: ChangeLog::default(),
            recorder: RecorderShared::new(telemetry_capacity),
            on_target: OnTargetShared::default(),
        })
    }

    pub fn state(&self) -> State {
        State::try_from(self.state.load(Ordering::Acquire)).unwrap_or(State::Unconfigured)
    }

    pub(super) fn set_state(&self, s: State) {
        self.state.store(s as u32, Ordering::Release);
    }
}

impl<C: Recorded> RtShared<C> {
    /// Queues `command` for the RT thread and, when the recorder is on,
    /// logs its record with it (off the RT thread: the log locks).
    pub fn submit(&self, command: LoopCommand<C>) -> Result<(), LoopCommand<C>> {
        if self.blackbox.enabled() {
            let r = match &command {
                LoopCommand::Station(c) => c.record(),
                LoopCommand::ClearFault => ChangeRecord::new(CLEAR_FAULT, serde_json::Value::Null),
            };
            self.change_log.logged(r, || self.changes.push(command))
        } else {
            self.changes.push(command)
        }
    }
}
