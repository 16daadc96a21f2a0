//! What the RT loop needs of a stage, and what it takes between cycles.

use hal::DAC_CHANNELS;
use protocol::messages::TelemetrySample;

use super::blackbox::IoRecord;
use super::change_log::Recorded;
use super::events::EventKind;
use super::lifecycle::FaultReason;

/// A stage and its controller as the RT loop drives them. Every method is
/// allocation-free and panic-free.
pub trait RtStation {
    /// What the stage takes between two cycles (validated off this thread).
    /// Dropping one on the RT thread must free nothing. The flight
    /// recorder keeps each as a record.
    type Change: Send + Recorded;
    /// The stage's [`hal::CycleIo::start`], once, on the RT thread, before
    /// the first cycle; `Err`: the stage cannot run (the loop does not start).
    fn start(&mut self) -> Result<(), FaultReason>;
    /// One control cycle; `wake_ns` stamps its telemetry. On `Err` nothing
    /// was written this cycle: the caller must drive the outputs safe.
    fn run_cycle(&mut self, wake_ns: i64) -> Result<TelemetrySample, FaultReason>;
    /// A cycle that only writes `volts` (safe values, a stop ramp's step).
    fn hold(&mut self, volts: [f64; DAC_CHANNELS]) -> Result<(), FaultReason>;
    /// A validated change, between two cycles. `Err` is a bug of the
    /// validator and leaves the station unchanged.
    fn apply(&mut self, change: Self::Change) -> Result<(), &'static str>;
    /// On clear-fault, once per Fault cycle until it says `true`: the
    /// stage's [`hal::CycleIo::recover`] (a fieldbus brings its devices back
    /// into operation). `Err`: not this cycle either.
    fn recover(&mut self) -> Result<bool, FaultReason> {
        Ok(true)
    }
    /// Start over after a fault from where the stage stands.
    fn restart(&mut self);
    fn last_volts(&self) -> [f64; DAC_CHANNELS];
    fn safe_volts(&self) -> [f64; DAC_CHANNELS];
    /// What the cycle's device calls returned and were given (the stage's
    /// `stations::Tap`), taken once per cycle for the flight recorder.
    fn take_io(&mut self) -> IoRecord;
    /// A short name of a change, for the event log.
    fn change_name(change: &Self::Change) -> &'static str;
    /// Whether each applied change is worth an event (the nanopositioner's
    /// buffer exchanges, several a second, are not).
    const LOG_CHANGES: bool = true;
    /// Something the station has to report after a cycle (its supervisor
    /// tripped, say); polled once per Active cycle.
    fn take_event(&mut self) -> Option<EventKind> {
        None
    }
    /// The stage's [`hal::CycleIo::phase_correction_ns`]: added to the next
    /// deadline, so the loop follows a fieldbus's clock.
    fn phase_correction_ns(&self) -> i64 {
        0
    }
}

/// What the RT thread takes between two cycles: a station's change, or a
/// request only the loop can carry out.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopCommand<C> {
    Station(C),
    /// Leave the Fault state: start over from where the stage stands.
    ClearFault,
}
