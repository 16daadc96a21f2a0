//! The `piezoctl` binary's own contract: exit codes and messages when
//! there is nothing to talk to or the input is bad (the verbs against a
//! running daemon are tested end to end in the workspace's `tests`).

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use std::process::{Command, Output};

fn piezoctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_piezoctl")).args(args).output().unwrap()
}

#[test]
fn a_request_to_an_instance_that_does_not_run_is_an_error_naming_it() {
    let out = piezoctl(&["set", "--instance", "piezoctl-cli-test-nobody", "rc", "on"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no piezod instance 'piezoctl-cli-test-nobody' is running"), "{stderr}");
}

#[test]
fn an_unreadable_array_file_is_refused_before_anything_is_sent() {
    let path = std::env::temp_dir().join(format!("piezoctl-cli-{}-rho.txt", std::process::id()));
    std::fs::write(&path, "0.5 zero 0.5\n").unwrap();
    let out = piezoctl(&["set", "--instance", "nobody", "iic-rho", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("'zero'"), "{stderr}");
}

#[test]
fn a_design_that_fails_criterion_8_exits_2() {
    let path = std::env::temp_dir().join(format!("piezoctl-cli-{}-wide.toml", std::process::id()));
    // A Q that passes everything up to 1500 Hz cannot hold criterion (8).
    std::fs::write(&path, "stage = \"walking-piezo\"\n[q_filter]\ncutoff_hz = 1500.0\n").unwrap();
    let out = piezoctl(&["design", "--config", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stdout));
    assert!(String::from_utf8_lossy(&out.stdout).contains("FAILS"));
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const IIC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/nanopositioner-iic.toml");
const WALKING: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/walking-piezo-dvrc.toml");

#[test]
fn usage_errors_have_their_own_exit_code_and_negative_numbers_are_values() {
    let out = piezoctl(&["set", "--instance", "nobody", "velocity"]);
    assert_eq!(out.status.code(), Some(64), "a missing value is a usage error: {}", stderr(&out));
    let out = piezoctl(&["frobnicate"]);
    assert_eq!(out.status.code(), Some(64));
    for args in [&["velocity", "-10"][..], &["setpoint", "-1500"], &["feedback-gain", "-1"], &["triangle", "-5"]] {
        let mut all = vec!["set", "--instance", "nobody"];
        all.extend_from_slice(args);
        let out = piezoctl(&all);
        // Parsed, then no daemon to send it to: a transport error, not usage.
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains("nobody"), "{args:?}: {}", stderr(&out));
    }
}

#[test]
fn simulate_refuses_what_it_cannot_hold_and_flags_of_the_other_stage() {
    for (args, says) in [
        (vec!["--config", IIC, "--mismatch-bin-hz", "NaN", "--mismatch", "model-sign"], "--mismatch-bin-hz NaN"),
        (vec!["--config", IIC, "--mismatch-bin-hz", "-5", "--mismatch", "model-sign"], "--mismatch-bin-hz -5"),
        (vec!["--config", IIC, "--mismatch-bin-hz", "1e9", "--mismatch", "model-sign"], "--mismatch-bin-hz 1000000000"),
        (vec!["--config", IIC, "--iterations", "1000000"], "--iterations 1000000"),
        (vec!["--config", IIC, "--velocity-um-s", "5"], "--velocity-um-s applies to a walking-piezo profile only"),
        (vec!["--config", WALKING, "--duration-s", "1e9"], "--duration-s 1000000000"),
        (vec!["--config", WALKING, "--iterations", "3"], "--iterations applies to a nanopositioner profile only"),
        (vec!["--config", WALKING, "--velocity-um-s", "1e-9"], "reference.velocity_um_s = 1e-9"),
    ] {
        let mut all = vec!["simulate"];
        all.extend_from_slice(&args);
        let out = piezoctl(&all);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(says), "{args:?}: {}", stderr(&out));
    }
}

#[test]
fn a_record_without_samples_fails() {
    let out = piezoctl(&["record", "--instance", "nobody-here", "--duration", "0.2"]);
    assert_ne!(out.status.code(), Some(0), "{}", stderr(&out));
}
