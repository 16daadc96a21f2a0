//! Device faults the simulators inject, for testing the daemon's fault
//! handling: what breaks, from when, for how long.

use profile_bounds::{Bound, Bounded};
use serde::{Deserialize, Serialize};

/// What breaks, and when.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFault {
    pub kind: SimFaultKind,
    /// Simulated time from which the fault is present.
    pub at_s: f64,
    /// Size of an `encoder-jump`.
    #[serde(default)]
    pub jump_nm: f64,
    /// How long the fault lasts (absent: for good).
    #[serde(default)]
    pub duration_s: Option<f64>,
}

/// The range of each of its numbers.
impl Bounded for SimFault {
    const BOUNDS: &'static [Bound] =
        &[Bound::new("at_s", 0.0, 1e6), Bound::new("jump_nm", -1e9, 1e9), Bound::new("duration_s", 0.0, 1e6)];
}

impl SimFault {
    pub(crate) fn in_samples(&self, sample_rate_hz: f64) -> ScheduledFault {
        let from = (self.at_s.max(0.0) * sample_rate_hz).round() as u64;
        let until = self.duration_s.map_or(u64::MAX, |d| from + (d.max(0.0) * sample_rate_hz).round() as u64);
        ScheduledFault { kind: self.kind, from, until, jump_nm: self.jump_nm }
    }
}

/// A [`SimFault`] on a simulator's sample clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ScheduledFault {
    kind: SimFaultKind,
    from: u64,
    /// First sample after the fault (`u64::MAX`: for good).
    until: u64,
    jump_nm: f64,
}

impl ScheduledFault {
    /// The fault's kind and jump while `sample` lies in its window.
    pub(crate) fn active(&self, sample: u64) -> Option<(SimFaultKind, f64)> {
        (self.from..self.until).contains(&sample).then_some((self.kind, self.jump_nm))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimFaultKind {
    /// The capacitive sensor reads NaN.
    NanReading,
    /// The encoder keeps returning the same count.
    StuckEncoder,
    /// The encoder count jumps by `jump_nm` (a lost or spurious count burst).
    EncoderJump,
    /// The encoder stops answering.
    EncoderDisconnect,
    /// The DAC rejects writes.
    DacError,
}
