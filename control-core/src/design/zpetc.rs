use serde::{Deserialize, Serialize};

use profile_bounds::{Bound, Bounded};

use super::{DesignError, DiscreteTf, Poly};
use crate::C64;

/// Which zeros of T the ZPETC inverse may cancel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZpetcOptions {
    /// Zeros whose equivalent continuous damping ratio `ζ = −Re(s)/|s|`,
    /// `s = ln(z)/Ts`, is below this are treated as uncancellable: cancelling
    /// them would put lightly damped poles into L, which ring on any model
    /// error. 0 cancels every zero strictly inside the unit circle.
    pub min_zero_damping: f64,
}

/// The range of each of its numbers.
impl Bounded for ZpetcOptions {
    const BOUNDS: &'static [Bound] = &[Bound::new("min_zero_damping", 0.0, 1.0)];
}

impl Default for ZpetcOptions {
    fn default() -> Self {
        Self { min_zero_damping: 0.0 }
    }
}

/// A ZPETC inverse and what went into it.
#[derive(Debug, Clone)]
pub struct Zpetc {
    /// Causal learning filter L; `T·L·z^{l_d}` is real and 1 at DC.
    pub filter: DiscreteTf,
    /// Preview `l_d` in samples: the delay of `L` relative to the ideal inverse.
    pub preview_samples: usize,
    pub cancelled_zeros: Vec<C64>,
    pub uncancelled_zeros: Vec<C64>,
}

/// Zero-phase-error tracking inverse (Tomizuka 1987) of a stable `T`.
///
/// With `T = z^{−d} B_a(z⁻¹) B_u(z⁻¹) / A(z⁻¹)`, where `B_u` holds the
/// zeros that may not be cancelled, the causal filter is
/// `L = A(z⁻¹) · z^{−s}B_u(z) / (B_a(z⁻¹) · B_u(1)²)` with `s = deg B_u` and
/// preview `l_d = d + s`; then `T L z^{l_d} = B_u(z⁻¹) B_u(z) / B_u(1)²`,
/// real and non-negative on the unit circle and 1 at DC.
pub fn zpetc(t: &DiscreteTf, options: ZpetcOptions) -> Result<Zpetc, DesignError> {
    if !(options.min_zero_damping.is_finite() && (0.0..1.0).contains(&options.min_zero_damping)) {
        return Err(DesignError::param("min_zero_damping", format!("{} must lie in [0, 1)", options.min_zero_damping)));
    }
    t.check_stable("T (ZPETC needs a stable system to invert)")?;
    if t.num().is_zero() {
        return Err(DesignError::InvalidModel("T is identically zero: nothing to invert".into()));
    }
    let ts = t.ts_s();
    let d = t.delay_samples();
    let lead = t.num().coeffs()[d];
    let (cancelled, uncancelled): (Vec<C64>, Vec<C64>) =
        t.zeros()?.into_iter().partition(|z| z.norm() < 1.0 - 1e-9 && damping_ratio(*z) >= options.min_zero_damping);
    let b_a = Poly::from_reciprocal_roots(&cancelled)?.scale(lead);
    let b_u = Poly::from_reciprocal_roots(&uncancelled)?;
    let b_u_dc: f64 = b_u.coeffs().iter().sum();
    if b_u_dc.abs() < 1e-12 {
        return Err(DesignError::InvalidModel("T has a zero at z = 1: no inverse with unit DC gain exists".into()));
    }
    let s = uncancelled.len();
    let num = t.den().mul(&b_u.reversed_to_degree(s));
    let den = b_a.scale(b_u_dc * b_u_dc);
    Ok(Zpetc {
        filter: DiscreteTf::from_polys(&num, &den, ts)?,
        preview_samples: d + s,
        cancelled_zeros: cancelled,
        uncancelled_zeros: uncancelled,
    })
}

/// Damping ratio of the continuous pole `ln(z)/Ts` (independent of Ts).
fn damping_ratio(z: C64) -> f64 {
    let s = z.ln();
    if s.norm() == 0.0 { 1.0 } else { -s.re / s.norm() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t_with_outside_zero() -> DiscreteTf {
        // T = z⁻² (1 − 0.5 z⁻¹)(1 + 2 z⁻¹) / A with A stable and T(1) = 1.
        let num = Poly::from_reciprocal_roots(&[C64::new(0.5, 0.0), C64::new(-2.0, 0.0)]).unwrap();
        let den = Poly::from_reciprocal_roots(&[C64::new(0.6, 0.2), C64::new(0.6, -0.2), C64::new(0.3, 0.0)]).unwrap();
        let k = den.coeffs().iter().sum::<f64>() / num.coeffs().iter().sum::<f64>();
        DiscreteTf::from_polys(&num.scale(k).shift(2), &den, 1e-3).unwrap()
    }

    #[test]
    fn t_l_preview_is_real_and_unity_at_dc() {
        let t = t_with_outside_zero();
        let z = zpetc(&t, ZpetcOptions::default()).unwrap();
        assert_eq!(z.preview_samples, 3);
        assert_eq!(z.uncancelled_zeros.len(), 1);
        let ts = t.ts_s();
        for f in [0.0, 10.0, 100.0, 300.0, 499.0] {
            let w = 2.0 * std::f64::consts::PI * f * ts;
            let v = t.eval_hz(f) * z.filter.eval_hz(f) * C64::from_polar(1.0, w * z.preview_samples as f64);
            assert!(v.im.abs() < 1e-9, "imaginary part {} at {f} Hz", v.im);
            assert!(v.re > 0.0 && v.re <= 1.0 + 1e-12);
        }
        let dc = t.eval_hz(0.0) * z.filter.eval_hz(0.0);
        assert!((dc.re - 1.0).abs() < 1e-12 && dc.im.abs() < 1e-12);
    }

    #[test]
    fn damping_threshold_keeps_light_zeros() {
        let zeros = [C64::from_polar(0.99, 0.5), C64::from_polar(0.99, -0.5)];
        let num = Poly::from_reciprocal_roots(&zeros).unwrap().shift(1);
        let t = DiscreteTf::from_polys(&num, &Poly::new(vec![1.0, -0.5]), 1e-3).unwrap();
        assert_eq!(zpetc(&t, ZpetcOptions::default()).unwrap().cancelled_zeros.len(), 2);
        let strict = zpetc(&t, ZpetcOptions { min_zero_damping: 0.1 }).unwrap();
        assert_eq!(strict.uncancelled_zeros.len(), 2);
        assert_eq!(strict.preview_samples, 3);
    }

    #[test]
    fn rejects_unstable_and_bad_options() {
        let t = DiscreteTf::new(vec![0.0, 1.0], vec![1.0, -1.2], 1e-3).unwrap();
        assert!(matches!(zpetc(&t, ZpetcOptions::default()), Err(DesignError::Unstable { .. })));
        let t = t_with_outside_zero();
        assert!(zpetc(&t, ZpetcOptions { min_zero_damping: f64::NAN }).is_err());
        let zero_at_one = DiscreteTf::new(vec![0.0, 1.0, -1.0], vec![1.0, -0.5], 1e-3).unwrap();
        assert!(zpetc(&zero_at_one, ZpetcOptions::default()).is_err());
    }
}
