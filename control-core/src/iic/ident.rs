//! Identification for IIC: maximum-length PRBS excitation, the H1 estimate
//! of the plant from closed-loop data, and the process sensitivity
//! `G_m = Ĥ/(1 + Ĥ C_fb)` on the trial's frequency grid.

use serde::Serialize;

use crate::C64;
use crate::design::{DesignError, DiscreteTf, welch_spectra};

/// The bytes [`prbs_mls`] allocates for `bits` (at most 16).
pub const fn prbs_mls_bytes(bits: u32) -> u64 {
    ((1u64 << bits) - 1) * size_of::<f64>() as u64
}

/// Maximum-length sequence of `2^bits − 1` chips, ±1, from a Fibonacci LFSR
/// with primitive feedback taps (3 ≤ bits ≤ 16).
pub fn prbs_mls(bits: u32) -> Result<Vec<f64>, DesignError> {
    // Taps (1-based) of primitive trinomials/pentanomials for each length.
    const TAPS: [&[u32]; 14] = [
        &[3, 2],
        &[4, 3],
        &[5, 3],
        &[6, 5],
        &[7, 6],
        &[8, 6, 5, 4],
        &[9, 5],
        &[10, 7],
        &[11, 9],
        &[12, 11, 10, 4],
        &[13, 12, 11, 8],
        &[14, 13, 12, 2],
        &[15, 14],
        &[16, 15, 13, 4],
    ];
    if !(3..=16).contains(&bits) {
        return Err(DesignError::param("prbs bits", format!("{bits} is outside 3..=16")));
    }
    let taps = TAPS[(bits - 3) as usize];
    let len = (1usize << bits) - 1;
    let mut state: u32 = 1;
    Ok((0..len)
        .map(|_| {
            let out = state & 1;
            let fb = taps.iter().fold(0, |acc, &t| acc ^ ((state >> (bits - t)) & 1));
            state = (state >> 1) | (fb << (bits - 1));
            if out == 1 { 1.0 } else { -1.0 }
        })
        .collect())
}

/// An identified model on the trial grid (`n/2 + 1` bins of `k·fs/n`).
#[derive(Debug, Clone, Serialize)]
pub struct Identified {
    pub freqs_hz: Vec<f64>,
    /// H1 estimate of the plant H.
    #[serde(skip)]
    pub h: Vec<C64>,
    pub coherence: Vec<f64>,
    /// Process sensitivity; zero on unusable bins.
    #[serde(skip)]
    pub g_m: Vec<C64>,
    /// Bins left out of learning (DC, low coherence, |G_m| ≈ 0), with the reason.
    pub unusable: Vec<(usize, &'static str)>,
    pub segments: usize,
}

impl Identified {
    /// The bytes an identification on trials of `n` holds: per bin the
    /// frequency, Ĥ, the coherence and G_m (the unusable bins' list at most
    /// one entry per bin).
    pub const fn bytes(n: usize) -> u64 {
        let bins = n as u64 / 2 + 1;
        bins * (2 * size_of::<f64>() + 2 * size_of::<C64>() + size_of::<(usize, &str)>()) as u64
    }
}

/// H1 (`S_uy/S_uu`, Welch, Hann, half overlap, segments of `n`) from the
/// plant input `u` and output `y` recorded in closed loop, then
/// `G_m = Ĥ/(1 + Ĥ C_fb)`. Bins with coherence below `min_coherence`, DC
/// (C_fb's integrator makes G_m(0) = 0) and bins where |G_m| is below
/// `1e-9·max|G_m|` are marked unusable and get G_m = 0.
pub fn identify(
    u: &[f64],
    y: &[f64],
    cfb: &DiscreteTf,
    n: usize,
    min_coherence: f64,
) -> Result<Identified, DesignError> {
    if !(0.0..=1.0).contains(&min_coherence) {
        return Err(DesignError::param("min_coherence", format!("{min_coherence} must lie in [0, 1]")));
    }
    if u.len() < n {
        return Err(DesignError::param("identification record", format!("{} samples < one trial of {n}", u.len())));
    }
    let fs = 1.0 / cfb.ts_s();
    let s = welch_spectra(u, y, fs, n)?;
    let coherence = s.coherence();
    let h: Vec<C64> =
        s.sxy.iter().zip(&s.sxx).map(|(c, a)| if *a > 0.0 { c / a } else { C64::new(0.0, 0.0) }).collect();
    let mut g_m: Vec<C64> =
        h.iter().zip(&s.freqs_hz).map(|(h, &f)| h / (C64::new(1.0, 0.0) + h * cfb.eval_hz(f))).collect();
    let max = g_m.iter().skip(1).fold(0.0_f64, |m, g| m.max(g.norm()));
    let mut unusable = vec![(0, "DC: the integrator of C_fb makes G_m zero")];
    for k in 1..g_m.len() {
        let reason = if !(g_m[k].re.is_finite() && g_m[k].im.is_finite()) {
            Some("non-finite estimate")
        } else if coherence[k] < min_coherence {
            Some("coherence below the threshold")
        } else if g_m[k].norm() < 1e-9 * max {
            Some("|G_m| ≈ 0")
        } else {
            None
        };
        if let Some(r) = reason {
            unusable.push((k, r));
        }
    }
    for &(k, _) in &unusable {
        g_m[k] = C64::new(0.0, 0.0);
    }
    Ok(Identified { freqs_hz: s.freqs_hz, h, coherence, g_m, unusable, segments: s.segments })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mls_has_full_period_and_balance() {
        for bits in [3, 7, 12] {
            let s = prbs_mls(bits).unwrap();
            assert_eq!(s.len(), (1 << bits) - 1);
            // An m-sequence has one more +1 than −1, and its cyclic
            // autocorrelation is −1 at every non-zero lag.
            assert_eq!(s.iter().sum::<f64>(), 1.0);
            for lag in [1, 2, s.len() / 2] {
                let r: f64 = (0..s.len()).map(|i| s[i] * s[(i + lag) % s.len()]).sum();
                assert_eq!(r, -1.0, "bits {bits}, lag {lag}");
            }
        }
        assert!(prbs_mls(2).is_err());
    }
}
