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
