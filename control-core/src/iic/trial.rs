//! The 20 kHz run-time side of robust IIC: feedback plus trial playback of a
//! feed-forward buffer, and capture of the measured trial's error.

use crate::rt::{FilterError, Sos};

/// Where the trial clock stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrialPhase {
    /// The first trial after a feed-forward change: the loop settles into its
    /// periodic steady state (the premise of IIC), nothing is recorded.
    Settling,
    /// The second trial: its error is captured for the next update.
    Measuring,
}

/// Feedback `C_fb` plus feed-forward playback: `u = C_fb(e) + u_ff[k mod N]`.
///
/// The feed-forward is double-buffered: [`load_feedforward`] stages a new
/// buffer, which takes effect at the next trial boundary (a safe point: the
/// playback never mixes two buffers inside one trial). After a change, one
/// trial settles and the next is measured; then [`capture`] holds its error
/// and [`capture_ready`] is true until [`release_capture`] — or until a new
/// feed-forward takes effect, since the capture then describes the old one.
#[derive(Debug, Clone)]
pub struct IicTrial {
    feedback: Sos,
    active: Vec<f64>,
    staged: Vec<f64>,
    staged_pending: bool,
    capture: Vec<f64>,
    capture_ready: bool,
    k: usize,
    phase: TrialPhase,
    trials: u64,
}

impl IicTrial {
    pub fn new(feedback: Sos, trial_samples: usize) -> Result<Self, FilterError> {
        if trial_samples < 2 {
            return Err(FilterError::Invalid {
                what: "IIC trial",
                reason: format!("{trial_samples} samples per trial"),
            });
        }
        Ok(Self {
            feedback,
            active: vec![0.0; trial_samples],
            staged: vec![0.0; trial_samples],
            staged_pending: false,
            capture: vec![0.0; trial_samples],
            capture_ready: false,
            k: 0,
            phase: TrialPhase::Settling,
            trials: 0,
        })
    }

    pub fn trial_samples(&self) -> usize {
        self.active.len()
    }

    pub fn phase(&self) -> TrialPhase {
        self.phase
    }

    /// Sample index within the trial.
    pub fn sample_in_trial(&self) -> usize {
        self.k
    }

    pub fn trials_completed(&self) -> u64 {
        self.trials
    }

    pub fn feedforward(&self) -> &[f64] {
        &self.active
    }

    /// Stages a feed-forward buffer for the next trial boundary. Rejects a
    /// wrong length or non-finite values and leaves everything as it was.
    pub fn load_feedforward(&mut self, u_v: &[f64]) -> Result<(), FilterError> {
        let invalid = |reason: String| FilterError::Invalid { what: "IIC feed-forward", reason };
        if u_v.len() != self.active.len() {
            return Err(invalid(format!("{} samples, the trial has {}", u_v.len(), self.active.len())));
        }
        if let Some(i) = u_v.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!("sample {i} is not finite")));
        }
        self.staged.copy_from_slice(u_v);
        self.staged_pending = true;
        Ok(())
    }

    pub fn capture_ready(&self) -> bool {
        self.capture_ready
    }

    /// The measured trial's error (nm), valid while `capture_ready()`.
    pub fn capture(&self) -> &[f64] {
        &self.capture
    }

    /// Hands the capture buffer back; the next measured trial refills it.
    pub fn release_capture(&mut self) {
        self.capture_ready = false;
    }

    /// One sample: error (nm) in, amplifier input (V) out. O(1), no allocation.
    #[inline]
    pub fn step(&mut self, e_nm: f64) -> f64 {
        let u = self.feedback.step(e_nm) + self.active[self.k];
        if self.phase == TrialPhase::Measuring && !self.capture_ready {
            self.capture[self.k] = e_nm;
        }
        self.k += 1;
        if self.k == self.active.len() {
            self.end_of_trial();
        }
        u
    }

    fn end_of_trial(&mut self) {
        self.k = 0;
        self.trials += 1;
        self.phase = match self.phase {
            TrialPhase::Measuring => {
                self.capture_ready = true;
                TrialPhase::Settling
            }
            TrialPhase::Settling => TrialPhase::Measuring,
        };
        if self.staged_pending {
            std::mem::swap(&mut self.active, &mut self.staged);
            self.staged_pending = false;
            // Whatever was measured belongs to the old feed-forward: a
            // half-finished measurement restarts, a finished one is dropped.
            self.phase = TrialPhase::Settling;
            self.capture_ready = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::Biquad;

    fn zero_feedback() -> Sos {
        Sos::new(0.0, vec![Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: 0.0, a2: 0.0 }]).unwrap()
    }

    #[test]
    fn settle_then_measure_then_capture() {
        let mut t = IicTrial::new(zero_feedback(), 4).unwrap();
        for k in 0..4 {
            t.step(k as f64);
        }
        assert_eq!(t.phase(), TrialPhase::Measuring);
        assert!(!t.capture_ready());
        for k in 0..4 {
            t.step(10.0 + k as f64);
        }
        assert!(t.capture_ready());
        assert_eq!(t.capture(), &[10.0, 11.0, 12.0, 13.0]);
        // Not overwritten until released.
        for _ in 0..8 {
            t.step(99.0);
        }
        assert_eq!(t.capture()[0], 10.0);
    }

    #[test]
    fn feedforward_switches_at_the_trial_boundary_and_restarts_settling() {
        let mut t = IicTrial::new(zero_feedback(), 3).unwrap();
        t.step(0.0);
        t.load_feedforward(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!(t.step(0.0), 0.0, "still the old buffer inside this trial");
        t.step(0.0);
        assert_eq!(t.phase(), TrialPhase::Settling);
        assert_eq!([t.step(0.0), t.step(0.0), t.step(0.0)], [1.0, 2.0, 3.0]);
    }

    #[test]
    fn a_new_feedforward_drops_a_capture_of_the_old_one() {
        let mut t = IicTrial::new(zero_feedback(), 2).unwrap();
        for _ in 0..3 {
            t.step(1.0);
        }
        t.load_feedforward(&[0.5, 0.5]).unwrap();
        t.step(1.0); // the measured trial of the old buffer ends here, then the swap
        assert!(!t.capture_ready());
        for _ in 0..4 {
            t.step(2.0);
        }
        assert!(t.capture_ready());
        assert_eq!(t.capture(), &[2.0, 2.0]);
    }

    #[test]
    fn bad_feedforward_is_rejected_and_changes_nothing() {
        let mut t = IicTrial::new(zero_feedback(), 3).unwrap();
        assert!(t.load_feedforward(&[1.0, 2.0]).is_err());
        assert!(t.load_feedforward(&[1.0, f64::NAN, 0.0]).is_err());
        for _ in 0..6 {
            assert_eq!(t.step(0.0), 0.0);
        }
    }
}
