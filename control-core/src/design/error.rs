use thiserror::Error;

use crate::rt::FilterError;

/// Why a design step failed. Every message names the offending quantity.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DesignError {
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    #[error("invalid model: {0}")]
    InvalidModel(String),
    #[error("improper model: numerator degree {num_degree} exceeds denominator degree {den_degree}")]
    Improper { num_degree: usize, den_degree: usize },
    #[error("{what} is unstable: pole at {pole} with |z| = {} ≥ 1", short(*.radius))]
    Unstable { what: &'static str, pole: String, radius: f64 },
    #[error(
        "stability criterion violated for delay range {range}: peak {peak_db:.2} dB at {peak_hz:.1} Hz exceeds the bound {bound_db:.2} dB"
    )]
    CriterionViolated { range: String, peak_db: f64, peak_hz: f64, bound_db: f64 },
    #[error("numerical failure: {0}")]
    Numerical(String),
    #[error(transparent)]
    Filter(#[from] FilterError),
}

impl DesignError {
    pub(crate) fn param(name: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidParameter { name, reason: reason.into() }
    }
}

/// `x` in at most a dozen characters: fixed below 10⁴, else scientific (a
/// message must fit the 128 bytes of a reply).
pub(crate) fn short(x: f64) -> String {
    if x.abs() < 1e4 { format!("{x:.6}") } else { format!("{x:.4e}") }
}

/// Checks that `x` is finite and strictly positive.
pub(crate) fn positive(name: &'static str, x: f64) -> Result<f64, DesignError> {
    if x.is_finite() && x > 0.0 { Ok(x) } else { Err(DesignError::param(name, format!("{x} must be finite and > 0"))) }
}
