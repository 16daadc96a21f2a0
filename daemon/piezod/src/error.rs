//! piezod's one error type. Each error carries the exit code the binary
//! ends with: 1 an error (the message names the field or the cause), 2 a
//! design or loop that would not be stable, 3 a run that ended in Fault.

use control_core::design::DesignError;
use protocol::iox::TransportError;

use std::path::PathBuf;

/// A profile that cannot be read or parsed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("config {path} is invalid: {message}")]
    Parse { path: PathBuf, message: String },
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The profile cannot be read or parsed.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A value of the profile (or a flag) is out of range; the message names it.
    #[error("{0}")]
    Invalid(String),
    /// A stability gate failed: criterion (8), a closed loop, a filter.
    #[error("{context}: {source}")]
    NotStable { context: String, source: DesignError },
    /// A design step failed for another reason.
    #[error("{context}: {source}")]
    Design { context: String, source: DesignError },
    /// The iceoryx2 services could not be set up.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The process could not be set up (threads, signals, real-time settings).
    #[error("{0}")]
    Setup(String),
    /// The loop ended in Fault (the outputs were driven safe).
    #[error("the loop ended in Fault: {0}")]
    Faulted(String),
}

impl Error {
    /// A design step's error, sorted by whether it is about stability.
    pub fn design(context: impl Into<String>, source: DesignError) -> Self {
        let context = context.into();
        match source {
            DesignError::Unstable { .. } | DesignError::CriterionViolated { .. } => {
                Error::NotStable { context, source }
            }
            _ => Error::Design { context, source },
        }
    }

    /// The exit code of the binary that ends with this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::NotStable { .. } => 2,
            Error::Faulted(_) => 3,
            _ => 1,
        }
    }
}

/// `Err(Error::Invalid(..))` unless `ok`.
pub fn ensure(ok: bool, message: impl FnOnce() -> String) -> Result<(), Error> {
    if ok { Ok(()) } else { Err(Error::Invalid(message())) }
}
