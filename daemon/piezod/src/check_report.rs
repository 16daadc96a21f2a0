//! `piezod check-config`: the profile checked as `run` checks it, the
//! stage built against the backend it names (an EtherCAT profile against
//! the emulated rig: the same terminal map and ranges, without opening the
//! NIC), and what would run printed — design, rates, limits, recorder,
//! memory and warnings.

use crate::assemble::{self, NanopositionerParts, Prepared, Simulator, WalkingParts};
use crate::config::{Config, HalBackend, StageKind};
use crate::console;
use crate::design_report::DesignSummary;
use crate::error::Error;
use crate::ethercat::{Emulator, Ethercat};

/// Checks `cfg` completely and prints what would run.
pub fn check_config(cfg: &Config) -> Result<(), Error> {
    let checked = cfg.check()?;
    match (cfg.stage, cfg.daemon.hal) {
        (StageKind::WalkingPiezo, HalBackend::Sim) => {
            walking(cfg, assemble::prepare_walking(cfg, checked, &Simulator, false)?)
        }
        // The profile is checked against the emulated rig: the same terminal
        // map and ranges, without opening the NIC.
        (StageKind::WalkingPiezo, HalBackend::Ethercat | HalBackend::EthercatEmulated) => {
            walking(cfg, assemble::prepare_walking(cfg, checked, &Ethercat::<Emulator>::new(), false)?)
        }
        (StageKind::Nanopositioner, _) => {
            nanopositioner(cfg, assemble::prepare_nanopositioner(cfg, checked, &Simulator, false)?)
        }
    }
}

/// What `check-config` prints of a prepared walking piezo.
fn walking<S>(cfg: &Config, p: Prepared<WalkingParts<S>>) -> Result<(), Error> {
    let w = &p.parts;
    console::text(&DesignSummary::new(&cfg.dvrc_design_params(), &w.design).to_string());
    let range = w.plan.delay_range.map_or("—".into(), |r| format!("[{}, {}]", r.min_samples, r.max_samples));
    let rep = &cfg.repetitive;
    let what = format!(
        "{} at {} µm/s, nominal N = {}, delay range {range}, L {}, N {}",
        p.controller,
        cfg.reference.velocity_um_s,
        w.plan.nominal_delay_samples,
        rep.learning_filter_position.name(),
        rep.delay_estimate()
    );
    loop_and_limits(cfg, &p, &what)
}

/// What `check-config` prints of a prepared nanopositioner.
fn nanopositioner<S>(cfg: &Config, p: Prepared<NanopositionerParts<S>>) -> Result<(), Error> {
    let c = &cfg.iic;
    let mut what = format!(
        "{}: identification ({} trials of PRBS), then learning on a {} nm, {} Hz triangle, {} periods per trial",
        p.controller, c.identification_trials, c.amplitude_nm, c.reference_frequency_hz, c.periods_per_trial
    );
    for (name, a) in [("y", &c.y), ("z", &c.z)] {
        let Some(a) = a else { continue };
        what += &match a.raster {
            Some(r) => {
                format!("; {name} a raster of {} lines of {} nm around {} nm", r.lines, r.pitch_nm, a.offset_nm)
            }
            None => format!("; {name} holding {} nm", a.offset_nm),
        };
    }
    if c.y.is_some() {
        what += " (the axes identify in turn, the others held still)";
    }
    loop_and_limits(cfg, &p, &what)
}

/// The loop, its limits, the recorder, memory and warnings: the same for either stage.
fn loop_and_limits<P>(cfg: &Config, p: &Prepared<P>, what: &str) -> Result<(), Error> {
    let backend = match cfg.daemon.hal {
        HalBackend::Ethercat => {
            format!("ethercat ({:?}; checked against the emulated rig, the NIC is not opened)", cfg.ethercat.interface)
        }
        _ => p.backend.to_string(),
    };
    console::line(&format!(
        "would run: {what}, {} Hz on {backend}, SCHED_FIFO {} on CPU {}, overruns: {:?}",
        cfg.rate().hz(),
        cfg.daemon.rt_priority,
        cfg.daemon.rt_cpu.map_or("any".into(), |c| c.to_string()),
        cfg.daemon.overrun_policy,
    ));
    console::line(&format!(
        "limits: following error {} nm, safe output {} V, stop ramp {} s",
        cfg.following_error_limit_nm(),
        cfg.daemon.safe_v,
        cfg.daemon.stop_ramp_s
    ));
    let b = &cfg.blackbox;
    console::line(&if b.seconds > 0.0 {
        format!(
            "flight recorder: every cycle of the last {} s ({} cycles), dumped to {} on a fault{}",
            b.seconds,
            b.cycles(cfg.rate()),
            b.directory().display(),
            if b.dump_on_stop { " and at a clean stop" } else { "" }
        )
    } else {
        "flight recorder: off (blackbox.seconds = 0)".to_string()
    });
    console::line(&format!("memory: {}", p.checked.memory));
    for w in &p.checked.warnings {
        console::line(&format!("WARNING: {w}"));
    }
    Ok(())
}
