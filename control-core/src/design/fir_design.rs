use serde::{Deserialize, Serialize};

use super::DesignError;
use super::error::positive;

/// Window for FIR design by the window method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Window {
    Rectangular,
    Hann,
    #[default]
    Hamming,
    Blackman,
}

impl Window {
    /// Symmetric window of `taps` points (for filter design).
    fn weight(self, n: usize, taps: usize) -> f64 {
        if taps == 1 {
            return 1.0;
        }
        self.at(n as f64 / (taps - 1) as f64)
    }

    /// Periodic window of period `len` (for spectral estimation: the DFT of a
    /// segment sees it as one period of a periodic signal).
    pub(crate) fn weight_periodic(self, n: usize, len: usize) -> f64 {
        self.at(n as f64 / len as f64)
    }

    /// The window at relative position `t ∈ [0, 1]`.
    fn at(self, t: f64) -> f64 {
        let x = 2.0 * std::f64::consts::PI * t;
        match self {
            Window::Rectangular => 1.0,
            Window::Hann => 0.5 - 0.5 * x.cos(),
            Window::Hamming => 0.54 - 0.46 * x.cos(),
            Window::Blackman => 0.42 - 0.5 * x.cos() + 0.08 * (2.0 * x).cos(),
        }
    }
}

/// Linear-phase low-pass FIR by the window method: a windowed ideal
/// low-pass `sinc`, normalised to unit DC gain.
///
/// `taps` must be odd so the group delay `q_d = (taps − 1)/2` is a whole
/// number of samples and the memory loop of repetitive control stays
/// sample-aligned (an even count gives a half-sample delay).
pub fn lowpass_fir(taps: usize, cutoff_hz: f64, fs_hz: f64, window: Window) -> Result<Vec<f64>, DesignError> {
    positive("sample rate", fs_hz)?;
    positive("cut-off frequency", cutoff_hz)?;
    if taps.is_multiple_of(2) {
        return Err(DesignError::param(
            "taps",
            format!("{taps} is even: the group delay would be a half sample; use an odd count such as {}", taps + 1),
        ));
    }
    if cutoff_hz >= fs_hz / 2.0 {
        return Err(DesignError::param(
            "cut-off frequency",
            format!("{cutoff_hz} Hz is not below the Nyquist frequency {} Hz", fs_hz / 2.0),
        ));
    }
    let fc = cutoff_hz / fs_hz; // cycles per sample
    let centre = (taps - 1) / 2;
    // Compute one half and mirror it, so the taps are symmetric to the bit
    // and the phase is exactly linear.
    let mut h: Vec<f64> = (0..taps)
        .map(|n| {
            let k = n.min(taps - 1 - n);
            let m = (centre - k) as f64;
            let ideal = if k == centre {
                2.0 * fc
            } else {
                (2.0 * std::f64::consts::PI * fc * m).sin() / (std::f64::consts::PI * m)
            };
            ideal * window.weight(k, taps)
        })
        .collect();
    let sum: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= sum);
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::Fir;

    #[test]
    fn paper_q_is_symmetric_unit_dc_with_stated_delay() {
        let h = lowpass_fir(101, 220.0, 4000.0, Window::Hamming).unwrap();
        let fir = Fir::new(&h).unwrap();
        assert!((fir.dc_gain() - 1.0).abs() < 1e-14);
        assert_eq!(fir.linear_phase_delay_samples(), Some(50.0));
        for i in 0..50 {
            assert_eq!(h[i], h[100 - i]);
        }
    }

    #[test]
    fn response_is_half_at_cutoff_and_small_in_stopband() {
        let fs = 4000.0;
        let h = lowpass_fir(101, 220.0, fs, Window::Hamming).unwrap();
        let mag = |f: f64| {
            let w = 2.0 * std::f64::consts::PI * f / fs;
            let (re, im) = h
                .iter()
                .enumerate()
                .fold((0.0, 0.0), |(r, i), (n, v)| (r + v * (w * n as f64).cos(), i - v * (w * n as f64).sin()));
            (re * re + im * im).sqrt()
        };
        assert!((mag(220.0) - 0.5).abs() < 0.02, "{}", mag(220.0));
        // Hamming: ≥ 50 dB stop-band attenuation beyond the transition band.
        assert!(mag(400.0) < 10f64.powf(-50.0 / 20.0));
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(lowpass_fir(100, 220.0, 4000.0, Window::Hamming).is_err());
        assert!(lowpass_fir(101, 2000.0, 4000.0, Window::Hamming).is_err());
        assert!(lowpass_fir(101, f64::NAN, 4000.0, Window::Hamming).is_err());
        assert!(lowpass_fir(101, 0.0, 4000.0, Window::Hamming).is_err());
    }
}
