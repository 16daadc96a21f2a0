//! Start-up: the profile validated completely and the loop built — the
//! work of `piezod check-config`, and the first half of `run`. The one
//! place that opens the backend a profile names ([`Backend`]); stations are
//! built generically over what it returns. Errors name the field.

use std::sync::Arc;

use control_core::design::{ControllerKind, ControllerPlan, DvrcDesign, build_walking_controller};
use control_core::iic::IicTrial;
use hal::PiezoDac;
use protocol::Axis;
use sim_hal::{NanopositionerSim, WalkingPiezoSim};

use crate::config::{AxisLoop, Checked, Config, IicLoop, StageKind};
use crate::error::{Error, ensure};
use crate::rt::{LifecycleLimits, RtParams, RtShared};
use crate::stations::nanopositioner::{IicLink, IicStation, IicStats, Learner, LearnerParams, Learners, ToAxis};
use crate::stations::walking::{Limits, Validator, WalkingChange, WalkingStation};
use crate::stations::{NanopositionerStage, WalkingStage};

/// A HAL backend: opens the stage a profile describes.
pub trait Backend {
    type Walking: WalkingStage + Send + 'static;
    type Nanopositioner: NanopositionerStage + Send + 'static;
    /// Names the backend in reports and logs.
    const NAME: &'static str;
    /// Whether a late cycle harms nothing (a simulator: no hardware, and
    /// laptops and CI machines give no latency guarantee). Otherwise too
    /// many consecutive overruns are a fault.
    const OVERRUNS_HARMLESS: bool = false;
    fn walking(&self, cfg: &Config) -> Result<Self::Walking, Error>;
    fn nanopositioner(&self, cfg: &Config) -> Result<Self::Nanopositioner, Error>;
    /// Where the device's output range comes from, for messages.
    fn limits_source(&self, stage: StageKind) -> &'static str;
}

/// The simulated stages of the profile's `[sim]` and `[nanopositioner]`
/// sections, paced by the loop like hardware.
#[derive(Debug, Clone, Copy)]
pub struct Simulator;

impl Backend for Simulator {
    type Walking = WalkingPiezoSim;
    type Nanopositioner = NanopositionerSim;
    const NAME: &'static str = "sim";
    const OVERRUNS_HARMLESS: bool = true;

    fn walking(&self, cfg: &Config) -> Result<WalkingPiezoSim, Error> {
        WalkingPiezoSim::new(&cfg.sim, cfg.rate().hz()).map_err(|e| Error::design("simulator", e))
    }

    fn nanopositioner(&self, cfg: &Config) -> Result<NanopositionerSim, Error> {
        NanopositionerSim::new(&cfg.nanopositioner, cfg.rate().hz()).map_err(|e| Error::design("simulator", e))
    }

    fn limits_source(&self, stage: StageKind) -> &'static str {
        match stage {
            StageKind::WalkingPiezo => "sim.dac_min_v/dac_max_v",
            StageKind::Nanopositioner => "nanopositioner.dac_min_v/dac_max_v",
        }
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

/// The stage-specific half of what `prepare` built.
#[derive(Debug)]
pub enum PreparedStage<W, N> {
    Walking(WalkingParts<W>),
    Nanopositioner(NanopositionerParts<N>),
}

/// Everything checked and built before the loop may start.
#[derive(Debug)]
pub struct Prepared<W, N> {
    pub stage: PreparedStage<W, N>,
    pub rt: RtParams,
    /// What runs: "none", "rc", "horc", "dvrc" or "robust-iic".
    pub controller: &'static str,
    /// The backend's name.
    pub backend: &'static str,
    /// Protective limits switched off, and the memory the profile needs.
    pub checked: Checked,
}

/// Validates the whole profile, opens the stage through `backend` and
/// builds its loop.
pub fn prepare<B: Backend>(
    cfg: &Config,
    backend: &B,
    require_rt: bool,
) -> Result<Prepared<B::Walking, B::Nanopositioner>, Error> {
    prepare_checked(cfg, cfg.check()?, backend, require_rt)
}

/// [`prepare`] for a profile `Config::check` has already passed, with what
/// it found.
pub fn prepare_checked<B: Backend>(
    cfg: &Config,
    checked: Checked,
    backend: &B,
    require_rt: bool,
) -> Result<Prepared<B::Walking, B::Nanopositioner>, Error> {
    let (d, rate) = (&cfg.daemon, checked.rate);
    let (stage, controller) = match cfg.stage {
        StageKind::WalkingPiezo => {
            let kind = cfg.repetitive.controller;
            let (station, plan, design) = walking_station(
                cfg,
                backend.walking(cfg)?,
                backend.limits_source(cfg.stage),
                kind,
                cfg.reference.velocity_um_s,
            )?;
            let parts = WalkingParts {
                station: Box::new(station),
                shared: RtShared::new(cfg.telemetry_samples(), cfg.blackbox.ring_cycles(rate)),
                plan,
                design: Box::new(design),
            };
            (PreparedStage::Walking(parts), kind.name())
        }
        StageKind::Nanopositioner => (
            PreparedStage::Nanopositioner(nanopositioner(
                cfg,
                backend.nanopositioner(cfg)?,
                backend.limits_source(cfg.stage),
            )?),
            "robust-iic",
        ),
    };
    let rt = RtParams {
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
        },
        require_rt,
    };
    Ok(Prepared { stage, rt, controller, backend: B::NAME, checked })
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
    cfg: &Config,
    stage: S,
    limits_source: &str,
    kind: ControllerKind,
    velocity_um_s: f64,
) -> Result<(WalkingStation<S>, ControllerPlan, DvrcDesign), Error> {
    let d = &cfg.daemon;
    let a = &cfg.actuator;
    ensure((a.min_v..=a.max_v).contains(&d.safe_v), || {
        format!("daemon.safe_v = {} V lies outside the actuator limits [{}, {}] V", d.safe_v, a.min_v, a.max_v)
    })?;
    check_device_limits(&stage, limits_source, d.safe_v, Some(("actuator.min_v/max_v", a.min_v, a.max_v)))?;
    let params = cfg.dvrc_design_params();
    let design = DvrcDesign::new(&params).map_err(|e| Error::design("design failed", e))?;
    let velocity_nm_s = velocity_um_s * 1e3;
    let (controller, plan) = build_walking_controller(&params, &design, a, kind, velocity_nm_s)
        .map_err(|e| Error::design(format!("controller {}", kind.name()), e))?;
    let limits = Limits {
        encoder_jump_nm: d.encoder_jump_limit_nm,
        stuck_cycles: d.encoder_stuck_cycles,
        following_error_nm: cfg.following_error_limit_nm(),
        travel_nm: (cfg.reference.min_position_nm, cfg.reference.max_position_nm),
    };
    Ok((WalkingStation::new(stage, controller, velocity_nm_s, cfg.rate(), limits, d.safe_v), plan, design))
}

/// The request validator of a walking piezo built from `cfg` with `design` and `plan`.
pub fn walking_validator(cfg: &Config, design: DvrcDesign, plan: &ControllerPlan) -> Result<Validator, Error> {
    Validator::new(
        cfg.dvrc_design_params(),
        design,
        plan.kind,
        plan.delay_range,
        cfg.actuator.max_leg_frequency_hz,
        cfg.reference.velocity_um_s,
        (cfg.reference.min_position_nm, cfg.reference.max_position_nm),
    )
}

/// The nanopositioner's station and learners against `stage`, sharing the
/// queues the RT loop will use: what piezod runs and `piezoctl simulate`
/// simulates. One trial, link and learner per axis the profile controls;
/// the stage must read a capacitive sensor for each.
pub fn nanopositioner<S: NanopositionerStage>(
    cfg: &Config,
    stage: S,
    limits_source: &str,
) -> Result<NanopositionerParts<S>, Error> {
    let (c, rate) = (&cfg.iic, cfg.rate());
    let IicLoop { trial_samples: n, axes } = cfg.iic_loop()?;
    ensure(stage.channels() >= axes.len(), || {
        format!("the profile controls {} axes; the stage reads {} capacitive sensors", axes.len(), stage.channels())
    })?;
    let capacity = c.max_trial_samples.max(n);
    let shared = RtShared::new(cfg.telemetry_samples(), cfg.blackbox.ring_cycles(rate));
    let (mut players, mut learners, mut stats) = (Vec::new(), Vec::new(), Vec::new());
    for AxisLoop { axis, iic, raster, cfb, .. } in axes {
        // The identification drives ±prbs_amplitude_v open loop: the device must take it.
        let (a, section) =
            (iic.prbs_amplitude_v, if axis == Axis::X { "iic".to_string() } else { format!("iic.{axis}") });
        let what = format!("the identification's PRBS ±{section}.prbs_amplitude_v");
        check_device_limits(&stage, limits_source, cfg.daemon.safe_v, Some((&what, -a, a)))?;
        let sos = cfb.to_sos().map_err(|e| Error::design(format!("iic feedback of {axis}"), e))?;
        let trial = IicTrial::with_capacity(sos, n, capacity).map_err(|e| Error::Invalid(format!("iic: {e}")))?;
        let (link, axis_stats) = (IicLink::new(), Arc::new(IicStats::default()));
        let params = LearnerParams { axis, iic, raster, rate, cfb, capacity };
        let learner = Learner::new(params, Arc::clone(&link), Arc::clone(&shared), Arc::clone(&axis_stats))
            .map_err(|e| Error::Invalid(format!("iic ({axis}): {}", e.reason)))?;
        players.push((trial, link));
        learners.push(learner);
        stats.push(axis_stats);
    }
    let ramp_nm = c.setpoint_speed_nm_s / rate.hz();
    let station = IicStation::new(stage, players, cfg.daemon.safe_v, cfg.following_error_limit_nm(), ramp_nm)
        .ok_or_else(|| Error::Invalid("iic: one to three axes".into()))?;
    let learners = Box::new(Learners::new(learners));
    Ok(NanopositionerParts { station: Box::new(station), shared, learners, stats })
}
