use super::FilterError;

/// Second-order tracking filter (α-β tracker) for the memory-loop delay.
///
/// Why: in closed loop the leg angle α is the integral of the control, so
/// the raw N(α_k) of eqs. (6)–(7) responds within a few samples to the RC's
/// own output. Where the learned signal is steep, that makes a fast inner
/// loop (RC output → α → N → read position → RC output) which the stability
/// proof, treating N as exogenous, does not cover; with L after the memory
/// (whose high-frequency gain on the noise reaches α) it keeps DVRC far from
/// its converged error. The true leg period varies slowly (step-size drift
/// along the stroke, velocity changes, and within a leg cycle at the leg
/// frequency), so a tracker of about the leg frequency (default 2 Hz; 1–5 Hz
/// give the same error) keeps what DVRC needs and cuts the inner loop, which
/// lives at tens of hertz and above. The tracker is type 2: a steadily
/// drifting N is followed without lag.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct DelaySmoother {
    gain_position: f64,
    gain_rate: f64,
    estimate: Option<(f64, f64)>,
}

impl DelaySmoother {
    /// Critically damped, natural frequency `bandwidth_hz`.
    pub fn new(bandwidth_hz: f64, sample_rate_hz: f64) -> Result<Self, FilterError> {
        let ok = bandwidth_hz.is_finite()
            && bandwidth_hz > 0.0
            && sample_rate_hz.is_finite()
            && bandwidth_hz < sample_rate_hz / 20.0;
        if !ok {
            return Err(FilterError::Invalid {
                what: "delay smoother",
                reason: format!("bandwidth {bandwidth_hz} Hz must lie in (0, f_s/20) for f_s = {sample_rate_hz} Hz"),
            });
        }
        let w = 2.0 * std::f64::consts::PI * bandwidth_hz / sample_rate_hz;
        Ok(Self { gain_position: 2.0 * w, gain_rate: w * w, estimate: None })
    }

    /// Feeds the raw delay, returns the tracked delay (fractional samples).
    #[inline]
    pub fn update(&mut self, raw: f64) -> f64 {
        let (n, rate) = match self.estimate {
            None => (raw, 0.0),
            Some((n, rate)) => {
                let predicted = n + rate;
                let r = raw - predicted;
                (predicted + self.gain_position * r, rate + self.gain_rate * r)
            }
        };
        self.estimate = Some((n, rate));
        n.max(0.0)
    }

    pub fn reset(&mut self) {
        self.estimate = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_a_drifting_delay_without_lag() {
        let mut s = DelaySmoother::new(0.5, 4000.0).unwrap();
        let mut out = 0i64;
        for k in 0..200_000u64 {
            // 3000 + 12 samples per second of drift.
            out = s.update((3000 + k * 12 / 4000) as f64).round() as i64;
        }
        let truth = 3000 + 200_000 * 12 / 4000;
        assert!((out - truth as i64).abs() <= 1, "{out} vs {truth}");
    }

    #[test]
    fn attenuates_fast_fluctuations_as_designed() {
        let mut s = DelaySmoother::new(0.5, 4000.0).unwrap();
        let mut worst = 0i64;
        for k in 0..100_000 {
            // ±100 samples at 5 Hz on top of 3100.
            let raw = (3100.0 + 100.0 * (2.0 * std::f64::consts::PI * 5.0 * k as f64 / 4000.0).sin()).trunc();
            let n = s.update(raw).round() as i64;
            if k > 40_000 {
                worst = worst.max((n - 3100).abs());
            }
        }
        // Far above its bandwidth the tracker rolls off as 2 f_n / f: 0.2 at 5 Hz.
        assert!((15..=22).contains(&worst), "fluctuation passed: ±{worst}");
    }

    #[test]
    fn rejects_bad_bandwidth() {
        assert!(DelaySmoother::new(0.0, 4000.0).is_err());
        assert!(DelaySmoother::new(500.0, 4000.0).is_err());
        assert!(DelaySmoother::new(f64::NAN, 4000.0).is_err());
    }
}
