use serde::Serialize;

use super::freq::crossing;
use super::{DesignError, DiscreteTf, Poly, lin_grid};
use crate::C64;

/// The designed range `[m, M]` of the repetitive delay, in samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct DelayRange {
    pub min_samples: usize,
    pub max_samples: usize,
}

impl DelayRange {
    pub fn new(min_samples: usize, max_samples: usize) -> Result<Self, DesignError> {
        if max_samples < min_samples {
            return Err(DesignError::param("delay range", format!("M = {max_samples} is below m = {min_samples}")));
        }
        Ok(Self { min_samples, max_samples })
    }

    /// `1/√(M − m + 1)`: the ℓ₂ gain bound of the varying delay (Theorem 3).
    pub fn bound(&self) -> f64 {
        1.0 / ((self.max_samples - self.min_samples + 1) as f64).sqrt()
    }
}

/// Grid points per half-width of the narrowest feature of the curve: a
/// peak then lies at most 1/8 of its half-width from a grid point, where a
/// resonance is at most 0.07 dB below its top.
const POINTS_PER_HALF_WIDTH: f64 = 4.0;

/// The finest grid a design may need (≈ 0.002 Hz at 4 kHz). A design whose
/// features are narrower than this grid resolves is refused, not checked
/// on a grid that would miss them.
pub const MAX_GRID_POINTS: usize = 1_000_001;

/// `1 − T(z)L(z)z^{l_d}` precomputed on a dense linear grid from DC to
/// Nyquist, so that checking a Q filter or a delay range — which the daemon
/// does for every parameter update — costs one FIR evaluation per point.
///
/// The grid is never coarser than the filters need ([`required_points`](Self::required_points)):
/// a profile may ask for a finer one, and a coarse one would pass a Q that
/// violates the criterion between two grid points.
#[derive(Debug, Clone)]
pub struct CriterionGrid {
    freqs_hz: Vec<f64>,
    ts_s: f64,
    one_minus_tl: Vec<C64>,
    max_q_taps: usize,
}

/// Result of criterion (8) `|Q(1 − T L z^{l_d})| < 1/√(M − m + 1)` on the grid.
#[derive(Debug, Clone, Serialize)]
pub struct CriterionReport {
    pub bound: f64,
    pub bound_db: f64,
    pub peak: f64,
    pub peak_db: f64,
    pub peak_hz: f64,
    /// `bound_db − peak_db`: positive when the criterion holds.
    pub margin_db: f64,
    pub holds: bool,
    /// Lowest frequency (interpolated) where the curve exceeds the bound.
    pub first_violation_hz: Option<f64>,
    /// `|Q(1 − T L z^{l_d})|` on the grid, in dB.
    #[serde(skip)]
    pub curve_db: Vec<f64>,
}

impl CriterionReport {
    /// The bytes a report on a grid of `points` allocates: its curve.
    pub const fn bytes(points: usize) -> u64 {
        points as u64 * size_of::<f64>() as u64
    }
}

impl CriterionGrid {
    /// The bytes a grid of `points` allocates: the frequencies and 1 − TL.
    pub const fn bytes(points: usize) -> u64 {
        points as u64 * (size_of::<f64>() + size_of::<C64>()) as u64
    }

    /// The grid for `T` and `L`, with at least `min_points` points and as
    /// many as a Q of up to `q_taps` taps and the poles and zeros of T and
    /// L need. `T` must be stable (condition (a): the poles of S̄ are those of T).
    pub fn new(
        t: &DiscreteTf,
        l: &DiscreteTf,
        preview_samples: usize,
        min_points: usize,
        q_taps: usize,
    ) -> Result<Self, DesignError> {
        t.same_rate(l)?;
        t.check_stable("closed loop T (condition (a) of criterion (8))")?;
        let points = min_points.max(Self::required_points(t, l, preview_samples, q_taps)?);
        if points > MAX_GRID_POINTS {
            return Err(DesignError::param(
                "criterion grid",
                format!("{points} points are needed to resolve T, L and Q, more than the {MAX_GRID_POINTS} allowed"),
            ));
        }
        let ts_s = t.ts_s();
        let freqs_hz = lin_grid(0.0, 0.5 / ts_s, points)?;
        let one_minus_tl = freqs_hz
            .iter()
            .map(|&f| {
                let lead = C64::from_polar(1.0, 2.0 * std::f64::consts::PI * f * ts_s * preview_samples as f64);
                C64::new(1.0, 0.0) - t.eval_hz(f) * l.eval_hz(f) * lead
            })
            .collect::<Vec<_>>();
        if one_minus_tl.iter().any(|v| !(v.re.is_finite() && v.im.is_finite())) {
            return Err(DesignError::Numerical("T·L is not finite on the unit circle".into()));
        }
        let max_q_taps = ((points - 1) as f64 / (2.0 * POINTS_PER_HALF_WIDTH)) as usize;
        Ok(Self { freqs_hz, ts_s, one_minus_tl, max_q_taps })
    }

    /// The fewest DC-to-Nyquist points that resolve `|Q(1 − T L z^{l_d})|`
    /// for a Q of up to `q_taps` taps. Each feature of the curve must be
    /// spanned by [`POINTS_PER_HALF_WIDTH`] points per half-width:
    /// - a pole or zero of T or L at radius r makes a peak or notch of
    ///   half-width `|1 − r|·f_s/2π`;
    /// - a polynomial of degree n in z⁻¹ (Q's taps, or T·L with its
    ///   preview) oscillates at most every `f_s/n`: half-width `f_s/2n`.
    ///
    /// Roots on the circle (|1 − r| < 10⁻⁹, such as Tustin's zeros at z = −1)
    /// are exact notches, never peaks, and are left to the degree rule.
    pub fn required_points(
        t: &DiscreteTf,
        l: &DiscreteTf,
        preview_samples: usize,
        q_taps: usize,
    ) -> Result<usize, DesignError> {
        let fs = 1.0 / t.ts_s();
        let degree = t.num().degree() + t.den().degree() + l.num().degree() + l.den().degree() + preview_samples;
        let mut half_width_hz = fs / (2.0 * degree.max(q_taps).max(1) as f64);
        for root in [t.poles()?, t.zeros()?, l.poles()?, l.zeros()?].iter().flatten() {
            let distance = (1.0 - root.norm()).abs();
            if distance > 1e-9 {
                half_width_hz = half_width_hz.min(distance * fs / (2.0 * std::f64::consts::PI));
            }
        }
        let spacing_hz = half_width_hz / POINTS_PER_HALF_WIDTH;
        let points = (0.5 * fs / spacing_hz).ceil() + 1.0;
        Ok(if points.is_finite() && points < usize::MAX as f64 { points as usize } else { usize::MAX })
    }

    pub fn freqs_hz(&self) -> &[f64] {
        &self.freqs_hz
    }

    /// The longest Q this grid resolves.
    pub fn max_q_taps(&self) -> usize {
        self.max_q_taps
    }

    /// Criterion (8) for the FIR `q_taps` (`None`: without Q, i.e. Q = 1).
    pub fn evaluate(&self, q_taps: Option<&[f64]>, range: DelayRange) -> Result<CriterionReport, DesignError> {
        self.evaluate_scaled(q_taps, range, 1.0)
    }

    /// [`evaluate`](Self::evaluate) with the curve multiplied by `gain`:
    /// `Σ|wᵢ|` makes it the high-order RC's sufficient condition from (4).
    pub fn evaluate_scaled(
        &self,
        q_taps: Option<&[f64]>,
        range: DelayRange,
        gain: f64,
    ) -> Result<CriterionReport, DesignError> {
        if let Some(q) = q_taps
            && (q.is_empty() || q.iter().any(|v| !v.is_finite()))
        {
            return Err(DesignError::param("Q taps", "must be non-empty and finite"));
        }
        if let Some(q) = q_taps
            && q.len() > self.max_q_taps
        {
            return Err(DesignError::param(
                "Q taps",
                format!(
                    "{} taps are more than the {}-point criterion grid resolves ({}): raise design.criterion_grid_points",
                    q.len(),
                    self.freqs_hz.len(),
                    self.max_q_taps
                ),
            ));
        }
        let q = q_taps.map(|taps| Poly::new(taps.to_vec()));
        let mags: Vec<f64> = self
            .freqs_hz
            .iter()
            .zip(&self.one_minus_tl)
            .map(|(&f, v)| {
                let qv = q
                    .as_ref()
                    .map_or(1.0, |q| q.eval(C64::from_polar(1.0, -2.0 * std::f64::consts::PI * f * self.ts_s)).norm());
                gain * qv * v.norm()
            })
            .collect();
        let bound = range.bound();
        let (i_peak, &peak) = mags
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .ok_or_else(|| DesignError::Numerical("empty grid".into()))?;
        let db = |x: f64| 20.0 * x.log10();
        Ok(CriterionReport {
            bound,
            bound_db: db(bound),
            peak,
            peak_db: db(peak),
            peak_hz: self.freqs_hz[i_peak],
            margin_db: db(bound) - db(peak),
            holds: peak < bound,
            first_violation_hz: crossing(&self.freqs_hz, &mags, bound, true),
            curve_db: mags.iter().map(|&m| db(m)).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_for_paper_range_is_minus_22_6_db() {
        let r = DelayRange::new(2000, 2180).unwrap();
        assert!((20.0 * r.bound().log10() - (-22.58)).abs() < 0.01);
        assert!(DelayRange::new(10, 9).is_err());
        assert_eq!(DelayRange::new(5, 5).unwrap().bound(), 1.0);
    }

    #[test]
    fn perfect_inverse_meets_any_bound() {
        let ts = 1e-3;
        let t = DiscreteTf::new(vec![0.0, 0.5], vec![1.0, -0.5], ts).unwrap();
        let l = DiscreteTf::new(vec![1.0, -0.5], vec![0.5], ts).unwrap();
        let grid = CriterionGrid::new(&t, &l, 1, 501, 1).unwrap();
        let rep = grid.evaluate(None, DelayRange::new(0, 10_000).unwrap()).unwrap();
        assert!(rep.holds && rep.peak < 1e-12 && rep.first_violation_hz.is_none());
    }

    #[test]
    fn rejects_bad_q_and_unstable_t() {
        let ts = 1e-3;
        let t = DiscreteTf::new(vec![0.0, 0.5], vec![1.0, -0.5], ts).unwrap();
        let grid = CriterionGrid::new(&t, &t, 0, 11, 1).unwrap();
        let r = DelayRange::new(0, 1).unwrap();
        assert!(grid.evaluate(Some(&[]), r).is_err());
        assert!(grid.evaluate(Some(&[f64::NAN]), r).is_err());
        let unstable = DiscreteTf::new(vec![1.0], vec![1.0, -2.0], ts).unwrap();
        assert!(CriterionGrid::new(&unstable, &t, 0, 11, 1).is_err());
    }
}
