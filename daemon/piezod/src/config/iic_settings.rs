//! Robust IIC as the learners run it, converted once from `[iic]`,
//! `[iic.y]` and `[iic.z]`: what the station's axes share (the trial, the
//! identification, the rules of learning) and what each axis has of its
//! own. No type means both "the section" and "one learner's settings".

use control_core::C64;
use control_core::iic::{FeedbackControllerParams, prbs_mls};
use protocol::Axis;

use super::iic::IicConfig;
use super::iic_axes::{IicAxisConfig, LearningBins, Raster};
use crate::error::Error;

/// What every axis of the station shares.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSettings {
    /// x's triangle: frequency and periods per trial (a raster's lines are
    /// one x period each).
    pub reference_frequency_hz: f64,
    pub periods_per_trial: usize,
    /// Identification: MLS order, trials recorded, coherence threshold.
    pub prbs_bits: u32,
    pub identification_trials: usize,
    pub min_coherence: f64,
    /// A measured error this many times the best so far rolls the feed-forward back.
    pub divergence_factor: f64,
    /// Iterations without a new best error before learning is reported stalled.
    pub stall_iterations: u32,
    /// Let the tuner adjust ρ and φ per bin.
    pub auto_tune: bool,
    /// Gain margin a C_fb gain change must leave on the identified loop.
    pub min_gain_margin_db: f64,
    /// A wave table's limits on every axis (nm/s, nm/s²).
    pub wave_max_speed_nm_s: f64,
    pub wave_max_acceleration_nm_s2: f64,
}

impl TrialSettings {
    /// The identification's feed-forward at `amplitude_v`: the MLS
    /// repeated over a trial of `n` samples.
    pub fn excitation_v(&self, amplitude_v: f64, n: usize) -> Result<Vec<f64>, Error> {
        let mls = prbs_mls(self.prbs_bits).map_err(|e| Error::Invalid(format!("iic.prbs_bits: {e}")))?;
        Ok((0..n).map(|k| amplitude_v * mls[k % mls.len()]).collect())
    }
}

/// One axis's own: its C_fb, learning gains and band, identification
/// amplitude, travel and reference.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisSettings {
    pub feedback: FeedbackControllerParams,
    pub rho: f64,
    pub phi: f64,
    pub learning_cutoff_hz: f64,
    pub learning_bins: LearningBins,
    pub prbs_amplitude_v: f64,
    pub travel_nm: f64,
    /// The reference's centre (the setpoint when the amplitude is 0).
    pub offset_nm: f64,
    /// x: the triangle's; y: the raster's half height; z: 0.
    pub amplitude_nm: f64,
    /// y: the raster's slow axis.
    pub raster: Option<Raster>,
}

impl AxisSettings {
    /// ρ on every learning bin (see [`LearningBins`]) with a model up to
    /// the cut-off, 0 elsewhere; φ everywhere. `periods` is the trial's.
    pub fn initial_gains(&self, g_m: &[C64], bin_hz: f64, periods: usize) -> (Vec<f64>, Vec<f64>) {
        let learns = |k: usize| match self.learning_bins {
            LearningBins::All => true,
            LearningBins::ReferenceHarmonics => k.is_multiple_of(periods.max(1)),
        };
        let rho = (0..g_m.len())
            .map(|k| {
                let usable = g_m[k].norm() > 0.0 && k as f64 * bin_hz <= self.learning_cutoff_hz;
                if usable && learns(k) { self.rho } else { 0.0 }
            })
            .collect();
        (rho, vec![self.phi; g_m.len()])
    }
}

impl IicConfig {
    /// What the axes share.
    pub fn trial(&self) -> TrialSettings {
        TrialSettings {
            reference_frequency_hz: self.reference_frequency_hz,
            periods_per_trial: self.periods_per_trial,
            prbs_bits: self.prbs_bits,
            identification_trials: self.identification_trials,
            min_coherence: self.min_coherence,
            divergence_factor: self.divergence_factor,
            stall_iterations: self.stall_iterations,
            auto_tune: self.auto_tune,
            min_gain_margin_db: self.min_gain_margin_db,
            wave_max_speed_nm_s: self.wave_max_speed_nm_s,
            wave_max_acceleration_nm_s2: self.wave_max_acceleration_nm_s2,
        }
    }

    /// What `axis` has of its own; `None` for an axis the profile lacks.
    /// x's numbers are `[iic]`'s own, with the triangle's amplitude; a
    /// further axis's amplitude is its raster's half height (0: it holds).
    pub fn axis(&self, axis: Axis) -> Option<AxisSettings> {
        let (a, amplitude_nm) = match axis {
            Axis::X => (self.x(), self.amplitude_nm),
            Axis::Y | Axis::Z => {
                let a = if axis == Axis::Y { self.y.clone() } else { self.z.clone() }?;
                let half = a.raster.map_or(0.0, |r| r.half_height_nm());
                (a, half)
            }
        };
        Some(AxisSettings::of(a, amplitude_nm))
    }

    /// x as an axis: `[iic]`'s per-axis numbers, without a raster.
    fn x(&self) -> IicAxisConfig {
        IicAxisConfig {
            feedback: self.feedback.clone(),
            rho: self.rho,
            phi: self.phi,
            learning_cutoff_hz: self.learning_cutoff_hz,
            learning_bins: self.learning_bins,
            prbs_amplitude_v: self.prbs_amplitude_v,
            travel_nm: self.travel_nm,
            offset_nm: self.offset_nm,
            raster: None,
        }
    }
}

impl AxisSettings {
    /// An axis's section as its learner runs it, its reference `amplitude_nm` high.
    fn of(a: IicAxisConfig, amplitude_nm: f64) -> Self {
        Self {
            feedback: a.feedback,
            rho: a.rho,
            phi: a.phi,
            learning_cutoff_hz: a.learning_cutoff_hz,
            learning_bins: a.learning_bins,
            prbs_amplitude_v: a.prbs_amplitude_v,
            travel_nm: a.travel_nm,
            offset_nm: a.offset_nm,
            amplitude_nm,
            raster: a.raster,
        }
    }
}
