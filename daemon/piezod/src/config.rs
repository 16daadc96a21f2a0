//! The TOML configuration of a stage. Unknown keys are errors (a typo must
//! not silently fall back to a default); every parameter defaults to the
//! paper's value, so a file lists only what differs.

use std::path::Path;

use control_core::C64;
use control_core::design::{
    ActuatorParams, DvrcDesignParams, PiParams, QFilterParams, RepetitiveParams, WalkingPiezoPlant, ZpetcOptions,
};
use control_core::design::{DiscreteTf, feedback};
use control_core::iic::{FeedbackControllerParams, prbs_mls};
use serde::Deserialize;
use sim_hal::{NanopositionerSimParams, WalkingPiezoSimParams};

use crate::error::{ConfigError, Error};
use crate::rt::OverrunPolicy;
use thiserror::Error;

#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Which stage the profile describes.
    pub stage: StageKind,
    #[serde(rename = "loop")]
    pub rt_loop: LoopConfig,
    pub plant: WalkingPiezoPlant,
    pub feedback: PiParams,
    pub learning: ZpetcOptions,
    pub q_filter: QFilterParams,
    pub repetitive: RepetitiveParams,
    pub actuator: ActuatorParams,
    pub reference: ReferenceConfig,
    /// The daemon: real-time settings, fault limits, safe stop.
    pub daemon: DaemonConfig,
    /// The simulated stage (`--hal sim`, `piezoctl simulate`).
    pub sim: WalkingPiezoSimParams,
    /// Robust IIC (nanopositioner profiles).
    pub iic: IicConfig,
    /// The simulated nanopositioner axis.
    pub nanopositioner: NanopositionerSimParams,
    pub design: DesignConfig,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    pub sample_rate_hz: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self { sample_rate_hz: 4000.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RepetitiveConfig {
    /// Worst-case `M − m` over the stage's velocity range (paper: 180).
    pub delay_variation_samples: usize,
}

impl Default for RepetitiveConfig {
    fn default() -> Self {
        Self { delay_variation_samples: 180 }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StageKind {
    /// Walking piezo actuator, DVRC family, 4 kHz.
    #[default]
    WalkingPiezo,
    /// Nanopositioner x axis, robust IIC, 20 kHz.
    Nanopositioner,
}

/// Robust IIC: trials, learning gains, identification (paper values).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IicConfig {
    /// C_fb of eq. (25).
    pub feedback: FeedbackControllerParams,
    /// Triangle reference: frequency, periods per trial, amplitude.
    pub reference_frequency_hz: f64,
    pub periods_per_trial: usize,
    pub amplitude_nm: f64,
    /// Initial ρ on every usable bin up to `learning_cutoff_hz`, φ everywhere.
    pub rho: f64,
    pub phi: f64,
    pub learning_cutoff_hz: f64,
    /// Identification: MLS order, amplitude, trials recorded, coherence threshold.
    pub prbs_bits: u32,
    pub prbs_amplitude_v: f64,
    pub identification_trials: usize,
    pub min_coherence: f64,
    /// A measured error this many times the best so far rolls the feed-forward back.
    pub divergence_factor: f64,
    /// Let the tuner adjust ρ and φ per bin.
    pub auto_tune: bool,
    /// Longest trial piezod can switch to while running (buffers are sized
    /// for it at start).
    pub max_trial_samples: usize,
    /// Largest |reference| (centre ± amplitude) the stage may be asked for.
    pub travel_nm: f64,
    /// Centre of the triangle (the setpoint when the amplitude is 0).
    pub offset_nm: f64,
    /// Gain margin a C_fb gain change must leave on the identified loop.
    pub min_gain_margin_db: f64,
}

impl Default for IicConfig {
    fn default() -> Self {
        Self {
            feedback: FeedbackControllerParams::default(),
            reference_frequency_hz: 50.0,
            periods_per_trial: 10,
            amplitude_nm: 5000.0,
            rho: 0.6,
            phi: 1.0,
            learning_cutoff_hz: 3700.0,
            prbs_bits: 12,
            prbs_amplitude_v: 0.5,
            identification_trials: 20,
            min_coherence: 0.9,
            divergence_factor: 3.0,
            auto_tune: true,
            max_trial_samples: 8000,
            travel_nm: 9_000.0,
            offset_nm: 0.0,
            min_gain_margin_db: 6.0,
        }
    }
}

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
    /// Validates `[iic]`, sizes the trial and discretises C_fb; the
    /// simulated axis is known, so a C_fb that cannot hold it is refused.
    pub fn iic_loop(&self) -> Result<IicLoop, Error> {
        let (c, fs) = (&self.iic, self.rt_loop.sample_rate_hz);
        c.validate()?;
        let trial_samples = trial_samples(fs, c.reference_frequency_hz, c.periods_per_trial)
            .map_err(|e| Error::Invalid(format!("iic: {e}")))?;
        let cfb = c.feedback.discrete(fs).map_err(|e| Error::design("iic.feedback", e))?;
        let axis = self.nanopositioner.plant.discrete(fs).map_err(|e| Error::design("nanopositioner.plant", e))?;
        feedback(&axis, &cfb).map_err(|e| Error::design("iic.feedback with the simulated axis", e))?;
        Ok(IicLoop { trial_samples, cfb, axis })
    }
}

/// Why a trial cannot be sized.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrialError {
    #[error(
        "sample rate {sample_rate_hz} Hz, reference frequency {f_hz} Hz and periods per trial {periods} must be > 0"
    )]
    NotPositive { sample_rate_hz: f64, f_hz: f64, periods: usize },
    #[error("reference frequency {f_hz} Hz: a period of {period} samples is not whole")]
    NotWhole { f_hz: f64, period: f64 },
}

/// Samples per trial: `periods` periods of `f_hz`, each a whole number of samples.
pub fn trial_samples(sample_rate_hz: f64, f_hz: f64, periods: usize) -> Result<usize, TrialError> {
    if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0 && f_hz.is_finite() && f_hz > 0.0 && periods > 0) {
        return Err(TrialError::NotPositive { sample_rate_hz, f_hz, periods });
    }
    let period = sample_rate_hz / f_hz;
    if (period - period.round()).abs() > 1e-9 {
        return Err(TrialError::NotWhole { f_hz, period });
    }
    Ok(period.round() as usize * periods)
}

impl IicConfig {
    /// The ranges the learner relies on, checked at start.
    pub fn validate(&self) -> Result<(), Error> {
        let checks = [
            ("iic.rho", self.rho.abs() <= 2.0),
            ("iic.phi", (0.0..=1.0).contains(&self.phi)),
            ("iic.learning_cutoff_hz", self.learning_cutoff_hz > 0.0),
            ("iic.prbs_amplitude_v", self.prbs_amplitude_v > 0.0),
            ("iic.identification_trials", self.identification_trials >= 2),
            ("iic.min_coherence", (0.0..1.0).contains(&self.min_coherence)),
            ("iic.divergence_factor", self.divergence_factor > 1.0),
            ("iic.travel_nm", self.travel_nm > 0.0),
            ("iic.amplitude_nm", self.amplitude_nm >= 0.0),
            ("iic.offset_nm", self.offset_nm.is_finite()),
            ("iic.min_gain_margin_db", self.min_gain_margin_db >= 0.0),
        ];
        match checks.iter().find(|(_, ok)| !ok) {
            Some((name, _)) => Err(Error::Invalid(format!(
                "{name} is out of range (ρ within ±2, φ in [0, 1], coherence in [0, 1), divergence > 1, \
                 at least 2 identification trials, the rest > 0)"
            ))),
            None => Ok(()),
        }
    }

    /// The identification's feed-forward: the MLS repeated over a trial.
    pub fn excitation_v(&self, n: usize) -> Result<Vec<f64>, Error> {
        let mls = prbs_mls(self.prbs_bits).map_err(|e| Error::Invalid(format!("iic.prbs_bits: {e}")))?;
        Ok((0..n).map(|k| self.prbs_amplitude_v * mls[k % mls.len()]).collect())
    }

    /// ρ on every bin with a model up to the cut-off, 0 elsewhere; φ everywhere.
    pub fn initial_gains(&self, g_m: &[C64], bin_hz: f64) -> (Vec<f64>, Vec<f64>) {
        let rho = (0..g_m.len())
            .map(|k| if g_m[k].norm() > 0.0 && k as f64 * bin_hz <= self.learning_cutoff_hz { self.rho } else { 0.0 })
            .collect();
        (rho, vec![self.phi; g_m.len()])
    }
}

/// How piezod runs the loop.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Names this daemon instance (systemd instance, IPC service prefix).
    pub instance: String,
    /// The HAL backend that drives the stage (`piezod run --hal` overrides).
    pub hal: HalBackend,
    /// SCHED_FIFO priority of the RT thread (1–99).
    pub rt_priority: i32,
    /// CPU the RT thread is pinned to; none: no pinning.
    pub rt_cpu: Option<usize>,
    pub rt_stack_kib: usize,
    pub overrun_policy: OverrunPolicy,
    /// More consecutive overruns than this is a fault.
    pub max_consecutive_overruns: u64,
    /// Largest credible encoder change per cycle.
    pub encoder_jump_limit_nm: f64,
    /// Cycles of an unchanged encoder count while moving that mean "stuck" (0: off).
    pub encoder_stuck_cycles: u64,
    /// Voltage every DAC channel is driven to on fault and stop.
    pub safe_v: f64,
    /// Time of the ramp to the safe voltage on a stop.
    pub stop_ramp_s: f64,
    /// Interval of the live summary and the systemd STATUS line.
    pub summary_interval_s: f64,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            instance: "walking-piezo".into(),
            hal: HalBackend::Sim,
            rt_priority: 80,
            rt_cpu: None,
            rt_stack_kib: 512,
            overrun_policy: OverrunPolicy::CatchUp,
            max_consecutive_overruns: 10,
            encoder_jump_limit_nm: 5000.0,
            encoder_stuck_cycles: 2000,
            safe_v: 0.0,
            stop_ramp_s: 0.1,
            summary_interval_s: 1.0,
        }
    }
}

/// The backends piezod can drive a stage with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum HalBackend {
    /// The simulated stage of the profile's `[sim]` / `[nanopositioner]`
    /// section, paced in real time.
    #[default]
    Sim,
}

/// The motion the stage runs when the daemon starts.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceConfig {
    /// Ramp velocity from the position at start (paper: 10 µm/s).
    pub velocity_um_s: f64,
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self { velocity_um_s: 10.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DesignConfig {
    /// Points of the DC-to-Nyquist grid on which criterion (8) is checked.
    pub criterion_grid_points: usize,
}

impl Default for DesignConfig {
    fn default() -> Self {
        Self { criterion_grid_points: 20_001 }
    }
}

impl Config {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_owned(), source })?;
        Self::parse(&text).map_err(|e| ConfigError::Parse { path: path.to_owned(), message: e.to_string() })
    }

    pub fn parse(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }

    pub fn dvrc_design_params(&self) -> DvrcDesignParams {
        DvrcDesignParams {
            sample_rate_hz: self.rt_loop.sample_rate_hz,
            plant: self.plant.clone(),
            feedback: self.feedback,
            learning: self.learning,
            q_filter: self.q_filter,
            repetitive: self.repetitive.clone(),
            criterion_grid_points: self.design.criterion_grid_points,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_paper() {
        let c = Config::parse("").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.q_filter.taps, 101);
        assert_eq!(c.plant.c, 14.9e9);
    }

    #[test]
    fn unknown_keys_are_rejected_with_their_name() {
        let e = Config::parse("[q_filter]\ntap = 101\n").unwrap_err().to_string();
        assert!(e.contains("tap"), "{e}");
        let e = Config::parse("[nonsense]\n").unwrap_err().to_string();
        assert!(e.contains("nonsense"), "{e}");
    }

    #[test]
    fn wrong_types_are_rejected() {
        assert!(Config::parse("[q_filter]\ntaps = \"many\"\n").is_err());
        assert!(Config::parse("[q_filter]\nwindow = \"kaiser\"\n").is_err());
        assert!(Config::parse("[repetitive]\ndelay_variation_samples = -5\n").is_err());
    }

    #[test]
    fn shipped_nanopositioner_profile_is_the_paper() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/nanopositioner-iic.toml");
        let c = Config::load(&path).unwrap();
        assert_eq!(c.stage, StageKind::Nanopositioner);
        assert_eq!(c.rt_loop.sample_rate_hz, 20_000.0);
        assert_eq!(c.iic, IicConfig::default());
        assert_eq!(c.nanopositioner, NanopositionerSimParams::default());
    }

    #[test]
    fn shipped_profile_parses_and_is_the_paper() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/walking-piezo-dvrc.toml");
        assert_eq!(Config::load(&path).unwrap(), Config::default());
    }
}
