//! The IIC loop a nanopositioner profile describes: trial length, and per
//! axis its learner's settings, C_fb, and the simulated axis it must hold.

use control_core::design::{DiscreteTf, feedback};
use protocol::Axis;
use wave::{AxisLimits, Compiled, Limits, WaveError, WaveFile};

use super::iic::trial_samples;
use super::iic_settings::{AxisSettings, TrialSettings};
use super::profile::Config;
use crate::error::Error;

/// Trial buffers each learner keeps for reuse (sized here, where the memory
/// budget counts them).
pub const POOL_BUFFERS: usize = 16;
/// Capture buffers in circulation between a learner and the RT thread.
pub const SPARE_BUFFERS: usize = 2;

/// The IIC loop a nanopositioner profile describes, checked.
#[derive(Debug, Clone)]
pub struct IicLoop {
    /// The station's trial, every axis's: its length and what the axes share.
    pub trial_samples: usize,
    /// The longest trial it can switch to while running: its buffers' size.
    pub capacity: usize,
    pub trial: TrialSettings,
    /// How fast every axis approaches a new reference (nm/s).
    pub setpoint_speed_nm_s: f64,
    /// x, then y and z when the profile has them.
    pub axes: Vec<AxisLoop>,
}

/// One axis of the loop.
#[derive(Debug, Clone)]
pub struct AxisLoop {
    pub axis: Axis,
    /// What its learner runs on of its own.
    pub own: AxisSettings,
    /// Its C_fb (eq. (25)'s form).
    pub cfb: DiscreteTf,
    /// The simulated axis' true plant.
    pub plant: DiscreteTf,
}

impl IicLoop {
    /// Sizes the trial and discretises every axis's C_fb of `cfg`, whose
    /// values are within their bounds; the simulated axes are known, so a
    /// C_fb that cannot hold its axis is refused.
    pub(super) fn of(cfg: &Config) -> Result<Self, Error> {
        let (c, rate) = (&cfg.iic, cfg.rate());
        let fs = rate.hz();
        let trial_samples = trial_samples(rate, c.reference_frequency_hz, c.periods_per_trial)
            .map_err(|e| Error::Invalid(format!("iic: {e}")))?;
        let sim = &cfg.nanopositioner;
        let axes = c
            .axes()
            .into_iter()
            .map(|axis| {
                let own = c.axis(axis).ok_or_else(|| Error::Invalid(format!("iic.{axis}: missing")))?;
                let (section, key, plant) = match axis {
                    Axis::X => ("iic", "nanopositioner.plant", Some(&sim.plant)),
                    Axis::Y => ("iic.y", "nanopositioner.y.plant", sim.y.as_ref().map(|a| &a.plant)),
                    Axis::Z => ("iic.z", "nanopositioner.z.plant", sim.z.as_ref().map(|a| &a.plant)),
                };
                let plant = plant.ok_or_else(|| {
                    Error::Invalid(format!(
                        "{section} controls an axis the stage lacks: nanopositioner.{axis} is missing"
                    ))
                })?;
                let cfb = own.feedback.discrete(fs).map_err(|e| Error::design(format!("{section}.feedback"), e))?;
                let plant = plant.discrete(fs).map_err(|e| Error::design(key, e))?;
                feedback(&plant, &cfb)
                    .map_err(|e| Error::design(format!("{section}.feedback with the simulated axis"), e))?;
                Ok(AxisLoop { axis, own, cfb, plant })
            })
            .collect::<Result<_, Error>>()?;
        Ok(Self {
            trial_samples,
            capacity: c.max_trial_samples.max(trial_samples),
            trial: c.trial(),
            setpoint_speed_nm_s: c.setpoint_speed_nm_s,
            axes,
        })
    }
}

impl IicLoop {
    /// What the stage allows a wave: each axis's travel around 0 and the
    /// shared speed and acceleration limits, and the longest trial.
    pub fn wave_limits(&self) -> Limits {
        let mut axes = [None; 3];
        for a in &self.axes {
            let t = a.own.travel_nm;
            axes[a.axis.index()] = Some(AxisLimits {
                min_nm: -t,
                max_nm: t,
                max_speed_nm_s: self.trial.wave_max_speed_nm_s,
                max_acceleration_nm_s2: self.trial.wave_max_acceleration_nm_s2,
            });
        }
        Limits { axes, max_period_samples: self.capacity, budget: "iic.max_trial_samples" }
    }

    /// `file` compiled at the loop's `rate_hz` and checked against [`wave_limits`](Self::wave_limits).
    pub fn wave(&self, file: &WaveFile, rate_hz: f64) -> Result<Compiled, WaveError> {
        let limits = self.wave_limits();
        wave::check(wave::compile(file, rate_hz, &limits)?, &limits)
    }
}
