use super::{FilterError, check_coefficients};

/// One second-order section
/// `(b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Biquad {
    pub b0: f64,
    pub b1: f64,
    pub b2: f64,
    pub a1: f64,
    pub a2: f64,
}

impl Biquad {
    /// Gain at z = 1, or `None` when a pole sits there (an integrator).
    pub fn dc_gain(&self) -> Option<f64> {
        let den = 1.0 + self.a1 + self.a2;
        (den.abs() > 1e-14).then(|| (self.b0 + self.b1 + self.b2) / den)
    }

    /// True when both poles lie inside or on the unit circle (the stability
    /// triangle of `1 + a1 z⁻¹ + a2 z⁻²`, closed so integrators pass).
    fn poles_not_outside(&self) -> bool {
        let tol = 1e-12;
        self.a2.abs() <= 1.0 + tol && self.a1.abs() <= 1.0 + self.a2 + tol
    }
}

/// Cascade of second-order sections in transposed direct form II, the
/// numerically sound form for high-order or lightly damped filters (a
/// single high-order polynomial in z⁻¹ loses its poles to rounding).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Sos {
    sections: Vec<Biquad>,
    state: Vec<[f64; 2]>,
    gain: f64,
}

impl Sos {
    /// `gain · Π sections`. Rejects non-finite coefficients and sections with
    /// a pole outside the unit circle.
    pub fn new(gain: f64, sections: Vec<Biquad>) -> Result<Self, FilterError> {
        check_coefficients("SOS gain", &[gain])?;
        for (i, s) in sections.iter().enumerate() {
            check_coefficients("SOS section", &[s.b0, s.b1, s.b2, s.a1, s.a2])?;
            if !s.poles_not_outside() {
                return Err(FilterError::Invalid {
                    what: "SOS section",
                    reason: format!("section {i} has a pole outside the unit circle: {s:?}"),
                });
            }
        }
        let state = vec![[0.0; 2]; sections.len()];
        Ok(Self { sections, state, gain })
    }

    /// Replaces gain and sections in place, keeping the state. Allocation-
    /// free: the section count must stay the same. On `Err` nothing changed.
    pub fn set_coefficients(&mut self, gain: f64, sections: &[Biquad]) -> Result<(), &'static str> {
        self.check_replacement(gain, sections)?;
        self.gain = gain;
        self.sections.copy_from_slice(sections);
        Ok(())
    }

    /// Whether [`set_coefficients`](Self::set_coefficients) would take these.
    pub fn check_replacement(&self, gain: f64, sections: &[Biquad]) -> Result<(), &'static str> {
        if sections.len() != self.sections.len() {
            return Err("SOS section count differs from the running filter's");
        }
        let finite = |s: &Biquad| [s.b0, s.b1, s.b2, s.a1, s.a2].iter().all(|c| c.is_finite());
        if !gain.is_finite() || !sections.iter().all(|s| finite(s) && s.poles_not_outside()) {
            return Err("SOS coefficients not finite or a pole outside the unit circle");
        }
        Ok(())
    }

    pub fn sections(&self) -> &[Biquad] {
        &self.sections
    }

    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// Filters one sample. O(sections), no allocation, no panic.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let mut v = self.gain * x;
        for (s, z) in self.sections.iter().zip(self.state.iter_mut()) {
            let y = s.b0 * v + z[0];
            z[0] = s.b1 * v - s.a1 * y + z[1];
            z[1] = s.b2 * v - s.a2 * y;
            v = y;
        }
        v
    }

    pub fn reset(&mut self) {
        self.state.fill([0.0; 2]);
    }

    /// State as if `x` had been applied for ever. From the first section with
    /// a pole at z = 1 on (no steady state exists), the state is zero.
    pub fn reset_to(&mut self, x: f64) {
        let mut v = self.gain * x;
        let mut settled = true;
        for (s, z) in self.sections.iter().zip(self.state.iter_mut()) {
            match s.dc_gain().filter(|_| settled) {
                Some(g) => {
                    let y = g * v;
                    z[1] = s.b2 * v - s.a2 * y;
                    z[0] = y - s.b0 * v;
                    v = y;
                }
                None => {
                    settled = false;
                    *z = [0.0; 2];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_pole(p: f64) -> Biquad {
        Biquad { b0: 1.0 - p, b1: 0.0, b2: 0.0, a1: -p, a2: 0.0 }
    }

    #[test]
    fn cascade_matches_difference_equation() {
        let mut f = Sos::new(2.0, vec![one_pole(0.5), one_pole(0.25)]).unwrap();
        let (mut y1, mut y2) = (0.0, 0.0);
        for k in 0..50 {
            let x = (k as f64 * 0.3).sin();
            y1 = 0.5 * y1 + 0.5 * 2.0 * x;
            y2 = 0.25 * y2 + 0.75 * y1;
            assert!((f.step(x) - y2).abs() < 1e-14);
        }
    }

    #[test]
    fn reset_to_is_steady_state() {
        let s = Biquad { b0: 0.2, b1: 0.3, b2: -0.1, a1: -1.2, a2: 0.5 };
        let mut f = Sos::new(1.5, vec![s, one_pole(0.9)]).unwrap();
        f.reset_to(2.0);
        let g = 1.5 * s.dc_gain().unwrap();
        for _ in 0..5 {
            assert!((f.step(2.0) - 2.0 * g).abs() < 1e-12);
        }
    }

    #[test]
    fn rejects_unstable_section() {
        let s = Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: 0.0, a2: -1.5 };
        assert!(matches!(Sos::new(1.0, vec![s]), Err(FilterError::Invalid { .. })));
        assert!(Sos::new(f64::NAN, vec![]).is_err());
    }
}
