//! Robust iterative inversion-based control (de Rozario, Fleming, Oomen):
//! trial-based feed-forward learned per DFT bin,
//! `U ← φ(U + ρ G_m⁻¹ E)`, with G_m identified from a PRBS experiment.
//!
//! * [`IicTrial`] — run time, per sample at 20 kHz: feedback + playback + capture.
//! * [`IicUpdater`] — between trials: the FFT update over preallocated buffers.
//! * [`identify`], [`prbs_mls`] — the identification experiment.
//! * [`Tuner`] — automated per-bin choice of ρ and φ (Sect. 3.4's rules).
//! * [`NanopositionerPlant`], [`FeedbackControllerParams`] — the paper's stage.

mod ident;
mod plant;
mod trial;
mod tuner;
mod update;

pub use ident::{Identified, identify, prbs_mls};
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
