//! piezoctl's one error type; each carries the exit code: 1 an error, 2 a
//! design, simulation or request that was not stable or was rejected.

use protocol::Rejection;
use protocol::iox::TransportError;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// From piezod's library: profile, design, assembly.
    #[error(transparent)]
    Daemon(#[from] piezod::error::Error),
    /// A running daemon could not be reached.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    File { path: String, message: String },
    /// A flag or an input is out of range.
    #[error("{0}")]
    Invalid(String),
    /// A request this tool cannot even send (too long for one command).
    #[error(transparent)]
    Request(#[from] Rejection),
}

impl Error {
    /// `path` could not be read or written: `e` says why.
    pub fn file(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        Error::File { path: path.display().to_string(), message: e.to_string() }
    }

    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Daemon(e) => e.exit_code(),
            _ => 1,
        }
    }
}

/// Messages of the report and plot helpers, which name their cause.
impl From<String> for Error {
    fn from(message: String) -> Self {
        Error::Invalid(message)
    }
}
