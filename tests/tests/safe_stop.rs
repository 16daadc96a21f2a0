//! Every way of ending reaches the safe stop:
//! each terminating signal, a closed stdout, a stall of the whole process.
//! Against the simulator, on whatever latency this host gives: these prove
//! the logic of the stop and of the catch-up bound, not hardware timing.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::io::Read as _;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{arg, config, config_replacing, json, spawn_run};

fn kill(pid: u32, signal: &str) {
    let status = Command::new("kill").args([&format!("-{signal}"), &pid.to_string()]).status().unwrap();
    assert!(status.success(), "kill -{signal}");
}

#[test]
fn every_terminating_signal_ramps_to_the_safe_outputs_and_exits_0() {
    // Every signal that ends a process by default and can be caught; the
    // real-time ones at both ends and between.
    let named = [
        "HUP", "QUIT", "USR1", "USR2", "TERM", "INT", "ALRM", "VTALRM", "PROF", "PWR", "XCPU", "IO", "STKFLT", "SYS",
        "TRAP",
    ];
    // kill(1) takes the real-time ones by number.
    let (rtmin, rtmax) = (libc::SIGRTMIN(), libc::SIGRTMAX());
    let realtime = [rtmin, rtmin + 7, rtmax - 3, rtmax].map(|n| n.to_string());
    let signals: Vec<&str> = named.into_iter().chain(realtime.iter().map(String::as_str)).collect();
    // Four daemons at a time: this host has two cores.
    for batch in signals.chunks(4) {
        let daemons: Vec<_> = batch.iter().map(|sig| spawn_run(&config(&format!("signal-{sig}"), ""), "20")).collect();
        std::thread::sleep(Duration::from_millis(2000));
        let sent = Instant::now();
        for (daemon, signal) in daemons.iter().zip(batch) {
            kill(daemon.id(), signal);
        }
        for (daemon, signal) in daemons.into_iter().zip(batch) {
            let out = daemon.wait_with_output().unwrap();
            let took = sent.elapsed();
            assert_eq!(out.status.code(), Some(0), "{signal}: a safe stop, not death by signal");
            let s = json(&out);
            assert_eq!(s["final_state"], "stopped", "{signal}");
            assert_eq!(s["final_volts"], serde_json::json!([0.0, 0.0, 0.0, 0.0]), "{signal}");
            assert!(took < Duration::from_secs(4), "{signal}: stopped in {took:?}");
        }
    }
}

#[test]
fn sigxfsz_is_caught_and_does_not_end_the_run() {
    let cfg = config("signal-xfsz", "");
    let daemon = spawn_run(&cfg, "3");
    std::thread::sleep(Duration::from_millis(1500));
    kill(daemon.id(), "XFSZ");
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "SIGXFSZ neither kills nor stops the run");
    let s = json(&out);
    assert_eq!(s["final_state"], "stopped");
    assert!(s["run_time_s"].as_f64().unwrap() > 2.9, "it ran its full duration: {s}");
}

#[test]
fn a_closed_stdout_changes_nothing_but_the_output() {
    // `piezod run | head -n 1`: the live line's write fails with EPIPE
    // from the second line on; before, that was a panic and an abort (134).
    let cfg = config("closed-stdout", "");
    let mut daemon = common::command("piezod")
        .args(["run", "--config", arg(&cfg), "--duration", "3"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first = [0u8; 16];
    daemon.stdout.take().unwrap().read_exact(&mut first).unwrap();
    // The pipe's read end is dropped here: every later write fails.
    let status = daemon.wait().unwrap();
    assert_eq!(status.code(), Some(0), "the run ends as it would have, with a safe stop");
}

#[test]
fn a_second_and_third_signal_during_the_ramp_do_not_cut_it_short() {
    // A double Ctrl-C, then a TERM: the 2 s ramp runs to its end and the
    // legs reach the safe outputs (only SIGKILL ends piezod without it).
    let cfg = config_replacing("second-signal", "stop_ramp_s = 0.1", "stop_ramp_s = 2.0");
    let daemon = spawn_run(&cfg, "20");
    std::thread::sleep(Duration::from_millis(1500));
    let sent = Instant::now();
    kill(daemon.id(), "INT");
    std::thread::sleep(Duration::from_millis(200));
    kill(daemon.id(), "INT");
    std::thread::sleep(Duration::from_millis(200));
    kill(daemon.id(), "TERM");
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert!(sent.elapsed() >= Duration::from_millis(1900), "the ramp ran: {:?}", sent.elapsed());
    let s = json(&out);
    assert_eq!(s["final_state"], "stopped");
    assert_eq!(s["final_volts"], serde_json::json!([0.0, 0.0, 0.0, 0.0]));
}

/// Runs `cfg` for `seconds`, stopping the whole process for 2 s after 1 s.
fn run_with_a_stall(cfg: &std::path::Path, instance: &str, seconds: &str, require_rt: bool) -> serde_json::Value {
    let mut args = vec!["run", "--config", arg(cfg), "--duration", seconds, "--json"];
    if require_rt {
        args.push("--require-rt");
    }
    let daemon = common::daemon_command(cfg).args(&args).stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap();
    // The stall must hit the running loop, not a start-up a busy host slowed.
    common::wait_until_up(instance);
    std::thread::sleep(Duration::from_millis(300));
    kill(daemon.id(), "STOP");
    std::thread::sleep(Duration::from_millis(2000));
    kill(daemon.id(), "CONT");
    json(&daemon.wait_with_output().unwrap())
}

#[test]
fn a_stall_is_skipped_not_replayed_and_with_require_rt_is_a_fault_at_once() {
    // Once, a 2 s stall replayed ~8000 cycles back to back.
    let instance = |name: &str| format!("test-{}-{name}", std::process::id());
    let s = run_with_a_stall(&config("stall", ""), &instance("stall"), "6", false);
    let skipped = s["skipped_periods"].as_u64().unwrap();
    assert!(skipped > 7000, "the ~8000 stalled periods are skipped: {s}");
    assert_eq!(s["fault"], serde_json::Value::Null, "the simulator is not hurt by a stall: {s}");
    // With --require-rt the first wake-up after the stall faults; no stale
    // cycles run first (ordinary overruns may not fault first on a busy host).
    // (--require-rt also needs the RT thread pinned: CPU 1 of this host's.)
    let cfg =
        config_replacing("stall-rt", "max_consecutive_overruns = 10", "max_consecutive_overruns = 10000\nrt_cpu = 1");
    let s = run_with_a_stall(&cfg, &instance("stall-rt"), "6", true);
    let fault = s["fault"].as_str().unwrap_or_default();
    assert!(fault.contains("periods late"), "{s}");
    assert_eq!(s["final_volts"], serde_json::json!([0.0, 0.0, 0.0, 0.0]));
}

/// The iceoryx2 files of `instance` in the runtime directory and /dev/shm.
fn iceoryx2_files(instance: &str) -> Vec<String> {
    let dir = protocol::runtime::runtime_dir();
    let root = protocol::runtime::iceoryx2_root(&dir);
    let stem = protocol::runtime::instance_stem(instance);
    [root.join("services"), root.join("nodes"), std::path::PathBuf::from("/dev/shm")]
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flat_map(|entries| entries.flatten().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|name| name.starts_with(&stem))
        .collect()
}

#[test]
fn a_killed_daemon_is_restarted_on_the_same_instance_and_its_leftovers_are_swept() {
    let cfg = config("killed", "");
    let instance = format!("test-{}-killed", std::process::id());
    let first = spawn_run(&cfg, "20");
    // Up (its services made), not a fixed time: a loaded host starts late.
    common::wait_until_up(&instance);
    let prefix =
        std::fs::read_to_string(protocol::runtime::prefix_file(&protocol::runtime::runtime_dir(), &instance)).unwrap();
    kill(first.id(), "KILL");
    let _ = first.wait_with_output();
    assert!(iceoryx2_files(&instance).iter().any(|f| f.starts_with(&prefix)), "SIGKILL leaves files behind");
    // The lock died with the process: the same instance starts again.
    let second = spawn_run(&cfg, "4");
    // The sweep comes at its start, before its services answer.
    common::wait_until_up(&instance);
    let left: Vec<String> = iceoryx2_files(&instance).into_iter().filter(|f| f.starts_with(&prefix)).collect();
    assert!(left.is_empty(), "the restart sweeps the killed run's files: {left:?}");
    let s = json(&second.wait_with_output().unwrap());
    assert_eq!(s["final_state"], "stopped", "{s}");
}

#[test]
fn require_rt_refuses_an_unpinned_rt_thread() {
    // The profile leaves daemon.rt_cpu unset and this test's process may
    // run on every CPU: not real time, so --require-rt does not run the loop.
    if std::thread::available_parallelism().map_or(1, usize::from) < 2 {
        println!("one CPU: every thread is pinned to it; nothing to refuse");
        return;
    }
    let cfg = config("unpinned", "");
    let out = common::piezod(&["run", "--config", arg(&cfg), "--duration", "2", "--require-rt", "--json"]);
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(!out.status.success(), "{text}");
    assert!(text.contains("not pinned to one CPU"), "{text}");
}
