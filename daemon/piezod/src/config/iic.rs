//! `[iic]`: the nanopositioner's robust IIC — trials, learning gains,
//! identification — and the loop it describes, checked.

use control_core::iic::FeedbackControllerParams;
use protocol::Axis;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use profile_bounds::{Bound, Bounded};

use super::iic_axes::{IicAxisConfig, LearningBins};
use super::rate::Rate;

/// Robust IIC: trials, learning gains, identification (paper values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IicConfig {
    /// C_fb of eq. (25).
    pub feedback: FeedbackControllerParams,
    /// Triangle reference: frequency, periods per trial, amplitude.
    pub reference_frequency_hz: f64,
    pub periods_per_trial: usize,
    pub amplitude_nm: f64,
    /// Initial ρ on every usable bin up to `learning_cutoff_hz`, φ everywhere.
    /// The paper stopped at 3700 Hz, where its stage converged; here the
    /// identification's coherence test decides which bins are trusted, and
    /// the default band (9 kHz) takes every trusted bin (docs/results.md: robust IIC).
    pub rho: f64,
    pub phi: f64,
    pub learning_cutoff_hz: f64,
    /// Which bins below the cut-off learn (see [`LearningBins`]).
    pub learning_bins: LearningBins,
    /// Identification: MLS order, amplitude, trials recorded, coherence threshold.
    pub prbs_bits: u32,
    pub prbs_amplitude_v: f64,
    pub identification_trials: usize,
    pub min_coherence: f64,
    /// A measured error this many times the best so far rolls the feed-forward back.
    pub divergence_factor: f64,
    /// Iterations without a new best error after which learning is
    /// reported as stalled rather than learning.
    pub stall_iterations: u32,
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
    /// How fast every axis approaches a new reference (nm/s): a new centre
    /// (a setpoint), amplitude or shape never jumps; the played reference
    /// ramps from where it was at this speed, and the trial the ramp runs in
    /// is not learned from. 0.2 mm/s takes the full 18 µm of travel in
    /// 90 ms with a ramp-following error of ~0.3 µm (docs/results.md: three axes).
    pub setpoint_speed_nm_s: f64,
    /// The fastest and the most accelerating a wave table may move any
    /// axis, measured on the samples it plays (`piezoctl wave load`
    /// refuses a wave beyond them, naming the segment). The defaults take
    /// the paper's 50 Hz, 5 µm triangle (1 mm/s, 4·10¹⁰ nm/s² at its sampled turns).
    pub wave_max_speed_nm_s: f64,
    pub wave_max_acceleration_nm_s2: f64,
    /// The further axes of a three-axis stage (absent: x alone).
    pub y: Option<IicAxisConfig>,
    pub z: Option<IicAxisConfig>,
}

/// The range of each of its numbers (x's own numbers, which it shares with every axis, are `IicAxisConfig`'s).
impl Bounded for IicConfig {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("reference_frequency_hz", 0.01, 10_000.0),
        Bound::new("periods_per_trial", 1.0, 1000.0),
        Bound::new("amplitude_nm", 0.0, 1e7),
        Bound::new("prbs_bits", 3.0, 16.0),
        Bound::new("identification_trials", 2.0, 200.0),
        Bound::new("min_coherence", 0.0, 0.999),
        Bound::new("divergence_factor", 1.01, 1000.0),
        Bound::new("stall_iterations", 2.0, 10_000.0),
        Bound::new("max_trial_samples", 16.0, 1e6),
        Bound::new("min_gain_margin_db", 0.0, 60.0),
        Bound::new("setpoint_speed_nm_s", 1e2, 1e8),
        Bound::new("wave_max_speed_nm_s", 1.0, 1e9),
        Bound::new("wave_max_acceleration_nm_s2", 1.0, 1e14),
    ];
}

impl Default for IicConfig {
    /// The paper's values; what every axis has of its own is
    /// [`IicAxisConfig`]'s default, x's as any other's.
    fn default() -> Self {
        let axis = IicAxisConfig::default();
        Self {
            feedback: axis.feedback,
            reference_frequency_hz: 50.0,
            periods_per_trial: 10,
            amplitude_nm: 5000.0,
            rho: axis.rho,
            phi: axis.phi,
            learning_cutoff_hz: axis.learning_cutoff_hz,
            learning_bins: axis.learning_bins,
            prbs_bits: 12,
            prbs_amplitude_v: axis.prbs_amplitude_v,
            identification_trials: 20,
            min_coherence: 0.9,
            divergence_factor: 3.0,
            stall_iterations: 10,
            auto_tune: true,
            max_trial_samples: 8000,
            travel_nm: axis.travel_nm,
            offset_nm: axis.offset_nm,
            min_gain_margin_db: 6.0,
            setpoint_speed_nm_s: 2e5,
            wave_max_speed_nm_s: 5e6,
            wave_max_acceleration_nm_s2: 1e11,
            y: None,
            z: None,
        }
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
    #[error("reference frequency {f_hz} Hz: a period of {period} samples is shorter than {MIN_PERIOD_SAMPLES}")]
    TooShort { f_hz: f64, period: usize },
    #[error("{periods} periods of {period} samples are more than {MAX_TRIAL_SAMPLES} samples")]
    TooLong { period: usize, periods: usize },
}

/// Fewest samples a triangle period may have: fewer is no triangle at all.
pub const MIN_PERIOD_SAMPLES: usize = 4;

/// Samples per trial: `periods` periods of `f_hz`, each a whole number of samples.
pub fn trial_samples(rate: Rate, f_hz: f64, periods: usize) -> Result<usize, TrialError> {
    let sample_rate_hz = rate.hz();
    if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0 && f_hz.is_finite() && f_hz > 0.0 && periods > 0) {
        return Err(TrialError::NotPositive { sample_rate_hz, f_hz, periods });
    }
    let period = sample_rate_hz / f_hz;
    if (period - period.round()).abs() > 1e-9 {
        return Err(TrialError::NotWhole { f_hz, period });
    }
    let period = period.round() as usize;
    if period < MIN_PERIOD_SAMPLES {
        return Err(TrialError::TooShort { f_hz, period });
    }
    period.checked_mul(periods).filter(|&n| n <= MAX_TRIAL_SAMPLES).ok_or(TrialError::TooLong { period, periods })
}

/// Longest trial anything may ask for (50 s at 20 kHz); a profile's
/// `iic.max_trial_samples` bounds it further.
pub const MAX_TRIAL_SAMPLES: usize = 1_000_000;

impl IicConfig {
    /// The axes the profile controls: x, then y and z when it has them.
    pub fn axes(&self) -> Vec<Axis> {
        let more = [(Axis::Y, self.y.is_some()), (Axis::Z, self.z.is_some())];
        std::iter::once(Axis::X).chain(more.into_iter().filter(|(_, on)| *on).map(|(a, _)| a)).collect()
    }
}
