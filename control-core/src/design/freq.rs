use serde::Serialize;

use super::{DesignError, DiscreteTf};

/// `n` frequencies spaced logarithmically from `f_lo_hz` to `f_hi_hz`.
pub fn log_grid(f_lo_hz: f64, f_hi_hz: f64, n: usize) -> Result<Vec<f64>, DesignError> {
    check_grid(f_lo_hz, f_hi_hz, n, true)?;
    let (a, b) = (f_lo_hz.ln(), f_hi_hz.ln());
    Ok((0..n).map(|i| (a + (b - a) * i as f64 / (n - 1) as f64).exp()).collect())
}

/// `n` frequencies spaced linearly from `f_lo_hz` to `f_hi_hz` inclusive.
pub fn lin_grid(f_lo_hz: f64, f_hi_hz: f64, n: usize) -> Result<Vec<f64>, DesignError> {
    check_grid(f_lo_hz, f_hi_hz, n, false)?;
    Ok((0..n).map(|i| f_lo_hz + (f_hi_hz - f_lo_hz) * i as f64 / (n - 1) as f64).collect())
}

fn check_grid(lo: f64, hi: f64, n: usize, log: bool) -> Result<(), DesignError> {
    if n < 2 {
        return Err(DesignError::param("grid points", format!("{n} < 2")));
    }
    let lo_ok = if log { lo > 0.0 } else { lo >= 0.0 };
    if !(lo.is_finite() && hi.is_finite() && lo_ok && hi > lo) {
        return Err(DesignError::param("grid range", format!("[{lo}, {hi}] Hz is not a valid range")));
    }
    Ok(())
}

/// The loop `G·K` closed with unity negative feedback.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    /// Complementary sensitivity `T = GK/(1 + GK)`.
    pub t: DiscreteTf,
    /// Sensitivity `S = 1/(1 + GK)`.
    pub s: DiscreteTf,
}

/// Closes the loop and checks that it is stable (the poles of S).
pub fn feedback(g: &DiscreteTf, k: &DiscreteTf) -> Result<ClosedLoop, DesignError> {
    g.same_rate(k)?;
    let ol_num = g.num().mul(k.num());
    let ol_den = g.den().mul(k.den());
    let cl_den = ol_den.add(&ol_num);
    let ts = g.ts_s();
    let s = DiscreteTf::from_polys(&ol_den, &cl_den, ts)?;
    s.check_stable("closed loop S = 1/(1 + GK)")?;
    Ok(ClosedLoop { t: DiscreteTf::from_polys(&ol_num, &cl_den, ts)?, s })
}

/// Largest magnitude on a grid and where it occurs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub magnitude: f64,
    pub f_hz: f64,
}

impl Peak {
    pub fn db(&self) -> f64 {
        20.0 * self.magnitude.log10()
    }
}

pub fn peak(tf: &DiscreteTf, freqs_hz: &[f64]) -> Peak {
    freqs_hz
        .iter()
        .map(|&f| Peak { magnitude: tf.eval_hz(f).norm(), f_hz: f })
        .fold(Peak { magnitude: 0.0, f_hz: 0.0 }, |a, b| if b.magnitude > a.magnitude { b } else { a })
}

/// Classical margins of an open loop `L = G·K`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Margins {
    /// First frequency where |L| falls through 1.
    pub crossover_hz: Option<f64>,
    pub phase_margin_deg: Option<f64>,
    /// First frequency above the crossover where the phase crosses −180°.
    pub phase_crossover_hz: Option<f64>,
    pub gain_margin_db: Option<f64>,
}

/// Margins of `open_loop` on `freqs_hz` (ascending; a log grid is best).
pub fn margins(open_loop: &DiscreteTf, freqs_hz: &[f64]) -> Margins {
    let l = open_loop.response(freqs_hz);
    let mags: Vec<f64> = l.iter().map(|v| v.norm()).collect();
    let crossover_hz = crossover_index(&mags).map(|i| freqs_hz[i]);
    let phase_margin_deg = crossover_index(&mags).map(|i| 180.0 + l[i].arg().to_degrees());
    // Unwrapped phase; the first crossing of −180° at or after the crossover.
    let mut unwrapped = Vec::with_capacity(l.len());
    let mut offset = 0.0;
    for (i, v) in l.iter().enumerate() {
        let p = v.arg().to_degrees();
        if i > 0 {
            let prev: f64 = unwrapped[i - 1];
            while p + offset - prev > 180.0 {
                offset -= 360.0;
            }
            while p + offset - prev < -180.0 {
                offset += 360.0;
            }
        }
        unwrapped.push(p + offset);
    }
    let start = crossover_index(&mags).unwrap_or(0);
    let pc = (start.max(1)..l.len()).find(|&i| (unwrapped[i - 1] + 180.0) * (unwrapped[i] + 180.0) <= 0.0);
    Margins {
        crossover_hz,
        phase_margin_deg,
        phase_crossover_hz: pc.map(|i| freqs_hz[i]),
        gain_margin_db: pc.map(|i| -20.0 * mags[i].log10()),
    }
}

fn crossover_index(mags: &[f64]) -> Option<usize> {
    (1..mags.len()).find(|&i| mags[i - 1] >= 1.0 && mags[i] < 1.0)
}

/// First frequency (interpolated) at which `|tf|` falls below `1/√2` of its
/// value at the first grid point; `None` if it never does on the grid.
pub fn bandwidth_hz(tf: &DiscreteTf, freqs_hz: &[f64]) -> Option<f64> {
    let mags: Vec<f64> = freqs_hz.iter().map(|&f| tf.eval_hz(f).norm()).collect();
    let level = mags.first()? / std::f64::consts::SQRT_2;
    crossing(freqs_hz, &mags, level, false)
}

/// First grid interval in which `values` crosses `level` (upwards when
/// `rising`), linearly interpolated in frequency.
pub(crate) fn crossing(freqs_hz: &[f64], values: &[f64], level: f64, rising: bool) -> Option<f64> {
    let beyond = |v: f64| if rising { v > level } else { v < level };
    let i = values.iter().position(|&v| beyond(v))?;
    if i == 0 {
        return Some(freqs_hz[0]);
    }
    let (f0, f1, v0, v1) = (freqs_hz[i - 1], freqs_hz[i], values[i - 1], values[i]);
    Some(f0 + (f1 - f0) * (level - v0) / (v1 - v0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_have_exact_ends() {
        let g = log_grid(1.0, 1000.0, 4).unwrap();
        assert!((g[1] - 10.0).abs() < 1e-9 && (g[3] - 1000.0).abs() < 1e-9);
        assert_eq!(lin_grid(0.0, 2.0, 3).unwrap(), vec![0.0, 1.0, 2.0]);
        assert!(log_grid(0.0, 1.0, 10).is_err());
        assert!(lin_grid(0.0, 1.0, 1).is_err());
    }

    #[test]
    fn first_order_loop_has_textbook_bandwidth() {
        // G = Ts/(1 − z⁻¹)·z⁻¹ (integrator), K = ω_c: T ≈ ω_c/(s + ω_c), f_bw ≈ 10 Hz.
        let ts = 1e-4;
        let g = DiscreteTf::new(vec![0.0, ts], vec![1.0, -1.0], ts).unwrap();
        let k = DiscreteTf::gain(2.0 * std::f64::consts::PI * 10.0, ts).unwrap();
        let cl = feedback(&g, &k).unwrap();
        let bw = bandwidth_hz(&cl.t, &log_grid(0.1, 1000.0, 4000).unwrap()).unwrap();
        assert!((bw - 10.0).abs() < 0.1, "{bw}");
        assert!((cl.s.eval_hz(0.0).norm()) < 1e-12, "integrator rejects DC");
    }

    #[test]
    fn unstable_loop_is_rejected() {
        let ts = 1e-3;
        let g = DiscreteTf::new(vec![0.0, 0.0, 0.0, 1.0], vec![1.0, -1.0], ts).unwrap();
        let k = DiscreteTf::gain(5.0, ts).unwrap();
        assert!(matches!(feedback(&g, &k), Err(DesignError::Unstable { .. })));
    }
}
