//! The DVRC design of the walking-piezo paper, reproduced from the printed model.

use control_core::C64;
use control_core::design::{DelayRange, DesignError, DvrcDesign, DvrcDesignParams, WalkingPiezoPlant};

fn paper_params() -> DvrcDesignParams {
    DvrcDesignParams { criterion_grid_points: 20_001, ..DvrcDesignParams::default() }
}

#[test]
fn plant_gain_is_1252_nm_per_radian() {
    // sim-hal/MODELLING.md: the mechanics' DC gain is ≈1252 nm of travel per rad of α.
    let p = WalkingPiezoPlant::default();
    assert!((p.travel_per_rad_nm() - 1252.0).abs() < 1.0, "{}", p.travel_per_rad_nm());
    // The discrete model, times (1 − z⁻¹)/(2π·Ts) to remove the integrator, has the same DC gain.
    let g = p.discrete(4000.0).unwrap();
    let f = 0.01;
    let ts = 1.0 / 4000.0;
    let integrator =
        2.0 * std::f64::consts::PI * ts / (1.0 - C64::from_polar(1.0, -2.0 * std::f64::consts::PI * f * ts));
    let mech = g.eval_hz(f) / integrator;
    assert!((mech.norm() - p.travel_per_rad_nm()).abs() / p.travel_per_rad_nm() < 1e-3, "{mech}");
    assert_eq!(g.delay_samples(), 4, "ZOH adds one sample, the I/O delay three");
}

#[test]
fn plant_discretisation_matches_continuous_response() {
    let p = WalkingPiezoPlant::default();
    let (gc, gd) = (p.continuous().unwrap(), p.discrete(4000.0).unwrap());
    for f in [1.0, 10.0, 100.0, 400.0, 527.0, 624.0, 800.0] {
        let ratio = gd.eval_hz(f).norm() / gc.eval_hz(f).norm();
        // ZOH's sinc droop is below 0.5 dB up to 800 Hz at 4 kHz.
        assert!((ratio.log10() * 20.0).abs() < 0.6, "{f} Hz: {ratio}");
    }
}

#[test]
fn paper_design_meets_criterion_with_q_and_fails_without() {
    let d = DvrcDesign::new(&paper_params()).unwrap();
    assert!((d.with_q.bound_db - (-22.6)).abs() < 0.05, "bound {}", d.with_q.bound_db);
    assert!(d.with_q.holds, "with Q: peak {} dB at {} Hz", d.with_q.peak_db, d.with_q.peak_hz);
    assert!(d.with_q.margin_db > 0.0);
    assert!(!d.without_q.holds);
    let f = d.without_q.first_violation_hz.unwrap();
    assert!(f > 100.0 && f < 2000.0, "without Q the criterion must fail at high frequency, failed at {f} Hz");
    assert_eq!(d.q_delay_samples, 50);
    println!(
        "ld {} | T bw {:?} Hz, peak {:.2} dB at {:.1} Hz | without Q fails above {f:.1} Hz | with Q peak {:.2} dB, margin {:.2} dB",
        d.learning.preview_samples,
        d.t_bandwidth_hz,
        d.t_peak.db(),
        d.t_peak.f_hz,
        d.with_q.peak_db,
        d.with_q.margin_db
    );
}

#[test]
fn t_l_preview_is_real_and_one_at_dc() {
    let d = DvrcDesign::new(&paper_params()).unwrap();
    let (t, l, ld) = (&d.closed_loop.t, &d.learning.filter, d.learning.preview_samples);
    assert!((t.dc_gain() - 1.0).abs() < 1e-9, "integral action makes T(1) = 1");
    let ts = t.ts_s();
    for f in [0.0, 5.0, 50.0, 220.0, 527.0, 624.0, 1000.0, 1999.0] {
        let v = t.eval_hz(f) * l.eval_hz(f) * C64::from_polar(1.0, 2.0 * std::f64::consts::PI * f * ts * ld as f64);
        assert!(v.im.abs() < 1e-6, "{f} Hz: {v}");
        if f == 0.0 {
            assert!((v.re - 1.0).abs() < 1e-9, "DC: {v}");
        }
    }
}

#[test]
fn closed_loop_bandwidth_is_near_paper() {
    // The paper states f_BW = 5 Hz for its loop shaping.
    let d = DvrcDesign::new(&paper_params()).unwrap();
    let bw = d.t_bandwidth_hz.unwrap();
    assert!(bw > 3.0 && bw < 15.0, "{bw}");
}

#[test]
fn bad_design_inputs_give_clear_errors() {
    let mut p = paper_params();
    p.q_filter.taps = 100;
    assert!(matches!(DvrcDesign::new(&p), Err(DesignError::InvalidParameter { name: "taps", .. })));
    let mut p = paper_params();
    p.q_filter.cutoff_hz = 2000.0;
    assert!(DvrcDesign::new(&p).is_err());
    let mut p = paper_params();
    p.plant.b_p1 = f64::NAN;
    assert!(DvrcDesign::new(&p).is_err());
    let mut p = paper_params();
    p.feedback.k = 1.0; // far too much gain for this plant: unstable loop
    assert!(matches!(DvrcDesign::new(&p), Err(DesignError::Unstable { .. })));
    let mut p = paper_params();
    p.sample_rate_hz = -1.0;
    assert!(DvrcDesign::new(&p).is_err());
    assert!(DelayRange::new(2200, 2020).is_err());
}

#[test]
fn a_coarse_grid_from_the_profile_cannot_hide_a_violation() {
    // Once, with 2 grid points, a 1500 Hz Q "held by 46.9 dB".
    let wide_q = |points| {
        let mut p = DvrcDesignParams { criterion_grid_points: points, ..DvrcDesignParams::default() };
        p.q_filter.cutoff_hz = 1500.0;
        DvrcDesign::new(&p).unwrap()
    };
    let (coarse, fine) = (wide_q(2), wide_q(20_001));
    assert!(!fine.with_q.holds, "the reference: a 1500 Hz Q violates (8) on the paper's grid");
    assert!(!coarse.with_q.holds, "2 points asked for, yet the design must still see the violation");
    assert!(
        (coarse.with_q.margin_db - fine.with_q.margin_db).abs() < 0.5,
        "{} vs {}",
        coarse.with_q.margin_db,
        fine.with_q.margin_db
    );
    let needed = coarse.criterion.freqs_hz().len();
    assert!(needed > 100 && needed < 20_001, "the design's own minimum: {needed} points");
    // The paper's design on the minimum grid gives the paper's margin.
    let paper = DvrcDesign::new(&DvrcDesignParams { criterion_grid_points: 2, ..DvrcDesignParams::default() }).unwrap();
    let reference = DvrcDesign::new(&paper_params()).unwrap();
    assert!((paper.with_q.margin_db - reference.with_q.margin_db).abs() < 0.1);
    println!(
        "minimum grid {needed} points; 1500 Hz Q margin {:.2} dB (20001 points: {:.2} dB)",
        coarse.with_q.margin_db, fine.with_q.margin_db
    );
}

#[test]
fn a_q_longer_than_the_grid_resolves_is_refused() {
    let d = DvrcDesign::new(&DvrcDesignParams { criterion_grid_points: 2, ..DvrcDesignParams::default() }).unwrap();
    let long = vec![1.0 / 4001.0; d.criterion.max_q_taps() + 2];
    let e = d.criterion.evaluate(Some(&long), DelayRange::new(0, 180).unwrap()).unwrap_err().to_string();
    assert!(e.contains("criterion_grid_points"), "{e}");
}
