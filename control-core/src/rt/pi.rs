use super::FilterError;

/// PI feedback controller `K(s) = k (s + 2π f_zc) / s`, discretised by Tustin:
///
/// `K(z) = (b0 + b1 z⁻¹) / (1 − z⁻¹)`, `b0 = k (1 + ω Ts/2)`, `b1 = k (ω Ts/2 − 1)`,
/// with `ω = 2π f_zc`.
///
/// Realised as a proportional path plus a trapezoidal integrator, which is
/// the same transfer function but keeps the integrator as explicit state, so
/// output limits can stop it winding up (the integrator is held so that the
/// output sits at the limit).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Pi {
    kp: f64,
    /// `k ω Ts / 2`: weight of each of the two samples in the trapezoid.
    ki_half: f64,
    integrator: f64,
    e_prev: f64,
    limits: (f64, f64),
}

impl Pi {
    pub fn new(k: f64, f_zc_hz: f64, ts_s: f64) -> Result<Self, FilterError> {
        let invalid = |reason: String| FilterError::Invalid { what: "PI controller", reason };
        if !k.is_finite() {
            return Err(invalid(format!("gain k = {k} is not finite")));
        }
        if !(f_zc_hz.is_finite() && f_zc_hz >= 0.0) {
            return Err(invalid(format!("zero frequency {f_zc_hz} Hz must be finite and ≥ 0")));
        }
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(invalid(format!("sample time {ts_s} s must be finite and > 0")));
        }
        if f_zc_hz >= 0.5 / ts_s {
            return Err(invalid(format!(
                "zero frequency {f_zc_hz} Hz is not below the Nyquist frequency {} Hz",
                0.5 / ts_s
            )));
        }
        Ok(Self {
            kp: k,
            ki_half: ki_half(k, f_zc_hz, ts_s),
            integrator: 0.0,
            e_prev: 0.0,
            limits: (f64::NEG_INFINITY, f64::INFINITY),
        })
    }

    /// New gain and zero, keeping the integrator: the output moves by
    /// `Δk·e` at once (no integrator bump). Refuses what `new` refuses.
    /// The checks of [`new`](Self::new) without its messages, for the RT thread.
    pub fn check_gains(k: f64, f_zc_hz: f64, ts_s: f64) -> Result<(), &'static str> {
        let valid = k.is_finite() && f_zc_hz.is_finite() && f_zc_hz >= 0.0 && ts_s.is_finite() && ts_s > 0.0;
        if valid && f_zc_hz < 0.5 / ts_s { Ok(()) } else { Err("PI gains out of range") }
    }

    pub fn retune(&mut self, k: f64, f_zc_hz: f64, ts_s: f64) -> Result<(), &'static str> {
        Self::check_gains(k, f_zc_hz, ts_s)?;
        self.kp = k;
        self.ki_half = ki_half(k, f_zc_hz, ts_s);
        Ok(())
    }

    /// Clamps the output to `[lo, hi]` with anti-windup.
    pub fn with_output_limits(mut self, lo: f64, hi: f64) -> Result<Self, FilterError> {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(FilterError::Invalid {
                what: "PI controller",
                reason: format!("output limits [{lo}, {hi}] are not an interval"),
            });
        }
        self.limits = (lo, hi);
        Ok(self)
    }

    /// `(b0, b1)` of `K(z) = (b0 + b1 z⁻¹)/(1 − z⁻¹)`.
    pub fn coefficients(&self) -> (f64, f64) {
        (self.kp + self.ki_half, self.ki_half - self.kp)
    }

    /// One sample: error in, control out.
    #[inline]
    pub fn step(&mut self, e: f64) -> f64 {
        self.integrator += self.ki_half * (e + self.e_prev);
        self.e_prev = e;
        let u = self.kp * e + self.integrator;
        let (lo, hi) = self.limits;
        if u > hi {
            self.integrator = hi - self.kp * e;
            hi
        } else if u < lo {
            self.integrator = lo - self.kp * e;
            lo
        } else {
            u
        }
    }

    pub fn reset(&mut self) {
        self.reset_to_output(0.0);
    }

    /// Bumpless start: the next output for zero error is `u`.
    pub fn reset_to_output(&mut self, u: f64) {
        self.integrator = u;
        self.e_prev = 0.0;
    }
}

/// `k·ω_zc·Ts/2`: the Tustin integrator gain of `k (s + ω_zc)/s`.
fn ki_half(k: f64, f_zc_hz: f64, ts_s: f64) -> f64 {
    k * 2.0 * std::f64::consts::PI * f_zc_hz * ts_s / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_match_closed_form_tustin() {
        let (k, fzc, ts) = (2.8e-3, 5.0, 1.0 / 4000.0);
        let pi = Pi::new(k, fzc, ts).unwrap();
        let w = 2.0 * std::f64::consts::PI * fzc;
        let (b0, b1) = pi.coefficients();
        assert!((b0 - k * (1.0 + w * ts / 2.0)).abs() < 1e-18);
        assert!((b1 - k * (w * ts / 2.0 - 1.0)).abs() < 1e-18);
    }

    #[test]
    fn step_follows_difference_equation() {
        let mut pi = Pi::new(1.3, 20.0, 1e-3).unwrap();
        let (b0, b1) = pi.coefficients();
        let (mut u, mut e1) = (0.0, 0.0);
        for k in 0..100 {
            let e = (k as f64 * 0.17).cos();
            u += b0 * e + b1 * e1;
            e1 = e;
            assert!((pi.step(e) - u).abs() < 1e-12);
        }
    }

    #[test]
    fn limits_stop_windup() {
        let mut pi = Pi::new(1.0, 10.0, 1e-3).unwrap().with_output_limits(-1.0, 1.0).unwrap();
        for _ in 0..10_000 {
            assert!(pi.step(5.0) <= 1.0);
        }
        // Wound-up integrator would keep the output at the limit for long;
        // with anti-windup a negative error acts at once.
        assert!(pi.step(-0.5) < 1.0);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(Pi::new(f64::NAN, 5.0, 1e-3).is_err());
        assert!(Pi::new(1.0, 600.0, 1e-3).is_err());
        assert!(Pi::new(1.0, 5.0, 0.0).is_err());
        assert!(Pi::new(1.0, 5.0, 1e-3).unwrap().with_output_limits(1.0, -1.0).is_err());
    }
}
