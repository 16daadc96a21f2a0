//! Builds the run-time walking-piezo controller (feedback + RC variant +
//! actuator) from a DVRC design, and checks it before it may run.

use serde::{Deserialize, Serialize};

use profile_bounds::{Bound, Bounded};

use super::error::positive;
use super::{CriterionReport, DelayRange, DesignError, DvrcDesign, DvrcDesignParams};
use crate::rt::{
    DelayEstimator, DelayResolution, DelaySmoother, LearningPosition, LegActuator, Repetition, RepetitiveController,
    WalkingPiezoController, WaveformTable,
};

/// Which repetitive controller runs on top of the feedback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// Feedback only.
    None,
    /// Standard RC, fixed N (eq. (1)).
    Rc,
    /// High-order RC with fixed N and the configured W (paper: order 2, W = (2, −1)).
    Horc,
    /// Delay-varying RC, N(α) on line.
    Dvrc,
}

impl std::str::FromStr for ControllerKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let all = [ControllerKind::None, ControllerKind::Rc, ControllerKind::Horc, ControllerKind::Dvrc];
        crate::parse_named(s, &all, ControllerKind::name, "controller")
    }
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::None => "none",
            ControllerKind::Rc => "rc",
            ControllerKind::Horc => "horc",
            ControllerKind::Dvrc => "dvrc",
        }
    }
}

/// The leg waveform and the limits of the drive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorParams {
    pub offset_v: f64,
    pub amplitude_v: f64,
    pub table_points: usize,
    pub min_v: f64,
    pub max_v: f64,
    /// Limit of |u|, the commanded leg frequency (anti-windup limit of K).
    pub max_leg_frequency_hz: f64,
}

/// The range of each of its numbers.
impl Bounded for ActuatorParams {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("offset_v", -1000.0, 1000.0),
        Bound::new("amplitude_v", 1e-3, 1000.0),
        Bound::new("table_points", 16.0, 65_536.0),
        Bound::new("min_v", -1000.0, 1000.0),
        Bound::new("max_v", -1000.0, 1000.0),
        Bound::new("max_leg_frequency_hz", 1e-3, 50_000.0),
    ];
}

impl Default for ActuatorParams {
    fn default() -> Self {
        Self {
            offset_v: 24.0,
            amplitude_v: 20.0,
            table_points: 1024,
            min_v: 0.0,
            max_v: 48.0,
            max_leg_frequency_hz: 1000.0,
        }
    }
}

/// The repetitive controller's memory loop and its supervisor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RepetitiveParams {
    /// Which controller runs by default (`piezoctl simulate --controller` overrides).
    pub controller: ControllerKind,
    /// Repetitive period P_α of the leg angle.
    pub period_rad: f64,
    /// Worst-case `M − m` over the velocity range (paper: 180).
    pub delay_variation_samples: usize,
    /// Explicit `[m, M]`; when absent, `M − m = delay_variation_samples`
    /// centred on the nominal N of the commanded velocity.
    pub delay_min_samples: Option<usize>,
    pub delay_max_samples: Option<usize>,
    /// W of high-order RC (paper: (2, −1)).
    pub high_order_weights: Vec<f64>,
    /// Where L sits in the memory loop (see `rt::LearningPosition`).
    pub learning_filter_position: LearningPosition,
    /// Whole-sample N (eq. (7)) or interpolated (see `rt::DelayResolution`).
    pub delay_resolution: DelayResolution,
    /// Bandwidth of the tracking filter on N(α) (0: use the raw N of
    /// eqs. (6)–(7), as the paper). See `rt::DelaySmoother` for why.
    pub delay_smoothing_hz: f64,
    /// Supervisor bound on the memory-loop signal.
    pub memory_bound_nm: f64,
    /// Fade-out time after a trip.
    pub fade_out_s: f64,
}

/// The range of each of its numbers.
impl Bounded for RepetitiveParams {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("period_rad", 1e-3, 1e3),
        Bound::new("delay_variation_samples", 0.0, 100_000.0),
        Bound::new("delay_min_samples", 1.0, 1e6),
        Bound::new("delay_max_samples", 1.0, 1e6),
        Bound::new("high_order_weights", -10.0, 10.0),
        Bound::new("delay_smoothing_hz", 0.0, 100.0),
        Bound::new("memory_bound_nm", 1.0, 1e6),
        Bound::new("fade_out_s", 1e-3, 10.0),
    ];
    const LENGTHS: &'static [(&'static str, usize)] = &[("high_order_weights", 8)];
}

impl RepetitiveParams {
    /// How DVRC gets its N, for reports: "interpolated, tracked at 2 Hz",
    /// "nearest-sample, raw".
    pub fn delay_estimate(&self) -> String {
        match self.delay_smoothing_hz {
            0.0 => format!("{}, raw", self.delay_resolution.name()),
            f => format!("{}, tracked at {f} Hz", self.delay_resolution.name()),
        }
    }
}

impl Default for RepetitiveParams {
    fn default() -> Self {
        Self {
            controller: ControllerKind::Dvrc,
            period_rad: 2.0 * std::f64::consts::PI,
            delay_variation_samples: 180,
            delay_min_samples: None,
            delay_max_samples: None,
            high_order_weights: vec![2.0, -1.0],
            learning_filter_position: LearningPosition::default(),
            delay_resolution: DelayResolution::default(),
            delay_smoothing_hz: 2.0,
            memory_bound_nm: 2000.0,
            fade_out_s: 0.1,
        }
    }
}

/// What was built, for reports.
#[derive(Debug, Clone)]
pub struct ControllerPlan {
    pub kind: ControllerKind,
    /// `P_α K0 / (|v| Ts)`: samples per leg period at the commanded velocity.
    pub nominal_delay_samples: usize,
    /// The delay range the memory loop is designed for (`[N, N]` for fixed N).
    pub delay_range: Option<DelayRange>,
    /// The stability check that admitted the controller.
    pub criterion: Option<CriterionReport>,
}

/// Builds and checks the controller for a ramp at `velocity_nm_s`.
///
/// Stability gates, all on the designed T, L and Q: DVRC needs criterion (8)
/// for its `[m, M]`; standard RC needs criterion (4) (`|Q(1 − TLz^{l_d})| < 1`);
/// high-order RC needs `Σ|wᵢ| · |Q(1 − TLz^{l_d})| < 1`, a sufficient small-gain
/// form of its condition. A failed gate is an error naming the figures.
pub fn build_walking_controller(
    params: &DvrcDesignParams,
    design: &DvrcDesign,
    actuator: &ActuatorParams,
    kind: ControllerKind,
    velocity_nm_s: f64,
) -> Result<(WalkingPiezoController, ControllerPlan), DesignError> {
    let fs = params.sample_rate_hz;
    let rep = &params.repetitive;
    positive("repetitive.period_rad", rep.period_rad)?;
    if !(velocity_nm_s.is_finite() && velocity_nm_s != 0.0) {
        return Err(DesignError::param("velocity", format!("{velocity_nm_s} nm/s must be finite and non-zero")));
    }
    let nominal = params.nominal_delay_samples(velocity_nm_s);
    let direction = velocity_nm_s.signum();

    let feedback = params
        .feedback
        .runtime(fs)?
        .with_output_limits(-actuator.max_leg_frequency_hz, actuator.max_leg_frequency_hz)?;
    let table = WaveformTable::sinusoidal(
        actuator.offset_v,
        actuator.amplitude_v,
        actuator.table_points,
        (actuator.min_v, actuator.max_v),
    )?;
    let legs = LegActuator::new(table, 1.0 / fs)?;
    let fade = (positive("repetitive.fade_out_s", rep.fade_out_s)? * fs).round() as usize;
    let new_rc = |weights: &[f64], max_delay: usize| {
        RepetitiveController::new(
            rep.learning_filter_position,
            design.learning.filter.to_sos()?,
            design.learning.preview_samples,
            &design.q_taps,
            weights,
            max_delay,
            rep.memory_bound_nm,
            fade,
        )
        .map_err(DesignError::from)
    };
    // `source` names the configuration that set the range, for the error.
    let gate = |range: DelayRange, gain: f64, source: &str| -> Result<CriterionReport, DesignError> {
        let report = design.criterion.evaluate_scaled(Some(&design.q_taps), range, gain)?;
        if report.holds {
            Ok(report)
        } else {
            Err(DesignError::CriterionViolated {
                range: format!("[{}, {}] ({source})", range.min_samples, range.max_samples),
                peak_db: report.peak_db,
                peak_hz: report.peak_hz,
                bound_db: report.bound_db,
            })
        }
    };

    let (repetition, range, criterion) = match kind {
        ControllerKind::None => (Repetition::None, None, None),
        ControllerKind::Rc | ControllerKind::Horc => {
            let weights: &[f64] = if kind == ControllerKind::Rc { &[1.0] } else { &rep.high_order_weights };
            let range = DelayRange::new(nominal, nominal)?;
            let report = gate(range, weights.iter().map(|w| w.abs()).sum(), "fixed N of the reference velocity")?;
            let rc = new_rc(weights, nominal)?;
            check_min_delay(&rc, nominal)?;
            (Repetition::Fixed { rc, delay_samples: nominal }, Some(range), Some(report))
        }
        ControllerKind::Dvrc => {
            let half = rep.delay_variation_samples / 2;
            let (range, source) = match (rep.delay_min_samples, rep.delay_max_samples) {
                (Some(m), Some(big_m)) => {
                    (DelayRange::new(m, big_m)?, "repetitive.delay_min_samples and repetitive.delay_max_samples")
                }
                (None, None) => {
                    let m = nominal.saturating_sub(half);
                    (
                        DelayRange::new(m, m + rep.delay_variation_samples)?,
                        "repetitive.delay_variation_samples around the nominal N",
                    )
                }
                _ => {
                    return Err(DesignError::param(
                        "repetitive.delay_min_samples/delay_max_samples",
                        "give both or neither",
                    ));
                }
            };
            let report = gate(range, 1.0, source)?;
            let rc = new_rc(&[1.0], range.max_samples)?;
            check_min_delay(&rc, range.min_samples)?;
            let estimator = DelayEstimator::new(rep.period_rad, range.min_samples, range.max_samples)?;
            let smoother = match rep.delay_smoothing_hz {
                0.0 => None,
                f => Some(DelaySmoother::new(f, fs)?),
            };
            (
                Repetition::Varying { rc, estimator, smoother, direction, resolution: rep.delay_resolution },
                Some(range),
                Some(report),
            )
        }
    };
    let hz_per_nm_s = 1.0 / params.travel_per_period_nm();
    let mut controller = WalkingPiezoController::new(feedback, repetition, legs, hz_per_nm_s);
    controller.preset_leg_frequency(velocity_nm_s * hz_per_nm_s);
    Ok((controller, ControllerPlan { kind, nominal_delay_samples: nominal, delay_range: range, criterion }))
}

fn check_min_delay(rc: &RepetitiveController, n: usize) -> Result<(), DesignError> {
    if n < rc.min_delay_samples() {
        return Err(DesignError::param(
            "delay range",
            format!("N = {n} is below l_d + q_d + 1 = {}: the memory loop cannot realise it", rc.min_delay_samples()),
        ));
    }
    Ok(())
}
