//! Automated per-bin tuning of ρ and φ, following the design rules of
//! Sect. 3.4 instead of the paper's trial and error: start from φ = 1 and a
//! common ρ; a bin whose error keeps growing first gets a smaller ρ, then
//! the opposite sign (a model whose phase is wrong there), then — if the
//! flipped sign converges — its full magnitude back for speed; failing all
//! that φ < 1 buys convergence at the price of a residual (eq. (22)), and
//! as a last resort the bin stops learning. Every change is logged.

use serde::Serialize;

use crate::C64;

/// One change the tuner made, and why.
#[derive(Debug, Clone, Serialize)]
pub struct TuningEvent {
    pub iteration: usize,
    pub bin: usize,
    pub f_hz: f64,
    pub action: &'static str,
    pub rho: f64,
    pub phi: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Nominal,
    Reduced,
    SignTest,
    SignFlipped,
    Robust,
    Off,
}

/// Watches each bin's error over the iterations and adjusts its gains.
#[derive(Debug, Clone)]
pub struct Tuner {
    rho: Vec<f64>,
    phi: Vec<f64>,
    nominal: Vec<f64>,
    stage: Vec<Stage>,
    previous: Vec<f64>,
    rising: Vec<u8>,
    falling: Vec<u8>,
    bin_hz: f64,
    iteration: usize,
    log: Vec<TuningEvent>,
}

/// Consecutive iterations of growth (or decay) before a bin is acted on.
const PATIENCE: u8 = 3;
/// Growth per iteration that counts as growing (noise makes smaller steps meaningless).
const GROWTH: f64 = 1.02;
/// A bin below this multiple of the median bin error is noise, not divergence.
const NOISE_MULTIPLE: f64 = 4.0;

impl Tuner {
    /// The bytes [`new`](Self::new) allocates for `bins` bins (its log of
    /// events grows by one per action, and is not in it).
    pub const fn bytes(bins: usize) -> u64 {
        bins as u64 * (5 * size_of::<f64>() + size_of::<Stage>() + 2) as u64
    }

    pub fn new(rho: &[f64], phi: &[f64], bin_hz: f64) -> Self {
        let bins = rho.len();
        Self {
            rho: rho.to_vec(),
            phi: phi.to_vec(),
            nominal: rho.to_vec(),
            stage: vec![Stage::Nominal; bins],
            previous: vec![f64::NAN; bins],
            rising: vec![0; bins],
            falling: vec![0; bins],
            bin_hz,
            iteration: 0,
            log: Vec::new(),
        }
    }

    pub fn rho(&self) -> &[f64] {
        &self.rho
    }

    pub fn phi(&self) -> &[f64] {
        &self.phi
    }

    pub fn log(&self) -> &[TuningEvent] {
        &self.log
    }

    /// Takes the error spectrum of the latest measured trial; returns true
    /// when it changed any gain.
    pub fn observe(&mut self, e_spec: &[C64]) -> bool {
        self.iteration += 1;
        let mags: Vec<f64> = e_spec.iter().map(|e| e.norm()).collect();
        let mut sorted = mags.clone();
        sorted.sort_by(f64::total_cmp);
        let floor = NOISE_MULTIPLE * sorted[sorted.len() / 2];
        let mut changed = false;
        for (k, &m) in mags.iter().enumerate().take(self.rho.len()) {
            if self.nominal[k] == 0.0 || self.stage[k] == Stage::Off {
                continue;
            }
            let prev = self.previous[k];
            self.previous[k] = m;
            if !prev.is_finite() {
                continue;
            }
            let grows = m > floor && m > GROWTH * prev;
            let decays = m < prev / GROWTH;
            self.rising[k] = if grows { self.rising[k] + 1 } else { 0 };
            self.falling[k] = if decays { self.falling[k] + 1 } else { 0 };
            let action = if self.rising[k] >= PATIENCE {
                Some(self.escalate(k))
            } else if self.falling[k] >= PATIENCE && self.stage[k] == Stage::SignTest {
                self.stage[k] = Stage::SignFlipped;
                self.rho[k] = -self.nominal[k];
                Some("the opposite sign converges: full |ρ| with that sign")
            } else {
                None
            };
            if let Some(action) = action {
                self.rising[k] = 0;
                self.falling[k] = 0;
                self.log.push(TuningEvent {
                    iteration: self.iteration,
                    bin: k,
                    f_hz: k as f64 * self.bin_hz,
                    action,
                    rho: self.rho[k],
                    phi: self.phi[k],
                });
                changed = true;
            }
        }
        changed
    }

    fn escalate(&mut self, k: usize) -> &'static str {
        let nominal = self.nominal[k];
        let (stage, rho, phi, why) = match self.stage[k] {
            Stage::Nominal => (Stage::Reduced, 0.1 * nominal, 1.0, "error grows: ρ reduced tenfold"),
            Stage::Reduced => (Stage::SignTest, -0.1 * nominal, 1.0, "still grows: sign test with small −ρ"),
            Stage::SignTest | Stage::SignFlipped => {
                (Stage::Robust, 0.1 * nominal, 0.5, "neither sign converges: φ = 0.5 for robustness")
            }
            Stage::Robust | Stage::Off => (Stage::Off, 0.0, 1.0, "no setting converges: learning off here"),
        };
        self.stage[k] = stage;
        self.rho[k] = rho;
        self.phi[k] = phi;
        why
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A single bin whose model has the wrong sign (Δ = −1): the tuner must
    /// find the sign flip and converge, on the exact per-bin recursion.
    #[test]
    fn finds_the_sign_of_a_wrong_model_bin() {
        let bins = 40;
        let delta = |k: usize| if k == 7 { -1.0 } else { 1.0 };
        let mut tuner = Tuner::new(&vec![0.6; bins], &vec![1.0; bins], 5.0);
        // E_{i+1} = φ(1 − ρΔ) E_i + (1 − φ) R, with R = 1 everywhere and a noise floor.
        let mut e: Vec<f64> = vec![1.0; bins];
        for _ in 0..60 {
            let spec: Vec<C64> = e.iter().map(|&v| C64::new(v.abs() + 1e-3, 0.0)).collect();
            tuner.observe(&spec);
            for (k, ek) in e.iter_mut().enumerate() {
                let (r, p) = (tuner.rho()[k], tuner.phi()[k]);
                *ek = p * (1.0 - r * delta(k)) * *ek + (1.0 - p);
            }
        }
        assert!(e[7].abs() < 1e-3, "bin 7 did not converge: {}", e[7]);
        assert!(tuner.rho()[7] < 0.0);
        assert!(tuner.log().iter().all(|ev| ev.bin == 7), "{:?}", tuner.log());
        assert!(e.iter().enumerate().all(|(k, v)| k == 7 || v.abs() < 1e-6));
    }
}
