//! `piezod check-config`: the profile checked as `run` checks it, the
//! stage built against the backend it names (an EtherCAT profile against
//! the emulated rig: the same terminal map and ranges, without opening the
//! NIC), and what would run printed — design, rates, limits, recorder,
//! memory and warnings.

use crate::assemble::{self, OpensNanopositioner, OpensWalking};
use crate::backends::{self, Nic, StageJob};
use crate::config::{Common, Config, HalBackend, NanopositionerProfile, WalkingProfile};
use crate::console;
use crate::design_report::DesignSummary;
use crate::error::Error;

/// Checks `cfg` completely and prints what would run.
pub fn check_config(cfg: &Config) -> Result<(), Error> {
    backends::with_backend(&cfg.check()?, Nic::Emulate, Report)
}

/// What `check-config` prints of a prepared stage.
struct Report;

impl StageJob for Report {
    type Output = ();

    fn walking<B: OpensWalking>(self, p: &WalkingProfile, backend: &B) -> Result<(), Error> {
        let prepared = assemble::prepare_walking(p, backend, false)?;
        let w = &prepared.parts;
        console::text(&DesignSummary::new(&p.design, &w.design).to_string());
        let range = w.plan.delay_range.map_or("—".into(), |r| format!("[{}, {}]", r.min_samples, r.max_samples));
        let rep = &p.design.repetitive;
        let what = format!(
            "{} at {} µm/s, nominal N = {}, delay range {range}, L {}, N {}",
            prepared.controller,
            p.reference.velocity_um_s,
            w.plan.nominal_delay_samples,
            rep.learning_filter_position.name(),
            rep.delay_estimate()
        );
        let backend = match p.hal {
            HalBackend::Ethercat => {
                format!(
                    "ethercat ({:?}; checked against the emulated rig, the NIC is not opened)",
                    p.ethercat.interface
                )
            }
            _ => prepared.backend.to_string(),
        };
        loop_and_limits(&p.common, &what, &backend);
        Ok(())
    }

    fn nanopositioner<B: OpensNanopositioner>(self, p: &NanopositionerProfile, backend: &B) -> Result<(), Error> {
        let prepared = assemble::prepare_nanopositioner(p, backend, false)?;
        let (trial, x) = (&p.iic.trial, &p.iic.axes[0].own);
        let mut what = format!(
            "{}: identification ({} trials of PRBS), then learning on a {} nm, {} Hz triangle, {} periods per trial",
            prepared.controller,
            trial.identification_trials,
            x.amplitude_nm,
            trial.reference_frequency_hz,
            trial.periods_per_trial
        );
        for a in &p.iic.axes[1..] {
            let (name, own) = (a.axis.name(), &a.own);
            what += &match own.raster {
                Some(r) => {
                    format!("; {name} a raster of {} lines of {} nm around {} nm", r.lines, r.pitch_nm, own.offset_nm)
                }
                None => format!("; {name} holding {} nm", own.offset_nm),
            };
        }
        if p.iic.axes.len() > 1 {
            what += " (the axes identify in turn, the others held still)";
        }
        loop_and_limits(&p.common, &what, prepared.backend);
        Ok(())
    }
}

/// The loop, its limits, the recorder, memory and warnings: the same for either stage.
fn loop_and_limits(c: &Common, what: &str, backend: &str) {
    let d = &c.daemon();
    console::line(&format!(
        "would run: {what}, {} Hz on {backend}, SCHED_FIFO {} on CPU {}, overruns: {:?}",
        c.rate.hz(),
        d.rt_priority,
        d.rt_cpu.map_or("any".into(), |c| c.to_string()),
        d.overrun_policy,
    ));
    console::line(&format!(
        "limits: following error {} nm, safe output {} V, stop ramp {} s",
        c.following_error_nm, d.safe_v, d.stop_ramp_s
    ));
    let b = &c.blackbox();
    console::line(&if b.seconds > 0.0 {
        format!(
            "flight recorder: every cycle of the last {} s ({} cycles), dumped to {} on a fault{}",
            b.seconds,
            b.cycles(c.rate),
            b.directory().display(),
            if b.dump_on_stop { " and at a clean stop" } else { "" }
        )
    } else {
        "flight recorder: off (blackbox.seconds = 0)".to_string()
    });
    console::line(&format!("memory: {}", c.memory));
    for w in &c.warnings {
        console::line(&format!("WARNING: {w}"));
    }
}
