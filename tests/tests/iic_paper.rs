//! The robust-IIC paper's results on the simulated nanopositioner.
//!
//! Paper: rms falls nearly 3 decades in 9 iterations; after 30 the maximum
//! error is below 0.5 % of the 5 µm amplitude; at the third resonance
//! (3050 Hz) a wrong model diverges with φ = 1 and converges with φ = 0.5.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use piezoctl::sim::nanopositioner::{IicReport, IicSpec, Mismatch, simulate_iic};
use piezod::config::{Config, LearningBins};

fn profile() -> Config {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/nanopositioner-iic.toml");
    Config::load(std::path::Path::new(path)).unwrap()
}

fn run(spec: IicSpec) -> IicReport {
    run_with(&profile(), spec)
}

fn run_with(cfg: &Config, spec: IicSpec) -> IicReport {
    let (r, _) = simulate_iic(&cfg.check().unwrap().nanopositioner().unwrap(), &spec).unwrap();
    println!(
        "rms {:?}\nmax {:.3} %, bin {:?}: {:?}, rolled back {:?}, tuner {:?}",
        r.rms_per_iteration_nm.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>(),
        100.0 * r.max_error_fraction,
        r.mismatch_bin_hz,
        r.mismatch_bin_error_nm,
        r.rolled_back_at,
        r.tuning_events.iter().map(|e| (e.bin, e.action)).collect::<Vec<_>>()
    );
    r
}

const HAND: IicSpec = IicSpec { iterations: 30, mismatch: None, auto_tune: false };

#[test]
fn identification_matches_the_true_plant_within_5_percent_median_over_the_learning_band() {
    let r = run(IicSpec { iterations: 0, ..HAND });
    assert!(r.identification_median_error < 0.05, "{}", r.identification_median_error);
    assert!(r.identified_bins > 1400, "most bins up to 7 kHz must be usable: {}", r.identified_bins);
    // The feedback loop of eq. (25) with the stage is stable, with margins.
    assert!(r.feedback_margins.phase_margin_deg.unwrap() > 30.0);
    assert!(r.feedback_margins.gain_margin_db.unwrap() > 3.0);
}

#[test]
fn rms_falls_three_decades_to_1_56_nm_in_9_iterations_and_max_error_ends_below_0_4_percent() {
    // Beyond the paper (its Fig. 5: nearly 3 decades, max < 0.5 %): the
    // profile learns on every bin the identification trusts and only on the
    // reference's harmonics. Measured 1.05 nm at iteration 9, max 0.138 %.
    let r = run(HAND);
    let e = &r.rms_per_iteration_nm;
    assert_eq!(e.len(), 31);
    assert!(e[9] <= 1.56, "{:.3} nm at iteration 9 from {:.1} nm: {:.2} decades", e[9], e[0], (e[0] / e[9]).log10());
    assert!(r.max_error_fraction < 0.004, "max error {:.3} % of the amplitude", 100.0 * r.max_error_fraction);
    assert!(r.rolled_back_at.is_none());
}

#[test]
fn the_papers_settings_reproduce_its_figure_5_and_each_change_beyond_it_is_measured() {
    // The paper's band (ρ = 0.6 up to 3700 Hz, every bin) against the two
    // changes, each alone and together. Printed for docs/results.md.
    let mut table = Vec::new();
    for (cutoff_hz, bins) in [
        (3700.0, LearningBins::All),
        (3700.0, LearningBins::ReferenceHarmonics),
        (9000.0, LearningBins::All),
        (9000.0, LearningBins::ReferenceHarmonics),
    ] {
        let mut cfg = profile();
        cfg.iic.learning_cutoff_hz = cutoff_hz;
        cfg.iic.learning_bins = bins;
        let r = run_with(&cfg, HAND);
        let e = &r.rms_per_iteration_nm;
        println!(
            "cut-off {cutoff_hz} Hz, bins {bins:?}: {:.2} → {:.3} nm at iteration 9 ({:.2} decades), {:.3} nm at 30, max {:.3} %",
            e[0],
            e[9],
            (e[0] / e[9]).log10(),
            e[30],
            100.0 * r.max_error_fraction
        );
        table.push((e[9], r.max_error_fraction));
    }
    // Paper: nearly 3 decades in 9 iterations (measured 2.82), max < 0.5 % (0.498 %).
    let (paper_rms, paper_max) = table[0];
    assert!((1563.0 / paper_rms).log10() >= 2.8, "paper settings: {paper_rms:.2} nm at iteration 9");
    assert!(paper_max < 0.005, "paper settings: max {:.3} %", 100.0 * paper_max);
    // The band is what matters: the triangle's harmonics above 3700 Hz
    // are what the paper's settings leave (measured 2.38 → 1.05 nm).
    assert!(table[2].0 < 0.6 * table[0].0, "{table:?}");
    // Harmonic bins alone change little here: 0.3 nm of sensor noise is not the limit.
    assert!(table[1].0 <= table[0].0 * 1.01 && table[3].0 <= table[2].0 * 1.01, "{table:?}");
}

#[test]
fn a_model_with_the_wrong_sign_at_3050_hz_diverges_with_phi_1_and_converges_with_phi_half() {
    let at = |phi| IicSpec { mismatch: Some((3050.0, Mismatch::ModelSign, phi)), ..HAND };
    let diverging = run(at(1.0));
    let b = &diverging.mismatch_bin_error_nm;
    // γ = |1 + ρ| = 1.6 per iteration: ten times larger within 6 iterations.
    assert!(b[6] > 10.0 * b[0], "{b:?}");
    // The divergence is caught: rolled back to the best feed-forward, stopped.
    assert!(diverging.rolled_back_at.is_some());

    let robust = run(at(0.5));
    let b = &robust.mismatch_bin_error_nm;
    // γ = |0.5 (1 + 0.6)| = 0.8: converges, to E∞ = 0.5 R/(1 − 0.8) = 2.5 R.
    let (late, last) = (b[b.len() - 6], b[b.len() - 1]);
    assert!((last - late).abs() < 0.02 * last, "bin still moving: {b:?}");
    assert!(last < 5.0 * b[0], "converged far from the predicted 2.5 R: {b:?}");
    assert!(robust.rolled_back_at.is_none());
}

#[test]
fn the_literal_rho_minus_one_reading_does_not_converge() {
    // sim-hal/MODELLING.md: |0.5 (1 + Δ)| ≈ 1 for Δ ≈ 1, so ρ(ω*) = −1 with φ = 0.5 does
    // not converge; reported, not hidden.
    let r = run(IicSpec { mismatch: Some((3050.0, Mismatch::RhoMinusOne, 0.5)), ..HAND });
    let b = &r.mismatch_bin_error_nm;
    assert!(b[b.len() - 1] > 2.0 * b[0], "{b:?}");
}

#[test]
fn the_tuner_finds_the_bad_bin_itself_and_matches_the_hand_settings() {
    // Hand settings: the paper's fix at the known bad bin (φ = 0.5 there).
    let hand = run(IicSpec { mismatch: Some((3050.0, Mismatch::ModelSign, 0.5)), ..HAND });
    // The tuner is given the same wrong model and φ = 1, and no hint.
    let auto = run(IicSpec { mismatch: Some((3050.0, Mismatch::ModelSign, 1.0)), auto_tune: true, ..HAND });
    assert!(auto.rolled_back_at.is_none());
    assert!(auto.tuning_events.iter().all(|e| e.bin == 610), "only the 3050 Hz bin is touched");
    let (h, a) = (hand.rms_per_iteration_nm.last().unwrap(), auto.rms_per_iteration_nm.last().unwrap());
    assert!(a <= &(1.05 * h), "auto {a} nm vs hand {h} nm");
    assert!(auto.max_error_fraction <= hand.max_error_fraction * 1.05);
    assert!(auto.max_error_fraction < 0.006);
}

#[test]
fn learning_that_gets_nowhere_is_reported_stalled_and_convergence_is_not() {
    // Once, with nothing to learn from, the learner said
    // "learning" for 34 iterations stuck at 1563 nm. ρ = 0 learns nothing.
    let mut cfg = profile();
    cfg.iic.rho = 0.0;
    let (stuck, _) =
        simulate_iic(&cfg.check().unwrap().nanopositioner().unwrap(), &IicSpec { iterations: 12, ..HAND }).unwrap();
    assert_eq!(stuck.final_state, "stalled", "{:?}", stuck.rms_per_iteration_nm);
    let learned = run(HAND);
    assert_eq!(learned.final_state, "learning", "converged at the noise floor is not stalled");
}

#[test]
fn with_piezo_hysteresis_learning_still_gains_two_decades_and_never_ends_worse_than_its_best() {
    // No target: an honest table. A Prandtl–Ishlinskii loop of
    // 12 % of the swing over the full ±10 V stroke, at the paper's 5 µm and
    // at 7.5 µm (15 µm peak to peak), with ρ = 0.6 (the profile) and 0.3.
    // Printed for docs/results.md. The loop is the study profile's.
    let study = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/nanopositioner-hysteresis.toml");
    let loop_ = Config::load(std::path::Path::new(study)).unwrap().nanopositioner.hysteresis;
    assert_eq!(loop_.fraction, 0.12);
    for amplitude_nm in [5000.0, 7500.0] {
        for fraction in [0.0, loop_.fraction] {
            for rho in [0.6, 0.3] {
                let mut cfg = profile();
                cfg.iic.amplitude_nm = amplitude_nm;
                cfg.iic.rho = rho;
                cfg.nanopositioner.hysteresis = sim_hal::HysteresisParams { fraction, ..loop_ };
                let r = run_with(&cfg, HAND);
                let e = &r.rms_per_iteration_nm;
                let best = e.iter().copied().fold(f64::INFINITY, f64::min);
                println!(
                    "hysteresis {fraction}, amplitude {amplitude_nm} nm, ρ {rho}: {:.1} → {:.3} nm at iteration 9, best {best:.3} nm, last {:.3} nm, max {:.3} %, identification median error {:.1} %, {} tuner changes, {}",
                    e[0],
                    e[9],
                    e[e.len() - 1],
                    100.0 * r.max_error_fraction,
                    100.0 * r.identification_median_error,
                    r.tuning_events.len(),
                    r.rolled_back_at.map_or(r.final_state.to_string(), |i| format!("rolled back at iteration {i}"))
                );
                if fraction > 0.0 && amplitude_nm == 5000.0 {
                    assert!(e[0] / best >= 100.0, "hysteresis: only {:.0}× from {:.1} nm", e[0] / best, e[0]);
                }
                if r.rolled_back_at.is_some() {
                    // The guard hands back the best feed-forward: the extra trial it measures is the best again.
                    assert!(
                        e[e.len() - 1] <= 1.05 * best,
                        "after the roll-back {:.3} vs best {best:.3} nm",
                        e[e.len() - 1]
                    );
                }
            }
        }
    }
}
