//! The DVRC paper's result, reproduced in simulation (sim-hal/MODELLING.md modelling).
//!
//! Paper (10 µm/s): no RC 109 nm, RC 18.3 nm, high-order RC 13.7 nm,
//! DVRC 2.77 nm (−97 %), N ∈ [2006, 2029]. The printed model gives N ≈ 3150
//! at 10 µm/s; the paper's N ≈ 2020 regime is 15.6 µm/s (sim-hal/MODELLING.md), so both
//! are run. Each assertion states the paper's figure it stands for.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use control_core::design::ControllerKind;
use control_core::rt::{DelayResolution, LearningPosition};
use piezoctl::sim::walking::{SimulationReport, SimulationSpec, simulate};
use piezod::config::Config;

fn run(cfg: &Config, kind: ControllerKind, velocity_um_s: f64) -> SimulationReport {
    run_spec(cfg, kind, velocity_um_s, false)
}

fn run_spec(cfg: &Config, kind: ControllerKind, velocity_um_s: f64, noise_floor: bool) -> SimulationReport {
    let spec = SimulationSpec { kind, velocity_um_s, duration_s: 120.0, settle_s: 60.0, noise_floor };
    let (report, _) = simulate(&cfg.check().unwrap().walking().unwrap(), &spec).unwrap();
    println!(
        "{:>4} at {velocity_um_s} µm/s: rms {:.2} nm, N observed {:?}–{:?}, designed {:?}–{:?}, stable {}, events {:?}",
        report.controller,
        report.rms_error_nm,
        report.delay_min,
        report.delay_max,
        report.designed_delay_min,
        report.designed_delay_max,
        report.stable,
        report.events
    );
    report
}

/// Checks one velocity; returns (feedback-only, RC, DVRC) rms for the caller.
fn check_dvrc_against_baselines(velocity_um_s: f64) -> (f64, f64, f64) {
    let cfg = Config::default();
    let fb = run(&cfg, ControllerKind::None, velocity_um_s);
    let rc = run(&cfg, ControllerKind::Rc, velocity_um_s);
    let dvrc = run(&cfg, ControllerKind::Dvrc, velocity_um_s);
    assert!(fb.stable && rc.stable && dvrc.stable);

    // Paper: DVRC reduces the error by 97 % against feedback only.
    let reduction = 1.0 - dvrc.rms_error_nm / fb.rms_error_nm;
    assert!(reduction >= 0.97, "DVRC reduction {:.1} % < 97 %", 100.0 * reduction);
    // Paper: DVRC 85 % better than RC (×6.6); we require at least ×8.
    let vs_rc = rc.rms_error_nm / dvrc.rms_error_nm;
    assert!(vs_rc >= 8.0, "DVRC only {vs_rc:.1}× better than fixed-N RC");

    // Paper Fig. 5: N varies by about ±0.6 % and stays in the designed range.
    let (lo, hi) = (dvrc.delay_min.unwrap(), dvrc.delay_max.unwrap());
    assert!(lo >= dvrc.designed_delay_min.unwrap() && hi <= dvrc.designed_delay_max.unwrap());
    let width = (hi - lo) as f64 / dvrc.nominal_delay as f64;
    assert!(width >= 0.008, "N range {lo}–{hi} is only {:.2} % of N", 100.0 * width);
    (fb.rms_error_nm, rc.rms_error_nm, dvrc.rms_error_nm)
}

#[test]
fn at_10_um_s_feedback_only_error_is_the_papers_109_nm_and_dvrc_removes_97_percent() {
    let (fb, rc, dvrc) = check_dvrc_against_baselines(10.0);
    // Paper: 109 nm without RC; the disturbance default is scaled to it.
    assert!((fb - 109.0).abs() / 109.0 < 0.10, "feedback-only rms {fb:.1} nm");
    println!("10 µm/s: none {fb:.1} nm, RC {rc:.2} nm, DVRC {dvrc:.2} nm");
}

#[test]
fn at_15_6_um_s_the_papers_n_2020_regime_dvrc_removes_97_percent() {
    let (fb, rc, dvrc) = check_dvrc_against_baselines(15.6);
    println!("15.6 µm/s: none {fb:.1} nm, RC {rc:.2} nm, DVRC {dvrc:.2} nm");
    let cfg = Config::default();
    let d = run(&cfg, ControllerKind::Dvrc, 15.6);
    assert!((d.nominal_delay as f64 - 2020.0).abs() < 0.01 * 2020.0, "N {}", d.nominal_delay);
}

#[test]
fn high_order_rc_loses_stability_at_the_default_disturbance_and_beats_rc_on_a_small_one() {
    // Honest report: with the default d_r (five harmonics of 64 nm) the
    // stage's local gain dx/dα = K0 + d_r'(α) swings between ≈0.4 and ≈1.8
    // times the model's K0. Standard RC tolerates that model error; W = 2 − z^{−N}
    // has |W| up to 3, which turns it into a loop gain above one: the
    // supervisor catches the growth and fades HORC out.
    let cfg = Config::default();
    let horc = run(&cfg, ControllerKind::Horc, 10.0);
    assert!(!horc.stable, "HORC was expected to need the supervisor here");
    assert!(horc.events.iter().any(|e| e.message.contains("supervisor")));
    assert!(horc.rms_error_nm.is_finite() && horc.rms_error_nm < 150.0, "fade-out returns to feedback only");

    // With a 10 nm disturbance the model error is small and HORC does what
    // the paper shows: better than standard RC (paper: 13.7 vs 18.3 nm).
    let mut small = Config::default();
    small.sim.disturbance_amplitude_nm = 10.0;
    let rc = run(&small, ControllerKind::Rc, 10.0);
    let horc = run(&small, ControllerKind::Horc, 10.0);
    assert!(horc.stable && rc.stable);
    assert!(horc.rms_error_nm < rc.rms_error_nm, "HORC {} vs RC {}", horc.rms_error_nm, rc.rms_error_nm);
}

#[test]
fn strong_high_harmonics_end_in_a_supervised_fade_out_not_a_divergence() {
    // sim-hal/MODELLING.md closed-loop caveat: criterion (8) holds, yet harmonics up to 20
    // make the learning diverge. The supervisor must fade RC out and say so.
    let mut cfg = Config::default();
    cfg.sim.disturbance_harmonics = (2..=20).collect();
    cfg.sim.disturbance_amplitude_nm = 30.0;
    let fb = run(&cfg, ControllerKind::None, 10.0);
    let spec = SimulationSpec {
        kind: ControllerKind::Dvrc,
        velocity_um_s: 10.0,
        duration_s: 60.0,
        settle_s: 30.0,
        noise_floor: false,
    };
    let (dvrc, trace) = simulate(&cfg.check().unwrap().walking().unwrap(), &spec).unwrap();
    assert!(!dvrc.stable);
    assert!(dvrc.events.iter().any(|e| e.message.contains("faded out")), "{:?}", dvrc.events);
    assert!(trace.e_nm.iter().chain(&trace.u_hz).chain(&trace.w_nm).all(|v| v.is_finite()));
    // After the fade-out the loop is back to feedback only, not worse.
    assert!(dvrc.rms_error_nm < 1.1 * fb.rms_error_nm, "{} vs {}", dvrc.rms_error_nm, fb.rms_error_nm);
}

/// One cell of the realisation × N-estimator table.
struct Cell {
    position: LearningPosition,
    resolution: DelayResolution,
    smoothing_hz: f64,
}

impl Cell {
    fn config(&self) -> Config {
        let mut cfg = Config::default();
        cfg.repetitive.learning_filter_position = self.position;
        cfg.repetitive.delay_resolution = self.resolution;
        cfg.repetitive.delay_smoothing_hz = self.smoothing_hz;
        cfg
    }

    fn name(&self) -> String {
        let n = if self.smoothing_hz == 0.0 { "raw".into() } else { format!("tracked {} Hz", self.smoothing_hz) };
        format!("L {:<13} N {:<14} {n:<14}", self.position.name(), self.resolution.name())
    }
}

#[test]
fn dvrc_as_printed_with_the_raw_n_of_eqs_6_7_reaches_the_targets() {
    // Fig. 1 as printed (L before the memory) with eq. (7)'s whole-sample
    // N, untracked: ≤ 1.6 nm at 10 µm/s, ≤ 2.0 nm at 15.6 µm/s, and ≥ 8×
    // better than fixed-N RC at 10 µm/s (measured 1.53, 1.48 nm and 8.7×).
    let printed = Cell {
        position: LearningPosition::BeforeMemory,
        resolution: DelayResolution::NearestSample,
        smoothing_hz: 0.0,
    }
    .config();
    let at_10 = run(&printed, ControllerKind::Dvrc, 10.0);
    let at_15 = run(&printed, ControllerKind::Dvrc, 15.6);
    assert!(at_10.stable && at_15.stable);
    assert!(at_10.rms_error_nm <= 1.6, "printed DVRC at 10 µm/s: {:.3} nm", at_10.rms_error_nm);
    assert!(at_15.rms_error_nm <= 2.0, "printed DVRC at 15.6 µm/s: {:.3} nm", at_15.rms_error_nm);
    let rc = run(&printed, ControllerKind::Rc, 10.0);
    assert!(
        rc.rms_error_nm / at_10.rms_error_nm >= 8.0,
        "RC {:.2} nm vs DVRC {:.2} nm",
        rc.rms_error_nm,
        at_10.rms_error_nm
    );
    // Its raw N spans the stage's own period variation (3128–3167 at 10 µm/s), no jitter beyond it.
    let (lo, hi) = (at_10.delay_min.unwrap(), at_10.delay_max.unwrap());
    assert!(lo >= 3124 && hi <= 3172, "raw N {lo}–{hi}");
}

#[test]
fn the_default_dvrc_is_within_1_2_times_its_noise_floor_and_the_best_of_the_table() {
    // Every realisation × N estimator at both velocities, each against its
    // own noise floor (the same run with the disturbance off). Printed for
    // the table in docs/results.md.
    let mut cells = Vec::new();
    for position in [LearningPosition::BeforeMemory, LearningPosition::AfterMemory] {
        for resolution in [DelayResolution::NearestSample, DelayResolution::Interpolated] {
            for smoothing_hz in [0.0, 2.0] {
                cells.push(Cell { position, resolution, smoothing_hz });
            }
        }
    }
    let mut worst_ratio = Vec::new();
    for cell in &cells {
        let cfg = cell.config();
        let mut worst = 0.0_f64;
        let mut line = cell.name();
        for v in [10.0, 15.6] {
            let r = run_spec(&cfg, ControllerKind::Dvrc, v, true);
            let ratio = if r.stable { r.noise_floor_ratio.unwrap() } else { f64::INFINITY };
            worst = worst.max(ratio);
            line += &format!(
                " | {v} µm/s: {:.3} nm, floor {:.3} nm, ×{ratio:.3}, N {}–{}{}",
                r.rms_error_nm,
                r.noise_floor_nm.unwrap(),
                r.delay_min.unwrap(),
                r.delay_max.unwrap(),
                if r.stable { "" } else { " (supervisor faded RC out)" }
            );
        }
        println!("{line}");
        worst_ratio.push(worst);
    }
    let defaults = Config::default().repetitive;
    let default_cell = cells
        .iter()
        .position(|c| {
            c.position == defaults.learning_filter_position
                && c.resolution == defaults.delay_resolution
                && c.smoothing_hz == defaults.delay_smoothing_hz
        })
        .expect("the default is one of the table's cells");
    // Target: ≤ 1.2× the floor at 10 and 15.6 µm/s (measured 1.147 and 1.127).
    assert!(worst_ratio[default_cell] <= 1.2, "default DVRC at {:.3}× its noise floor", worst_ratio[default_cell]);
    let best = worst_ratio.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(worst_ratio[default_cell], best, "the default must be the table's best: {worst_ratio:?}");
}
