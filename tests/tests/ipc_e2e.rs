//! piezod and its tools over iceoryx2: a subscriber that keeps up loses
//! nothing at 20 kHz; a subscriber killed and restarted leaves the loop alone
//! and resumes; a stalled subscriber loses batches on its side only.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{arg, config_with, piezoctl, spawn_run};
use iceoryx2::prelude::*;
use piezoctl::client::set::LearningFile;
use protocol::messages::{TelemetryBatch, service_name};

fn start_daemon(name: &str, rate: &str, seconds: &str) -> (Child, String) {
    let cfg = config_with(name, "sample_rate_hz = 4000.0", &format!("sample_rate_hz = {rate}"), "");
    let child = spawn_run(&cfg, seconds);
    // Until the services exist.
    let instance = format!("test-{}-{name}", std::process::id());
    common::wait_until_up(&instance);
    (child, instance)
}

fn record(instance: &str, seconds: &str) -> serde_json::Value {
    let out = piezoctl(&["record", "--instance", instance, "--duration", seconds]);
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)))
}

fn finish(child: Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
}

#[test]
fn a_subscriber_that_keeps_up_sees_no_gap_over_10_s_at_20_khz() {
    let (daemon, instance) = start_daemon("keeps-up", "20000.0", "13");
    let r = record(&instance, "10");
    assert_eq!(r["sequence_gaps"], 0, "{r}");
    assert_eq!(r["lost_samples"], 0, "{r}");
    // No gap and none lost is the exact property; how many of the 200,000
    // periods a loaded VM runs in 10 s is its scheduling (stalls are skipped,
    // not replayed), so the count only shows that the loop ran.
    assert!(r["samples"].as_u64().unwrap() > 100_000, "{r}");
    let s = finish(daemon);
    assert_eq!(s["telemetry_dropped"], 0, "{s}");
    assert_eq!(s["subscriber_lost_batches"], 0, "{s}");
    assert_eq!(s["rt_heap_allocations"], 0, "{s}");
    println!("telemetry latency p50 {} µs, p99 {} µs", r["latency_p50_us"], r["latency_p99_us"]);
}

#[test]
fn a_killed_subscriber_leaves_the_loop_alone_and_a_new_one_resumes() {
    let (daemon, instance) = start_daemon("killed", "4000.0", "9");
    let mut victim = Command::new(common::bin("piezoctl"))
        .args(["record", "--instance", &instance, "--duration", "30"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    victim.kill().unwrap(); // SIGKILL: no clean-up of its iceoryx2 resources
    victim.wait().unwrap();
    // The daemon releases the dead process's port within about a second
    // (until then it counts the batches its full buffer refuses).
    std::thread::sleep(Duration::from_millis(2500));
    let status: serde_json::Value =
        serde_json::from_slice(&piezoctl(&["status", "--instance", &instance, "--json"]).stdout).unwrap();
    assert_eq!(status["subscribers"], 0, "the dead subscriber was not cleaned up: {status}");
    let r = record(&instance, "3");
    assert_eq!(r["sequence_gaps"], 0, "{r}");
    assert!(r["samples"].as_u64().unwrap() >= 11_000, "{r}");
    let s = finish(daemon);
    assert_eq!(s["fault"], serde_json::Value::Null);
    assert_eq!(s["telemetry_dropped"], 0, "the RT ring never filled: {s}");
}

#[test]
fn a_stalled_subscriber_loses_batches_only_on_its_side() {
    let (daemon, instance) = start_daemon("stalled", "4000.0", "9");
    let node = protocol::iox::node(&instance).unwrap();
    let name: ServiceName = service_name(&instance, "telemetry").as_str().try_into().unwrap();
    let service = node.service_builder(&name).publish_subscribe::<TelemetryBatch>().open().unwrap();
    let slow = service.subscriber_builder().create().unwrap();
    // While `slow` takes nothing for 3 s, another subscriber records cleanly.
    let r = record(&instance, "3");
    assert_eq!(r["sequence_gaps"], 0, "{r}");
    let mut sequences = Vec::new();
    while let Some(b) = slow.receive().unwrap() {
        sequences.push(b.sequence);
    }
    // The batches it had no room for were not delivered to it: it holds
    // the oldest run since it subscribed (its buffer) plus the few batches
    // published while it drains (about one per ms), fewer than the
    // recorder received meanwhile — and the daemon counted the difference.
    let first_run = sequences.windows(2).take_while(|w| w[1] == w[0] + 1).count() + 1;
    assert!((1000..=1024).contains(&first_run), "{first_run} contiguous batches kept");
    let recorded = r["batches"].as_u64().unwrap() as usize;
    assert!(
        // (How many the recorder got in 3 s is this host's scheduling.)
        sequences.len() <= 1024 + 16 && sequences.len() < recorded,
        "{} kept, {recorded} recorded",
        sequences.len()
    );
    std::thread::sleep(Duration::from_millis(1500)); // the next status
    let status: serde_json::Value =
        serde_json::from_slice(&piezoctl(&["status", "--instance", &instance, "--json"]).stdout).unwrap();
    let lost = status["subscriber_lost_batches"].as_u64().unwrap() as usize;
    // ± 2: a send while the recorder attaches or leaves counts against the
    // smaller subscriber count.
    assert!(lost + sequences.len() + 2 >= recorded, "status counts {lost} lost: {status}");
    let s = finish(daemon);
    assert_eq!(s["telemetry_dropped"], 0, "the daemon lost nothing: {s}");
}

fn set(instance: &str, what: &[&str]) -> serde_json::Value {
    let mut args = vec!["set", "--instance", instance];
    args.extend_from_slice(what);
    serde_json::from_slice(&piezoctl(&args).stdout).unwrap()
}

/// One column of a recorded CSV, by its header name.
fn column<T: std::str::FromStr>(path: &std::path::Path, name: &str) -> Vec<T>
where
    T::Err: std::fmt::Debug,
{
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let i = lines.next().unwrap().split(',').position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    lines.map(|l| l.split(',').nth(i).unwrap().parse().unwrap()).collect()
}

/// Columns `k`, `r_nm`, `u_hz`, `delay_samples` of a recorded CSV.
fn read_csv(path: &std::path::Path) -> Vec<(u64, f64, f64, u32)> {
    let (k, r, u, n) = (column(path, "k"), column(path, "r_nm"), column(path, "u_hz"), column(path, "delay_samples"));
    k.into_iter().zip(r).zip(u).zip(n).map(|(((k, r), u), n)| (k, r, u, n)).collect()
}

#[test]
fn bad_requests_are_rejected_with_a_reason_and_change_nothing() {
    let (daemon, instance) = start_daemon("rejects", "4000.0", "8");
    std::thread::sleep(Duration::from_secs(1));
    let nan = set(&instance, &["feedback-gain", "NaN"]);
    assert_eq!((nan["accepted"].as_bool(), nan["code"].as_u64()), (Some(false), Some(3)), "{nan}");
    let unstable = set(&instance, &["feedback-gain", "1.0"]);
    assert_eq!(unstable["code"], 5, "{unstable}");
    assert!(unstable["reason"].as_str().unwrap().contains("unstable"));
    let too_wide = set(&instance, &["delay-range", "100", "9000"]);
    assert_eq!(too_wide["code"], 4, "{too_wide}");
    let short_q = set(&instance, &["q-filter", "--cutoff-hz", "150", "--taps", "99"]);
    assert_eq!(short_q["code"], 9, "a Q of another length must be refused: {short_q}");
    let tripled_l = set(&instance, &["learning-filter", arg(&learning_file("tripled", 3.0))]);
    assert_eq!(tripled_l["code"], 6, "criterion (8) with L·3 must refuse: {tripled_l}");
    // A wider Q is still safe for the designed [m, M], not for a wide range.
    assert_eq!(set(&instance, &["q-filter", "--cutoff-hz", "300"])["accepted"], true);
    let wide = set(&instance, &["delay-range", "56", "3238"]);
    assert_eq!(wide["code"], 6, "criterion (8) must refuse [56, 3238] with this Q: {wide}");
    // The loop runs on the designed range [3058, 3238] as before.
    let out = std::env::temp_dir().join(format!("piezod-test-{}-rejects.csv", std::process::id()));
    let r = record_to(&instance, "2", &out);
    assert_eq!(r["lost_samples"], 0);
    let rows = read_csv(&out);
    assert!(rows.iter().all(|&(_, _, _, n)| (3058..=3238).contains(&n)), "delay left the designed range");
    let s = finish(daemon);
    assert_eq!(s["fault"], serde_json::Value::Null);
    assert_eq!(s["changes_applied"], 1, "only the accepted Q reached the loop: {s}");
}

/// The `flags` column of a recorded CSV.
fn flags(path: &std::path::Path) -> Vec<u32> {
    column(path, "flags")
}

/// The designed L of the profile as `piezoctl design --export-learning`
/// writes it, its numerator scaled by `gain`.
fn learning_file(name: &str, gain: f64) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("piezod-test-{}-{name}-l.toml", std::process::id()));
    let out = piezoctl(&["design", "--config", common::PROFILE, "--export-learning", arg(&path)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut l: LearningFile = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    l.num.iter_mut().for_each(|b| *b *= gain);
    std::fs::write(&path, toml::to_string(&l).unwrap()).unwrap();
    path
}

fn record_to(instance: &str, seconds: &str, out: &std::path::Path) -> serde_json::Value {
    let o = piezoctl(&["record", "--instance", instance, "--duration", seconds, "--out", out.to_str().unwrap()]);
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn valid_changes_take_effect_at_the_next_safe_point_without_a_jump() {
    let (daemon, instance) = start_daemon("accepts", "4000.0", "9");
    std::thread::sleep(Duration::from_secs(3));
    let out = std::env::temp_dir().join(format!("piezod-test-{}-accepts.csv", std::process::id()));
    let recorder = {
        let (instance, out) = (instance.clone(), out.clone());
        std::thread::spawn(move || record_to(&instance, "3", &out))
    };
    std::thread::sleep(Duration::from_millis(1200));
    assert_eq!(set(&instance, &["feedback-gain", "2.85e-3"])["accepted"], true);
    // The designed L, exported and loaded back: close enough to the new T's
    // inverse for criterion (8); the pending gain waits for it instead.
    let designed = set(&instance, &["learning-filter", arg(&learning_file("designed", 1.0))]);
    assert_eq!(designed["accepted"], true, "{designed}");
    assert_eq!(set(&instance, &["velocity", "12"])["accepted"], true);
    let r = recorder.join().unwrap();
    assert_eq!(r["lost_samples"], 0, "{r}");
    let rows = read_csv(&out);
    // The reference slope goes from 10 to 12 µm/s (per sample at 4 kHz: 2.5 → 3 nm).
    let slope = |w: &[(u64, f64, f64, u32)]| (w[w.len() - 1].1 - w[0].1) / (w.len() - 1) as f64;
    assert!((slope(&rows[..1000]) - 2.5).abs() < 1e-6, "{}", slope(&rows[..1000]));
    let tail = &rows[rows.len() - 1000..];
    assert!((slope(tail) - 3.0).abs() < 1e-6, "{}", slope(tail));
    // No jump in u where a change takes over: the L staging starts and ends
    // (flag 8's edges; the gain switches with L) and the slope changes. Each
    // step of u around them stays within the largest step before the first
    // one (the P-path step is |Δk|·|e| ≈ 10⁻⁴ Hz). Only the switch samples
    // are compared: later, at 12 µm/s, u legitimately moves faster and RC
    // relearns, and the largest step over seconds says nothing about a jump.
    let recorded_flags = flags(&out);
    let flag_edges = recorded_flags.windows(2).enumerate().filter(|(_, f)| (f[0] ^ f[1]) & 8 != 0).map(|(i, _)| i + 1);
    let slope_change = rows.windows(3).position(|w| ((w[2].1 - w[1].1) - (w[1].1 - w[0].1)).abs() > 0.1).map(|i| i + 1);
    let switches = flag_edges.chain(slope_change).collect::<Vec<_>>();
    assert_eq!(switches.len(), 3, "staging, takeover and the new slope: {switches:?}");
    let step = |i: usize| (rows[i + 1].2 - rows[i].2).abs();
    let first = *switches.iter().min().unwrap();
    let before = (0..first - 2).map(step).fold(0.0, f64::max);
    for &i in &switches {
        let at = (i - 2..i + 2).map(step).fold(0.0, f64::max);
        assert!(at <= before, "u stepped by {at} Hz at sample {i}, at most {before} Hz before any change");
    }
    // The gain waited for its redesigned L to settle (flag 8), then both switched.
    let staged = recorded_flags.iter().map(|f| f & 8 != 0).collect::<Vec<_>>();
    assert!(staged.iter().any(|&s| s), "the new L was never staged");
    assert!(!staged[staged.len() - 1], "the new L never took over");
    assert_eq!(finish(daemon)["changes_applied"], 3, "gain, L and velocity");
}

/// Rows `(k, r_nm, e_nm, flags)` of a recorded CSV.
fn read_motion(path: &std::path::Path) -> Vec<(u64, f64, f64, u32)> {
    let (k, r, e) = (column(path, "k"), column(path, "r_nm"), column(path, "e_nm"));
    k.into_iter().zip(r).zip(e).zip(flags(path)).map(|(((k, r), e), f)| (k, r, e, f)).collect()
}

#[test]
fn a_setpoint_is_reached_and_held_and_motion_resumes_with_rc_relearning() {
    let (daemon, instance) = start_daemon("setpoint", "4000.0", "10");
    std::thread::sleep(Duration::from_secs(2));
    let out = std::env::temp_dir().join(format!("piezod-test-{}-setpoint.csv", std::process::id()));
    record_to(&instance, "0.3", &out);
    let here = read_motion(&out).last().unwrap().1;
    // 3 µm ahead at 10 µm/s: there in 0.3 s, then held.
    let target = (here + 3000.0).round();
    let reply = set(&instance, &["setpoint", &target.to_string(), "--wait-on-target", "--timeout", "3"]);
    assert_eq!((&reply["accepted"], &reply["on_target"]), (&true.into(), &true.into()), "{reply}");
    assert!(reply["waited_s"].as_f64().unwrap() >= 0.25, "3 µm at 10 µm/s take 0.3 s: {reply}");
    record_to(&instance, "1.5", &out);
    let rows = read_motion(&out);
    let held = &rows[rows.len() - 1000..];
    assert!(held.iter().all(|&(_, r, _, _)| r == target), "the reference must hold {target} nm");
    let worst = held.iter().map(|&(_, _, e, _)| e.abs()).fold(0.0, f64::max);
    assert!(worst < 10.0, "holding with feedback alone, |e| ≤ {worst} nm");
    let on_target = protocol::messages::FLAG_ON_TARGET_X;
    assert!(held.iter().all(|&(_, _, _, f)| f & on_target != 0), "inside the 10 nm window, held: on target");
    assert!(held.iter().all(|&(_, _, _, f)| f & 1 == 0), "RC is off while α stands still");
    // Moving again: RC relearns.
    assert_eq!(set(&instance, &["velocity", "10"])["accepted"], true);
    record_to(&instance, "1.5", &out);
    let rows = read_motion(&out);
    assert!(rows[rows.len() - 1].3 & 1 == 1, "RC active again once the stage moves");
    assert!(rows[rows.len() - 1].1 > target + 10_000.0 * 1.0, "the ramp continues from the setpoint");
    finish(daemon);
}

#[test]
fn a_cleared_fault_returns_to_active_from_where_the_stage_stands() {
    let extra = "[sim.fault]\nkind = \"encoder-jump\"\nat_s = 1.0\njump_nm = 20000.0";
    let cfg = config_with("clear", "", "", extra);
    let daemon = spawn_run(&cfg, "7");
    let instance = format!("test-{}-clear", std::process::id());
    let faulted = |s: &serde_json::Value| s["line"].to_string().contains("fault");
    let s = common::wait_for_status(&instance, Duration::from_secs(6), faulted);
    assert!(faulted(&s), "the injected jump must fault the loop: {s}");
    // A change in Fault is taken, and the answer says it waits for the clear.
    let held = set(&instance, &["velocity", "11"]);
    assert_eq!(held["accepted"], true, "{held}");
    assert!(held["reason"].as_str().unwrap().contains("acts after clear-fault"), "{held}");
    let reply = set(&instance, &["clear-fault"]);
    assert_eq!(reply["accepted"], true, "{reply}");
    std::thread::sleep(Duration::from_millis(2500));
    let line = common::status(&instance).expect("the daemon answers its status")["line"].to_string();
    assert!(line.contains("active"), "{line}");
    let s = finish(daemon);
    assert_eq!(s["fault"], serde_json::Value::Null, "{s}");
    assert_eq!(s["faults_cleared"], 1, "{s}");
    assert!(s["rms_error_last_interval_nm"].as_f64().unwrap() < 200.0, "control resumed: {s}");
}
