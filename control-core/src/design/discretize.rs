use nalgebra::DMatrix;

use super::error::positive;
use super::{ContinuousTf, DesignError, DiscreteTf, Poly};
use crate::C64;

/// Zero-order-hold discretisation with sample time `ts_s`, followed by an
/// extra input delay of `delay_samples` (`z^{−d}`).
///
/// The model is realised in controllable canonical form after scaling
/// frequency by ω₀ (so the companion matrix has entries of order ω₀ rather
/// than spanning twenty decades), then `[[A, B], [0, 0]]·Ts` is
/// exponentiated. The numerator follows as `det(zI − A_d + B_d C) +
/// (D − 1)·det(zI − A_d)`, the SISO identity behind MATLAB's `ss2tf`.
pub fn zoh(g: &ContinuousTf, ts_s: f64, delay_samples: usize) -> Result<DiscreteTf, DesignError> {
    positive("sample time ts_s", ts_s)?;
    let (num, den) = (g.num().coeffs(), g.den().coeffs());
    let n = g.den().degree();
    if n == 0 {
        return Ok(DiscreteTf::gain(num[0] / den[0], ts_s)?.delayed(delay_samples));
    }
    let w0 = frequency_scale(den);
    // G(ω₀σ): divide coefficient i by d_n·ω₀^{n−i} to make the σ-denominator monic.
    let scaled = |c: &[f64]| -> Vec<f64> {
        (0..=n).map(|i| c.get(i).copied().unwrap_or(0.0) / (den[n] * w0.powi((n - i) as i32))).collect()
    };
    let (sn, sd) = (scaled(num), scaled(den));
    let d_through = sn[n];
    let c_row: Vec<f64> = (0..n).map(|i| sn[i] - d_through * sd[i]).collect();

    // Augmented matrix [[A, B], [0, 0]]·Ts with A = ω₀·A_σ, B = ω₀·e_n.
    let mut m = DMatrix::<f64>::zeros(n + 1, n + 1);
    for i in 0..n - 1 {
        m[(i, i + 1)] = w0 * ts_s;
    }
    for j in 0..n {
        m[(n - 1, j)] = -sd[j] * w0 * ts_s;
    }
    m[(n - 1, n)] = w0 * ts_s;
    let phi = m.exp();
    if phi.iter().any(|v| !v.is_finite()) {
        return Err(DesignError::Numerical("matrix exponential overflowed".into()));
    }
    let ad = phi.view((0, 0), (n, n)).into_owned();
    let bd = phi.view((0, n), (n, 1)).into_owned();
    let c = DMatrix::from_row_slice(1, n, &c_row);
    let den_z = char_poly_z_inv(&ad)?;
    let closed = char_poly_z_inv(&(&ad - &bd * &c))?;
    let num_z = closed.add(&den_z.scale(d_through - 1.0));
    Ok(DiscreteTf::from_polys(&num_z, &den_z, ts_s)?.delayed(delay_samples))
}

/// Tustin (bilinear) discretisation `s = c·(1 − z⁻¹)/(1 + z⁻¹)` with
/// `c = 2/Ts`, or with `c = ω_p / tan(ω_p Ts/2)` when `prewarp_hz` is given
/// (the response is then exact at that frequency).
pub fn tustin(g: &ContinuousTf, ts_s: f64, prewarp_hz: Option<f64>) -> Result<DiscreteTf, DesignError> {
    positive("sample time ts_s", ts_s)?;
    let c = match prewarp_hz {
        None => 2.0 / ts_s,
        Some(f) => {
            positive("prewarp frequency", f)?;
            if f >= 0.5 / ts_s {
                return Err(DesignError::param("prewarp frequency", format!("{f} Hz is not below Nyquist")));
            }
            let w = 2.0 * std::f64::consts::PI * f;
            w / (w * ts_s / 2.0).tan()
        }
    };
    let n = g.den().degree();
    // Σ pᵢ cⁱ (1 − z⁻¹)ⁱ (1 + z⁻¹)ⁿ⁻ⁱ
    let map = |p: &Poly| {
        p.coeffs().iter().enumerate().fold(Poly::new(vec![0.0]), |acc, (i, &pi)| {
            let term = Poly::binomial_power(1.0, -1.0, i).mul(&Poly::binomial_power(1.0, 1.0, n - i));
            acc.add(&term.scale(pi * c.powi(i as i32)))
        })
    };
    DiscreteTf::from_polys(&map(g.num()), &map(g.den()), ts_s)
}

/// A characteristic frequency of `D(s)`: `|d_k/d_n|^{1/(n−k)}` for the lowest
/// non-zero `d_k` (the geometric mean of the non-zero root magnitudes).
fn frequency_scale(den: &[f64]) -> f64 {
    let n = den.len() - 1;
    den.iter()
        .position(|&c| c != 0.0)
        .filter(|&k| k < n)
        .map(|k| (den[k] / den[n]).abs().powf(1.0 / (n - k) as f64))
        .filter(|w| w.is_finite() && *w > 0.0)
        .unwrap_or(1.0)
}

/// `det(zI − X)` as a polynomial in z⁻¹: `Π(1 − λᵢ z⁻¹)`.
fn char_poly_z_inv(x: &DMatrix<f64>) -> Result<Poly, DesignError> {
    let eig: Vec<C64> = x.complex_eigenvalues().iter().copied().collect();
    if eig.iter().any(|l| !(l.re.is_finite() && l.im.is_finite())) {
        return Err(DesignError::Numerical("eigenvalues did not converge".into()));
    }
    Poly::from_reciprocal_roots(&eig)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoh_first_order_matches_closed_form() {
        // a/(s + a) → (1 − e^{−aTs}) z⁻¹ / (1 − e^{−aTs} z⁻¹)
        let (a, ts) = (300.0, 1e-3);
        let g = ContinuousTf::new(vec![a], vec![a, 1.0]).unwrap();
        let gd = zoh(&g, ts, 0).unwrap();
        let p = (-a * ts).exp();
        let (b, d) = (gd.num().coeffs(), gd.den().coeffs());
        assert!(b[0].abs() < 1e-14);
        assert!((b[1] - (1.0 - p)).abs() < 1e-12, "{b:?}");
        assert!((d[1] + p).abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn zoh_integrator_and_extra_delay() {
        // 1/s → Ts z⁻¹/(1 − z⁻¹), then ·z⁻³
        let ts = 2.5e-4;
        let gd = zoh(&ContinuousTf::new(vec![1.0], vec![0.0, 1.0]).unwrap(), ts, 3).unwrap();
        assert_eq!(gd.delay_samples(), 4);
        assert!((gd.num().coeffs()[4] - ts).abs() < 1e-15);
        assert!((gd.den().coeffs()[1] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn zoh_resonance_matches_continuous_at_low_frequency() {
        // ω²/(s² + 2ζωs + ω²) at 500 Hz, ζ = 0.02, sampled at 20 kHz: ZOH adds
        // half a sample of delay; its magnitude must agree closely below the mode.
        let w: f64 = 2.0 * std::f64::consts::PI * 500.0;
        let g = ContinuousTf::new(vec![w * w], vec![w * w, 2.0 * 0.02 * w, 1.0]).unwrap();
        let gd = zoh(&g, 5e-5, 0).unwrap();
        for f in [1.0, 50.0, 200.0] {
            let (c, d) = (g.eval_hz(f), gd.eval_hz(f));
            assert!((c.norm() - d.norm()).abs() / c.norm() < 1e-3, "at {f} Hz: {c} vs {d}");
        }
        assert!((gd.dc_gain() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn tustin_maps_pi_to_closed_form() {
        let (k, wz, ts) = (2.0, 30.0, 1e-3);
        let pi = ContinuousTf::new(vec![k * wz, k], vec![0.0, 1.0]).unwrap();
        let d = tustin(&pi, ts, None).unwrap();
        let b = d.num().coeffs();
        assert!((b[0] - k * (1.0 + wz * ts / 2.0)).abs() < 1e-12);
        assert!((b[1] - k * (wz * ts / 2.0 - 1.0)).abs() < 1e-12);
        assert_eq!(d.den().coeffs(), &[1.0, -1.0]);
    }

    #[test]
    fn tustin_prewarp_is_exact_at_its_frequency() {
        let w: f64 = 2.0 * std::f64::consts::PI * 900.0;
        let g = ContinuousTf::new(vec![w], vec![w, 1.0]).unwrap();
        let d = tustin(&g, 1.0 / 4000.0, Some(900.0)).unwrap();
        assert!((d.eval_hz(900.0) - g.eval_hz(900.0)).norm() < 1e-12);
        assert!(tustin(&g, 1.0 / 4000.0, Some(2000.0)).is_err());
    }
}
