use super::{FilterError, check_coefficients};

/// Finite impulse response filter `y_k = Σ h_i x_{k-i}`.
///
/// The history is kept twice in a buffer of `2·taps` samples, so the most
/// recent `taps` inputs are always one contiguous slice: the inner product has
/// no wrap-around branch and the compiler can vectorise it.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Fir {
    taps: Vec<f64>,
    history: Vec<f64>,
    /// Index of the newest sample in `history[pos..pos + taps]`.
    pos: usize,
}

impl Fir {
    /// Builds the filter from its impulse response `taps` (`h_0` first).
    /// The bytes [`new`](Self::new) allocates for `taps` taps: the taps and
    /// a doubled history.
    pub const fn bytes(taps: usize) -> u64 {
        3 * taps as u64 * size_of::<f64>() as u64
    }

    pub fn new(taps: &[f64]) -> Result<Self, FilterError> {
        check_coefficients("FIR taps", taps)?;
        Ok(Self { taps: taps.to_vec(), history: vec![0.0; 2 * taps.len()], pos: 0 })
    }

    pub fn taps(&self) -> &[f64] {
        &self.taps
    }

    /// Sum of the taps: the gain for a constant input.
    pub fn dc_gain(&self) -> f64 {
        self.taps.iter().sum()
    }

    /// `Some((taps − 1)/2)` when the taps are symmetric (linear phase, constant
    /// group delay), else `None`.
    pub fn linear_phase_delay_samples(&self) -> Option<f64> {
        asymmetric_tap(&self.taps).is_none().then(|| (self.taps.len() as f64 - 1.0) / 2.0)
    }

    /// Replaces the taps in place, keeping the history (the input sequence
    /// is the same for the old and the new filter, so the output moves on
    /// smoothly). Allocation-free: the count must stay the one the storage
    /// was sized for. On `Err` nothing changed.
    pub fn set_taps(&mut self, taps: &[f64]) -> Result<(), &'static str> {
        if taps.len() != self.taps.len() {
            return Err("FIR tap count differs from the running filter's");
        }
        if taps.iter().any(|h| !h.is_finite()) {
            return Err("FIR taps not finite");
        }
        self.taps.copy_from_slice(taps);
        Ok(())
    }

    /// Filters one sample. O(taps), no allocation, no panic.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let n = self.taps.len();
        self.pos = if self.pos == 0 { n - 1 } else { self.pos - 1 };
        self.history[self.pos] = x;
        self.history[self.pos + n] = x;
        dot(&self.taps, &self.history[self.pos..self.pos + n])
    }

    /// Zero history.
    pub fn reset(&mut self) {
        self.reset_to(0.0);
    }

    /// History as if `x` had been applied for ever: the output is `x·dc_gain()`.
    pub fn reset_to(&mut self, x: f64) {
        self.history.fill(x);
    }
}

/// Inner product with four independent accumulators, so the additions do
/// not form one serial dependency chain.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0_f64; 4];
    let (a4, a_rest) = a.split_at(a.len() - a.len() % 4);
    let (b4, b_rest) = b.split_at(a4.len());
    for (ca, cb) in a4.chunks_exact(4).zip(b4.chunks_exact(4)) {
        for j in 0..4 {
            acc[j] += ca[j] * cb[j];
        }
    }
    let tail: f64 = a_rest.iter().zip(b_rest).map(|(x, y)| x * y).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// The first tap `i` that differs from its mirror `taps[n − 1 − i]` (beyond
/// rounding), or `None` when the taps are symmetric: linear phase.
/// Allocation-free.
pub fn asymmetric_tap(taps: &[f64]) -> Option<usize> {
    let n = taps.len();
    let scale = taps.iter().fold(0.0_f64, |m, h| m.max(h.abs()));
    (0..n / 2).find(|&i| (taps[i] - taps[n - 1 - i]).abs() > 1e-12 * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_states_what_new_allocates() {
        let f = Fir::new(&[0.25; 101]).unwrap();
        let held = (f.taps.capacity() + f.history.capacity()) * size_of::<f64>();
        assert_eq!(Fir::bytes(101), held as u64);
    }

    #[test]
    fn impulse_response_equals_taps() {
        let taps = [0.5, -0.25, 0.125, 2.0, 1.0, -3.0];
        let mut f = Fir::new(&taps).unwrap();
        let out: Vec<f64> = (0..10).map(|k| f.step(if k == 0 { 1.0 } else { 0.0 })).collect();
        assert_eq!(&out[..6], &taps);
        assert!(out[6..].iter().all(|&y| y == 0.0));
    }

    #[test]
    fn reset_to_gives_steady_state() {
        let mut f = Fir::new(&[0.25, 0.5, 0.25]).unwrap();
        f.reset_to(4.0);
        assert!((f.step(4.0) - 4.0).abs() < 1e-15);
        f.reset();
        assert_eq!(f.step(0.0), 0.0);
    }

    #[test]
    fn symmetry_detects_linear_phase() {
        assert_eq!(Fir::new(&[1.0, 2.0, 1.0]).unwrap().linear_phase_delay_samples(), Some(1.0));
        assert_eq!(Fir::new(&[1.0, 2.0, 3.0]).unwrap().linear_phase_delay_samples(), None);
    }

    #[test]
    fn rejects_bad_taps() {
        assert_eq!(Fir::new(&[]).unwrap_err(), FilterError::Empty("FIR taps"));
        assert!(matches!(Fir::new(&[1.0, f64::NAN]), Err(FilterError::NonFinite { index: 1, .. })));
    }
}
