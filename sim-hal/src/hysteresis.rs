//! Rate-independent piezo hysteresis for the simulated nanopositioner: a
//! Prandtl–Ishlinskii operator between the amplifier voltage and the
//! voltage the linear dynamics see (sim-hal/MODELLING.md: hysteresis).
//!
//! `v_eff = c + w₀ (v − c) + Σᵢ w F_{rᵢ}(v − c)`, with `F_r` the play
//! operator of threshold r (its output follows the input at a distance of
//! at most r, and holds while the input reverses within ±r), n operators
//! at `rᵢ = (i − ½)/n · V` (V half the full stroke in volts, c the centre of
//! the DAC range), equal weights w and `w₀ + n w = 1`: a long monotone
//! sweep has the linear model's slope, and right after a reversal the slope
//! drops to w₀. For a cycle over the full stroke (±V) an operator holds
//! `∓min(r, V − r)` at the centre and swings by `2(V − r)`, so the loop
//! opens by `2w Σ min(rᵢ, V − rᵢ)` against a swing of `2V − 2w Σ rᵢ`;
//! `fraction` is that ratio, which fixes w. Smaller cycles engage only
//! the operators whose threshold they exceed: less hysteresis, lower gain.

use profile_bounds::{Bound, Bounded};
use serde::{Deserialize, Serialize};

/// Most play operators a model may have.
pub const MAX_OPERATORS: usize = 64;
/// Widest loop a model may have (opening over swing): far beyond any piezo.
pub const MAX_FRACTION: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HysteresisParams {
    /// Loop opening at the centre over the swing, for a cycle over the full
    /// stroke (0: off, as in the paper profile; piezo stacks: 0.10–0.15).
    pub fraction: f64,
    /// The full stroke in volts of drive, peak to peak.
    pub full_stroke_v: f64,
    /// Play operators (1 to `MAX_OPERATORS`): more give a smoother loop.
    pub operators: usize,
}

/// The range of each of its numbers.
impl Bounded for HysteresisParams {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("fraction", 0.0, MAX_FRACTION),
        Bound::new("full_stroke_v", 1e-3, 2000.0),
        Bound::new("operators", 1.0, MAX_OPERATORS as f64),
    ];
}

impl Default for HysteresisParams {
    fn default() -> Self {
        Self { fraction: 0.0, full_stroke_v: 20.0, operators: 16 }
    }
}

/// The operator's state: one play output per threshold.
#[derive(Debug, Clone)]
pub struct Hysteresis {
    centre_v: f64,
    linear_weight: f64,
    operator_weight: f64,
    /// Sized at construction; `step` never allocates.
    thresholds_v: Vec<f64>,
    plays_v: Vec<f64>,
}

impl Hysteresis {
    /// `None` when `fraction` is 0 (off); `Err` names the bad field.
    pub fn new(p: &HysteresisParams, centre_v: f64) -> Result<Option<Self>, &'static str> {
        if !(p.fraction.is_finite() && (0.0..=MAX_FRACTION).contains(&p.fraction)) {
            return Err("nanopositioner.hysteresis.fraction");
        }
        if !(p.full_stroke_v.is_finite() && p.full_stroke_v > 0.0) {
            return Err("nanopositioner.hysteresis.full_stroke_v");
        }
        if !(1..=MAX_OPERATORS).contains(&p.operators) {
            return Err("nanopositioner.hysteresis.operators");
        }
        if p.fraction == 0.0 {
            return Ok(None);
        }
        let n = p.operators;
        let half_stroke_v = p.full_stroke_v / 2.0;
        let thresholds_v: Vec<f64> = (1..=n).map(|i| (i as f64 - 0.5) / n as f64 * half_stroke_v).collect();
        let opening: f64 = thresholds_v.iter().map(|r| 2.0 * r.min(half_stroke_v - r)).sum();
        let shrink: f64 = thresholds_v.iter().map(|r| 2.0 * r).sum();
        let w = 2.0 * half_stroke_v * p.fraction / (opening + p.fraction * shrink);
        Ok(Some(Self {
            centre_v,
            linear_weight: 1.0 - n as f64 * w,
            operator_weight: w,
            thresholds_v,
            plays_v: vec![0.0; n],
        }))
    }

    /// One sample: the amplifier voltage in, the effective voltage out.
    #[inline]
    pub fn step(&mut self, v: f64) -> f64 {
        let x = v - self.centre_v;
        let mut sum = 0.0;
        for (play, r) in self.plays_v.iter_mut().zip(&self.thresholds_v) {
            *play = play.clamp(x - r, x + r);
            sum += *play;
        }
        self.centre_v + self.linear_weight * x + self.operator_weight * sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two cycles of a triangle of `n` samples each; the second, settled one.
    fn cycle_of(h: &mut Hysteresis, amplitude_v: f64, n: usize) -> Vec<(f64, f64)> {
        let v = control_core::iic::triangle_nm(2 * n, n as f64, 1.0, amplitude_v);
        v.iter().map(|&v| (v, h.step(v))).skip(n).collect()
    }

    fn cycle(h: &mut Hysteresis, amplitude_v: f64) -> Vec<(f64, f64)> {
        cycle_of(h, amplitude_v, 400)
    }

    /// The loop's opening at the centre (input 0) and its output swing.
    fn opening_and_swing(loop_: &[(f64, f64)]) -> (f64, f64) {
        let span = |ys: &mut dyn Iterator<Item = f64>| {
            let (lo, hi) = ys.fold((f64::MAX, f64::MIN), |(lo, hi), y| (lo.min(y), hi.max(y)));
            hi - lo
        };
        let opening = span(&mut loop_.iter().filter(|(v, _)| v.abs() < 1e-9).map(|(_, y)| *y));
        (opening, span(&mut loop_.iter().map(|(_, y)| *y)))
    }

    #[test]
    fn a_full_stroke_cycle_opens_by_the_fraction_of_its_swing() {
        let p = HysteresisParams { fraction: 0.12, full_stroke_v: 20.0, operators: 16 };
        let mut h = Hysteresis::new(&p, 0.0).unwrap().unwrap();
        let loop_ = cycle(&mut h, 10.0);
        let (opening, swing) = opening_and_swing(&loop_);
        assert!((opening / swing - 0.12).abs() < 1e-9, "opening {opening} V of a {swing} V swing");
        // Rate independence: at half the speed, every other sample is the same loop.
        let mut h2 = Hysteresis::new(&p, 0.0).unwrap().unwrap();
        let slow: Vec<(f64, f64)> = cycle_of(&mut h2, 10.0, 800).into_iter().step_by(2).collect();
        assert_eq!(slow, loop_);
    }

    #[test]
    fn a_small_cycle_has_less_hysteresis_and_off_is_none() {
        let p = HysteresisParams { fraction: 0.12, full_stroke_v: 20.0, operators: 16 };
        let mut h = Hysteresis::new(&p, 0.0).unwrap().unwrap();
        let (opening, swing) = opening_and_swing(&cycle(&mut h, 2.0));
        assert!(opening > 0.0 && opening / swing < 0.06, "±2 V: opening {opening} V of a {swing} V swing");
        assert!(Hysteresis::new(&HysteresisParams::default(), 0.0).unwrap().is_none());
        assert!(Hysteresis::new(&HysteresisParams { fraction: f64::NAN, ..p }, 0.0).is_err());
        assert!(Hysteresis::new(&HysteresisParams { operators: 0, ..p }, 0.0).is_err());
    }
}
