use super::{DesignError, Poly};
use crate::C64;

/// Continuous-time transfer function `N(s)/D(s)`, proper.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousTf {
    num: Poly,
    den: Poly,
}

impl ContinuousTf {
    /// Rejects empty, non-finite, zero-denominator and improper models.
    pub fn new(num: Vec<f64>, den: Vec<f64>) -> Result<Self, DesignError> {
        if num.is_empty() || den.is_empty() {
            return Err(DesignError::InvalidModel("numerator and denominator need coefficients".into()));
        }
        let (num, den) = (Poly::new(num), Poly::new(den));
        if !num.is_finite() || !den.is_finite() {
            return Err(DesignError::InvalidModel("coefficients must be finite".into()));
        }
        if den.is_zero() {
            return Err(DesignError::InvalidModel("denominator is zero".into()));
        }
        if num.degree() > den.degree() && !num.is_zero() {
            return Err(DesignError::Improper { num_degree: num.degree(), den_degree: den.degree() });
        }
        Ok(Self { num, den })
    }

    pub fn num(&self) -> &Poly {
        &self.num
    }

    pub fn den(&self) -> &Poly {
        &self.den
    }

    /// Frequency response at `f_hz`.
    pub fn eval_hz(&self, f_hz: f64) -> C64 {
        let s = C64::new(0.0, 2.0 * std::f64::consts::PI * f_hz);
        self.num.eval(s) / self.den.eval(s)
    }
}

/// Continuous model in zero/pole/gain form `k·Π(s − zᵢ)/Π(s − pᵢ)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Zpk {
    pub zeros: Vec<C64>,
    pub poles: Vec<C64>,
    pub gain: f64,
}

impl Zpk {
    /// A second-order factor `s² + 2π f b s + (2π f)²` written as in the
    /// DVRC paper: its damping term is read literally, so ζ = b/2.
    pub fn paper_quadratic_roots(f_hz: f64, b: f64) -> [C64; 2] {
        Self::quadratic_roots(f_hz, b / 2.0)
    }

    /// Roots of `s² + 2ζω s + ω²`, `ω = 2π f`.
    pub fn quadratic_roots(f_hz: f64, zeta: f64) -> [C64; 2] {
        let w = 2.0 * std::f64::consts::PI * f_hz;
        let re = -zeta * w;
        let disc = zeta * zeta - 1.0;
        if disc < 0.0 {
            let im = w * (-disc).sqrt();
            [C64::new(re, im), C64::new(re, -im)]
        } else {
            let d = w * disc.sqrt();
            [C64::new(re + d, 0.0), C64::new(re - d, 0.0)]
        }
    }

    pub fn to_tf(&self) -> Result<ContinuousTf, DesignError> {
        let num = Poly::from_roots(&self.zeros)?.scale(self.gain);
        let den = Poly::from_roots(&self.poles)?;
        ContinuousTf::new(num.coeffs().to_vec(), den.coeffs().to_vec())
    }
}
