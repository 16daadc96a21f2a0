//! Position-distance trigger outputs (PI's "position distance"): a pulse
//! on a digital line each time an axis's position passes the next of the
//! thresholds `start, start + step, …` up to `stop`, in one direction of
//! travel, on the measured or the reference position, `width` cycles long.
//! A pulse comes in the cycle the position first reaches its threshold, so
//! it lies within one cycle's travel of it. Noise cannot double a pulse:
//! the thresholds behind are re-armed only once the position has gone back
//! more than a whole step (what PI calls the position filter). Runs on the
//! RT thread: a few comparisons a cycle.

use serde::{Deserialize, Serialize};

/// What the user asked for (checked by the server before it reaches the loop).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DistanceTrigger {
    /// The measured position (else the reference).
    pub measured: bool,
    pub start_nm: f64,
    pub step_nm: f64,
    pub stop_nm: f64,
    /// Pulses while the position rises (else while it falls).
    pub rising: bool,
    /// Cycles a pulse stays high (≥ 1).
    pub width: u32,
}

/// A trigger as it runs: in the coordinate `q` that rises in its direction
/// (`q = p` rising, `−p` falling), the next threshold and the pulse's time left.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Distance {
    pub spec: DistanceTrigger,
    /// Thresholds in `q`: from `lo` to `hi`, `step` apart.
    lo: f64,
    hi: f64,
    next: Option<f64>,
    high_for: u32,
}

impl Distance {
    pub fn new(spec: DistanceTrigger) -> Self {
        let (lo, hi) = if spec.rising { (spec.start_nm, spec.stop_nm) } else { (-spec.stop_nm, -spec.start_nm) };
        Self { spec, lo, hi, next: None, high_for: 0 }
    }

    /// Armed anew from the next cycle's position (the trial restarted after a fault).
    pub fn rearm(&mut self) {
        (self.next, self.high_for) = (None, 0);
    }

    /// The first threshold above `q` (none beyond `hi`).
    fn above(&self, q: f64) -> Option<f64> {
        let m = if q < self.lo { 0.0 } else { ((q - self.lo) / self.spec.step_nm).floor() + 1.0 };
        let t = self.lo + m * self.spec.step_nm;
        (t <= self.hi).then_some(t)
    }

    /// One cycle at position `p` (the measured or the reference one, as
    /// the spec says): whether the line is high this cycle.
    #[inline]
    pub fn step(&mut self, p: f64) -> bool {
        let q = if self.spec.rising { p } else { -p };
        self.high_for = self.high_for.saturating_sub(1);
        match self.next {
            // Armed on the first cycle for the threshold ahead: one passed before is not a crossing.
            None => self.next = self.above(q),
            Some(t) if q >= t => {
                self.high_for = self.spec.width;
                self.next = self.above(q);
            }
            // Gone back more than a step: the thresholds behind count again.
            Some(t) if q < t - 2.0 * self.spec.step_nm => self.next = self.above(q),
            Some(_) => {}
        }
        // Past `stop` and back: re-armed from below once back more than a step.
        if self.next.is_none() && q < self.hi - self.spec.step_nm {
            self.next = self.above(q);
        }
        self.high_for > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(rising: bool) -> DistanceTrigger {
        DistanceTrigger { measured: false, start_nm: 0.0, step_nm: 100.0, stop_nm: 1000.0, rising, width: 2 }
    }

    /// The cycles whose pulse starts, over the positions `p`.
    fn pulses(d: &mut Distance, p: impl Iterator<Item = f64>) -> Vec<(usize, f64)> {
        let mut before = false;
        let mut out = Vec::new();
        for (k, p) in p.enumerate() {
            let high = d.step(p);
            if high && !before {
                out.push((k, p));
            }
            before = high;
        }
        out
    }

    #[test]
    fn a_ramp_gives_one_pulse_per_step_within_one_cycles_travel_and_none_beyond_stop() {
        let mut d = Distance::new(spec(true));
        // 7 nm a cycle from −50 to 1500.
        let p = (0..222).map(|k| -50.0 + 7.0 * k as f64);
        let got = pulses(&mut d, p);
        assert_eq!(got.len(), 11, "0, 100, …, 1000: {got:?}");
        for (m, (_, p)) in got.iter().enumerate() {
            let ideal = 100.0 * m as f64;
            assert!(*p >= ideal && *p < ideal + 7.0, "pulse {m} at {p}, ideal {ideal}");
        }
    }

    #[test]
    fn noise_around_a_threshold_never_doubles_a_pulse_but_a_return_trace_rearms() {
        let mut d = Distance::new(spec(true));
        // Up to 150 with ±30 nm of noise, dwelling on the 100 threshold.
        let dither = (0..400).map(|k| 100.0 + if k % 2 == 0 { 30.0 } else { -30.0 });
        let up = (0..24).map(|k| -20.0 + 5.0 * k as f64);
        let first = pulses(&mut d, up.clone().chain(dither));
        // 0 on the way up, 100 on the dither's first swing above it, and never again.
        assert_eq!(first.iter().map(|(_, p)| *p).collect::<Vec<_>>(), [0.0, 130.0], "{first:?}");
        // Back down a whole step below 0 and up again: 0 and 100 pulse again.
        let down = (0..50).map(|k| 100.0 - 5.0 * k as f64);
        let again = pulses(&mut d, down.chain(up).chain([100.0, 105.0]));
        assert_eq!(again.len(), 2, "{again:?}");
    }

    #[test]
    fn falling_counts_the_thresholds_downwards() {
        let mut d = Distance::new(spec(false));
        let got = pulses(&mut d, (0..300).map(|k| 1100.0 - 5.0 * k as f64));
        let at: Vec<f64> = got.iter().map(|(_, p)| *p).collect();
        assert_eq!(at, [1000.0, 900.0, 800.0, 700.0, 600.0, 500.0, 400.0, 300.0, 200.0, 100.0, 0.0]);
    }
}
