//! The walking piezo's changes, as the RT thread takes them.

use control_core::rt::ControlChange;

use crate::rt::{ChangeRecord, Recorded};

/// A change the RT thread applies to the walking piezo between two cycles.
/// Fixed size (the filters in `heapless` storage): dropping one frees nothing.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// The flight recorder's name of a walking-piezo change.
pub const WALKING_CHANGE: &str = "walking";

/// The recorder's copy is the change itself, exact (serde_json reads its
/// floats back bit for bit).
impl Recorded for WalkingChange {
    fn record(&self) -> ChangeRecord {
        ChangeRecord::new(WALKING_CHANGE, serde_json::to_value(self).unwrap_or_default())
    }

    fn from_record(r: &ChangeRecord) -> Result<Self, String> {
        serde_json::from_value(r.fields.clone()).map_err(|e| format!("a walking change: {e}"))
    }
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
