use nalgebra::DMatrix;

use super::DesignError;
use crate::C64;

/// Real polynomial `c[0] + c[1]·x + … + c[n]·xⁿ` (ascending powers).
#[derive(Debug, Clone, PartialEq)]
pub struct Poly {
    coeffs: Vec<f64>,
}

impl Poly {
    /// Trailing (highest-power) exact zeros are dropped; the zero polynomial
    /// keeps one coefficient.
    pub fn new(mut coeffs: Vec<f64>) -> Self {
        while coeffs.len() > 1 && coeffs.last() == Some(&0.0) {
            coeffs.pop();
        }
        if coeffs.is_empty() {
            coeffs.push(0.0);
        }
        Self { coeffs }
    }

    pub fn coeffs(&self) -> &[f64] {
        &self.coeffs
    }

    pub fn degree(&self) -> usize {
        self.coeffs.len() - 1
    }

    pub fn is_zero(&self) -> bool {
        self.coeffs.iter().all(|&c| c == 0.0)
    }

    pub fn is_finite(&self) -> bool {
        self.coeffs.iter().all(|c| c.is_finite())
    }

    /// Horner evaluation at a complex point.
    pub fn eval(&self, x: C64) -> C64 {
        self.coeffs.iter().rev().fold(C64::new(0.0, 0.0), |acc, &c| acc * x + c)
    }

    pub fn mul(&self, other: &Poly) -> Poly {
        let mut out = vec![0.0; self.coeffs.len() + other.coeffs.len() - 1];
        for (i, a) in self.coeffs.iter().enumerate() {
            for (j, b) in other.coeffs.iter().enumerate() {
                out[i + j] += a * b;
            }
        }
        Poly::new(out)
    }

    pub fn add(&self, other: &Poly) -> Poly {
        let n = self.coeffs.len().max(other.coeffs.len());
        let at = |p: &Poly, i: usize| p.coeffs.get(i).copied().unwrap_or(0.0);
        Poly::new((0..n).map(|i| at(self, i) + at(other, i)).collect())
    }

    pub fn scale(&self, k: f64) -> Poly {
        Poly::new(self.coeffs.iter().map(|c| c * k).collect())
    }

    /// `x^k · self`.
    pub fn shift(&self, k: usize) -> Poly {
        let mut c = vec![0.0; k];
        c.extend_from_slice(&self.coeffs);
        Poly::new(c)
    }

    /// Coefficients in reverse order: `xⁿ·p(1/x)`.
    pub fn reversed(&self) -> Poly {
        Poly::new(self.coeffs.iter().rev().copied().collect())
    }

    /// `(a + b·x)^k`.
    pub fn binomial_power(a: f64, b: f64, k: usize) -> Poly {
        (0..k).fold(Poly::new(vec![1.0]), |p, _| p.mul(&Poly::new(vec![a, b])))
    }

    /// Roots, as eigenvalues of the companion matrix.
    pub fn roots(&self) -> Result<Vec<C64>, DesignError> {
        if !self.is_finite() {
            return Err(DesignError::Numerical("polynomial has non-finite coefficients".into()));
        }
        if self.is_zero() {
            return Err(DesignError::Numerical("the zero polynomial has no defined roots".into()));
        }
        let zeros_at_origin = self.coeffs.iter().take_while(|&&c| c == 0.0).count();
        let rest = &self.coeffs[zeros_at_origin..];
        let n = rest.len() - 1;
        let mut roots = vec![C64::new(0.0, 0.0); zeros_at_origin];
        if n == 0 {
            return Ok(roots);
        }
        let lead = rest[n];
        let companion = DMatrix::from_fn(n, n, |i, j| {
            if i == n - 1 {
                -rest[j] / lead
            } else if j == i + 1 {
                1.0
            } else {
                0.0
            }
        });
        let eig = companion.complex_eigenvalues();
        if eig.iter().any(|r| !(r.re.is_finite() && r.im.is_finite())) {
            return Err(DesignError::Numerical("root finding did not converge".into()));
        }
        roots.extend(eig.iter().copied());
        Ok(roots)
    }

    /// `Π (x − rᵢ)`; the roots must come in conjugate pairs.
    pub fn from_roots(roots: &[C64]) -> Result<Poly, DesignError> {
        let mut c = vec![C64::new(1.0, 0.0)];
        for &r in roots {
            let mut next = vec![C64::new(0.0, 0.0); c.len() + 1];
            for (i, &ci) in c.iter().enumerate() {
                next[i + 1] += ci;
                next[i] -= ci * r;
            }
            c = next;
        }
        real_part(c)
    }

    /// `Π (1 − rᵢ·x)`: the polynomial in z⁻¹ whose roots in z are `rᵢ`.
    pub fn from_reciprocal_roots(roots: &[C64]) -> Result<Poly, DesignError> {
        Ok(Poly::from_roots(roots)?.reversed_to_degree(roots.len()))
    }

    /// Reversal as a polynomial of formal degree `n`: `xⁿ·p(1/x)`, keeping
    /// the low-order zeros that [`reversed`](Self::reversed) would lose.
    pub(crate) fn reversed_to_degree(&self, n: usize) -> Poly {
        Poly::new((0..=n).map(|i| self.coeffs.get(n - i).copied().unwrap_or(0.0)).collect())
    }
}

fn real_part(c: Vec<C64>) -> Result<Poly, DesignError> {
    let scale = c.iter().fold(1.0_f64, |m, v| m.max(v.norm()));
    if let Some(v) = c.iter().find(|v| v.im.abs() > 1e-9 * scale) {
        return Err(DesignError::Numerical(format!(
            "roots are not in conjugate pairs (imaginary coefficient {:.3e})",
            v.im
        )));
    }
    Ok(Poly::new(c.into_iter().map(|v| v.re).collect()))
}

/// Groups roots into real factors: conjugate pairs, then real roots two by
/// two. Each factor is given by its roots (one or two).
pub(crate) fn real_factors(roots: &[C64]) -> Result<Vec<Vec<C64>>, DesignError> {
    let tol = |r: &C64| 1e-7 * r.norm().max(1.0);
    let (mut complex, mut real): (Vec<C64>, Vec<C64>) = roots.iter().partition(|r| r.im.abs() > tol(r));
    real.sort_by(|a, b| b.re.abs().total_cmp(&a.re.abs()));
    let mut factors = Vec::new();
    complex.retain(|r| r.im > 0.0);
    let negatives = roots.iter().filter(|r| r.im < -tol(r)).count();
    if negatives != complex.len() {
        return Err(DesignError::Numerical("complex roots without conjugate partner".into()));
    }
    for r in complex {
        factors.push(vec![r, r.conj()]);
    }
    for pair in real.chunks(2) {
        factors.push(pair.iter().map(|r| C64::new(r.re, 0.0)).collect());
    }
    Ok(factors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_round_trip() {
        let roots = [C64::new(-0.5, 0.3), C64::new(-0.5, -0.3), C64::new(2.0, 0.0), C64::new(0.0, 0.0)];
        let p = Poly::from_roots(&roots).unwrap();
        let mut found = p.roots().unwrap();
        found.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        let mut want = roots.to_vec();
        want.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        for (f, w) in found.iter().zip(&want) {
            assert!((f - w).norm() < 1e-12, "{f} vs {w}");
        }
    }

    #[test]
    fn reciprocal_roots_in_z_inverse() {
        // (1 − 0.5 z⁻¹)(1 + 0.25 z⁻¹) = 1 − 0.25 z⁻¹ − 0.125 z⁻²
        let p = Poly::from_reciprocal_roots(&[C64::new(0.5, 0.0), C64::new(-0.25, 0.0)]).unwrap();
        assert_eq!(p.coeffs(), &[1.0, -0.25, -0.125]);
    }

    #[test]
    fn zero_polynomial_has_no_roots() {
        assert!(Poly::new(vec![0.0, 0.0]).roots().is_err());
        assert!(Poly::new(vec![1.0, f64::NAN]).roots().is_err());
    }

    #[test]
    fn lone_complex_root_is_rejected() {
        assert!(Poly::from_roots(&[C64::new(0.0, 1.0)]).is_err());
    }
}
