use rustfft::FftPlanner;

use super::error::positive;
use super::{DesignError, Window};
use crate::C64;

/// One-sided power spectral density by Welch's method: Hann-windowed
/// segments of `segment_len` samples overlapping by half, averaged
/// periodograms, scaled to units²/Hz (so `Σ psd·Δf` is the variance).
///
/// Returns `(frequencies_hz, psd)`. A signal shorter than one segment uses
/// one segment of its own length.
pub fn welch_psd(x: &[f64], fs_hz: f64, segment_len: usize) -> Result<(Vec<f64>, Vec<f64>), DesignError> {
    let s = welch_spectra(x, x, fs_hz, segment_len)?;
    Ok((s.freqs_hz, s.sxx))
}

/// Averaged one-sided auto- and cross-spectra of two signals (Welch: Hann
/// window, half overlap, segment means removed), on the grid `k·fs/segment_len`.
#[derive(Debug, Clone)]
pub struct CrossSpectra {
    pub freqs_hz: Vec<f64>,
    pub sxx: Vec<f64>,
    pub syy: Vec<f64>,
    /// `E[X* Y]`: the H1 estimate of y over x is `sxy / sxx`.
    pub sxy: Vec<C64>,
    pub segments: usize,
}

impl CrossSpectra {
    /// Magnitude-squared coherence `|Sxy|² / (Sxx Syy)` per bin.
    pub fn coherence(&self) -> Vec<f64> {
        self.sxy
            .iter()
            .zip(self.sxx.iter().zip(&self.syy))
            .map(|(c, (a, b))| if a * b > 0.0 { c.norm_sqr() / (a * b) } else { 0.0 })
            .collect()
    }
}

pub fn welch_spectra(x: &[f64], y: &[f64], fs_hz: f64, segment_len: usize) -> Result<CrossSpectra, DesignError> {
    positive("sample rate", fs_hz)?;
    if x.len() != y.len() {
        return Err(DesignError::param("signals", format!("lengths differ: {} and {}", x.len(), y.len())));
    }
    if x.len() < 2 {
        return Err(DesignError::param("signal", format!("{} samples are too few for a spectrum", x.len())));
    }
    if x.iter().chain(y).any(|v| !v.is_finite()) {
        return Err(DesignError::param("signal", "contains non-finite samples"));
    }
    let n = segment_len.clamp(2, x.len());
    let window: Vec<f64> = (0..n).map(|i| Window::Hann.weight_periodic(i, n)).collect();
    let window_power: f64 = window.iter().map(|w| w * w).sum();
    let fft = FftPlanner::new().plan_fft_forward(n);
    let hop = (n / 2).max(1);
    let bins = n / 2 + 1;
    let (mut sxx, mut syy, mut sxy) = (vec![0.0; bins], vec![0.0; bins], vec![C64::new(0.0, 0.0); bins]);
    let mut bx = vec![C64::new(0.0, 0.0); n];
    let mut by = vec![C64::new(0.0, 0.0); n];
    let mut segments = 0usize;
    let mut start = 0;
    while start + n <= x.len() {
        for (seg, buf) in [(&x[start..start + n], &mut bx), (&y[start..start + n], &mut by)] {
            let mean = seg.iter().sum::<f64>() / n as f64;
            for ((b, &v), w) in buf.iter_mut().zip(seg).zip(&window) {
                *b = C64::new((v - mean) * w, 0.0);
            }
            fft.process(buf);
        }
        for k in 0..bins {
            sxx[k] += bx[k].norm_sqr();
            syy[k] += by[k].norm_sqr();
            sxy[k] += bx[k].conj() * by[k];
        }
        segments += 1;
        start += hop;
    }
    let scale = 1.0 / (fs_hz * window_power * segments as f64);
    for k in 0..bins {
        // One-sided: double all bins but DC and (for even n) Nyquist.
        let one_sided = if k == 0 || (n.is_multiple_of(2) && k == bins - 1) { 1.0 } else { 2.0 };
        sxx[k] *= scale * one_sided;
        syy[k] *= scale * one_sided;
        sxy[k] *= scale * one_sided;
    }
    let freqs_hz = (0..bins).map(|k| k as f64 * fs_hz / n as f64).collect();
    Ok(CrossSpectra { freqs_hz, sxx, syy, sxy, segments })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_power_lands_at_its_frequency_and_integrates_to_variance() {
        let fs = 4000.0;
        let x: Vec<f64> =
            (0..40_000).map(|k| 3.0 * (2.0 * std::f64::consts::PI * 250.0 * k as f64 / fs).sin()).collect();
        let (f, p) = welch_psd(&x, fs, 4000).unwrap();
        let (i_max, _) = p.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
        assert!((f[i_max] - 250.0).abs() < 1.0);
        let df = f[1] - f[0];
        let variance: f64 = p.iter().sum::<f64>() * df;
        assert!((variance - 4.5).abs() / 4.5 < 0.01, "{variance}");
    }

    #[test]
    fn h1_of_a_known_filter_and_full_coherence() {
        // y = 0.5 x[k] + 0.25 x[k−1] for white x: H1 must equal that FIR.
        let mut state = 1u64;
        let x: Vec<f64> = (0..40_000)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        let y: Vec<f64> = (0..x.len()).map(|k| 0.5 * x[k] + if k > 0 { 0.25 * x[k - 1] } else { 0.0 }).collect();
        let s = welch_spectra(&x, &y, 1000.0, 500).unwrap();
        let coh = s.coherence();
        for k in [1, 50, 125, 249] {
            let w = 2.0 * std::f64::consts::PI * k as f64 / 500.0;
            let truth = C64::new(0.5, 0.0) + C64::from_polar(0.25, -w);
            let h1 = s.sxy[k] / s.sxx[k];
            assert!((h1 - truth).norm() < 1e-2, "bin {k}: {h1} vs {truth}");
            assert!(coh[k] > 0.99);
        }
    }

    #[test]
    fn rejects_bad_signals() {
        assert!(welch_psd(&[1.0], 1000.0, 16).is_err());
        assert!(welch_psd(&[1.0, f64::NAN, 0.0], 1000.0, 2).is_err());
        assert!(welch_psd(&[1.0, 2.0, 3.0], 0.0, 2).is_err());
        assert!(welch_spectra(&[1.0, 2.0, 3.0], &[1.0, 2.0], 1.0, 2).is_err());
    }
}
