//! The real `piezod` binary in simulation: bounded runs, safe stop on
//! SIGTERM, refused configs, injected device faults, and the RT thread's
//! allocation count at 20 kHz.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::{Duration, Instant};

mod common;
use common::{PROFILE, arg, config, config_replacing, json, piezod};

#[test]
fn a_bounded_run_exits_0_and_its_summary_shows_dvrc_working() {
    let cfg = config("bounded", "");
    let out = piezod(&["run", "--config", arg(&cfg), "--duration", "8", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let s = json(&out);
    assert_eq!(s["fault"], serde_json::Value::Null);
    assert_eq!(s["controller"], "dvrc");
    let rms = s["rms_error_last_interval_nm"].as_f64().unwrap();
    // Feedback alone leaves ≈110 nm; after 8 s DVRC is down to a few nm.
    assert!(rms < 15.0, "rms {rms} nm");
    assert!(s["cycles"].as_u64().unwrap() >= 31_000);
    assert_eq!(s["rt_heap_allocations"], 0);
    // Live lines were printed once a second before the summary.
    assert!(String::from_utf8_lossy(&out.stdout).lines().filter(|l| l.contains(" active ")).count() >= 5);
}

#[test]
fn sigterm_mid_run_ramps_to_safe_outputs_within_a_second_and_exits_0() {
    let cfg = config("sigterm", "");
    let mut child = common::command("piezod")
        .args(["run", "--config", arg(&cfg), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    // Wait for two live lines: the loop is running.
    let first = lines.next().unwrap().unwrap();
    assert!(first.contains("active"), "{first}");
    lines.next().unwrap().unwrap();
    // SAFETY: kill() with a valid pid of our own child and a valid signal.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let sent = Instant::now();
    let rest: Vec<String> = lines.map(|l| l.unwrap()).collect();
    let status = child.wait().unwrap();
    let took = sent.elapsed();
    assert!(took < Duration::from_secs(1), "safe stop took {took:?}");
    assert_eq!(status.code(), Some(0));
    let summary: serde_json::Value = serde_json::from_str(rest.last().unwrap()).unwrap();
    assert_eq!(summary["final_state"], "stopped");
    assert_eq!(summary["final_volts"], serde_json::json!([0.0, 0.0, 0.0, 0.0]));
}

/// Both `check-config` and `run` refuse `cfg` with exit `code`; `run`'s stderr.
fn refused_with(cfg: &std::path::Path, code: i32) -> String {
    for sub in [vec!["check-config", cfg.to_str().unwrap()], vec!["run", "--config", cfg.to_str().unwrap()]] {
        let out = piezod(&sub);
        assert_eq!(out.status.code(), Some(code), "{sub:?} should refuse");
        assert!(out.stdout.is_empty() || !String::from_utf8_lossy(&out.stdout).contains("active"));
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        if sub[0] == "run" {
            return err;
        }
    }
    unreachable!()
}

fn refused(cfg: &std::path::Path) -> String {
    refused_with(cfg, 1)
}

#[test]
fn bad_configs_are_refused_naming_the_field() {
    let err = refused(&config_replacing("typo", "taps = 101", "tapz = 101"));
    assert!(err.contains("tapz"), "{err}");
    let err = refused(&config_replacing("negative-rate", "sample_rate_hz = 4000.0", "sample_rate_hz = -4000.0"));
    assert!(err.contains("sample_rate_hz"), "{err}");
    // A stability gate that fails is "not stable": exit 2.
    let err = refused_with(
        &config_replacing(
            "criterion",
            "delay_variation_samples = 180",
            "delay_variation_samples = 180\ndelay_min_samples = 100\ndelay_max_samples = 9000",
        ),
        2,
    );
    assert!(err.contains("criterion") && err.contains("repetitive.delay"), "{err}");
}

#[test]
fn check_config_accepts_the_shipped_profile_and_says_what_would_run() {
    let out = piezod(&["check-config", PROFILE]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("HOLDS") && text.contains("would run: dvrc"), "{text}");
}

fn fault_run(kind: &str, extra: &str) -> serde_json::Value {
    let cfg = config(&format!("fault-{kind}"), &format!("[sim.fault]\nkind = \"{kind}\"\nat_s = 0.5\n{extra}"));
    let out = piezod(&["run", "--config", cfg.to_str().unwrap(), "--duration", "2", "--json"]);
    assert_eq!(out.status.code(), Some(3), "a fault must end in exit code 3");
    let s = json(&out);
    assert_eq!(s["final_state"], "fault");
    s
}

#[test]
fn injected_sensor_faults_drive_the_outputs_safe_and_keep_the_reason() {
    for (kind, extra, reason) in [
        ("nan-reading", "", "non-finite reading from the capacitive sensor"),
        ("encoder-jump", "jump_nm = 20000.0", "encoder jumped"),
        ("stuck-encoder", "", "encoder count unchanged"),
        ("encoder-disconnect", "", "encoder error: disconnected"),
    ] {
        let s = fault_run(kind, extra);
        let fault = s["fault"].as_str().unwrap();
        assert!(fault.contains(reason), "{kind}: {fault}");
        assert_eq!(s["final_volts"], serde_json::json!([0.0, 0.0, 0.0, 0.0]), "{kind}");
    }
}

#[test]
fn an_injected_dac_error_is_a_fault_with_its_reason() {
    // A DAC that rejects writes cannot be driven safe; the fault says why.
    let s = fault_run("dac-error", "");
    assert!(s["fault"].as_str().unwrap().contains("DAC error: disconnected"), "{s}");
}

#[test]
fn the_rt_thread_does_not_allocate_over_10_s_at_20_khz() {
    let cfg = config_replacing("20khz", "sample_rate_hz = 4000.0", "sample_rate_hz = 20000.0");
    let out = piezod(&["run", "--config", cfg.to_str().unwrap(), "--duration", "10.5", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let s = json(&out);
    assert!(s["cycles"].as_u64().unwrap() >= 200_000, "{s}");
    assert_eq!(s["rt_heap_allocations"], 0, "{s}");
}

#[test]
fn systemd_hears_ready_status_watchdog_and_stopping() {
    use std::os::unix::net::UnixDatagram;
    let path = std::env::temp_dir().join(format!("piezod-test-{}-notify.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let socket = UnixDatagram::bind(&path).unwrap();
    socket.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let cfg = config("notify", "");
    let out = common::command("piezod")
        .args(["run", "--config", arg(&cfg), "--duration", "3"])
        .env("NOTIFY_SOCKET", &path)
        .env("WATCHDOG_USEC", "1000000")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let mut messages = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = socket.recv(&mut buf) {
        messages.push(String::from_utf8_lossy(&buf[..n]).into_owned());
    }
    let _ = std::fs::remove_file(&path);
    let first = |m: &str| messages.iter().position(|x| x.starts_with(m));
    let ready = first("READY=1").expect("READY=1");
    assert!(first("STATUS=").is_some_and(|s| s > ready), "{messages:?}");
    assert!(messages.iter().any(|m| m.starts_with("STATUS=") && m.contains("active") && m.contains("rms")));
    // 1 s watchdog: pinged every 0.5 s while the loop runs, so several times in 3 s.
    assert!(messages.iter().filter(|m| *m == "WATCHDOG=1").count() >= 4, "{messages:?}");
    assert!(first("STOPPING=1").is_some_and(|s| s > ready));
}

#[test]
fn a_safe_voltage_the_device_cannot_output_is_refused_naming_both() {
    // The simulated DAC outputs 3–48 V: 0 V (daemon.safe_v) is out of its reach.
    let err = refused(&config_replacing("dac-range", "dac_min_v = 0.0", "dac_min_v = 3.0"));
    assert!(err.contains("daemon.safe_v = 0 V") && err.contains("[3, 48] V"), "{err}");
}

#[test]
fn an_injected_fault_is_one_structured_log_event_with_its_fields() {
    let cfg = config("fault-log", "[sim.fault]\nkind = \"nan-reading\"\nat_s = 0.5\n");
    let out = piezod(&["run", "--config", arg(&cfg), "--duration", "1.5", "--json"]);
    assert_eq!(out.status.code(), Some(3));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let faults: Vec<&str> = stderr.lines().filter(|l| l.contains("ERROR") && l.contains("FAULT")).collect();
    assert_eq!(faults.len(), 1, "one fault event:\n{stderr}");
    let line = faults[0];
    let instance = format!("instance=\"test-{}-fault-log\"", std::process::id());
    for field in
        [instance.as_str(), "k=", "t_ns=", "state=\"fault\"", "reason=non-finite reading from the capacitive sensor"]
    {
        assert!(line.contains(field), "{field} missing in: {line}");
    }
    // About 0.5 s at 4 kHz: the cycle the fault happened in.
    let k: u64 = line.split("k=").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
    assert!((1990..=2010).contains(&k), "k = {k}");
    // The state changes are events too.
    assert!(stderr.contains("state active → fault"), "{stderr}");
}
