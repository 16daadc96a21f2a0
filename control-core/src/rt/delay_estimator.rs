use super::FilterError;

/// What the estimator made of one sample of the repetitive variable α.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DelayEstimate {
    /// α has not yet advanced one period `P_α` from its start: no delay yet.
    WarmingUp,
    /// `N(α_k) = k − k*(α_k)` inside the designed `[m, M]`.
    InRange(usize),
    /// The raw delay lay outside `[m, M]` and was clamped to `used`.
    Clamped { raw: usize, used: usize },
}

impl DelayEstimate {
    /// The delay to use this sample, if any.
    pub fn samples(self) -> Option<usize> {
        match self {
            DelayEstimate::WarmingUp => None,
            DelayEstimate::InRange(n) => Some(n),
            DelayEstimate::Clamped { used, .. } => Some(used),
        }
    }
}

/// How finely the memory-loop delay is resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DelayResolution {
    /// Eq. (7) as printed: N = k − k*, k* the nearest past sample.
    NearestSample,
    /// Eq. (5) on the sampled α: k* interpolated linearly between the two
    /// samples that bracket `α_k − P_α`, and the memory read between two
    /// samples. A whole-sample N misreads a period of, say, 3147.4 samples
    /// by up to half a sample every period; at the sixth harmonic of the
    /// walking piezo that alone leaves ≈0.35 nm. Reading `λ q_{k−n} +
    /// (1 − λ) q_{k−n−1}` with n, n + 1 in [m, M] keeps Theorem 3's bound:
    /// `‖v_k‖² ≤ λ‖q_{k−n}‖² + (1 − λ)‖q_{k−n−1}‖² ≤ Σ_{l=m}^{M} ‖q_{k−l}‖²`,
    /// the only step of the proof that uses the delay, so criterion (8)
    /// covers it unchanged.
    #[default]
    Interpolated,
}

impl DelayResolution {
    pub fn name(self) -> &'static str {
        match self {
            DelayResolution::NearestSample => "nearest-sample",
            DelayResolution::Interpolated => "interpolated",
        }
    }
}

impl core::str::FromStr for DelayResolution {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let all = [DelayResolution::NearestSample, DelayResolution::Interpolated];
        crate::parse_named(s, &all, DelayResolution::name, "delay resolution")
    }
}

/// Anomalies of the α sequence, counted since construction or reset.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AlphaAnomalies {
    /// Samples where α did not increase (held at its running maximum).
    pub not_increasing: u64,
    /// Samples where α was NaN or infinite (held as well).
    pub non_finite: u64,
    /// Samples whose delay had to be clamped to `[m, M]`.
    pub clamped: u64,
}

/// On-line delay `N(α_k) = k − k*(α_k)` of delay-varying repetitive control,
/// eqs. (6)–(7): `k*` is the past sample whose α is closest to `α_k − P_α`.
///
/// Because α is strictly increasing, so is the target `α_k − P_α`, and `k*`
/// never moves back: a pointer that only advances finds it in amortised O(1)
/// per sample, whatever N is. The history is a ring of `M + 2` samples.
///
/// α must be strictly increasing (take −α for reversed motion). A sample that
/// does not increase, or is not finite, is replaced by the running maximum and
/// counted, so the estimate stays defined (N then grows while α stalls, and is
/// clamped to M) and the caller's supervisor can see the anomaly.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct DelayEstimator {
    period: f64,
    min_samples: usize,
    max_samples: usize,
    history: Vec<f64>,
    /// Absolute index of the newest sample; `None` before the first.
    k: Option<u64>,
    start: f64,
    /// Absolute index of the last sample with α ≤ target (candidate k*).
    pointer: u64,
    anomalies: AlphaAnomalies,
    /// This sample's delay with k* interpolated (see [`DelayResolution`]).
    interpolated: f64,
}

impl DelayEstimator {
    /// `period` is `P_α` (2π for the walking piezo's legs); `[min, max]` is
    /// the designed delay range `[m, M]` in samples.
    pub fn new(period: f64, min_samples: usize, max_samples: usize) -> Result<Self, FilterError> {
        let invalid = |reason: String| FilterError::Invalid { what: "delay estimator", reason };
        if !(period.is_finite() && period > 0.0) {
            return Err(invalid(format!("repetitive period P_α = {period} must be finite and > 0")));
        }
        if min_samples == 0 || max_samples < min_samples {
            return Err(invalid(format!("delay range [{min_samples}, {max_samples}] must have 0 < m ≤ M")));
        }
        Ok(Self {
            period,
            min_samples,
            max_samples,
            history: vec![0.0; max_samples + 2],
            k: None,
            start: 0.0,
            pointer: 0,
            anomalies: AlphaAnomalies::default(),
            interpolated: 0.0,
        })
    }

    /// The bytes [`new`](Self::new) allocates for a range up to `max_samples`: one period of α.
    pub const fn bytes(max_samples: usize) -> u64 {
        (max_samples as u64 + 2) * size_of::<f64>() as u64
    }

    pub fn range(&self) -> (usize, usize) {
        (self.min_samples, self.max_samples)
    }

    /// A new `[m, M]` within the history this estimator was built for
    /// (`M ≤` the original M); the history is kept.
    pub fn set_range(&mut self, min_samples: usize, max_samples: usize) -> Result<(), FilterError> {
        if min_samples == 0 || max_samples < min_samples || max_samples + 2 > self.history.len() {
            return Err(FilterError::Invalid {
                what: "delay estimator",
                reason: format!(
                    "range [{min_samples}, {max_samples}] must have 0 < m ≤ M ≤ {}",
                    self.history.len() - 2
                ),
            });
        }
        self.min_samples = min_samples;
        self.max_samples = max_samples;
        Ok(())
    }

    /// The last sample's delay with k* interpolated linearly between the
    /// two samples bracketing `α_k − P_α` (unclamped; meaningful once
    /// [`update`](Self::update) returned a delay).
    pub fn interpolated_samples(&self) -> f64 {
        self.interpolated
    }

    pub fn anomalies(&self) -> AlphaAnomalies {
        self.anomalies
    }

    /// Forgets the history: the next sample starts a new warm-up.
    pub fn reset(&mut self) {
        self.k = None;
        self.pointer = 0;
        self.anomalies = AlphaAnomalies::default();
    }

    #[inline]
    fn at(&self, index: u64) -> f64 {
        self.history[(index % self.history.len() as u64) as usize]
    }

    /// Takes `α_k` and returns the delay for sample k. O(1) amortised.
    #[inline]
    pub fn update(&mut self, alpha: f64) -> DelayEstimate {
        let k = match self.k {
            None => {
                let a = if alpha.is_finite() { alpha } else { 0.0 };
                self.k = Some(0);
                self.start = a;
                self.pointer = 0;
                self.history[0] = a;
                return DelayEstimate::WarmingUp;
            }
            Some(prev) => prev + 1,
        };
        let newest = self.at(k - 1);
        let alpha = if !alpha.is_finite() {
            self.anomalies.non_finite += 1;
            newest
        } else if alpha <= newest {
            self.anomalies.not_increasing += 1;
            newest
        } else {
            alpha
        };
        self.k = Some(k);
        let len = self.history.len();
        self.history[(k % len as u64) as usize] = alpha;
        if alpha - self.start < self.period {
            return DelayEstimate::WarmingUp;
        }

        let target = alpha - self.period;
        let oldest = (k + 1).saturating_sub(len as u64);
        self.pointer = self.pointer.max(oldest);
        while self.pointer < k && self.at(self.pointer + 1) <= target {
            self.pointer += 1;
        }
        // k* is the pointer or its successor, whichever lies closer (ties: the earlier, as argmin).
        let p = self.pointer;
        let k_star = if p < k && (self.at(p + 1) - target).powi(2) < (self.at(p) - target).powi(2) { p + 1 } else { p };
        let raw = (k - k_star) as usize;
        // α_p ≤ target < α_{p+1} (strictly increasing): the fraction lies in [0, 1).
        self.interpolated = if p < k {
            let (before, after) = (self.at(p), self.at(p + 1));
            (k - p) as f64 - (target - before) / (after - before)
        } else {
            raw as f64
        };
        if (self.min_samples..=self.max_samples).contains(&raw) {
            DelayEstimate::InRange(raw)
        } else {
            self.anomalies.clamped += 1;
            DelayEstimate::Clamped { raw, used: raw.clamp(self.min_samples, self.max_samples) }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator for the randomised tests.
    fn lcg(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// eq. (6) literally: argmin over the whole history.
    fn brute_force(alphas: &[f64], k: usize, period: f64) -> usize {
        let target = alphas[k] - period;
        let mut best = 0;
        for l in 0..=k {
            if (alphas[l] - target).powi(2) < (alphas[best] - target).powi(2) {
                best = l;
            }
        }
        k - best
    }

    #[test]
    fn matches_brute_force_argmin_on_random_increasing_sequences() {
        let mut seed = 7;
        for trial in 0..20 {
            let period = 2.0 * std::f64::consts::PI;
            // Steps with a mean giving N ≈ 200 and a wide spread.
            let mean_step = period / 200.0;
            let spread = 0.2 + 1.6 * (trial as f64 / 20.0);
            let n = 3000;
            let mut alphas = vec![0.5 * trial as f64];
            for _ in 1..n {
                let step = mean_step * (1.0 + spread * (lcg(&mut seed) - 0.5)).max(1e-3);
                alphas.push(alphas.last().unwrap() + step);
            }
            let mut est = DelayEstimator::new(period, 1, 5000).unwrap();
            for k in 0..n {
                let e = est.update(alphas[k]);
                if alphas[k] - alphas[0] < period {
                    assert_eq!(e, DelayEstimate::WarmingUp, "trial {trial}, k {k}");
                } else {
                    assert_eq!(e, DelayEstimate::InRange(brute_force(&alphas, k, period)), "trial {trial}, k {k}");
                }
            }
            assert_eq!(est.anomalies(), AlphaAnomalies::default());
        }
    }

    #[test]
    fn interpolation_recovers_a_fractional_period() {
        // α advances P/100.25 per sample: the nearest sample says 100 every
        // time, a quarter sample short; the interpolated delay is 100.25.
        let period = 1.0;
        let mut est = DelayEstimator::new(period, 50, 200).unwrap();
        let mut whole = std::collections::BTreeSet::new();
        for k in 0..1000 {
            let n = est.update(k as f64 * period / 100.25).samples();
            if k > 200 {
                whole.insert(n.unwrap());
                assert!((est.interpolated_samples() - 100.25).abs() < 1e-9, "k {k}: {}", est.interpolated_samples());
            }
        }
        assert_eq!(whole.into_iter().collect::<Vec<_>>(), vec![100]);
    }

    #[test]
    fn clamps_to_designed_range_and_counts() {
        let mut est = DelayEstimator::new(1.0, 90, 110).unwrap();
        // 0.01 per sample: N = 100 in range; then 0.005 per sample: N → 200, clamped.
        let mut a = 0.0;
        let mut last = DelayEstimate::WarmingUp;
        for _ in 0..300 {
            a += 0.01;
            last = est.update(a);
        }
        assert_eq!(last, DelayEstimate::InRange(100));
        for _ in 0..300 {
            a += 0.005;
            last = est.update(a);
        }
        assert_eq!(last, DelayEstimate::Clamped { raw: 111, used: 110 }, "history holds M + 2 samples");
        assert!(est.anomalies().clamped > 0);
    }

    #[test]
    fn non_monotone_and_nan_alpha_are_held_and_counted() {
        let mut est = DelayEstimator::new(1.0, 1, 1000).unwrap();
        for i in 0..150 {
            est.update(i as f64 * 0.01);
        }
        let before = est.update(1.5);
        assert_eq!(before, DelayEstimate::InRange(100));
        est.update(1.4); // going back
        est.update(f64::NAN);
        let a = est.anomalies();
        assert_eq!((a.not_increasing, a.non_finite), (1, 1));
        // Held at 1.5 for two samples: N grows by two.
        assert_eq!(est.update(1.5 + 1e-9), DelayEstimate::InRange(103));
    }

    #[test]
    fn rejects_bad_construction() {
        assert!(DelayEstimator::new(0.0, 1, 10).is_err());
        assert!(DelayEstimator::new(-1.0, 1, 10).is_err());
        assert!(DelayEstimator::new(f64::NAN, 1, 10).is_err());
        assert!(DelayEstimator::new(1.0, 10, 9).is_err());
        assert!(DelayEstimator::new(1.0, 0, 9).is_err());
    }
}
