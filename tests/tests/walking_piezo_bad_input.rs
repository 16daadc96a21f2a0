//! Bad input to the walking-piezo pipeline: a clear error or a supervisor
//! event, never a panic, and nothing lost.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use control_core::design::{ActuatorParams, ControllerKind, DvrcDesign, DvrcDesignParams, build_walking_controller};
use control_core::rt::{Repetition, StepError, WalkingPiezoController};
use piezoctl::sim::walking::{SimulationSpec, simulate};
use piezod::config::Config;

fn dvrc_controller(params: &DvrcDesignParams) -> Result<WalkingPiezoController, String> {
    let design = DvrcDesign::new(params).map_err(|e| e.to_string())?;
    build_walking_controller(params, &design, &ActuatorParams::default(), ControllerKind::Dvrc, 10_000.0)
        .map(|(c, _)| c)
        .map_err(|e| e.to_string())
}

#[test]
fn a_delay_range_that_fails_criterion_8_is_refused_with_the_figures() {
    let mut cfg = Config::default();
    // M − m = 8900: bound −39.5 dB, below the −37.6 dB peak of the design.
    cfg.repetitive.delay_min_samples = Some(100);
    cfg.repetitive.delay_max_samples = Some(9000);
    let spec = SimulationSpec {
        kind: ControllerKind::Dvrc,
        velocity_um_s: 10.0,
        duration_s: 1.0,
        settle_s: 0.0,
        noise_floor: false,
    };
    let err = simulate(&cfg.check().unwrap().walking().unwrap(), &spec).unwrap_err();
    assert_eq!(err.exit_code(), 2, "a failed stability gate: {err}");
    let err = err.to_string();
    assert!(err.contains("stability criterion violated") && err.contains("[100, 9000]"), "{err}");
    // The same range with only one bound given is refused too.
    cfg.repetitive.delay_max_samples = None;
    assert!(
        simulate(&cfg.check().unwrap().walking().unwrap(), &spec).unwrap_err().to_string().contains("both or neither")
    );
}

#[test]
fn a_delay_range_below_the_filter_delays_is_refused() {
    let mut p = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
    p.repetitive.delay_min_samples = Some(40);
    p.repetitive.delay_max_samples = Some(80);
    let err = dvrc_controller(&p).unwrap_err();
    assert!(err.contains("l_d + q_d + 1"), "{err}");
}

#[test]
fn a_non_positive_repetitive_period_is_refused() {
    for period in [0.0, -1.0, f64::NAN] {
        let mut p = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
        p.repetitive.period_rad = period;
        let err = dvrc_controller(&p).unwrap_err();
        assert!(err.contains("period_rad"), "{err}");
    }
}

#[test]
fn a_nan_measurement_is_rejected_and_changes_nothing() {
    let p = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
    let mut hit = dvrc_controller(&p).unwrap();
    let mut clean = hit.clone();
    for k in 0..20_000 {
        let r = 2.5 * k as f64;
        let y = r + (k as f64 * 0.01).sin();
        if k % 1000 == 500 {
            assert!(matches!(hit.step(r, f64::NAN), Err(StepError::NonFiniteInput { y_nm, .. }) if y_nm.is_nan()));
        }
        assert_eq!(hit.step(r, y), clean.step(r, y), "sample {k}");
    }
}

#[test]
fn a_reversing_leg_angle_is_counted_not_a_panic() {
    let p = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
    let mut c = dvrc_controller(&p).unwrap();
    // Drive forward for a while, then push the legs backwards hard.
    for k in 0..40_000 {
        let y = if k < 20_000 { 0.0 } else { 5_000.0 };
        let out = c.step(0.0, y).unwrap();
        assert!(out.volts.iter().all(|v| v.is_finite() && (0.0..=48.0).contains(v)));
    }
    let Repetition::Varying { estimator, .. } = c.repetition() else { panic!("DVRC expected") };
    assert!(estimator.anomalies().not_increasing > 0);
}
