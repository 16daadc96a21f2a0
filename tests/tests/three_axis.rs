//! The three-axis nanopositioner scanning a raster (deploy/nanopositioner-3axis.toml):
//! x the paper's 50 Hz, 5 µm triangle; y the raster's slow axis, one line
//! per x period, up through an image and back down through the next, so
//! that a trial holds two images and repeats exactly; z a held height. x's
//! motion reaches y and z through the simulated stage's coupling (−30 dB),
//! and their learners learn it away. In virtual time (`piezoctl simulate`)
//! and in real time (piezod at 20 kHz). Simulator runs: they prove the
//! control and the protocol, not a real stage's coupling or timing.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::time::Duration;

use common::{arg, json, piezoctl, profile_with, spawn_run, status, wait_for_status};
use piezoctl::sim::nanopositioner::{IicSpec, simulate_iic};
use piezod::config::Config;

const PROFILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/nanopositioner-3axis.toml");

#[test]
fn every_axis_learns_to_its_floor_and_the_coupling_from_x_is_learned_away() {
    let cfg = Config::load(std::path::Path::new(PROFILE)).unwrap();
    let spec = IicSpec { iterations: 30, mismatch: None, auto_tune: cfg.iic.auto_tune };
    let (r, traces) = simulate_iic(&cfg.check().unwrap().nanopositioner().unwrap(), &spec).unwrap();
    let axes = r.axes.as_ref().unwrap();
    for (name, a) in axes {
        let rms = &a.rms_per_iteration_nm;
        println!(
            "{name}: {:.1} → {:.3} (9) → {:.3} nm (30), floor {:.3} nm, x harmonics {:.3} → {:.3} nm ({:.1} dB), coupling {:?} dB",
            rms[0],
            rms[9],
            rms[30],
            a.noise_floor_nm,
            a.x_harmonics_first_nm,
            a.x_harmonics_last_nm,
            a.x_harmonics_reduction_db,
            a.coupling_from_x_db
        );
    }
    // x, with y and z moving: the paper's ≥ 2.8 decades in 9 iterations
    // (measured 3.17) and max ≤ 0.5 % (measured 0.14 %).
    let x = &axes["x"];
    let decades = (x.rms_per_iteration_nm[0] / x.rms_per_iteration_nm[9]).log10();
    assert!(decades >= 2.8, "x fell {decades:.2} decades in 9 iterations");
    assert!(x.max_error_fraction.unwrap() <= 0.005, "x's max error {:?}", x.max_error_fraction);
    for name in ["y", "z"] {
        let a = &axes[name];
        let last = *a.rms_per_iteration_nm.last().unwrap();
        // ≤ 2× the run with x still (measured 1.01× and 1.00×).
        assert!(last <= 2.0 * a.noise_floor_nm, "{name}: {last:.3} nm against a floor of {:.3}", a.noise_floor_nm);
        // The coupled error on x's harmonics down ≥ 20 dB (measured 52 dB).
        assert!(a.x_harmonics_reduction_db >= 20.0, "{name}: {:.1} dB", a.x_harmonics_reduction_db);
        // The identification measured the simulated −30 dB (0.0316) at x's
        // 850 Hz mode, where y's and z's loops no longer reject it.
        let db = a.coupling_from_x_db.unwrap();
        assert!((db + 30.0).abs() < 1.5, "{name}: coupling measured {db:.1} dB, simulated −30 dB");
    }
    // y's own raster is learned too: its first trial tracks the staircase
    // with tens of nm of error (on top of the coupling), the last at the floor.
    let y = &traces.more_axes[0];
    let (lo, hi) = y.reference_nm.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    assert!((hi - lo - 1000.0).abs() < 1e-9, "5 lines of 250 nm span 1 µm: {lo}..{hi}");
    assert!(axes["y"].rms_per_iteration_nm[0] > 50.0 * axes["y"].rms_per_iteration_nm[30]);
}

fn set(instance: &str, axis: &str, what: &[&str]) -> serde_json::Value {
    let mut args = vec!["set", "--instance", instance, "--axis", axis];
    args.extend_from_slice(what);
    serde_json::from_slice(&piezoctl(&args).stdout).unwrap()
}

/// One column of a recorded CSV, by its header name.
fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let i = lines.next().unwrap().split(',').position(|c| c == name).unwrap();
    lines.map(|l| l.split(',').nth(i).unwrap().parse().unwrap()).collect()
}

#[test]
fn piezod_runs_the_raster_in_real_time_with_every_axis_in_its_telemetry() {
    let cfg = profile_with(PROFILE, "3axis", "", "", "");
    let instance = format!("test-{}-3axis", std::process::id());
    let daemon = spawn_run(&cfg, "120");
    // Three identifications of 22 trials of 0.2 s in turn (13 s), then learning.
    let learned_ten = |s: &serde_json::Value| {
        s["iic_state"] == 1
            && s["more_axes_iic_state"] == serde_json::json!([1, 1])
            && s["iic_iteration"].as_u64() >= Some(10)
    };
    let learned = wait_for_status(&instance, Duration::from_secs(30), learned_ten);
    assert!(learned_ten(&learned), "the axes did not learn: {learned}");
    println!("{}", learned["line"]);
    assert_eq!(learned["axes"], 3);
    for (i, rms) in learned["more_axes_trial_rms_nm"].as_array().unwrap().iter().enumerate() {
        assert!(rms.as_f64().unwrap() < 5.0, "axis {} did not learn: {learned}", i + 1);
    }

    // Requests per axis: what applies is taken, what does not is refused
    // with its code, and the loop runs on.
    let rho = std::env::temp_dir().join(format!("piezod-test-{}-3axis-rho.txt", std::process::id()));
    std::fs::write(&rho, "0.5 0.5 0.5\n").unwrap();
    assert_eq!(set(&instance, "z", &["iic-rho", arg(&rho)])["code"], 9, "3 bins for z's 2001");
    assert_eq!(set(&instance, "y", &["triangle", "100"])["code"], 7, "y follows the raster");
    assert_eq!(set(&instance, "x", &["trial", "5"])["code"], 7, "the raster keeps its trial");
    assert_eq!(set(&instance, "z", &["clear-fault"])["code"], 7, "clearing is the loop's, addressed to x");
    assert_eq!(set(&instance, "z", &["setpoint", "300"])["accepted"], true);
    std::thread::sleep(Duration::from_secs(1));

    // 10 s of 20 kHz telemetry of all three axes with a recorder attached.
    let out = std::env::temp_dir().join(format!("piezod-test-{}-3axis.csv", std::process::id()));
    let rec = piezoctl(&["record", "--instance", &instance, "--duration", "10", "--out", arg(&out)]);
    let r: serde_json::Value = serde_json::from_slice(&rec.stdout).unwrap();
    println!("{r}");
    assert_eq!((r["sequence_gaps"].as_u64(), r["lost_samples"].as_u64()), (Some(0), Some(0)), "{r}");
    // No gap and none lost is the exact property; how many of the 200,000
    // periods a loaded VM runs in 10 s is its scheduling (stalls are skipped,
    // not replayed), so the count only shows that the loop ran.
    assert!(r["samples"].as_u64().unwrap() > 100_000, "{r}");
    let csv = std::fs::read_to_string(&out).unwrap();
    // y's slow motion and the trials: its reference repeats exactly from
    // one trial (4000 samples, two images) to the next, so its learner sees
    // a periodic error, and it spans the image.
    let y_r = column(&csv, "y_r_nm");
    assert!(y_r.windows(4001).all(|w| w[0] == w[4000]), "y's reference must repeat every trial");
    let (lo, hi) = y_r.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    assert!((hi - lo - 1000.0).abs() < 1e-6, "{lo}..{hi}");
    // z holds its new height, its learned feed-forward kept (only the
    // centre moved); the errors of y and z stay at a few nm.
    let z_r = column(&csv, "z_r_nm");
    assert_eq!(z_r.last(), Some(&300.0));
    for name in ["y_e_nm", "z_e_nm"] {
        let e = column(&csv, name);
        let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
        assert!(rms < 5.0, "{name}: rms {rms:.2} nm");
    }

    // Setpoints across every axis's full travel: ramped at
    // iic.setpoint_speed_nm_s, never a step that trips the following error.
    for (axis, far) in [("x", 4000.0), ("y", 8000.0), ("z", 1800.0)] {
        for centre in [far, -far, 0.0] {
            let c = format!("{centre}");
            assert_eq!(set(&instance, axis, &["setpoint", &c])["accepted"], true, "{axis} to {c}");
            std::thread::sleep(Duration::from_millis(400));
            let s = status(&instance).unwrap();
            assert_eq!(s["state"], 2, "{axis} to {c} nm: still active: {s}");
        }
    }

    // SAFETY: kill(2) on the child's pid.
    assert_eq!(unsafe { libc::kill(daemon.id() as i32, libc::SIGTERM) }, 0);
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let r = json(&out);
    assert_eq!(r["fault"], serde_json::Value::Null, "{r}");
}
