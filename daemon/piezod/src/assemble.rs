//! Start-up: the profile validated completely and the loop built — the
//! work of `piezod check-config`, and the first half of `run`. The one
//! place that opens the device a profile's stage needs through its backend
//! ([`OpensWalking`], [`OpensNanopositioner`]); stations are built
//! generically over what it returns. Errors name the field.

use std::sync::Arc;

use control_core::design::{ControllerKind, ControllerPlan, DvrcDesign, build_walking_controller};
use control_core::iic::IicTrial;
use hal::PiezoDac;
use protocol::Axis;
use sim_hal::{NanopositionerSim, WalkingPiezoSim};

use crate::config::{AxisLoop, Common, IicLoop, NanopositionerProfile, WalkingProfile};
use crate::error::{Error, ensure};
use crate::rt::{LifecycleLimits, RtParams, RtShared};
use crate::stations::nanopositioner::{
    FEEDFORWARD_FADE_S, IicLink, IicStation, IicStats, Learner, LearnerParams, Learners, Ramps, ToAxis,
};
use crate::stations::walking::{Limits, Validator, WalkingChange, WalkingStation};
use crate::stations::{NanopositionerStage, WalkingStage};

/// How long a clear-fault request waits for the stage to come back into
/// operation (an EtherCAT terminal out of OP: acknowledged, then OP after
/// 200 ms of frames in step with SYNC0) before it lapses.
const RECOVER_S: f64 = 2.0;

/// A HAL backend: what it is called and how it takes a late cycle. It
/// opens a device for each stage it can drive ([`OpensWalking`],
/// [`OpensNanopositioner`]); a profile whose stage its backend cannot drive
/// is refused at check time.
pub trait Backend {
    /// Names the backend in reports and logs.
    const NAME: &'static str;
    /// Whether a late cycle harms nothing (a simulator: no hardware, and
    /// laptops and CI machines give no latency guarantee). Otherwise too
    /// many consecutive overruns are a fault.
    const OVERRUNS_HARMLESS: bool = false;
}

/// A backend that drives a walking piezo.
pub trait OpensWalking: Backend {
    type Walking: WalkingStage + Send + 'static;
    fn walking(&self, p: &WalkingProfile) -> Result<Self::Walking, Error>;
    /// Where the device's output range comes from, for messages.
    fn walking_limits(&self) -> &'static str;
}

/// A backend that drives a nanopositioner.
pub trait OpensNanopositioner: Backend {
    type Nanopositioner: NanopositionerStage + Send + 'static;
    fn nanopositioner(&self, p: &NanopositionerProfile) -> Result<Self::Nanopositioner, Error>;
    /// Where the device's output range comes from, for messages.
    fn nanopositioner_limits(&self) -> &'static str;
}

/// The simulated stages of the profile's `[sim]` and `[nanopositioner]`
/// sections, paced by the loop like hardware.
#[derive(Debug, Clone, Copy)]
pub struct Simulator;

impl Backend for Simulator {
    const NAME: &'static str = "sim";
    const OVERRUNS_HARMLESS: bool = true;
}

impl OpensWalking for Simulator {
    type Walking = WalkingPiezoSim;

    fn walking(&self, p: &WalkingProfile) -> Result<WalkingPiezoSim, Error> {
        WalkingPiezoSim::new(&p.sim, p.common.rate.hz()).map_err(|e| Error::design("simulator", e))
    }

    fn walking_limits(&self) -> &'static str {
        "sim.dac_min_v/dac_max_v"
    }
}

impl OpensNanopositioner for Simulator {
    type Nanopositioner = NanopositionerSim;

    fn nanopositioner(&self, p: &NanopositionerProfile) -> Result<NanopositionerSim, Error> {
        NanopositionerSim::new(&p.sim, p.common.rate.hz()).map_err(|e| Error::design("simulator", e))
    }

    fn nanopositioner_limits(&self) -> &'static str {
        "nanopositioner.dac_min_v/dac_max_v"
    }
}

/// The walking piezo, built: its station, the queues it shares, and what
/// the request validator needs to know of its design.
#[derive(Debug)]
pub struct WalkingParts<S> {
    pub station: Box<WalkingStation<S>>,
    pub shared: Arc<RtShared<WalkingChange>>,
    pub plan: ControllerPlan,
    pub design: Box<DvrcDesign>,
}

/// The nanopositioner, built: its station, the queues it shares, its
/// learners and their figures (x first).
#[derive(Debug)]
pub struct NanopositionerParts<S> {
    pub station: Box<IicStation<S>>,
    pub shared: Arc<RtShared<ToAxis>>,
    pub learners: Box<Learners>,
    pub stats: Vec<Arc<IicStats>>,
}

/// Everything checked and built before the loop may start: the stage's
/// `parts` ([`WalkingParts`] or [`NanopositionerParts`]) and the loop's.
#[derive(Debug)]
pub struct Prepared<P> {
    pub parts: P,
    pub rt: RtParams,
    /// What runs: "none", "rc", "horc", "dvrc" or "robust-iic".
    pub controller: &'static str,
    /// The backend's name.
    pub backend: &'static str,
}

/// The walking piezo of `p`, opened through `backend`, its loop built.
pub fn prepare_walking<B: OpensWalking>(
    p: &WalkingProfile,
    backend: &B,
    require_rt: bool,
) -> Result<Prepared<WalkingParts<B::Walking>>, Error> {
    let kind = p.design.repetitive.controller;
    let (station, plan, design) =
        walking_station(p, backend.walking(p)?, backend.walking_limits(), kind, p.reference.velocity_um_s)?;
    let parts = WalkingParts {
        station: Box::new(station),
        shared: shared_queues(&p.common, 1),
        plan,
        design: Box::new(design),
    };
    let rt = rt_params::<B>(&p.common, require_rt);
    Ok(Prepared { parts, rt, controller: kind.name(), backend: B::NAME })
}

/// The nanopositioner of `p`, opened through `backend`, its loop and
/// learners built.
pub fn prepare_nanopositioner<B: OpensNanopositioner>(
    p: &NanopositionerProfile,
    backend: &B,
    require_rt: bool,
) -> Result<Prepared<NanopositionerParts<B::Nanopositioner>>, Error> {
    let parts = nanopositioner(p, backend.nanopositioner(p)?, backend.nanopositioner_limits())?;
    let rt = rt_params::<B>(&p.common, require_rt);
    Ok(Prepared { parts, rt, controller: "robust-iic", backend: B::NAME })
}

/// The queues the RT loop shares (the telemetry ring and the flight
/// recorder's), and the on-target window of each of the stage's `axes`.
fn shared_queues<C>(c: &Common, axes: usize) -> Arc<RtShared<C>> {
    let shared = RtShared::new(c.telemetry_samples, c.blackbox().ring_cycles(c.rate));
    let l = &c.file.rt_loop;
    shared.on_target.configure(axes, l.on_target_window_nm, l.on_target_settle_s, c.rate.hz());
    shared
}

/// The RT loop's settings, in cycles of the loop's rate.
fn rt_params<B: Backend>(c: &Common, require_rt: bool) -> RtParams {
    let (d, rate) = (&c.daemon(), c.rate);
    RtParams {
        period_ns: rate.period_ns(),
        priority: d.rt_priority,
        cpu: d.rt_cpu,
        // A quarter of the stack: more than the loop uses (≈ 50 KiB), with
        // room for unoptimised builds, whose frames of the prefault are larger.
        prefault_stack_bytes: d.rt_stack_kib * 1024 / 4,
        overrun_policy: d.overrun_policy,
        max_consecutive_overruns: d.max_consecutive_overruns,
        max_lateness_periods: d.max_lateness_periods,
        fault_on_overruns: require_rt || !B::OVERRUNS_HARMLESS,
        summary_cycles: rate.cycles(d.summary_interval_s).max(1),
        lifecycle: LifecycleLimits {
            stop_ramp_cycles: rate.cycles(d.stop_ramp_s),
            dead_link_cycles: rate.cycles(d.dead_link_s).max(1),
            recover_cycles: rate.cycles(RECOVER_S).max(1),
        },
        require_rt,
    }
}

/// The device's output range, read once: `safe_v` and the range the
/// controller drives must lie inside it, or the profile is refused naming
/// both.
fn check_device_limits(
    dac: &impl PiezoDac,
    source: &str,
    safe_v: f64,
    drives: Option<(&str, f64, f64)>,
) -> Result<(), Error> {
    let (lo, hi) = dac.limits_v();
    ensure((lo..=hi).contains(&safe_v), || {
        format!("daemon.safe_v = {safe_v} V lies outside the device's output range [{lo}, {hi}] V ({source})")
    })?;
    if let Some((what, min_v, max_v)) = drives {
        ensure(lo <= min_v && max_v <= hi, || {
            format!("{what} [{min_v}, {max_v}] V exceeds the device's output range [{lo}, {hi}] V ({source})")
        })?;
    }
    Ok(())
}

/// The walking piezo's loop running `kind` at `velocity_um_s` against
/// `stage`: device limits, design, stability gates, sensor limits — what
/// piezod runs and `piezoctl simulate` simulates.
pub fn walking_station<S: WalkingStage>(
    p: &WalkingProfile,
    stage: S,
    limits_source: &str,
    kind: ControllerKind,
    velocity_um_s: f64,
) -> Result<(WalkingStation<S>, ControllerPlan, DvrcDesign), Error> {
    let d = &p.common.daemon();
    let a = &p.actuator;
    ensure((a.min_v..=a.max_v).contains(&d.safe_v), || {
        format!("daemon.safe_v = {} V lies outside the actuator limits [{}, {}] V", d.safe_v, a.min_v, a.max_v)
    })?;
    check_device_limits(&stage, limits_source, d.safe_v, Some(("actuator.min_v/max_v", a.min_v, a.max_v)))?;
    let params = &p.design;
    let design = DvrcDesign::new(params).map_err(|e| Error::design("design failed", e))?;
    let velocity_nm_s = velocity_um_s * 1e3;
    let (controller, plan) = build_walking_controller(params, &design, a, kind, velocity_nm_s)
        .map_err(|e| Error::design(format!("controller {}", kind.name()), e))?;
    let limits = Limits {
        encoder_jump_nm: d.encoder_jump_limit_nm,
        stuck_cycles: d.encoder_stuck_cycles,
        following_error_nm: p.common.following_error_nm,
        travel_nm: (p.reference.min_position_nm, p.reference.max_position_nm),
    };
    Ok((WalkingStation::new(stage, controller, velocity_nm_s, p.common.rate, limits, d.safe_v), plan, design))
}

/// The request validator of a walking piezo built from `p` with `design` and `plan`.
pub fn walking_validator(p: &WalkingProfile, design: DvrcDesign, plan: &ControllerPlan) -> Result<Validator, Error> {
    Validator::new(
        p.design.clone(),
        design,
        plan.kind,
        plan.delay_range,
        p.actuator.max_leg_frequency_hz,
        p.reference.velocity_um_s,
        (p.reference.min_position_nm, p.reference.max_position_nm),
    )
}

/// The nanopositioner's station and learners against `stage`, sharing the
/// queues the RT loop will use: what piezod runs and `piezoctl simulate`
/// simulates. One trial, link and learner per axis the profile controls;
/// the stage must read a capacitive sensor for each.
pub fn nanopositioner<S: NanopositionerStage>(
    p: &NanopositionerProfile,
    stage: S,
    limits_source: &str,
) -> Result<NanopositionerParts<S>, Error> {
    let (common, rate) = (&p.common, p.common.rate);
    let IicLoop { trial_samples: n, capacity, trial: shared_trial, setpoint_speed_nm_s, axes } = p.iic.clone();
    ensure(stage.channels() >= axes.len(), || {
        format!("the profile controls {} axes; the stage reads {} capacitive sensors", axes.len(), stage.channels())
    })?;
    let shared = shared_queues(common, axes.len());
    let (mut players, mut learners, mut stats) = (Vec::new(), Vec::new(), Vec::new());
    for AxisLoop { axis, own, cfb, .. } in axes {
        // The identification drives ±prbs_amplitude_v open loop: the device must take it.
        let (a, section) =
            (own.prbs_amplitude_v, if axis == Axis::X { "iic".to_string() } else { format!("iic.{axis}") });
        let what = format!("the identification's PRBS ±{section}.prbs_amplitude_v");
        check_device_limits(&stage, limits_source, common.daemon().safe_v, Some((&what, -a, a)))?;
        let sos = cfb.to_sos().map_err(|e| Error::design(format!("iic feedback of {axis}"), e))?;
        let trial = IicTrial::with_capacity(sos, n, capacity).map_err(|e| Error::Invalid(format!("iic: {e}")))?;
        let (link, axis_stats) = (IicLink::new(), Arc::new(IicStats::default()));
        let params = LearnerParams { axis, trial: shared_trial.clone(), own, rate, cfb, capacity };
        let learner = Learner::new(params, Arc::clone(&link), Arc::clone(&shared), Arc::clone(&axis_stats))
            .map_err(|e| Error::Invalid(format!("iic ({axis}): {}", e.reason)))?;
        players.push((trial, link));
        learners.push(learner);
        stats.push(axis_stats);
    }
    let ramps = Ramps {
        reference_nm: setpoint_speed_nm_s / rate.hz(),
        feedforward_fade_cycles: rate.cycles(FEEDFORWARD_FADE_S) as u32,
    };
    let station = IicStation::new(stage, players, common.daemon().safe_v, common.following_error_nm, ramps)
        .ok_or_else(|| Error::Invalid("iic: one to three axes".into()))?;
    let learners = Box::new(Learners::new(learners));
    Ok(NanopositionerParts { station: Box::new(station), shared, learners, stats })
}
