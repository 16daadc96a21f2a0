//! piezod running robust IIC on the simulated nanopositioner at 20 kHz:
//! it identifies G_m, learns the triangle down to a few nm, and takes the
//! IIC commands over iceoryx2 — refusing bad ones with a reason and keeping
//! what it learned across an amplitude change.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::{Child, Command};
use std::time::Duration;

use common::{IIC_PROFILE, arg, piezoctl, profile_with, spawn_run, status, wait_for_status as wait};

fn set(instance: &str, what: &[&str]) -> serde_json::Value {
    let mut args = vec!["set", "--instance", instance];
    args.extend_from_slice(what);
    serde_json::from_slice(&piezoctl(&args).stdout).unwrap()
}

fn iterations(s: &serde_json::Value) -> u64 {
    s["iic_iteration"].as_u64().unwrap()
}

fn start(name: &str, seconds: &str, extra: &str) -> (Child, String) {
    let cfg = profile_with(IIC_PROFILE, name, "", "", extra);
    (spawn_run(&cfg, seconds), format!("test-{}-{name}", std::process::id()))
}

#[test]
fn piezod_learns_the_triangle_and_takes_iic_commands() {
    let (daemon, instance) = start("iic", "30", "");
    // Identification (20 trials of PRBS, 4 s), then learning: the paper's
    // 2.8 decades take about 10 iterations of two 0.2 s trials each.
    let learned = wait(&instance, Duration::from_secs(25), |s| s["iic_state"] == 1 && iterations(s) >= 12);
    let rms = learned["iic_trial_rms_nm"].as_f64().unwrap();
    println!("after {} iterations: trial rms {rms:.2} nm", learned["iic_iteration"]);
    assert_eq!(learned["iic_trial_samples"], 4000, "{learned}");
    assert!(rms < 5.0, "IIC did not learn the 5 µm triangle: {learned}");

    // Bad requests change nothing.
    let rho = std::env::temp_dir().join(format!("piezod-test-{}-rho.txt", std::process::id()));
    std::fs::write(&rho, "0.5 0.5 0.5\n").unwrap();
    let short = set(&instance, &["iic-rho", arg(&rho)]);
    assert_eq!(short["code"], 9, "a ρ of 3 bins must be refused: {short}");
    let far = set(&instance, &["triangle", "20000"]);
    assert_eq!(far["code"], 4, "beyond the travel: {far}");
    let two_samples = set(&instance, &["triangle", "4000", "10000"]);
    assert_eq!(two_samples["code"], 4, "a 2-sample period is no triangle: {two_samples}");
    let nan = set(&instance, &["setpoint", "NaN"]);
    assert_eq!(nan["code"], 3, "{nan}");
    let unstable = set(&instance, &["feedback-gain", "6e-5"]);
    assert_eq!(unstable["code"], 5, "10× C_fb carries the loop past −1 on the identified Ĥ: {unstable}");

    // 80 % of C_fb's gain: G_m is recomputed from Ĥ, the feed-forward kept.
    let before = iterations(&status(&instance).unwrap());
    assert_eq!(set(&instance, &["feedback-gain", "4.886e-6"])["accepted"], true);
    let retuned = wait(&instance, Duration::from_secs(5), |s| iterations(s) >= before + 3);
    assert!(retuned["iic_trial_rms_nm"].as_f64().unwrap() < 5.0, "a gain change must not undo the learning: {retuned}");

    // Half the amplitude: the learned feed-forward scales, so the error
    // stays small at once instead of starting over from ≈ 780 nm.
    let before = status(&instance).unwrap()["iic_iteration"].as_u64().unwrap();
    assert_eq!(set(&instance, &["triangle", "2500"])["accepted"], true);
    let after = wait(&instance, Duration::from_secs(5), |s| iterations(s) >= before + 2);
    let halved = after["iic_trial_rms_nm"].as_f64().unwrap();
    println!("after halving the amplitude: trial rms {halved:.2} nm");
    assert!(halved < 5.0, "the scaled feed-forward should keep the error small: {after}");

    // Learning off: iterations stop, the feed-forward keeps working.
    assert_eq!(set(&instance, &["iic-learning", "off"])["accepted"], true);
    let off = wait(&instance, Duration::from_secs(3), |s| s["iic_state"] == 2);
    std::thread::sleep(Duration::from_millis(1500));
    let later = status(&instance).unwrap();
    assert_eq!(later["iic_iteration"], off["iic_iteration"], "no update while off");
    assert!(later["iic_trial_rms_nm"].as_f64().unwrap() < 5.0, "{later}");

    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let report: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(report["controller"], "robust-iic");
    assert_eq!(report["fault"], serde_json::Value::Null);
    assert_eq!(report["rt_heap_allocations"], 0, "the RT thread swapped buffers, never allocated: {report}");
}

#[test]
fn a_new_trial_length_identifies_again_and_a_cleared_fault_resumes_learning() {
    // The capacitive sensor reads NaN for 50 ms at 16 s, after the new trial is learned.
    let fault = "[nanopositioner.fault]\nkind = \"nan-reading\"\nat_s = 16.0\nduration_s = 0.05";
    let (daemon, instance) = start("iic-trial", "30", fault);
    wait(&instance, Duration::from_secs(25), |s| s["iic_state"] == 1 && iterations(s) >= 2);
    let too_long = set(&instance, &["trial", "21"]);
    assert_eq!(too_long["code"], 4, "8400 samples exceed iic.max_trial_samples: {too_long}");
    assert_eq!(set(&instance, &["trial", "5"])["accepted"], true);
    let identifying = wait(&instance, Duration::from_secs(3), |s| s["iic_state"] == 0);
    assert_eq!(identifying["iic_trial_samples"], 2000, "{identifying}");
    let learned = wait(&instance, Duration::from_secs(20), |s| s["iic_state"] == 1 && iterations(s) >= 12);
    println!("N = 2000: trial rms {:.2} nm", learned["iic_trial_rms_nm"]);
    assert!(learned["iic_trial_rms_nm"].as_f64().unwrap() < 5.0, "{learned}");

    let faulted = wait(&instance, Duration::from_secs(12), |s| s["state"] == 3);
    assert!(faulted["fault"].as_str().unwrap().contains("non-finite"), "{faulted}");
    let before = iterations(&faulted);
    assert_eq!(set(&instance, &["clear-fault"])["accepted"], true);
    let resumed = wait(&instance, Duration::from_secs(5), |s| s["state"] == 2 && iterations(s) >= before + 3);
    println!("after the cleared fault: trial rms {:.2} nm", resumed["iic_trial_rms_nm"]);
    assert!(resumed["iic_trial_rms_nm"].as_f64().unwrap() < 5.0, "learning resumed where it was: {resumed}");
    let mut daemon = daemon;
    terminate(&mut daemon);
    assert_eq!(daemon.wait().unwrap().code(), Some(0));
}

/// `piezoctl …`'s exit code and the JSON it printed.
fn run_json(args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let out = piezoctl(args);
    let json = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| panic!("{args:?}: {:?} {}", out.status, String::from_utf8_lossy(&out.stderr)));
    (out.status.code(), json)
}

#[test]
fn a_held_setpoint_is_on_target_in_telemetry_status_and_recorder_and_a_tight_window_times_out() {
    let (mut daemon, instance) = start("iic-on-target", "40", "");
    // Learning (a setpoint takes effect at a trial boundary, after the identification).
    wait(&instance, Duration::from_secs(25), |s| s["iic_state"] == 1);
    // A moving reference (the triangle) is never on target.
    let moving = wait(&instance, Duration::from_secs(3), |s| s["state"] == 2);
    assert_eq!(moving["on_target"], serde_json::json!([]), "{moving}");
    // Held (amplitude 0), then a move to 1 µm waited for.
    assert_eq!(set(&instance, &["triangle", "0"])["accepted"], true);
    let i = instance.as_str();
    let (code, r) = run_json(&["set", "--instance", i, "setpoint", "1000", "--wait-on-target", "--timeout", "5"]);
    println!("{r}");
    assert_eq!((code, &r["on_target"]), (Some(0), &serde_json::json!(true)), "{r}");
    assert!(r["e_nm"].as_f64().unwrap().abs() <= 10.0, "inside the profile's 10 nm window: {r}");
    let held = wait(&instance, Duration::from_secs(3), |s| s["on_target"] == serde_json::json!(["x"]));
    assert_eq!(held["on_target"], serde_json::json!(["x"]), "the status says so: {held}");
    // The recorder's on_target column agrees with the error and the window.
    let out = std::env::temp_dir().join(format!("piezod-test-{}-on-target.csv", std::process::id()));
    let (code, rec) =
        run_json(&["record", "--instance", i, "--signals", "on_target,e_nm", "--duration", "0.2", "--out", arg(&out)]);
    assert_eq!(code, Some(0), "{rec}");
    let x = &piezoctl::client::recording::read::read_csv(&out).unwrap().groups["/x"];
    let rows: Vec<(f64, f64)> = x.values["on_target"].iter().copied().zip(x.values["e_nm"].iter().copied()).collect();
    assert_eq!(rows.len(), 4000);
    assert!(rows.iter().all(|&(on, e)| on == 0.0 || e.abs() <= 10.0), "on target only inside the window");
    assert!(rows.iter().filter(|r| r.0 == 1.0).count() > 3000, "held: on target nearly throughout");
    // A window tighter than the noise: never on target, exit 3 at the timeout.
    assert_eq!(set(&instance, &["on-target", "0.001", "0.01"])["accepted"], true);
    let (code, r) = run_json(&["set", "--instance", i, "setpoint", "1500", "--wait-on-target", "--timeout", "1"]);
    assert_eq!((code, &r["on_target"]), (Some(3), &serde_json::json!(false)), "{r}");
    // Out of range and a missing axis are refused with their codes.
    assert_eq!(set(&instance, &["on-target", "0", "0.01"])["code"], 4);
    assert_eq!(set(&instance, &["on-target", "5", "11"])["code"], 4);
    assert_eq!(set(&instance, &["--axis", "y", "on-target", "5", "0.01"])["code"], 7);
    terminate(&mut daemon);
    assert_eq!(daemon.wait().unwrap().code(), Some(0));
}

/// SIGTERM: the daemon ramps the outputs safe and exits 0.
fn terminate(child: &mut Child) {
    let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
}
