//! The IIC loop a nanopositioner profile describes: trial length, C_fb,
//! and the simulated axis it must hold.

use control_core::design::{DiscreteTf, feedback};

use super::iic::trial_samples;
use super::profile::Config;
use crate::error::Error;

/// The IIC loop a nanopositioner profile describes, checked.
#[derive(Debug, Clone)]
pub struct IicLoop {
    pub trial_samples: usize,
    /// C_fb of eq. (25).
    pub cfb: DiscreteTf,
    /// The simulated axis' true plant.
    pub axis: DiscreteTf,
}

impl Config {
    /// Sizes the trial and discretises C_fb of a [checked](Config::check)
    /// profile; the simulated axis is known, so a C_fb that cannot hold it
    /// is refused.
    pub fn iic_loop(&self) -> Result<IicLoop, Error> {
        let (c, fs) = (&self.iic, self.rt_loop.sample_rate_hz);
        let trial_samples = trial_samples(fs, c.reference_frequency_hz, c.periods_per_trial)
            .map_err(|e| Error::Invalid(format!("iic: {e}")))?;
        let cfb = c.feedback.discrete(fs).map_err(|e| Error::design("iic.feedback", e))?;
        let axis = self.nanopositioner.plant.discrete(fs).map_err(|e| Error::design("nanopositioner.plant", e))?;
        feedback(&axis, &cfb).map_err(|e| Error::design("iic.feedback with the simulated axis", e))?;
        Ok(IicLoop { trial_samples, cfb, axis })
    }
}
