use nalgebra::{DMatrix, DVector};

use super::{FilterError, check_coefficients};

/// Discrete SISO state-space system `x⁺ = A x + B u`, `y = C x + D u`.
///
/// Matrices are stored flat (row-major) so `step` is two plain loops over
/// preallocated storage: O(n²), no allocation.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct StateSpace {
    n: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: f64,
    x: Vec<f64>,
    x_next: Vec<f64>,
    /// `(I − A)⁻¹ B`: the state per unit of constant input, if it exists.
    steady_state_per_input: Option<Vec<f64>>,
}

impl StateSpace {
    /// `a` is n×n, `b` and `c` have n entries.
    pub fn new(a: &DMatrix<f64>, b: &DVector<f64>, c: &DVector<f64>, d: f64) -> Result<Self, FilterError> {
        let n = a.nrows();
        if a.ncols() != n || b.len() != n || c.len() != n {
            return Err(FilterError::Invalid {
                what: "state space",
                reason: format!("dimensions do not agree: A {}×{}, B {}, C {}", a.nrows(), a.ncols(), b.len(), c.len()),
            });
        }
        let a_flat: Vec<f64> = a.transpose().as_slice().to_vec();
        check_coefficients("state-space A, B, C, D", &[a_flat.as_slice(), b.as_slice(), c.as_slice(), &[d]].concat())?;
        let steady_state_per_input = (DMatrix::identity(n, n) - a)
            .lu()
            .solve(b)
            .filter(|x| x.iter().all(|v| v.is_finite()))
            .map(|x| x.as_slice().to_vec());
        Ok(Self {
            n,
            a: a_flat,
            b: b.as_slice().to_vec(),
            c: c.as_slice().to_vec(),
            d,
            x: vec![0.0; n],
            x_next: vec![0.0; n],
            steady_state_per_input,
        })
    }

    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// Advances one sample and returns `y = C x + D u` for the current state.
    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        let y = self.c.iter().zip(&self.x).map(|(c, x)| c * x).sum::<f64>() + self.d * u;
        for (i, xn) in self.x_next.iter_mut().enumerate() {
            let row = &self.a[i * self.n..(i + 1) * self.n];
            *xn = row.iter().zip(&self.x).map(|(a, x)| a * x).sum::<f64>() + self.b[i] * u;
        }
        std::mem::swap(&mut self.x, &mut self.x_next);
        y
    }

    pub fn reset(&mut self) {
        self.x.fill(0.0);
    }

    /// State as if `u` had been applied for ever. When `I − A` is singular
    /// (an integrator: no steady state) the state is zero.
    pub fn reset_to(&mut self, u: f64) {
        match &self.steady_state_per_input {
            Some(xs) => self.x.iter_mut().zip(xs).for_each(|(x, s)| *x = s * u),
            None => self.x.fill(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_matches_recursion() {
        let a = DMatrix::from_element(1, 1, 0.8);
        let mut ss = StateSpace::new(&a, &DVector::from_element(1, 1.0), &DVector::from_element(1, 0.2), 0.0).unwrap();
        let mut x = 0.0;
        for k in 0..20 {
            let u = if k % 3 == 0 { 1.0 } else { -0.5 };
            assert!((ss.step(u) - 0.2 * x).abs() < 1e-15);
            x = 0.8 * x + u;
        }
    }

    #[test]
    fn reset_to_holds_output() {
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.1, -0.2, 0.7]);
        let b = DVector::from_column_slice(&[1.0, 0.5]);
        let c = DVector::from_column_slice(&[0.3, -1.0]);
        let mut ss = StateSpace::new(&a, &b, &c, 0.1).unwrap();
        ss.reset_to(2.0);
        let y0 = ss.step(2.0);
        assert!((ss.step(2.0) - y0).abs() < 1e-12);
    }

    #[test]
    fn rejects_mismatched_dimensions() {
        let a = DMatrix::from_element(2, 2, 0.0);
        let b = DVector::from_element(3, 0.0);
        assert!(StateSpace::new(&a, &b, &b, 0.0).is_err());
    }
}
