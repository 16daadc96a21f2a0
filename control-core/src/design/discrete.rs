use super::poly::real_factors;
use super::{DesignError, Poly};
use crate::C64;
use crate::rt::{Biquad, Sos};

/// Discrete-time transfer function `B(z⁻¹)/A(z⁻¹)` with sample time `ts_s`.
///
/// Polynomials are in z⁻¹ (ascending), `A(0) = 1` after normalisation, so the
/// system is causal by construction and a pure delay is a leading run of
/// zeros in `B`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteTf {
    num: Poly,
    den: Poly,
    ts_s: f64,
}

impl DiscreteTf {
    /// Rejects empty or non-finite coefficients, a bad sample time, and
    /// non-causal models (leading zeros of `A` not matched by `B`).
    pub fn new(num: Vec<f64>, den: Vec<f64>, ts_s: f64) -> Result<Self, DesignError> {
        super::error::positive("sample time ts_s", ts_s)?;
        if num.is_empty() || den.is_empty() {
            return Err(DesignError::InvalidModel("numerator and denominator need coefficients".into()));
        }
        if num.iter().chain(&den).any(|c| !c.is_finite()) {
            return Err(DesignError::InvalidModel("coefficients must be finite".into()));
        }
        let lead = den.iter().take_while(|&&c| c == 0.0).count();
        if lead == den.len() {
            return Err(DesignError::InvalidModel("denominator is zero".into()));
        }
        let num_lead = num.iter().take_while(|&&c| c == 0.0).count();
        if num_lead < lead && num_lead < num.len() {
            return Err(DesignError::InvalidModel(format!(
                "non-causal: the output would lead the input by {} samples",
                lead - num_lead
            )));
        }
        let a0 = den[lead];
        let den: Vec<f64> = den[lead..].iter().map(|c| c / a0).collect();
        let num: Vec<f64> = num.iter().skip(lead.min(num.len())).map(|c| c / a0).collect();
        let num = if num.is_empty() { vec![0.0] } else { num };
        Ok(Self { num: Poly::new(num), den: Poly::new(den), ts_s })
    }

    pub(crate) fn from_polys(num: &Poly, den: &Poly, ts_s: f64) -> Result<Self, DesignError> {
        Self::new(num.coeffs().to_vec(), den.coeffs().to_vec(), ts_s)
    }

    /// A static gain.
    pub fn gain(k: f64, ts_s: f64) -> Result<Self, DesignError> {
        Self::new(vec![k], vec![1.0], ts_s)
    }

    pub fn num(&self) -> &Poly {
        &self.num
    }

    pub fn den(&self) -> &Poly {
        &self.den
    }

    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// Number of leading zero coefficients of `B`: the pure delay in samples.
    pub fn delay_samples(&self) -> usize {
        self.num.coeffs().iter().take_while(|&&c| c == 0.0).count()
    }

    /// Response at `f_hz`: `B(e^{−jωTs})/A(e^{−jωTs})`.
    pub fn eval_hz(&self, f_hz: f64) -> C64 {
        let zinv = C64::from_polar(1.0, -2.0 * std::f64::consts::PI * f_hz * self.ts_s);
        self.num.eval(zinv) / self.den.eval(zinv)
    }

    pub fn response(&self, freqs_hz: &[f64]) -> Vec<C64> {
        freqs_hz.iter().map(|&f| self.eval_hz(f)).collect()
    }

    /// Gain at z = 1 (infinite for an integrator).
    pub fn dc_gain(&self) -> f64 {
        self.num.coeffs().iter().sum::<f64>() / self.den.coeffs().iter().sum::<f64>()
    }

    /// Zeros in the z-plane, the pure delay excluded.
    pub fn zeros(&self) -> Result<Vec<C64>, DesignError> {
        z_plane_roots(&self.num)
    }

    /// Poles in the z-plane (poles at z = 0 from a shorter `A` excluded).
    pub fn poles(&self) -> Result<Vec<C64>, DesignError> {
        z_plane_roots(&self.den)
    }

    /// `Ok` when every pole lies strictly inside the unit circle.
    pub fn check_stable(&self, what: &'static str) -> Result<(), DesignError> {
        let worst = self.poles()?.into_iter().max_by(|a, b| a.norm().total_cmp(&b.norm()));
        match worst {
            Some(p) if p.norm() >= 1.0 - 1e-12 => Err(DesignError::Unstable {
                what,
                pole: format!(
                    "{}{}{}i",
                    super::error::short(p.re),
                    if p.im < 0.0 { "" } else { "+" },
                    super::error::short(p.im)
                ),
                radius: p.norm(),
            }),
            _ => Ok(()),
        }
    }

    /// Series connection `self · other`.
    pub fn series(&self, other: &DiscreteTf) -> Result<DiscreteTf, DesignError> {
        self.same_rate(other)?;
        Self::from_polys(&self.num.mul(&other.num), &self.den.mul(&other.den), self.ts_s)
    }

    /// `z^{−d} · self`.
    pub fn delayed(&self, d: usize) -> DiscreteTf {
        Self { num: self.num.shift(d), den: self.den.clone(), ts_s: self.ts_s }
    }

    pub(crate) fn same_rate(&self, other: &DiscreteTf) -> Result<(), DesignError> {
        if (self.ts_s - other.ts_s).abs() > 1e-12 * self.ts_s {
            return Err(DesignError::InvalidModel(format!(
                "sample times differ: {} s and {} s",
                self.ts_s, other.ts_s
            )));
        }
        Ok(())
    }

    /// Second-order sections for the run-time loop. Poles are paired with the
    /// nearest zeros, most lightly damped first, to keep intermediate gains
    /// moderate; the pure delay becomes delay-only sections.
    pub fn to_sos(&self) -> Result<Sos, DesignError> {
        let d = self.delay_samples();
        if d == self.num.coeffs().len() {
            return Ok(Sos::new(0.0, Vec::new())?);
        }
        let gain = self.num.coeffs()[d] / self.den.coeffs()[0];
        let mut zero_factors = real_factors(&self.zeros()?)?;
        let mut pole_factors = real_factors(&self.poles()?)?;
        pole_factors.sort_by(|a, b| max_radius(b).total_cmp(&max_radius(a)));
        let mut sections = Vec::new();
        for poles in &pole_factors {
            let nearest = (0..zero_factors.len())
                .min_by(|&i, &j| distance(&zero_factors[i], poles).total_cmp(&distance(&zero_factors[j], poles)));
            let zeros = nearest.map(|i| zero_factors.swap_remove(i)).unwrap_or_default();
            sections.push(biquad(&zeros, poles)?);
        }
        for zeros in &zero_factors {
            sections.push(biquad(zeros, &[])?);
        }
        let pure_delay = |b1, b2| Biquad { b0: 0.0, b1, b2, a1: 0.0, a2: 0.0 };
        sections.extend(std::iter::repeat_n(pure_delay(0.0, 1.0), d / 2));
        if !d.is_multiple_of(2) {
            sections.push(pure_delay(1.0, 0.0));
        }
        Ok(Sos::new(gain, sections)?)
    }
}

/// Roots in z of a polynomial in z⁻¹, with leading zeros (delays) and the
/// implied poles/zeros at the origin left out.
fn z_plane_roots(p: &Poly) -> Result<Vec<C64>, DesignError> {
    let c = p.coeffs();
    let lead = c.iter().take_while(|&&x| x == 0.0).count();
    if lead == c.len() {
        return Ok(Vec::new());
    }
    // Σ cᵢ z⁻ⁱ (i ≥ lead) = z^{−n} Σ cᵢ z^{n−i}: reversed coefficients in z.
    Poly::new(c[lead..].to_vec()).reversed().roots()
}

fn max_radius(roots: &[C64]) -> f64 {
    roots.iter().fold(0.0, |m, r| m.max(r.norm()))
}

fn distance(a: &[C64], b: &[C64]) -> f64 {
    match (a.first(), b.first()) {
        (Some(x), Some(y)) => (x - y).norm(),
        _ => f64::INFINITY,
    }
}

/// `Π(1 − zᵢ z⁻¹) / Π(1 − pᵢ z⁻¹)` with at most two of each.
fn biquad(zeros: &[C64], poles: &[C64]) -> Result<Biquad, DesignError> {
    let quad = |roots: &[C64]| -> Result<[f64; 3], DesignError> {
        let c = Poly::from_reciprocal_roots(roots)?;
        let at = |i: usize| c.coeffs().get(i).copied().unwrap_or(0.0);
        Ok([at(0), at(1), at(2)])
    };
    let b = quad(zeros)?;
    let a = quad(poles)?;
    Ok(Biquad { b0: b[0], b1: b[1], b2: b[2], a1: a[1], a2: a[2] })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalises_and_strips_common_delay() {
        let tf = DiscreteTf::new(vec![0.0, 2.0, 1.0], vec![0.0, 2.0, -1.0], 1e-3).unwrap();
        assert_eq!(tf.num().coeffs(), &[1.0, 0.5]);
        assert_eq!(tf.den().coeffs(), &[1.0, -0.5]);
    }

    #[test]
    fn rejects_non_causal_and_bad_input() {
        assert!(matches!(
            DiscreteTf::new(vec![1.0], vec![0.0, 1.0], 1e-3),
            Err(DesignError::InvalidModel(m)) if m.contains("non-causal")
        ));
        assert!(DiscreteTf::new(vec![], vec![1.0], 1e-3).is_err());
        assert!(DiscreteTf::new(vec![f64::NAN], vec![1.0], 1e-3).is_err());
        assert!(DiscreteTf::new(vec![1.0], vec![0.0], 1e-3).is_err());
        assert!(DiscreteTf::new(vec![1.0], vec![1.0], 0.0).is_err());
    }

    #[test]
    fn sos_realisation_matches_transfer_function() {
        let ts = 1e-3;
        let num = Poly::from_reciprocal_roots(&[C64::new(0.9, 0.3), C64::new(0.9, -0.3), C64::new(-3.0, 0.0)])
            .unwrap()
            .shift(2)
            .scale(0.7);
        let den = Poly::from_reciprocal_roots(&[
            C64::new(0.95, 0.2),
            C64::new(0.95, -0.2),
            C64::new(0.5, 0.0),
            C64::new(-0.2, 0.0),
        ])
        .unwrap();
        let tf = DiscreteTf::from_polys(&num, &den, ts).unwrap();
        let mut sos = tf.to_sos().unwrap();
        // Impulse response by direct recursion of the difference equation.
        let (b, a) = (tf.num().coeffs(), tf.den().coeffs());
        let mut x = vec![0.0; 200];
        x[0] = 1.0;
        let mut y = vec![0.0; 200];
        for k in 0..200 {
            let mut acc = 0.0;
            for (i, bi) in b.iter().enumerate().filter(|(i, _)| *i <= k) {
                acc += bi * x[k - i];
            }
            for (i, ai) in a.iter().enumerate().skip(1).filter(|(i, _)| *i <= k) {
                acc -= ai * y[k - i];
            }
            y[k] = acc;
            assert!((sos.step(x[k]) - y[k]).abs() < 1e-10, "sample {k}");
        }
    }

    #[test]
    fn stability_check_names_the_pole() {
        let tf = DiscreteTf::new(vec![1.0], vec![1.0, -1.5], 1e-3).unwrap();
        assert!(matches!(tf.check_stable("test"), Err(DesignError::Unstable { .. })));
    }
}
