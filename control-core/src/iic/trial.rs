//! The 20 kHz run-time side of robust IIC: feedback plus trial playback of a
//! feed-forward buffer, and capture of the measured trial's error.

use crate::rt::{FilterError, Sos};

/// Where the trial clock stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum TrialPhase {
    /// The first trial after a feed-forward change: the loop settles into its
    /// periodic steady state (the premise of IIC), nothing is recorded.
    Settling,
    /// The second trial: its error is captured for the next update.
    Measuring,
}

/// Feedback `C_fb` plus feed-forward playback: `u = C_fb(e) + u_ff[k mod N]`.
///
/// The feed-forward is double-buffered: [`load_feedforward`] (a copy) or
/// [`stage_buffer`] (a swap, for handing buffers across threads) stages a
/// new buffer, which takes effect at the next trial boundary (a safe point:
/// the playback never mixes two buffers inside one trial). A staged buffer
/// may bring a new trial length N, up to the capacity fixed at
/// construction. After a change, one trial settles and the next is
/// measured; then [`capture`] holds its error and [`capture_ready`] is true
/// until [`release_capture`] or [`take_capture`] — or until a new
/// feed-forward takes effect, since the capture then describes the old one.
///
/// [`load_feedforward`]: Self::load_feedforward
/// [`stage_buffer`]: Self::stage_buffer
/// [`capture`]: Self::capture
/// [`capture_ready`]: Self::capture_ready
/// [`release_capture`]: Self::release_capture
/// [`take_capture`]: Self::take_capture
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct IicTrial {
    feedback: Sos,
    /// Buffers of `capacity` samples, the first `n` (`staged_n`) in use.
    active: Vec<f64>,
    staged: Vec<f64>,
    staged_pending: bool,
    capture: Vec<f64>,
    capture_ready: bool,
    n: usize,
    staged_n: usize,
    k: usize,
    phase: TrialPhase,
    trials: u64,
}

impl IicTrial {
    pub fn new(feedback: Sos, trial_samples: usize) -> Result<Self, FilterError> {
        Self::with_capacity(feedback, trial_samples, trial_samples)
    }

    /// The bytes [`with_capacity`](Self::with_capacity) allocates: the
    /// active, staged and captured trial.
    pub const fn bytes(capacity: usize) -> u64 {
        3 * capacity as u64 * size_of::<f64>() as u64
    }

    /// Room for trials of up to `capacity` samples, starting with `trial_samples`.
    pub fn with_capacity(feedback: Sos, trial_samples: usize, capacity: usize) -> Result<Self, FilterError> {
        if trial_samples < 2 || trial_samples > capacity {
            return Err(FilterError::Invalid {
                what: "IIC trial",
                reason: format!("{trial_samples} samples per trial (2 to {capacity})"),
            });
        }
        Ok(Self {
            feedback,
            active: vec![0.0; capacity],
            staged: vec![0.0; capacity],
            staged_pending: false,
            capture: vec![0.0; capacity],
            capture_ready: false,
            n: trial_samples,
            staged_n: trial_samples,
            k: 0,
            phase: TrialPhase::Settling,
            trials: 0,
        })
    }

    pub fn trial_samples(&self) -> usize {
        self.n
    }

    /// Length of the buffers [`stage_buffer`](Self::stage_buffer) and
    /// [`take_capture`](Self::take_capture) exchange.
    pub fn capacity(&self) -> usize {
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
        &self.active[..self.n]
    }

    /// The feed-forward the next step plays.
    pub fn feedforward_now(&self) -> f64 {
        self.active[self.k]
    }

    /// Right after a staged buffer took over at a boundary: what the
    /// replaced one would have played next (it sits in the staged slot
    /// until the next `stage_buffer`), the sample a switch is smoothed from.
    pub fn replaced_feedforward_now(&self) -> f64 {
        self.staged[self.k]
    }

    /// C_fb as it runs.
    pub fn feedback(&self) -> &Sos {
        &self.feedback
    }

    /// New C_fb coefficients (same sections), keeping its state: with only
    /// the gain changed, the output moves on without a jump. Allocation-free.
    pub fn set_feedback(&mut self, gain: f64, sections: &[crate::rt::Biquad]) -> Result<(), &'static str> {
        self.feedback.set_coefficients(gain, sections)
    }

    /// The trial length from the next boundary on (the staged one, if any).
    pub fn next_trial_samples(&self) -> usize {
        if self.staged_pending { self.staged_n } else { self.n }
    }

    /// Whether a staged buffer waits for the trial boundary.
    pub fn has_staged(&self) -> bool {
        self.staged_pending
    }

    /// Stages a copy of `u_v` (the current trial length) for the next trial
    /// boundary. Rejects a wrong length or non-finite values and leaves
    /// everything as it was.
    pub fn load_feedforward(&mut self, u_v: &[f64]) -> Result<(), FilterError> {
        let invalid = |reason: String| FilterError::Invalid { what: "IIC feed-forward", reason };
        if u_v.len() != self.n {
            return Err(invalid(format!("{} samples, the trial has {}", u_v.len(), self.n)));
        }
        if let Some(i) = u_v.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!("sample {i} is not finite")));
        }
        self.staged[..self.n].copy_from_slice(u_v);
        self.staged_n = self.n;
        self.staged_pending = true;
        Ok(())
    }

    /// Stages `buf` (a `capacity()`-long buffer whose first `trial_samples`
    /// entries are the feed-forward) for the next trial boundary, which then
    /// also switches the trial length; `buf` gets the previously staged
    /// buffer back. Allocation-free; on `Err` nothing changed.
    pub fn stage_buffer(&mut self, buf: &mut Vec<f64>, trial_samples: usize) -> Result<(), &'static str> {
        if buf.len() != self.capacity() || !(2..=self.capacity()).contains(&trial_samples) {
            return Err("feed-forward buffer or trial length does not fit the trial's capacity");
        }
        if buf[..trial_samples].iter().any(|v| !v.is_finite()) {
            return Err("feed-forward not finite");
        }
        core::mem::swap(&mut self.staged, buf);
        self.staged_n = trial_samples;
        self.staged_pending = true;
        Ok(())
    }

    pub fn capture_ready(&self) -> bool {
        self.capture_ready
    }

    /// The measured trial's error (nm), valid while `capture_ready()`.
    pub fn capture(&self) -> &[f64] {
        &self.capture[..self.n]
    }

    /// Hands the capture buffer back; the next measured trial refills it.
    pub fn release_capture(&mut self) {
        self.capture_ready = false;
    }

    /// Swaps a ready capture into `buf` (`capacity()` long; the first
    /// `trial_samples()` entries are the error) and gives the trial `buf`'s
    /// storage to fill next. False, and nothing changed, when no capture is
    /// ready or `buf` does not fit. Allocation-free.
    pub fn take_capture(&mut self, buf: &mut Vec<f64>) -> bool {
        if !self.capture_ready || buf.len() != self.capacity() {
            return false;
        }
        core::mem::swap(&mut self.capture, buf);
        self.capture_ready = false;
        true
    }

    /// Starts the trial over after the outputs were held (a fault): the
    /// feedback from rest, a new trial from its first sample, settling
    /// first. The feed-forward buffers are kept.
    pub fn restart(&mut self) {
        self.feedback.reset();
        self.k = 0;
        self.phase = TrialPhase::Settling;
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
        if self.k >= self.n {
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
            core::mem::swap(&mut self.active, &mut self.staged);
            self.n = self.staged_n;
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

    #[test]
    fn bytes_states_what_with_capacity_allocates() {
        let sos = Sos::new(1.0, vec![Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: 0.0, a2: 0.0 }]).unwrap();
        let t = IicTrial::with_capacity(sos, 100, 400).unwrap();
        let held = (t.active.capacity() + t.staged.capacity() + t.capture.capacity()) * size_of::<f64>();
        assert_eq!(IicTrial::bytes(400), held as u64);
    }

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

    #[test]
    fn swapped_buffers_change_the_trial_length_at_the_boundary() {
        let mut t = IicTrial::with_capacity(zero_feedback(), 2, 4).unwrap();
        let mut buf = vec![1.0, 2.0, 3.0, 9.0];
        t.stage_buffer(&mut buf, 3).unwrap();
        assert_eq!(buf, vec![0.0; 4], "the old staged buffer comes back");
        assert!(t.has_staged());
        assert_eq!([t.step(0.0), t.step(0.0)], [0.0, 0.0]);
        assert_eq!(t.trial_samples(), 3);
        assert_eq!([t.step(0.0), t.step(0.0), t.step(0.0)], [1.0, 2.0, 3.0]);
        assert!(t.stage_buffer(&mut vec![0.0; 3], 2).is_err(), "buffer shorter than the capacity");
        assert!(t.stage_buffer(&mut vec![0.0; 4], 5).is_err(), "trial longer than the capacity");
        // Measure the next trial, then take the capture by swapping.
        for k in 0..3 {
            t.step(k as f64 + 5.0);
        }
        let mut spare = vec![0.0; 4];
        assert!(t.take_capture(&mut spare));
        assert_eq!(&spare[..3], &[5.0, 6.0, 7.0]);
        assert!(!t.capture_ready());
    }
}
