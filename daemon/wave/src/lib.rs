//! Wave tables: what a stage plays when it is told to follow a waveform
//! rather than hold or scan its profile's triangle.
//!
//! A wave is written as a file ([`WaveFile`]: per axis a list of segments —
//! `line`, `ramp`, `sine`, `triangle`, `points` — with an offset, a scale,
//! a rate divider and a cycle count, or a `[raster]` with its scan clocks),
//! travels as numbers ([`wire`]: the daemon decodes and checks it itself,
//! whoever sent it), and is compiled ([`compile`]) into one table of points
//! per axis at the loop's rate over the divider, checked against the
//! stage's [`Limits`] (travel, speed, acceleration, whole samples, memory)
//! with the offending segment named. A raster's pixel, line and frame
//! clocks are [`ScanClocks`]: plain numbers from which the RT loop computes
//! its outputs at any sample without a table.
//!
//! The crate knows no stage and no transport: piezod and piezoctl map its
//! errors to their own.

mod check;
mod compile;
mod file;
mod limits;
mod raster;
mod table;
pub mod wire;

pub use check::check;
pub use compile::{Compiled, compile};
pub use file::{AXES, AxisName, AxisWave, Periodic, Raster, Segment, WaveFile};
pub use limits::{AxisLimits, Limits};
pub use raster::{FRAME, LINE, PIXEL, ScanClocks};
pub use table::AxisTable;

/// Why a wave cannot be played, in words a user can act on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WaveError {
    /// A number of the file out of its range or not a number at all.
    #[error("{place}: {what}")]
    Invalid { place: String, what: String },
    /// The compiled wave leaves a limit of the stage.
    #[error("{place}: {what}")]
    Limit { place: String, what: String },
    /// The wire form is cut short, too long, or not a wave.
    #[error("wave on the wire: {0}")]
    Wire(String),
}

impl WaveError {
    fn invalid(place: impl Into<String>, what: impl Into<String>) -> Self {
        Self::Invalid { place: place.into(), what: what.into() }
    }

    fn limit(place: impl Into<String>, what: impl Into<String>) -> Self {
        Self::Limit { place: place.into(), what: what.into() }
    }
}
