//! The walking piezo's changes, as the RT thread takes them.

use control_core::rt::ControlChange;

/// A change the RT thread applies to the walking piezo between two cycles.
/// Fixed size (the filters in `heapless` storage): dropping one frees nothing.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // fixed size on purpose, see `ControlChange`
pub enum WalkingChange {
    Control(ControlChange),
    /// New ramp velocity, continuing from where the reference stands now;
    /// DVRC's [m, M] re-centred on the new N when it left the old range.
    Velocity {
        nm_s: f64,
        delay_range: Option<(usize, usize)>,
    },
    /// Move to `target_nm` at `speed_nm_s`, then hold.
    MoveTo {
        target_nm: f64,
        speed_nm_s: f64,
        delay_range: Option<(usize, usize)>,
    },
}

impl WalkingChange {
    /// A short name for the event log.
    pub fn name(&self) -> &'static str {
        match self {
            WalkingChange::Control(ControlChange::FeedbackGain { .. }) => "feedback gain",
            WalkingChange::Control(ControlChange::Repetitive { .. }) => "repetitive on/off",
            WalkingChange::Control(ControlChange::DelayRange { .. }) => "delay range",
            WalkingChange::Control(ControlChange::QFilter(_)) => "Q filter",
            WalkingChange::Control(ControlChange::LearningFilter(_)) => "learning filter",
            WalkingChange::Velocity { .. } => "velocity",
            WalkingChange::MoveTo { .. } => "setpoint",
        }
    }
}
