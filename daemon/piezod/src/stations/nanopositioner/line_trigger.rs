//! The trigger outputs an axis drives on the lines above the scan clocks'
//! (PI's trigger modes): position distance ([`super::distance`]); a band,
//! high while the position lies inside [min, max] (or outside it); and on
//! target, high while the axis is on target by the same rule as the
//! on-target flag ([`Settling`]), with the window and settling time the
//! trigger carries (the server sends it again whenever `set on-target`
//! changes them). Each is worked out on the RT thread from the cycle's
//! reference and measured position before the outputs go out, and reaches
//! the loop through the change queue, so a replay drives the same lines.

use serde::{Deserialize, Serialize};

use super::distance::{Distance, DistanceTrigger};
use crate::rt::on_target::Settling;

/// A band output: high while the position is inside `[min_nm, max_nm]`
/// (`inside`) or outside it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BandTrigger {
    /// The measured position (else the reference).
    pub measured: bool,
    pub min_nm: f64,
    pub max_nm: f64,
    pub inside: bool,
}

/// An on-target output: the axis's window and its settling time in cycles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OnTargetTrigger {
    pub window_nm: f64,
    pub settle_cycles: u32,
}

/// What a line is asked to do (checked by the server before it reaches the loop).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum TriggerSpec {
    Distance(DistanceTrigger),
    Band(BandTrigger),
    OnTarget(OnTargetTrigger),
}

impl TriggerSpec {
    /// Its name, for a change's record.
    pub fn name(&self) -> &'static str {
        match self {
            TriggerSpec::Distance(_) => "position-distance trigger",
            TriggerSpec::Band(_) => "band trigger",
            TriggerSpec::OnTarget(_) => "on-target trigger",
        }
    }
}

/// A trigger's state as it runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum Running {
    Distance(Distance),
    Band(BandTrigger),
    OnTarget(OnTargetTrigger, Settling),
}

/// One line's trigger on the RT thread.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LineTrigger {
    pub line: u32,
    running: Running,
}

impl LineTrigger {
    pub fn new(line: u32, spec: TriggerSpec) -> Self {
        let running = match spec {
            TriggerSpec::Distance(d) => Running::Distance(Distance::new(d)),
            TriggerSpec::Band(b) => Running::Band(b),
            TriggerSpec::OnTarget(t) => Running::OnTarget(t, Settling::default()),
        };
        Self { line, running }
    }

    /// Armed anew from the next cycle (the trial restarted after a fault).
    pub fn rearm(&mut self) {
        match &mut self.running {
            Running::Distance(d) => d.rearm(),
            Running::Band(_) => {}
            Running::OnTarget(_, s) => *s = Settling::default(),
        }
    }

    /// Cycle `k` at reference `r_nm` and measured position `y_nm`: whether the line is high.
    #[inline]
    pub fn step(&mut self, k: u64, r_nm: f64, y_nm: f64) -> bool {
        match &mut self.running {
            Running::Distance(d) => d.step(if d.spec.measured { y_nm } else { r_nm }),
            Running::Band(b) => {
                let p = if b.measured { y_nm } else { r_nm };
                (b.min_nm <= p && p <= b.max_nm) == b.inside
            }
            Running::OnTarget(t, s) => s.step(k as i64, r_nm, y_nm, t.window_nm, i64::from(t.settle_cycles)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(t: &mut LineTrigger, cycles: impl Iterator<Item = (f64, f64)>) -> Vec<bool> {
        cycles.enumerate().map(|(k, (r, y))| t.step(k as u64, r, y)).collect()
    }

    #[test]
    fn a_band_is_high_exactly_while_the_position_it_watches_is_inside_or_outside() {
        let band = |measured, inside| BandTrigger { measured, min_nm: -10.0, max_nm: 10.0, inside };
        let cycles = [(0.0, -11.0), (0.0, -10.0), (50.0, 10.0), (0.0, 10.5)];
        let mut measured_inside = LineTrigger::new(4, TriggerSpec::Band(band(true, true)));
        assert_eq!(run(&mut measured_inside, cycles.into_iter()), [false, true, true, false]);
        let mut reference_outside = LineTrigger::new(4, TriggerSpec::Band(band(false, false)));
        assert_eq!(run(&mut reference_outside, cycles.into_iter()), [false, false, true, false]);
    }

    #[test]
    fn on_target_rises_after_the_settling_cycles_inside_the_window_and_a_rearm_starts_over() {
        let spec = TriggerSpec::OnTarget(OnTargetTrigger { window_nm: 2.0, settle_cycles: 3 });
        let mut t = LineTrigger::new(5, spec);
        // A moving reference, then held at 100 with the position settling in.
        let cycles = [(90.0, 80.0), (100.0, 90.0), (100.0, 99.0), (100.0, 101.5), (100.0, 100.2), (100.0, 99.0)];
        // Inside (and still) from cycle 2: high from cycle 2 + 3.
        assert_eq!(run(&mut t, cycles.into_iter()), [false, false, false, false, false, true]);
        t.rearm();
        assert!(!t.step(6, 100.0, 100.0), "after a rearm the settling starts over");
    }
}
