//! The closed loop in virtual time: the walking-piezo controller against the
//! simulated stage, through the HAL traits exactly as the daemon drives real
//! hardware, as fast as the machine computes.

use std::time::Instant;

use control_core::design::{ControllerKind, ControllerPlan};
use control_core::rt::{DelayEstimate, RcState, Repetition, WalkingPiezoController};
use serde::Serialize;

use piezod::assemble::{OpensWalking, Simulator, walking_station};
use piezod::config::WalkingProfile;
use piezod::stations::walking::CycleSample;

use crate::error::Error;

/// What to simulate.
#[derive(Debug, Clone, Copy)]
pub struct SimulationSpec {
    pub kind: ControllerKind,
    pub velocity_um_s: f64,
    pub duration_s: f64,
    /// Start of the steady-state window the figures are taken over.
    pub settle_s: f64,
    /// Also run the same spec with the disturbance off and report its rms
    /// as the noise floor (`SimulationReport::noise_floor_nm`).
    pub noise_floor: bool,
}

/// The per-sample record of a run.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    pub t_s: Vec<f64>,
    pub r_nm: Vec<f64>,
    pub y_nm: Vec<f64>,
    pub e_nm: Vec<f64>,
    pub w_nm: Vec<f64>,
    pub u_hz: Vec<f64>,
    pub alpha_rad: Vec<f64>,
    /// Memory-loop delay used, 0 when none.
    pub delay_samples: Vec<u32>,
    pub capacitive_nm: Vec<f64>,
    pub volts: Vec<[f64; 4]>,
}

impl Trace {
    fn push(&mut self, t: f64, s: &CycleSample) {
        let n = s.out.delay.and_then(DelayEstimate::samples).unwrap_or(0);
        self.t_s.push(t);
        self.r_nm.push(s.r_nm);
        self.y_nm.push(s.y_nm);
        self.capacitive_nm.push(s.capacitive_nm);
        self.e_nm.push(s.out.e_nm);
        self.w_nm.push(s.out.w_nm);
        self.u_hz.push(s.out.u_hz);
        self.alpha_rad.push(s.out.alpha_rad);
        self.delay_samples.push(n as u32);
        self.volts.push(s.out.volts);
    }

    fn with_capacity(n: usize) -> Self {
        Self {
            t_s: Vec::with_capacity(n),
            r_nm: Vec::with_capacity(n),
            y_nm: Vec::with_capacity(n),
            e_nm: Vec::with_capacity(n),
            w_nm: Vec::with_capacity(n),
            u_hz: Vec::with_capacity(n),
            alpha_rad: Vec::with_capacity(n),
            delay_samples: Vec::with_capacity(n),
            capacitive_nm: Vec::with_capacity(n),
            volts: Vec::with_capacity(n),
        }
    }
}

/// Something the user must hear about, with the simulated time it happened.
#[derive(Debug, Clone, Serialize)]
pub struct Event {
    pub t_s: f64,
    pub message: String,
}

/// The figures of a run (`--json` prints this object).
#[derive(Debug, Clone, Serialize)]
pub struct SimulationReport {
    pub controller: &'static str,
    pub velocity_um_s: f64,
    pub duration_s: f64,
    pub settle_s: f64,
    /// Steady-state rms of r − y (encoder reading), over [settle_s, duration_s].
    pub rms_error_nm: f64,
    /// The same run with `sim.disturbance_amplitude_nm = 0` (when asked):
    /// what the sensor noise and its passage through the loop leave.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_floor_nm: Option<f64>,
    /// `rms_error_nm / noise_floor_nm`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_floor_ratio: Option<f64>,
    pub max_abs_error_nm: f64,
    /// Where L sits in the memory loop (`repetitive.learning_filter_position`).
    pub learning_filter_position: &'static str,
    /// How DVRC gets N: resolution and tracking (`repetitive.delay_resolution`,
    /// `repetitive.delay_smoothing_hz`); empty for a fixed N.
    pub delay_estimate: String,
    pub nominal_delay: usize,
    pub designed_delay_min: Option<usize>,
    pub designed_delay_max: Option<usize>,
    /// Observed range of N(α) in the steady-state window.
    pub delay_min: Option<usize>,
    pub delay_max: Option<usize>,
    pub criterion_margin_db: Option<f64>,
    /// No supervisor trip, no device fault, everything finite.
    pub stable: bool,
    pub events: Vec<Event>,
    pub alpha_not_increasing: u64,
    pub delay_clamped: u64,
    /// Simulated time per wall-clock time.
    pub speed_x_realtime: f64,
}

/// Runs the spec (and, when asked, its noise floor); `Err` for
/// configurations that cannot run (bad config, failed stability gate) with
/// the reason.
pub fn simulate(p: &WalkingProfile, spec: &SimulationSpec) -> Result<(SimulationReport, Trace), Error> {
    let (mut report, trace) = run(p, spec)?;
    if spec.noise_floor {
        let mut quiet = p.clone();
        quiet.sim.disturbance_amplitude_nm = 0.0;
        let (floor, _) = run(&quiet, spec)?;
        report.noise_floor_nm = Some(floor.rms_error_nm);
        report.noise_floor_ratio = Some(report.rms_error_nm / floor.rms_error_nm);
    }
    Ok((report, trace))
}

fn run(p: &WalkingProfile, spec: &SimulationSpec) -> Result<(SimulationReport, Trace), Error> {
    if !(spec.duration_s.is_finite() && spec.duration_s > 0.0) {
        return Err(Error::Invalid(format!("duration {} s must be > 0", spec.duration_s)));
    }
    if !(spec.settle_s.is_finite() && (0.0..spec.duration_s).contains(&spec.settle_s)) {
        return Err(Error::Invalid(format!("settle time {} s must lie in [0, duration)", spec.settle_s)));
    }
    let stage = Simulator.walking(p)?;
    let (mut station, plan, _) = walking_station(p, stage, Simulator.walking_limits(), spec.kind, spec.velocity_um_s)?;
    let fs = p.common.rate.hz();

    let samples = (spec.duration_s * fs).round() as usize;
    let mut trace = Trace::with_capacity(samples);
    let mut events = Vec::new();
    let mut faulted = false;
    let mut last_state = RcState::Active;
    let wall = Instant::now();
    for k in 0..samples {
        let t = k as f64 / fs;
        match station.cycle() {
            Ok(s) => trace.push(t, &s),
            Err(reason) => {
                events.push(Event { t_s: t, message: format!("fault: {reason}; outputs driven safe, run ended") });
                faulted = true;
                break;
            }
        }
        watch_supervisor(station.controller(), &mut last_state, t, &mut events);
    }
    let speed = trace.t_s.last().copied().unwrap_or(0.0) / wall.elapsed().as_secs_f64().max(1e-9);
    let report = summarise(p, spec, &plan, station.controller(), &trace, events, faulted, speed);
    Ok((report, trace))
}

fn watch_supervisor(controller: &WalkingPiezoController, last: &mut RcState, t: f64, events: &mut Vec<Event>) {
    let Some(rc) = controller.repetitive_controller() else { return };
    let state = rc.state();
    if std::mem::discriminant(&state) != std::mem::discriminant(last) {
        if let (RcState::FadingOut { .. } | RcState::Off, Some(trip)) = (state, rc.trip())
            && matches!(last, RcState::Active)
        {
            events.push(Event { t_s: t, message: format!("supervisor: {trip}") });
        }
        *last = state;
    }
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    p: &WalkingProfile,
    spec: &SimulationSpec,
    plan: &ControllerPlan,
    controller: &WalkingPiezoController,
    trace: &Trace,
    events: Vec<Event>,
    faulted: bool,
    speed: f64,
) -> SimulationReport {
    let from = trace.t_s.partition_point(|&t| t < spec.settle_s);
    let window = &trace.e_nm[from..];
    let rms = control_core::rms(window);
    let max_abs = window.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
    let delays = trace.delay_samples[from..].iter().filter(|&&n| n > 0).map(|&n| n as usize);
    let (delay_min, delay_max) = (delays.clone().min(), delays.max());
    let (not_increasing, clamped) = match controller.repetition() {
        Repetition::Varying { estimator, .. } => (estimator.anomalies().not_increasing, estimator.anomalies().clamped),
        _ => (0, 0),
    };
    let tripped = controller.repetitive_controller().and_then(|rc| rc.trip()).is_some();
    let rep = &p.design.repetitive;
    let delay_estimate = match controller.repetition() {
        Repetition::Varying { .. } => rep.delay_estimate(),
        _ => String::new(),
    };
    SimulationReport {
        controller: spec.kind.name(),
        velocity_um_s: spec.velocity_um_s,
        duration_s: spec.duration_s,
        settle_s: spec.settle_s,
        rms_error_nm: rms,
        noise_floor_nm: None,
        noise_floor_ratio: None,
        max_abs_error_nm: max_abs,
        learning_filter_position: rep.learning_filter_position.name(),
        delay_estimate,
        nominal_delay: plan.nominal_delay_samples,
        designed_delay_min: plan.delay_range.map(|r| r.min_samples),
        designed_delay_max: plan.delay_range.map(|r| r.max_samples),
        delay_min,
        delay_max,
        criterion_margin_db: plan.criterion.as_ref().map(|c| c.margin_db),
        stable: !tripped && !faulted && rms.is_finite(),
        events,
        alpha_not_increasing: not_increasing,
        delay_clamped: clamped,
        speed_x_realtime: speed,
    }
}
