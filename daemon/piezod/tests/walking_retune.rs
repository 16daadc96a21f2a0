//! Parameter changes of a running DVRC loop, validated as piezod validates
//! them and applied between two cycles, against the simulated stage in
//! virtual time: a gain change (with L redesigned for the new T) and a new
//! Q keep the learned disturbance rejection.

#![allow(clippy::unwrap_used)]

use piezod::assemble::{Simulator, WalkingParts, prepare_walking, walking_validator};
use piezod::config::Config;
use protocol::WalkingRequest;

const PROFILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/walking-piezo-dvrc.toml");

/// rms of e over `[from_s, to_s)` of a run that applies `request` at `at_s`.
fn run(request: Option<WalkingRequest>, at_s: f64, windows_s: &[(f64, f64)]) -> Vec<f64> {
    let cfg = Config::load(std::path::Path::new(PROFILE)).unwrap();
    let profile = cfg.check().unwrap().walking().unwrap();
    let WalkingParts { mut station, plan, design, .. } = prepare_walking(&profile, &Simulator, false).unwrap().parts;
    let mut validator = walking_validator(&profile, *design, &plan).unwrap();
    let fs = profile.common.rate.hz();
    let end_s = windows_s.iter().map(|w| w.1).fold(0.0, f64::max);
    let mut e = Vec::new();
    for k in 0..(end_s * fs) as usize {
        if k == (at_s * fs) as usize
            && let Some(c) = &request
        {
            let change = validator.validate(c).unwrap_or_else(|r| panic!("rejected: {r:?}"));
            station.apply(&change).unwrap();
        }
        e.push(station.cycle().unwrap().out.e_nm);
        assert!(station.controller().repetitive_controller().unwrap().trip().is_none(), "tripped at {k}");
    }
    let rms = |(a, b): (f64, f64)| control_core::rms(&e[(a * fs) as usize..(b * fs) as usize]);
    windows_s.iter().map(|&w| rms(w)).collect()
}

#[test]
fn a_larger_gain_with_its_redesigned_l_keeps_the_learning() {
    // 3.0e-3 was refused while the designed L was kept: criterion (8) failed
    // with the new T and the old L. With L redesigned it holds. The new L
    // settles beside the old one (≈ 0.65 s), then gain and L switch; the
    // memory's content is then off by (K_new − K_old)·q, which the RC
    // relearns within about a second.
    let windows = [(20.0, 30.0), (30.0, 32.0), (33.0, 43.0)];
    let gain = WalkingRequest::Feedback { k: 3.0e-3, f_zc_hz: 5.0 };
    let [before, switch, after] = run(Some(gain), 30.0, &windows)[..] else { unreachable!() };
    println!("rms before {before:.2} nm, over the 2 s of the switch {switch:.2} nm, after {after:.2} nm");
    assert!(after < 1.2 * before, "the error grew from {before:.2} to {after:.2} nm");
    assert!(switch < 6.0 * before, "the switch disturbed the loop: {switch:.2} nm");
}

#[test]
fn a_new_q_filter_keeps_the_learning() {
    let q = control_core::design::QFilterParams { cutoff_hz: 180.0, ..Default::default() }.design(4000.0).unwrap();
    let windows = [(20.0, 30.0), (30.0, 31.0), (40.0, 50.0)];
    let change = WalkingRequest::QFilter { taps: q };
    let [before, switch, after] = run(Some(change), 30.0, &windows)[..] else { unreachable!() };
    println!("rms before {before:.2} nm, in the second of the switch {switch:.2} nm, after {after:.2} nm");
    assert!(after < 2.0 * before, "the error grew from {before:.2} to {after:.2} nm");
    assert!(switch < 3.0 * before, "the switch disturbed the loop: {switch:.2} nm");
}
