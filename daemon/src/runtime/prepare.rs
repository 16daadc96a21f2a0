//! Start-up: the config validated completely and the loop built — the
//! work of `piezod check-config`, and the first half of `run`. Errors name
//! the field.

use std::sync::Arc;

use control_core::design::{ControllerKind, ControllerPlan, DvrcDesign, build_walking_controller};
use control_core::iic::IicTrial;
use sim_hal::{NanopositionerSim, WalkingPiezoSim};

use super::iic_station::{IicLink, IicStation};
use super::rt_loop::RtParams;
use super::station::{SensorLimits, Station};
use crate::config::{Config, IicLoop, StageKind};
use crate::iic_learner::{IicStats, Learner, LearnerParams};

/// The stage-specific half of what `prepare` built.
#[derive(Debug)]
pub enum PreparedStage {
    Walking { plan: ControllerPlan, design: Box<DvrcDesign>, station: Box<Station<WalkingPiezoSim>> },
    Nanopositioner { station: Box<IicStation<NanopositionerSim>>, learner: Box<Learner>, stats: Arc<IicStats> },
}

/// Everything checked and built before the loop may start.
#[derive(Debug)]
pub struct Prepared {
    pub stage: PreparedStage,
    pub rt: RtParams,
    /// What runs: "none", "rc", "horc", "dvrc" or "robust-iic".
    pub controller: &'static str,
}

pub fn prepare(cfg: &Config, require_rt: bool) -> Result<Prepared, String> {
    let d = &cfg.daemon;
    if !(1..=99).contains(&d.rt_priority) {
        return Err(format!("daemon.rt_priority = {} must lie in 1..=99", d.rt_priority));
    }
    if d.rt_stack_kib < 256 {
        return Err(format!("daemon.rt_stack_kib = {} must be at least 256", d.rt_stack_kib));
    }
    let (lo, hi, limits) = match cfg.stage {
        StageKind::WalkingPiezo => (cfg.actuator.min_v, cfg.actuator.max_v, "the actuator limits"),
        StageKind::Nanopositioner => (cfg.nanopositioner.dac_min_v, cfg.nanopositioner.dac_max_v, "the DAC range"),
    };
    if !(lo..=hi).contains(&d.safe_v) {
        return Err(format!("daemon.safe_v = {} V lies outside {limits} [{lo}, {hi}] V", d.safe_v));
    }
    for (name, v) in [("daemon.stop_ramp_s", d.stop_ramp_s), ("daemon.summary_interval_s", d.summary_interval_s)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{name} = {v} must be finite and ≥ 0"));
        }
    }
    let fs = cfg.rt_loop.sample_rate_hz;
    if !(fs.is_finite() && fs > 0.0) {
        return Err(format!("loop.sample_rate_hz = {fs} must be > 0"));
    }
    let (stage, controller) = match cfg.stage {
        StageKind::WalkingPiezo => walking(cfg)?,
        StageKind::Nanopositioner => (nanopositioner(cfg)?, "robust-iic"),
    };
    let rt = RtParams {
        period_ns: (1e9 / fs).round() as i64,
        priority: d.rt_priority,
        cpu: d.rt_cpu,
        // A quarter of the stack: more than the loop uses (≈ 50 KiB), with
        // room for unoptimised builds, whose frames of the prefault are larger.
        prefault_stack_bytes: d.rt_stack_kib * 1024 / 4,
        overrun_policy: d.overrun_policy,
        max_consecutive_overruns: d.max_consecutive_overruns,
        // Only the simulator exists as a backend so far: see RtParams.
        fault_on_overruns: require_rt,
        summary_cycles: ((d.summary_interval_s * fs).round() as u64).max(1),
        stop_ramp_cycles: (d.stop_ramp_s * fs).round() as u64,
        require_rt,
    };
    Ok(Prepared { stage, rt, controller })
}

fn walking(cfg: &Config) -> Result<(PreparedStage, &'static str), String> {
    if !cfg.reference.velocity_um_s.is_finite() {
        return Err(format!("reference.velocity_um_s = {} must be finite", cfg.reference.velocity_um_s));
    }
    let kind = cfg.repetitive.controller;
    let (station, plan, design) = walking_station(cfg, kind, cfg.reference.velocity_um_s)?;
    Ok((PreparedStage::Walking { plan, design: Box::new(design), station: Box::new(station) }, kind.name()))
}

/// The walking piezo's loop running `kind` at `velocity_um_s` against the
/// simulated stage: design, stability gates, sensor limits — what piezod
/// runs and `piezoctl simulate` simulates.
pub fn walking_station(
    cfg: &Config,
    kind: ControllerKind,
    velocity_um_s: f64,
) -> Result<(Station<WalkingPiezoSim>, ControllerPlan, DvrcDesign), String> {
    let d = &cfg.daemon;
    if !(d.encoder_jump_limit_nm.is_finite() && d.encoder_jump_limit_nm > 0.0) {
        return Err(format!("daemon.encoder_jump_limit_nm = {} must be > 0", d.encoder_jump_limit_nm));
    }
    let params = cfg.dvrc_design_params();
    let design = DvrcDesign::new(&params).map_err(|e| format!("design failed: {e}"))?;
    let velocity_nm_s = velocity_um_s * 1e3;
    let (controller, plan) = build_walking_controller(&params, &design, &cfg.actuator, kind, velocity_nm_s)
        .map_err(|e| format!("controller {}: {e}", kind.name()))?;
    let fs = params.sample_rate_hz;
    let stage = WalkingPiezoSim::new(&cfg.sim, fs).map_err(|e| format!("simulator: {e}"))?;
    let limits = SensorLimits { encoder_jump_nm: d.encoder_jump_limit_nm, stuck_cycles: d.encoder_stuck_cycles };
    Ok((Station::new(stage, controller, velocity_nm_s, fs, limits, d.safe_v), plan, design))
}

fn nanopositioner(cfg: &Config) -> Result<PreparedStage, String> {
    let (c, fs) = (&cfg.iic, cfg.rt_loop.sample_rate_hz);
    let IicLoop { trial_samples: n, cfb, .. } = cfg.iic_loop()?;
    let capacity = c.max_trial_samples.max(n);
    let sos = cfb.to_sos().map_err(|e| format!("iic.feedback: {e}"))?;
    let trial = IicTrial::with_capacity(sos, n, capacity).map_err(|e| format!("iic: {e}"))?;
    let stage = NanopositionerSim::new(&cfg.nanopositioner, fs).map_err(|e| format!("simulator: {e}"))?;
    let link = IicLink::new();
    let stats = Arc::new(IicStats::default());
    let params = LearnerParams { iic: c.clone(), sample_rate_hz: fs, cfb, capacity };
    let learner = Learner::new(params, Arc::clone(&link), Arc::clone(&stats)).map_err(|e| format!("iic: {e}"))?;
    let station = IicStation::new(stage, trial, link, cfg.daemon.safe_v);
    Ok(PreparedStage::Nanopositioner { station: Box::new(station), learner: Box::new(learner), stats })
}
