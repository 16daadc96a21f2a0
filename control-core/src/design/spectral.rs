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
    positive("sample rate", fs_hz)?;
    if x.len() < 2 {
        return Err(DesignError::param("signal", format!("{} samples are too few for a spectrum", x.len())));
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(DesignError::param("signal", "contains non-finite samples"));
    }
    let n = segment_len.clamp(2, x.len());
    let window: Vec<f64> = (0..n).map(|i| Window::Hann.weight_periodic(i, n)).collect();
    let window_power: f64 = window.iter().map(|w| w * w).sum();
    let fft = FftPlanner::new().plan_fft_forward(n);
    let hop = (n / 2).max(1);
    let bins = n / 2 + 1;
    let mut psd = vec![0.0; bins];
    let mut buf = vec![C64::new(0.0, 0.0); n];
    let mut segments = 0usize;
    let mut start = 0;
    while start + n <= x.len() {
        let seg = &x[start..start + n];
        let mean = seg.iter().sum::<f64>() / n as f64;
        for ((b, &v), w) in buf.iter_mut().zip(seg).zip(&window) {
            *b = C64::new((v - mean) * w, 0.0);
        }
        fft.process(&mut buf);
        for (p, b) in psd.iter_mut().zip(&buf) {
            *p += b.norm_sqr();
        }
        segments += 1;
        start += hop;
    }
    let scale = 1.0 / (fs_hz * window_power * segments as f64);
    for (i, p) in psd.iter_mut().enumerate() {
        // One-sided: double all bins but DC and (for even n) Nyquist.
        let one_sided = if i == 0 || (n.is_multiple_of(2) && i == bins - 1) { 1.0 } else { 2.0 };
        *p *= scale * one_sided;
    }
    let freqs = (0..bins).map(|i| i as f64 * fs_hz / n as f64).collect();
    Ok((freqs, psd))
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
    fn rejects_bad_signals() {
        assert!(welch_psd(&[1.0], 1000.0, 16).is_err());
        assert!(welch_psd(&[1.0, f64::NAN, 0.0], 1000.0, 2).is_err());
        assert!(welch_psd(&[1.0, 2.0, 3.0], 0.0, 2).is_err());
    }
}
