//! Limits that hold: a following-error fault, soft travel limits,
//! a stability check no profile can coarsen, protective limits that cannot
//! be switched off by an absurd value. Against the simulator: these prove
//! the logic, not any hardware timing.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::time::Duration;

use common::{arg, config_replacing, config_with, json, piezoctl, piezod, spawn_run};

fn check_config(cfg: &std::path::Path) -> (Option<i32>, String) {
    let out = piezod(&["check-config", arg(cfg)]);
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.code(), text)
}

#[test]
fn legs_that_cannot_follow_end_in_a_following_error_fault() {
    // Once, with the legs limited to 0.001 Hz the stage stands
    // while the ramp runs away; before, it stayed Active as the error grew.
    let cfg = config_replacing("ferror", "max_leg_frequency_hz = 1000.0", "max_leg_frequency_hz = 0.001");
    let out = piezod(&["run", "--config", arg(&cfg), "--duration", "4", "--json"]);
    assert_eq!(out.status.code(), Some(3));
    let s = json(&out);
    let fault = s["fault"].as_str().unwrap();
    assert!(fault.contains("following error") && fault.contains("limit 10000.0 nm"), "{fault}");
    assert_eq!(s["final_volts"], serde_json::json!([0.0, 0.0, 0.0, 0.0]));
}

fn set(instance: &str, what: &[&str]) -> serde_json::Value {
    let mut args = vec!["set", "--instance", instance];
    args.extend_from_slice(what);
    serde_json::from_slice(&piezoctl(&args).stdout).unwrap()
}

#[test]
fn feedback_alone_at_full_speed_faults_instead_of_running_away() {
    // Once, controller none and 7869 µm/s left 179 µm of error, Active.
    let cfg = config_replacing("ferror-fast", "controller = \"dvrc\"", "controller = \"none\"");
    let daemon = spawn_run(&cfg, "5");
    let instance = format!("test-{}-ferror-fast", std::process::id());
    common::wait_until_up(&instance);
    assert_eq!(set(&instance, &["velocity", "7869"])["accepted"], true);
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3));
    let s = json(&out);
    assert!(s["fault"].as_str().unwrap().contains("following error"), "{s}");
}

#[test]
fn setpoints_beyond_the_travel_limits_are_refused_and_a_ramp_stops_at_one() {
    let cfg = config_with("travel", "velocity_um_s = 10.0", "velocity_um_s = 10.0\nmax_position_nm = 4000.0", "");
    let daemon = spawn_run(&cfg, "4");
    let instance = format!("test-{}-travel", std::process::id());
    common::wait_until_up(&instance);
    for target in ["1e12", "-1e15", "1e308", "4001"] {
        let reply = set(&instance, &["setpoint", target]);
        assert_eq!(reply["accepted"], false, "{target}: {reply}");
        let reason = reply["reason"].as_str().unwrap();
        assert!(reason.contains("beyond the travel limits [-5e6, 4000] nm"), "{reason}");
    }
    let reply = set(&instance, &["clear-fault"]);
    assert_eq!(reply["accepted"], false, "{reply}");
    assert!(reply["reason"].as_str().unwrap().contains("nothing to clear: the loop is active"), "{reply}");
    // The ramp from ≈ 0 reaches 4 µm at ≈ 0.4 s, stops there and holds.
    std::thread::sleep(Duration::from_millis(800));
    let out = std::env::temp_dir().join(format!("piezod-test-{}-travel.csv", std::process::id()));
    let rec = piezoctl(&["record", "--instance", &instance, "--duration", "0.5", "--out", arg(&out)]);
    assert!(rec.status.success(), "{}", String::from_utf8_lossy(&rec.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (r, flags) = (col("r_nm"), col("flags"));
    let last: Vec<&str> = text.lines().last().unwrap().split(',').collect();
    assert_eq!(last[r].parse::<f64>().unwrap(), 4000.0, "held at the limit: {}", text.lines().last().unwrap());
    assert_eq!(last[flags].parse::<u32>().unwrap() & protocol::messages::FLAG_AT_TRAVEL_LIMIT, 128);
    let s = json(&daemon.wait_with_output().unwrap());
    assert_eq!(s["fault"], serde_json::Value::Null, "holding at a limit is no fault: {s}");
}

#[test]
fn two_grid_points_do_not_make_a_wide_q_pass() {
    // Once "HOLDS, margin 46.9 dB"; the design's own grid finds the violation.
    let cfg = config_with("grid", "criterion_grid_points = 20001", "criterion_grid_points = 2", "");
    let text = std::fs::read_to_string(&cfg).unwrap().replace("cutoff_hz = 220.0", "cutoff_hz = 1500.0");
    std::fs::write(&cfg, text).unwrap();
    let (code, text) = check_config(&cfg);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("criterion violated"), "{text}");
}

#[test]
fn absurd_limits_are_refused_naming_the_key_and_a_switched_off_one_is_a_warning() {
    for (name, from, to, key) in [
        ("jump", "encoder_jump_limit_nm = 5000.0", "encoder_jump_limit_nm = 1e308", "daemon.encoder_jump_limit_nm"),
        ("bound", "memory_bound_nm = 2000.0", "memory_bound_nm = 1e308", "repetitive.memory_bound_nm"),
        ("fade", "fade_out_s = 0.1", "fade_out_s = 1e308", "repetitive.fade_out_s"),
        (
            "overruns",
            "max_consecutive_overruns = 10",
            "max_consecutive_overruns = 9223372036854775807",
            "daemon.max_consecutive_overruns",
        ),
        ("leg", "max_leg_frequency_hz = 1000.0", "max_leg_frequency_hz = inf", "actuator.max_leg_frequency_hz"),
        ("maxv", "max_v = 48.0", "max_v = 1e308", "actuator.max_v"),
        ("ramp", "stop_ramp_s = 0.1", "stop_ramp_s = 1e6", "daemon.stop_ramp_s"),
    ] {
        let (code, text) = check_config(&config_replacing(&format!("absurd-{name}"), from, to));
        assert_eq!(code, Some(1), "{name}: {text}");
        assert!(text.contains(&format!("{key} = ")) && text.contains("out of range"), "{name}: {text}");
    }
    let (code, text) =
        check_config(&config_replacing("stuck-off", "encoder_stuck_cycles = 2000", "encoder_stuck_cycles = 0"));
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("WARNING: daemon.encoder_stuck_cycles = 0: the stuck-encoder fault is OFF"), "{text}");
}

#[test]
fn a_fault_whose_safe_write_fails_says_so() {
    // Once "outputs driven to 0 V" was printed while they were not.
    let cfg = config_with("dac-refuses", "", "", "[sim.fault]\nkind = \"dac-error\"\nat_s = 0.5");
    let out = piezod(&["run", "--config", arg(&cfg), "--duration", "1.5", "--json"]);
    assert_eq!(out.status.code(), Some(3));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("the outputs could NOT be driven to 0 V"), "{stderr}");
    assert!(!stderr.contains("outputs driven to 0 V"), "{stderr}");
    assert!(stderr.contains("the safe outputs were NOT written"), "{stderr}");
}
