//! The IPC thread's check of a trigger output before it reaches the loop:
//! a line the device has and the scan clocks do not use, a step that
//! gives a finite number of thresholds, a pulse of whole cycles. The
//! trigger then goes to the RT thread through the change queue (and so
//! into the flight recorder), to the axis whose position it watches.

use protocol::messages::{LINE_FRAME_CLOCK, LINE_LINE_CLOCK, LINE_PIXEL_CLOCK};
use protocol::{Axis, Compact, DistanceSpec, Reject, Rejection};

use crate::stations::nanopositioner::{DistanceTrigger, ToAxis, ToRt};

/// Lines the scan clocks drive (0 to 2): a trigger takes one above them.
const FIRST_TRIGGER_LINE: u32 = (LINE_PIXEL_CLOCK | LINE_LINE_CLOCK | LINE_FRAME_CLOCK).count_ones();
/// Most thresholds one trigger may have.
const MAX_THRESHOLDS: f64 = 1e7;
/// Longest pulse: a second.
const MAX_WIDTH_S: f64 = 1.0;

#[derive(Debug)]
pub struct TriggerDesk {
    pub rate_hz: f64,
    /// The device's digital output lines.
    pub output_lines: u32,
}

impl TriggerDesk {
    /// The change that sets (or, with no spec, clears) line `line`'s
    /// position-distance trigger on `axis`, or why not.
    pub fn distance(&self, axis: Axis, line: u32, spec: Option<DistanceSpec>) -> Result<ToAxis, Rejection> {
        let range = |why: String| Err(Rejection::new(Reject::OutOfRange, why));
        if !(FIRST_TRIGGER_LINE..self.output_lines).contains(&line) {
            return range(format!(
                "line {line}: triggers take lines {FIRST_TRIGGER_LINE} to {} (0–2 carry the scan clocks; the device has {})",
                self.output_lines.saturating_sub(1),
                self.output_lines
            ));
        }
        let Some(s) = spec else { return Ok(ToAxis { axis, message: ToRt::Distance { line, trigger: None } }) };
        if !(s.step_nm > 0.0 && s.start_nm < s.stop_nm && (s.stop_nm - s.start_nm) / s.step_nm <= MAX_THRESHOLDS) {
            return range(format!(
                "thresholds from {} to {} nm every {} nm: start below stop, a step > 0, at most 10⁷ of them",
                Compact(s.start_nm),
                Compact(s.stop_nm),
                Compact(s.step_nm)
            ));
        }
        let cycles = s.width_s * self.rate_hz;
        if !(cycles >= 1.0 - 1e-9 && (cycles - cycles.round()).abs() < 1e-6 && s.width_s <= MAX_WIDTH_S) {
            return range(format!("a pulse of {} s is not 1 or more whole cycles up to 1 s", Compact(s.width_s)));
        }
        let trigger = DistanceTrigger {
            line,
            measured: s.measured,
            start_nm: s.start_nm,
            step_nm: s.step_nm,
            stop_nm: s.stop_nm,
            rising: s.rising,
            width: cycles.round() as u32,
        };
        Ok(ToAxis { axis, message: ToRt::Distance { line, trigger: Some(trigger) } })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DESK: TriggerDesk = TriggerDesk { rate_hz: 20_000.0, output_lines: 8 };

    fn spec(step_nm: f64, width_s: f64) -> DistanceSpec {
        DistanceSpec { measured: false, start_nm: 0.0, step_nm, stop_nm: 1000.0, rising: true, width_s }
    }

    #[test]
    fn a_clock_line_a_missing_line_a_bad_step_or_width_is_refused_with_the_reason() {
        let refused = |line, s| DESK.distance(Axis::X, line, s).unwrap_err().reason;
        assert!(refused(1, Some(spec(10.0, 5e-5))).contains("0–2 carry the scan clocks"));
        assert!(refused(8, Some(spec(10.0, 5e-5))).contains("the device has 8"));
        assert!(refused(3, Some(spec(0.0, 5e-5))).contains("a step > 0"));
        assert!(refused(3, Some(spec(1e-6, 5e-5))).contains("at most 10⁷"));
        assert!(refused(3, Some(spec(10.0, 7e-5))).contains("whole cycles"));
        let ok = DESK.distance(Axis::Y, 7, Some(spec(10.0, 1e-4))).unwrap();
        assert!(matches!(ok.message, ToRt::Distance { line: 7, trigger: Some(DistanceTrigger { width: 2, .. }) }));
        assert!(matches!(DESK.distance(Axis::X, 3, None).unwrap().message, ToRt::Distance { trigger: None, .. }));
    }
}
