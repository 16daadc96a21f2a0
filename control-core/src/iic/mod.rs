//! Robust iterative inversion-based control (de Rozario, Fleming, Oomen):
//! trial-based feed-forward learned per DFT bin,
//! `U ← φ(U + ρ G_m⁻¹ E)`, with G_m identified from a PRBS experiment.
//!
//! * [`IicTrial`] — run time, per sample at 20 kHz: feedback + playback + capture.
//! * [`IicUpdater`] — between trials: the FFT update over preallocated buffers.
//! * [`identify`], [`prbs_mls`] — the identification experiment.
//! * [`Tuner`] — automated per-bin choice of ρ and φ (Sect. 3.4's rules).
//! * [`NanopositionerPlant`], [`FeedbackControllerParams`] — the paper's stage.
//! * [`triangle_nm`], [`raster_staircase_nm`] — a raster's fast and slow axes.

mod ident;
mod plant;
mod trial;
mod tuner;
mod update;

pub use ident::{Identified, identify, prbs_mls, prbs_mls_bytes};
pub use plant::{FeedbackControllerParams, NanopositionerPlant};
pub use trial::{IicTrial, TrialPhase};
pub use tuner::{Tuner, TuningEvent};
pub use update::{IicError, IicUpdater, UpdateOutcome};

use crate::C64;

/// A triangle of `amplitude_nm` at `f_hz` over `n` samples, starting at 0
/// rising, as a scan from the centre does.
pub fn triangle_nm(n: usize, sample_rate_hz: f64, f_hz: f64, amplitude_nm: f64) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let p = (k as f64 * f_hz / sample_rate_hz).fract();
            let tri = if p < 0.25 {
                4.0 * p
            } else if p < 0.75 {
                2.0 - 4.0 * p
            } else {
                4.0 * p - 4.0
            };
            amplitude_nm * tri
        })
        .collect()
}

/// A bidirectional raster's slow axis over one trial of `n` samples: with
/// `lines` lines per image, one line per period of `f_hz`, the axis steps
/// through the lines upwards (one image), then back down through them (the
/// next image), so a trial of `2 · lines` periods repeats exactly and the
/// learning sees a periodic reference. Each step is a raised cosine over
/// `step_samples` (at most half a period), centred where `triangle_nm`'s
/// fast axis turns at its minimum (three quarters into the period). The
/// image is centred on 0: from `−half_height_nm` to `+half_height_nm`.
pub fn raster_staircase_nm(
    n: usize,
    sample_rate_hz: f64,
    f_hz: f64,
    lines: usize,
    half_height_nm: f64,
    step_samples: usize,
) -> Vec<f64> {
    let period = sample_rate_hz / f_hz;
    let pitch = if lines > 1 { 2.0 * half_height_nm / (lines - 1) as f64 } else { 0.0 };
    let cycle = 2 * lines.max(1);
    // Line j of the trial (0 ≤ j < 2·lines): up through the lines, then down.
    let level = |j: usize| {
        let j = j % cycle;
        let line = if j < lines { j } else { cycle - 1 - j };
        line as f64 * pitch - half_height_nm
    };
    let width = step_samples.max(1) as f64;
    (0..n)
        .map(|k| {
            let j = (k as f64 / period).floor() as usize;
            let t = k as f64 - j as f64 * period - 0.75 * period;
            // Before this period's step, the step of the one before may still run.
            let (from, to, t) = if t < -width / 2.0 {
                (level(j + cycle - 1), level(j), t + period)
            } else {
                (level(j), level(j + 1), t)
            };
            let s = ((t + width / 2.0) / width).clamp(0.0, 1.0);
            from + (to - from) * (1.0 - (std::f64::consts::PI * s).cos()) / 2.0
        })
        .collect()
}

/// Predicted convergence rate `γ = |φ (1 − ρ Δ)|` (eq. (24)).
pub fn convergence_rate(phi: f64, rho: f64, delta: C64) -> f64 {
    (phi * (C64::new(1.0, 0.0) - rho * delta)).norm()
}

/// Converged error `E∞ = (1 − φ) R / (1 − φ (1 − ρ Δ))` (eq. (22)).
pub fn converged_error(phi: f64, rho: f64, delta: C64, r: C64) -> C64 {
    let one = C64::new(1.0, 0.0);
    (1.0 - phi) * r / (one - phi * (one - rho * delta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_raster_steps_once_per_period_up_then_down_and_repeats() {
        // 3 lines of 4-sample periods, steps of 2 samples: a trial of 24.
        let r = raster_staircase_nm(48, 4.0, 1.0, 3, 100.0, 2);
        let line_levels: Vec<f64> = (0..6).map(|j| r[4 * j + 1]).collect();
        assert_eq!(line_levels, [-100.0, 0.0, 100.0, 100.0, 0.0, -100.0]);
        assert_eq!(r[..24], r[24..], "a trial repeats exactly");
        // Line 0 → 1: the step is centred at 3, half-way there; none at the top.
        assert!((r[3] - -50.0).abs() < 1e-9 && (r[4] - 0.0).abs() < 1e-9, "{r:?}");
        assert!(r[9..13].iter().all(|&v| v == 100.0), "{r:?}");
        assert!(r.windows(2).all(|w| (w[1] - w[0]).abs() <= 100.0), "no step is taken at once");
        let (lo, hi) = r.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        assert_eq!((lo, hi), (-100.0, 100.0));
    }

    #[test]
    fn paper_example_1() {
        // Δ = 1/2, ρ = 2: γ = 0. Δ = −1/2: γ < 1 needs φ < 1/2.
        assert_eq!(convergence_rate(1.0, 2.0, C64::new(0.5, 0.0)), 0.0);
        assert!(convergence_rate(0.49, 2.0, C64::new(-0.5, 0.0)) < 1.0);
        assert!(convergence_rate(0.51, 2.0, C64::new(-0.5, 0.0)) > 1.0);
        // φ = 1 rejects perfectly; φ < 1 leaves a fraction of R.
        assert_eq!(converged_error(1.0, 0.6, C64::new(1.0, 0.0), C64::new(1.0, 0.0)).norm(), 0.0);
        let e = converged_error(0.5, 0.6, C64::new(1.0, 0.0), C64::new(1.0, 0.0));
        assert!((e.norm() - 0.5 / 0.8).abs() < 1e-12);
    }
}
