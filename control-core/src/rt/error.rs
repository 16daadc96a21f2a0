use thiserror::Error;

/// Why a run-time filter could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FilterError {
    #[error("{0}: no coefficients given")]
    Empty(&'static str),
    #[error("{what}: coefficient {index} is not finite")]
    NonFinite { what: &'static str, index: usize },
    #[error("{what}: {reason}")]
    Invalid { what: &'static str, reason: String },
}
