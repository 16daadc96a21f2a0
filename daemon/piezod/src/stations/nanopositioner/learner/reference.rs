//! What one axis's learner plays as its reference, as the user defined it:
//! the profile's triangle (x; amplitude 0 is a setpoint), a raster's slow
//! axis (y), or a wave table loaded at run time. The trial is the
//! triangle's `periods` periods, or one period of the wave.

use std::sync::Arc;

use control_core::iic::{raster_staircase_nm, triangle_nm};
use wave::ScanClocks;

use crate::config::{Raster, Rate, TrialError, trial_samples};

#[derive(Debug, Clone, PartialEq)]
pub(super) enum Shape {
    /// A triangle of `amplitude_nm` around `offset_nm`.
    Triangle,
    /// A raster's slow axis whose half height is `amplitude_nm`.
    Raster(Raster),
    /// Whole periods of a wave table at the loop's rate, offset included,
    /// and the scan clocks the axis drives with it (a raster's, on x).
    Wave { samples: Arc<[f64]>, clocks: Option<ScanClocks> },
}

#[derive(Debug, Clone, PartialEq)]
pub(super) struct Reference {
    pub frequency_hz: f64,
    pub periods: usize,
    pub amplitude_nm: f64,
    pub offset_nm: f64,
    pub shape: Shape,
}

impl Reference {
    /// Loop cycles of one trial.
    pub fn trial_samples(&self, rate: Rate) -> Result<usize, TrialError> {
        match &self.shape {
            Shape::Wave { samples, .. } => Ok(samples.len()),
            _ => trial_samples(rate, self.frequency_hz, self.periods),
        }
    }

    /// Where it holds still: its centre, or where a wave starts.
    pub fn held_nm(&self) -> f64 {
        match &self.shape {
            Shape::Wave { samples, .. } => samples.first().copied().unwrap_or(0.0),
            _ => self.offset_nm,
        }
    }

    /// Holding still over the same trial, at [`held_nm`](Self::held_nm).
    pub fn still(&self) -> Reference {
        match &self.shape {
            Shape::Wave { samples, .. } => {
                let start = self.held_nm();
                let shape = Shape::Wave { samples: vec![start; samples.len()].into(), clocks: None };
                Reference { shape, offset_nm: start, ..self.clone() }
            }
            _ => Reference { amplitude_nm: 0.0, ..self.clone() },
        }
    }

    pub fn is_wave(&self) -> bool {
        matches!(self.shape, Shape::Wave { .. })
    }

    /// The scan clocks played with it.
    pub fn clocks(&self) -> Option<ScanClocks> {
        match self.shape {
            Shape::Wave { clocks, .. } => clocks,
            _ => None,
        }
    }

    /// One trial of `n` samples.
    pub fn samples(&self, n: usize, rate: Rate) -> Vec<f64> {
        let fs = rate.hz();
        let shape = match &self.shape {
            Shape::Wave { samples, .. } => return samples.to_vec(),
            Shape::Triangle => triangle_nm(n, fs, self.frequency_hz, self.amplitude_nm),
            Shape::Raster(raster) => {
                let step_samples = rate.cycles(raster.step_s) as usize;
                raster_staircase_nm(n, fs, self.frequency_hz, raster.lines, self.amplitude_nm, step_samples)
            }
        };
        shape.into_iter().map(|x| x + self.offset_nm).collect()
    }
}
