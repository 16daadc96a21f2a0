//! The IPC thread's check of a trigger output before it reaches the loop:
//! a line the device has and the scan clocks do not use, a step that
//! gives a finite number of thresholds, a pulse of whole cycles, a band
//! whose bounds are in order. The trigger then goes to the RT thread
//! through the change queue (and so into the flight recorder), to the axis
//! whose position it watches. An on-target trigger carries the axis's
//! window and settling time; the desk remembers which lines follow which
//! axis, so `set on-target` sends them again with the new ones.

use protocol::messages::{LINE_FRAME_CLOCK, LINE_LINE_CLOCK, LINE_PIXEL_CLOCK};
use protocol::{Axis, BandSpec, Compact, DistanceSpec, Reject, Rejection};

use crate::rt::on_target::settle_cycles;
use crate::stations::nanopositioner::{BandTrigger, DistanceTrigger, OnTargetTrigger, ToAxis, ToRt, TriggerSpec};

/// Lines the scan clocks drive (0 to 2): a trigger takes one above them.
const FIRST_TRIGGER_LINE: u32 = (LINE_PIXEL_CLOCK | LINE_LINE_CLOCK | LINE_FRAME_CLOCK).count_ones();
/// Most thresholds one trigger may have.
const MAX_THRESHOLDS: f64 = 1e7;
/// Longest pulse: a second.
const MAX_WIDTH_S: f64 = 1.0;

/// A checked trigger for one line (`spec` `None`: the line's trigger off).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriggerChange {
    pub axis: Axis,
    pub line: u32,
    pub spec: Option<TriggerSpec>,
}

impl TriggerChange {
    /// The station's change that carries it.
    pub fn to_rt(self) -> ToAxis {
        ToAxis { axis: self.axis, message: ToRt::Trigger { line: self.line, trigger: self.spec } }
    }
}

#[derive(Debug)]
pub struct TriggerDesk {
    rate_hz: f64,
    /// The device's digital output lines.
    output_lines: u32,
    /// The lines whose on-target trigger the loop has, and their axes.
    on_target: Vec<(u32, Axis)>,
}

impl TriggerDesk {
    pub fn new(rate_hz: f64, output_lines: u32) -> Self {
        Self { rate_hz, output_lines, on_target: Vec::new() }
    }

    /// Line `line`'s position-distance trigger on `axis` (no spec: the line's trigger off), or why not.
    pub fn distance(&self, axis: Axis, line: u32, spec: Option<DistanceSpec>) -> Result<TriggerChange, Rejection> {
        self.line(line)?;
        let Some(s) = spec else { return Ok(TriggerChange { axis, line, spec: None }) };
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
            measured: s.measured,
            start_nm: s.start_nm,
            step_nm: s.step_nm,
            stop_nm: s.stop_nm,
            rising: s.rising,
            width: cycles.round() as u32,
        };
        Ok(TriggerChange { axis, line, spec: Some(TriggerSpec::Distance(trigger)) })
    }

    /// Line `line` high while `axis`'s position is inside (or outside) a band, or why not.
    pub fn band(&self, axis: Axis, line: u32, s: BandSpec) -> Result<TriggerChange, Rejection> {
        self.line(line)?;
        if s.min_nm >= s.max_nm {
            return range(format!("a band from {} to {} nm: min below max", Compact(s.min_nm), Compact(s.max_nm)));
        }
        let band = BandTrigger { measured: s.measured, min_nm: s.min_nm, max_nm: s.max_nm, inside: s.inside };
        Ok(TriggerChange { axis, line, spec: Some(TriggerSpec::Band(band)) })
    }

    /// Line `line` high while `axis` is on target within `window_nm` for
    /// `settle_s` (its settings now), or why not.
    pub fn on_target(&self, axis: Axis, line: u32, window_nm: f64, settle_s: f64) -> Result<TriggerChange, Rejection> {
        self.line(line)?;
        Ok(TriggerChange { axis, line, spec: Some(self.on_target_spec(window_nm, settle_s)) })
    }

    /// The loop took `c`: which lines follow an axis's on-target settings changes with it.
    pub fn taken(&mut self, c: TriggerChange) {
        self.on_target.retain(|(line, _)| *line != c.line);
        if let Some(TriggerSpec::OnTarget(_)) = c.spec {
            self.on_target.push((c.line, c.axis));
        }
    }

    /// `axis`'s on-target triggers again, with its new window and settling time.
    pub fn following(&self, axis: Axis, window_nm: f64, settle_s: f64) -> Vec<TriggerChange> {
        let spec = Some(self.on_target_spec(window_nm, settle_s));
        self.on_target
            .iter()
            .filter(|(_, a)| *a == axis)
            .map(|&(line, axis)| TriggerChange { axis, line, spec })
            .collect()
    }

    /// The on-target rule in cycles, as the flag counts them.
    fn on_target_spec(&self, window_nm: f64, settle_s: f64) -> TriggerSpec {
        TriggerSpec::OnTarget(OnTargetTrigger { window_nm, settle_cycles: settle_cycles(settle_s, self.rate_hz) })
    }

    /// A line a trigger may drive.
    fn line(&self, line: u32) -> Result<(), Rejection> {
        if (FIRST_TRIGGER_LINE..self.output_lines).contains(&line) {
            return Ok(());
        }
        range(format!(
            "line {line}: triggers take lines {FIRST_TRIGGER_LINE} to {} (0–2 carry the scan clocks; the device has {})",
            self.output_lines.saturating_sub(1),
            self.output_lines
        ))
    }
}

fn range<T>(why: String) -> Result<T, Rejection> {
    Err(Rejection::new(Reject::OutOfRange, why))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn desk() -> TriggerDesk {
        TriggerDesk::new(20_000.0, 8)
    }

    fn spec(step_nm: f64, width_s: f64) -> DistanceSpec {
        DistanceSpec { measured: false, start_nm: 0.0, step_nm, stop_nm: 1000.0, rising: true, width_s }
    }

    #[test]
    fn a_clock_line_a_missing_line_a_bad_step_width_or_band_is_refused_with_the_reason() {
        let refused = |line, s| desk().distance(Axis::X, line, s).unwrap_err().reason;
        assert!(refused(1, Some(spec(10.0, 5e-5))).contains("0–2 carry the scan clocks"));
        assert!(refused(8, Some(spec(10.0, 5e-5))).contains("the device has 8"));
        assert!(refused(3, Some(spec(0.0, 5e-5))).contains("a step > 0"));
        assert!(refused(3, Some(spec(1e-6, 5e-5))).contains("at most 10⁷"));
        assert!(refused(3, Some(spec(10.0, 7e-5))).contains("whole cycles"));
        let ok = desk().distance(Axis::Y, 7, Some(spec(10.0, 1e-4))).unwrap();
        assert!(matches!(ok.spec, Some(TriggerSpec::Distance(DistanceTrigger { width: 2, .. }))));
        assert_eq!(desk().distance(Axis::X, 3, None).unwrap().spec, None);
        let band = |min_nm, max_nm| BandSpec { measured: true, min_nm, max_nm, inside: true };
        assert!(desk().band(Axis::X, 4, band(5.0, 5.0)).unwrap_err().reason.contains("min below max"));
        assert!(desk().band(Axis::X, 2, band(0.0, 5.0)).is_err());
        assert!(desk().on_target(Axis::X, 9, 5.0, 0.01).unwrap_err().reason.contains("the device has 8"));
    }

    #[test]
    fn on_target_lines_follow_their_axis_until_the_line_is_given_another_trigger() {
        let mut desk = desk();
        let c = desk.on_target(Axis::Y, 4, 5.0, 0.01).unwrap();
        assert_eq!(c.spec, Some(TriggerSpec::OnTarget(OnTargetTrigger { window_nm: 5.0, settle_cycles: 200 })));
        desk.taken(c);
        desk.taken(desk.on_target(Axis::Y, 5, 5.0, 0.01).unwrap());
        let moved = desk.following(Axis::Y, 2.0, 0.0);
        assert_eq!(moved.iter().map(|c| c.line).collect::<Vec<_>>(), [4, 5]);
        assert_eq!(moved[0].spec, Some(TriggerSpec::OnTarget(OnTargetTrigger { window_nm: 2.0, settle_cycles: 0 })));
        assert!(desk.following(Axis::X, 2.0, 0.0).is_empty(), "x has none");
        // Line 4 off, line 5 a band: neither follows y any more.
        desk.taken(desk.distance(Axis::Y, 4, None).unwrap());
        let band = BandSpec { measured: true, min_nm: 0.0, max_nm: 1.0, inside: true };
        desk.taken(desk.band(Axis::Z, 5, band).unwrap());
        assert!(desk.following(Axis::Y, 2.0, 0.0).is_empty());
    }
}
