//! Between trials: the per-bin robust-IIC update
//! `U_{i+1}(ω) = φ(ω) (U_i(ω) + ρ(ω) G_m⁻¹(ω) E_i(ω))` (eq. (20), sim-hal/MODELLING.md
//! erratum) on the DFT of the trial, with FFT plans and buffers allocated at
//! construction: an update allocates nothing.

use std::sync::Arc;

use rustfft::{Fft, FftPlanner};

use crate::C64;

/// Why an update or a gain change was refused. Nothing changed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IicError {
    #[error("{what} has {got} entries, the trial needs {want}")]
    WrongLength { what: &'static str, got: usize, want: usize },
    #[error("{what}[{bin}] = {value} is not finite")]
    NonFinite { what: &'static str, bin: usize, value: f64 },
    #[error("{what}[{bin}] = {value} lies outside {range}")]
    OutOfRange { what: &'static str, bin: usize, value: f64, range: &'static str },
    #[error("ρ[{bin}] = {rho} is non-zero where G_m is zero or unusable")]
    LearningOnZeroModel { bin: usize, rho: f64 },
    #[error("updates are halted after a diverging iteration; set new gains to resume")]
    Halted,
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// A new feed-forward was computed from the error.
    Updated { error_rms_nm: f64 },
    /// The error grew beyond `divergence_factor` × the best so far: the
    /// feed-forward went back to the one that gave the best error, and
    /// updates stop until new gains are set.
    RolledBack { error_rms_nm: f64, best_rms_nm: f64 },
}

/// The between-trial learning step over preallocated buffers.
pub struct IicUpdater {
    n: usize,
    forward: Arc<dyn Fft<f64>>,
    inverse: Arc<dyn Fft<f64>>,
    scratch: Vec<C64>,
    buf: Vec<C64>,
    g_m: Vec<C64>,
    /// `ρ/G_m` per bin, 0 where ρ is 0.
    gain: Vec<C64>,
    rho: Vec<f64>,
    phi: Vec<f64>,
    u_spec: Vec<C64>,
    u_time: Vec<f64>,
    e_spec: Vec<C64>,
    best_u_spec: Vec<C64>,
    best_rms_nm: f64,
    divergence_factor: f64,
    halted: bool,
}

impl std::fmt::Debug for IicUpdater {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IicUpdater").field("n", &self.n).field("halted", &self.halted).finish_non_exhaustive()
    }
}

impl IicUpdater {
    /// At most the bytes [`new`](Self::new) allocates for trials of `n`:
    /// per bin G_m, the gain, U, E and the best U (complex), ρ and φ; per
    /// sample the DFT's buffer, its scratch (at most `n`), u, and the two
    /// plans' twiddles.
    pub const fn bytes(n: usize) -> u64 {
        let (n, bins) = (n as u64, n as u64 / 2 + 1);
        let (f, c) = (size_of::<f64>() as u64, size_of::<C64>() as u64);
        bins * (5 * c + 2 * f) + n * (4 * c + f)
    }

    /// `g_m` on the `n/2 + 1` bins of the trial's real DFT (zero marks an
    /// unusable bin); initial gains `rho`, `phi` on the same bins.
    pub fn new(n: usize, g_m: &[C64], rho: &[f64], phi: &[f64], divergence_factor: f64) -> Result<Self, IicError> {
        let bins = n / 2 + 1;
        check_len("G_m", g_m.len(), bins)?;
        if let Some((bin, v)) = g_m.iter().enumerate().find(|(_, v)| !(v.re.is_finite() && v.im.is_finite())) {
            return Err(IicError::NonFinite { what: "G_m", bin, value: v.norm() });
        }
        if !(divergence_factor.is_finite() && divergence_factor > 1.0) {
            return Err(IicError::OutOfRange {
                what: "divergence_factor",
                bin: 0,
                value: divergence_factor,
                range: "(1, ∞)",
            });
        }
        let mut planner = FftPlanner::new();
        let forward = planner.plan_fft_forward(n);
        let inverse = planner.plan_fft_inverse(n);
        let scratch_len = forward.get_inplace_scratch_len().max(inverse.get_inplace_scratch_len());
        let zero = C64::new(0.0, 0.0);
        let mut me = Self {
            n,
            forward,
            inverse,
            scratch: vec![zero; scratch_len],
            buf: vec![zero; n],
            g_m: g_m.to_vec(),
            gain: vec![zero; bins],
            rho: vec![0.0; bins],
            phi: vec![1.0; bins],
            u_spec: vec![zero; bins],
            u_time: vec![0.0; n],
            e_spec: vec![zero; bins],
            best_u_spec: vec![zero; bins],
            best_rms_nm: f64::INFINITY,
            divergence_factor,
            halted: false,
        };
        me.set_gains(rho, phi)?;
        Ok(me)
    }

    pub fn bins(&self) -> usize {
        self.n / 2 + 1
    }

    pub fn rho(&self) -> &[f64] {
        &self.rho
    }

    pub fn phi(&self) -> &[f64] {
        &self.phi
    }

    /// The current feed-forward in the time domain (V).
    pub fn feedforward(&self) -> &[f64] {
        &self.u_time
    }

    /// DFT of the last error given to [`update`](Self::update) (unnormalised: Σ e_n e^{−jωn}).
    pub fn error_spectrum(&self) -> &[C64] {
        &self.e_spec
    }

    pub fn halted(&self) -> bool {
        self.halted
    }

    /// Scales the learned feed-forward (and the best one kept for a roll-
    /// back) by `factor`: the plant is linear, so a reference scaled by
    /// `factor` needs exactly this feed-forward. Non-finite factors are ignored.
    pub fn scale_feedforward(&mut self, factor: f64) {
        if !factor.is_finite() {
            return;
        }
        self.u_spec.iter_mut().chain(self.best_u_spec.iter_mut()).for_each(|u| *u *= factor);
        self.u_time.iter_mut().for_each(|u| *u *= factor);
        self.best_rms_nm *= factor.abs();
    }

    /// Replaces ρ and φ (validated: lengths, finite, |ρ| ≤ 2, 0 ≤ φ ≤ 1,
    /// ρ = 0 where G_m is zero). On error nothing changes. Clears a halt.
    pub fn set_gains(&mut self, rho: &[f64], phi: &[f64]) -> Result<(), IicError> {
        let bins = self.bins();
        check_len("ρ", rho.len(), bins)?;
        check_len("φ", phi.len(), bins)?;
        for (bin, (&r, &p)) in rho.iter().zip(phi).enumerate() {
            if !r.is_finite() {
                return Err(IicError::NonFinite { what: "ρ", bin, value: r });
            }
            if !p.is_finite() {
                return Err(IicError::NonFinite { what: "φ", bin, value: p });
            }
            if r.abs() > 2.0 {
                return Err(IicError::OutOfRange { what: "ρ", bin, value: r, range: "[−2, 2]" });
            }
            if !(0.0..=1.0).contains(&p) {
                return Err(IicError::OutOfRange { what: "φ", bin, value: p, range: "[0, 1]" });
            }
            if r != 0.0 && self.g_m[bin].norm() == 0.0 {
                return Err(IicError::LearningOnZeroModel { bin, rho: r });
            }
        }
        self.rho.copy_from_slice(rho);
        self.phi.copy_from_slice(phi);
        self.refresh_gain();
        self.halted = false;
        Ok(())
    }

    /// Replaces G_m (after a change of the feedback it was computed with),
    /// keeping the feed-forward and ρ, φ; the divergence watch starts over.
    /// Rejects a wrong length, non-finite values, or a zero model where ρ
    /// learns; on error nothing changes.
    pub fn set_model(&mut self, g_m: &[C64]) -> Result<(), IicError> {
        check_len("G_m", g_m.len(), self.bins())?;
        for (bin, (g, &r)) in g_m.iter().zip(&self.rho).enumerate() {
            if !(g.re.is_finite() && g.im.is_finite()) {
                return Err(IicError::NonFinite { what: "G_m", bin, value: g.norm() });
            }
            if r != 0.0 && g.norm() == 0.0 {
                return Err(IicError::LearningOnZeroModel { bin, rho: r });
            }
        }
        self.g_m.copy_from_slice(g_m);
        self.refresh_gain();
        self.best_rms_nm = f64::INFINITY;
        self.halted = false;
        Ok(())
    }

    /// `ρ/G_m` per bin, 0 where ρ is 0.
    fn refresh_gain(&mut self) {
        for (g, (&r, gm)) in self.gain.iter_mut().zip(self.rho.iter().zip(&self.g_m)) {
            *g = if r == 0.0 { C64::new(0.0, 0.0) } else { r / gm };
        }
    }

    /// One learning step from the measured trial's error (nm). Returns the
    /// new feed-forward through [`feedforward`](Self::feedforward).
    pub fn update(&mut self, error_nm: &[f64]) -> Result<UpdateOutcome, IicError> {
        check_len("error", error_nm.len(), self.n)?;
        if let Some((i, &v)) = error_nm.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(IicError::NonFinite { what: "error", bin: i, value: v });
        }
        if self.halted {
            return Err(IicError::Halted);
        }
        let rms = crate::rms(error_nm);
        self.forward_dft(error_nm);
        if rms > self.divergence_factor * self.best_rms_nm {
            self.u_spec.copy_from_slice(&self.best_u_spec);
            self.inverse_dft();
            self.halted = true;
            return Ok(UpdateOutcome::RolledBack { error_rms_nm: rms, best_rms_nm: self.best_rms_nm });
        }
        if rms < self.best_rms_nm {
            self.best_rms_nm = rms;
            self.best_u_spec.copy_from_slice(&self.u_spec);
        }
        for k in 0..self.bins() {
            self.u_spec[k] = self.phi[k] * (self.u_spec[k] + self.gain[k] * self.e_spec[k]);
        }
        self.inverse_dft();
        Ok(UpdateOutcome::Updated { error_rms_nm: rms })
    }

    fn forward_dft(&mut self, x: &[f64]) {
        for (b, &v) in self.buf.iter_mut().zip(x) {
            *b = C64::new(v, 0.0);
        }
        self.forward.process_with_scratch(&mut self.buf, &mut self.scratch);
        let bins = self.bins();
        self.e_spec.copy_from_slice(&self.buf[..bins]);
    }

    /// Real inverse DFT of the Hermitian spectrum held in `u_spec`.
    fn inverse_dft(&mut self) {
        let (n, bins) = (self.n, self.bins());
        self.buf[..bins].copy_from_slice(&self.u_spec);
        self.buf[0].im = 0.0;
        if n.is_multiple_of(2) {
            self.buf[n / 2].im = 0.0;
        }
        for k in 1..n - bins + 1 {
            self.buf[n - k] = self.u_spec[k].conj();
        }
        self.inverse.process_with_scratch(&mut self.buf, &mut self.scratch);
        for (u, b) in self.u_time.iter_mut().zip(&self.buf) {
            *u = b.re / n as f64;
        }
    }
}

fn check_len(what: &'static str, got: usize, want: usize) -> Result<(), IicError> {
    if got == want { Ok(()) } else { Err(IicError::WrongLength { what, got, want }) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A static plant of gain 2: the error after an update with ρ = 1 is zero.
    #[test]
    fn one_step_inverts_a_perfect_model() {
        let n = 64;
        let g = vec![C64::new(2.0, 0.0); n / 2 + 1];
        let mut up = IicUpdater::new(n, &g, &vec![1.0; n / 2 + 1], &vec![1.0; n / 2 + 1], 10.0).unwrap();
        let r: Vec<f64> = (0..n).map(|k| (2.0 * std::f64::consts::PI * 3.0 * k as f64 / n as f64).sin()).collect();
        // e = r − G u with u = 0.
        assert!(matches!(up.update(&r).unwrap(), UpdateOutcome::Updated { .. }));
        for (u, r) in up.feedforward().iter().zip(&r) {
            assert!((2.0 * u - r).abs() < 1e-12);
        }
    }

    #[test]
    fn divergence_rolls_back_to_the_best_feedforward() {
        let n = 16;
        let bins = n / 2 + 1;
        let mut up =
            IicUpdater::new(n, &vec![C64::new(1.0, 0.0); bins], &vec![0.5; bins], &vec![1.0; bins], 3.0).unwrap();
        up.update(&[1.0; 16]).unwrap();
        let good = up.feedforward().to_vec();
        up.update(&[0.5; 16]).unwrap();
        let out = up.update(&[10.0; 16]).unwrap();
        assert!(matches!(out, UpdateOutcome::RolledBack { .. }));
        // Back to the feed-forward that produced the 0.5 error.
        assert_eq!(up.feedforward(), good.as_slice());
        assert_eq!(up.update(&[0.1; 16]), Err(IicError::Halted));
    }

    #[test]
    fn bad_gains_and_inputs_are_refused() {
        let n = 16;
        let bins = n / 2 + 1;
        let mut g = vec![C64::new(1.0, 0.0); bins];
        g[0] = C64::new(0.0, 0.0);
        let mut rho = vec![0.5; bins];
        rho[0] = 0.0;
        let mut up = IicUpdater::new(n, &g, &rho, &vec![1.0; bins], 3.0).unwrap();
        assert!(matches!(up.set_gains(&[0.5; 3], &[1.0; 3]), Err(IicError::WrongLength { .. })));
        assert!(matches!(
            up.set_gains(&vec![0.5; bins], &vec![1.0; bins]),
            Err(IicError::LearningOnZeroModel { bin: 0, .. })
        ));
        let mut bad = rho.clone();
        bad[3] = f64::NAN;
        assert!(up.set_gains(&bad, &vec![1.0; bins]).is_err());
        assert!(up.set_gains(&rho, &vec![1.5; bins]).is_err());
        assert_eq!(up.rho(), rho.as_slice(), "a refused change leaves the gains");
        assert!(matches!(up.update(&[1.0; 15]), Err(IicError::WrongLength { .. })));
        let mut e = [0.0; 16];
        e[4] = f64::INFINITY;
        assert!(matches!(up.update(&e), Err(IicError::NonFinite { .. })));
        assert!(IicUpdater::new(n, &vec![C64::new(f64::NAN, 0.0); bins], &rho, &vec![1.0; bins], 3.0).is_err());
    }
}
