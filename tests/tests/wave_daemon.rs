//! A wave table on a running piezod (simulated nanopositioner at 20 kHz):
//! `piezoctl wave load|show|start|stop` over iceoryx2. The daemon checks
//! the wave itself (a wave beyond the travel or with a finite cycle count
//! is refused with its reason, nothing loaded), plays it as the IIC's
//! reference — the recorded reference is the raster's line, period for
//! period, and the recorded digital lines carry its pixel, line and frame
//! clocks — learns it, refuses a triangle while it plays, and stops it at
//! the end of its period without a fault, every line low.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::time::Duration;

use protocol::messages::{LINE_FRAME_CLOCK, LINE_LINE_CLOCK, LINE_PIXEL_CLOCK};

use common::{IIC_PROFILE, arg, piezoctl, profile_with, spawn_run, wait_for_status as wait};

const RASTER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/waves/raster-64.toml");

/// Exit code, stdout and stderr of a piezoctl call.
fn run(args: &[&str]) -> (Option<i32>, String, String) {
    let out = piezoctl(args);
    let text = |b: &[u8]| String::from_utf8_lossy(b).trim().to_string();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

/// `signals` of `instance` for `seconds`, recorded by the data recorder
/// into `csv` and read back: the file's groups (`/x`, `/loop`).
fn record(
    instance: &str,
    signals: &str,
    seconds: &str,
    csv: &std::path::Path,
) -> piezoctl::client::recording::read::Recorded {
    let (code, rec, err) =
        run(&["record", "--instance", instance, "--signals", signals, "--duration", seconds, "--out", arg(csv)]);
    assert_eq!(code, Some(0), "{rec} {err}");
    piezoctl::client::recording::read::read_csv(csv).unwrap()
}

fn wave(instance: &str, what: &[&str]) -> (Option<i32>, String, String) {
    let mut args = vec!["wave", "--instance", instance];
    args.extend_from_slice(what);
    run(&args)
}

#[test]
fn a_raster_loaded_and_started_is_learned_refused_waves_change_nothing_and_a_stop_holds() {
    let name = "wave";
    let cfg = profile_with(IIC_PROFILE, name, "", "", "");
    let daemon = spawn_run(&cfg, "35");
    let instance = format!("test-{}-{name}", std::process::id());
    let i = instance.as_str();
    let learning = |s: &serde_json::Value| s["iic_state"] == 1 && s["iic_iteration"].as_u64().unwrap() >= 2;
    wait(i, Duration::from_secs(20), learning);

    let (code, _, err) = wave(i, &["show"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no wave is loaded"), "{err}");

    // Refused by the daemon, each with its reason; nothing is loaded.
    let dir = std::env::temp_dir().join(format!("piezod-test-{}-waves", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // `text` written to `name` in `dir` and loaded: exit 2, and its stderr.
    let refused = |name: &str, text: &str| {
        let file = dir.join(name);
        std::fs::write(&file, text).unwrap();
        let (code, _, err) = wave(i, &["load", "--file", arg(&file)]);
        assert_eq!(code, Some(2), "{err}");
        err
    };
    let err = refused(
        "far.toml",
        "[x]\nsegments = [{ kind = \"sine\", amplitude_nm = 9500.0, frequency_hz = 50.0, duration_s = 0.1 }]\n",
    );
    assert!(err.contains("x segment 1 (sine): reaches") && err.contains("outside the travel"), "{err}");
    let err = refused(
        "counted.toml",
        "cycles = 3\n[x]\nsegments = [{ kind = \"line\", from_nm = 0.0, to_nm = 0.0, duration_s = 0.1 }]\n",
    );
    assert!(err.contains("cycles must be 0"), "{err}");
    assert_eq!(wave(i, &["show"]).0, Some(2), "a refused wave is not loaded");

    let (code, out, err) = wave(i, &["load", "--file", RASTER]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("x over 384 cycles") && out.contains("raster 64x64"), "{out}");
    let (code, out, _) = wave(i, &["show"]);
    assert_eq!((code, out.ends_with("not playing")), (Some(0), true), "{out}");
    let (code, out, err) = wave(i, &["start"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("3840 cycles a trial") && out.contains("identified on its bins first"), "{out}");
    let (code, triangle, _) = run(&["set", "--instance", i, "triangle", "1000"]);
    assert_eq!(code, Some(2));
    assert!(triangle.contains("\"code\":7") && triangle.contains("a wave plays"), "{triangle}");

    // Identified on the wave's trial (20 trials of 0.19 s), then learned.
    let learned = wait(i, Duration::from_secs(20), |s| {
        learning(s) && s["iic_trial_samples"] == 3840 && s["iic_iteration"].as_u64().unwrap() >= 10
    });
    let rms = learned["iic_trial_rms_nm"].as_f64().unwrap();
    assert!(rms < 3.0, "the raster's line is learned to a few nm: {learned}");
    let (_, out, _) = wave(i, &["show"]);
    assert!(out.ends_with("; playing"), "{out}");

    // The played reference is the raster's line: ±3 µm, repeating every 384 cycles.
    let csv = dir.join("r.csv");
    let file = record(i, "r_nm", "0.1", &csv);
    let r = &file.groups["/x"].values["r_nm"];
    assert_eq!(r.len(), 2000);
    let (lo, hi) = r.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    assert!((lo + 3000.0).abs() < 1e-6 && (hi - 3000.0).abs() < 1e-6, "{lo} {hi}");
    assert!(r.windows(385).all(|w| (w[0] - w[384]).abs() < 1e-9), "one line a period");

    // The scan clocks on the digital lines, as the recorder saw the device take
    // them: 4096 pixel and 64 line pulses in every whole frame (1.23 s each).
    let csv = dir.join("lines.csv");
    let file = record(i, "lines", "3", &csv);
    let bits: Vec<u32> = file.groups["/loop"].values["lines"].iter().map(|&v| v as u32).collect();
    let rising = |line: u32, w: &[u32]| u32::from(w[1] & line != 0 && w[0] & line == 0);
    let frames: Vec<usize> = (1..bits.len()).filter(|&k| rising(LINE_FRAME_CLOCK, &bits[k - 1..=k]) == 1).collect();
    assert!(frames.len() >= 2, "{} frame pulses in 3 s", frames.len());
    for f in frames.windows(2) {
        let count = |line| (f[0]..f[1]).map(|k| rising(line, &bits[k - 1..=k])).sum::<u32>();
        assert_eq!((count(LINE_PIXEL_CLOCK), count(LINE_LINE_CLOCK)), (4096, 64), "frame from cycle {}", f[0]);
        assert_eq!(f[1] - f[0], 64 * 384, "a frame is 64 lines of 384 cycles");
    }

    // Stopped at the end of its period: held where the wave starts, no fault.
    let (code, out, err) = wave(i, &["stop"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("stops at the end of its period"), "{out}");
    let held = wait(i, Duration::from_secs(5), |s| s["on_target"] == serde_json::json!(["x"]));
    assert_eq!((&held["on_target"], &held["fault"]), (&serde_json::json!(["x"]), &serde_json::json!("")), "{held}");
    let (_, out, _) = wave(i, &["show"]);
    assert!(out.ends_with("not playing"), "{out}");
    // Where it holds: the wave's start, the raster's corner.
    let csv = dir.join("held.csv");
    let file = record(i, "r_nm,lines", "0.05", &csv);
    let r = &file.groups["/x"].values["r_nm"];
    assert!(r.iter().all(|&v| (v + 3000.0).abs() < 1e-6), "held at −3 µm: {:?}", &r[..3]);
    assert!(file.groups["/loop"].values["lines"].iter().all(|&b| b == 0.0), "no wave: every line low");

    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stdout));
    let report = common::json(&out);
    assert_eq!(report["fault"], serde_json::Value::Null, "{report}");
    assert_eq!(report["rt_heap_allocations"], 0, "a wave's buffers are swapped in, never allocated: {report}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A nanopositioner instance `name` running for `seconds`, learning (the
/// profile's 5 µm, 50 Hz triangle plays once the identification is done).
fn learning(name: &str, seconds: &str) -> (std::process::Child, String) {
    let cfg = profile_with(IIC_PROFILE, name, "", "", "");
    let daemon = spawn_run(&cfg, seconds);
    let instance = format!("test-{}-{name}", std::process::id());
    wait(&instance, Duration::from_secs(20), |s| s["iic_state"] == 1);
    (daemon, instance)
}

/// `piezoctl set --instance I what…`: exit code and stdout.
fn steer(instance: &str, what: &[&str]) -> (Option<i32>, String) {
    let mut args = vec!["set", "--instance", instance];
    args.extend_from_slice(what);
    let (code, out, _) = run(&args);
    (code, out)
}

#[test]
fn position_distance_pulses_land_within_one_cycles_travel_of_their_thresholds_and_stop_when_off() {
    let (daemon, instance) = learning("distance", "20");
    let i = instance.as_str();
    let set = |what: &[&str]| steer(i, what);
    let (code, out) = set(&["trigger-distance", "1", "-4000", "500", "4000"]);
    assert_eq!(code, Some(2), "line 1 is the line clock's: {out}");
    assert!(out.contains("0–2 carry the scan clocks"), "{out}");
    let (code, out) = set(&["trigger-distance", "3", "-4000", "500", "4000"]);
    assert_eq!(code, Some(0), "{out}");

    let dir = std::env::temp_dir().join(format!("piezod-test-{}-distance", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("d.csv");
    let file = record(i, "r_nm,lines", "0.2", &csv);
    let (r, bits) = (&file.groups["/x"].values["r_nm"], &file.groups["/loop"].values["lines"]);
    let high = |k: usize| (bits[k] as u32) & 8 != 0;
    // 1 µm/ms at 20 kHz: 50 nm a cycle.
    let travel = 5000.0 * 4.0 * 50.0 / 20_000.0;
    let mut pulses = 0;
    for k in 1..r.len() {
        if high(k) && !high(k - 1) {
            pulses += 1;
            let threshold = (r[k] / 500.0).floor() * 500.0;
            assert!(r[k] - threshold < travel + 1e-6 && r[k] > r[k - 1], "a pulse at r = {} nm, rising", r[k]);
        }
    }
    // Ten periods, 17 thresholds (−4000 to 4000) passed on each rising half.
    assert!((168..=172).contains(&pulses), "{pulses} pulses in 10 periods");

    let (code, out) = set(&["trigger-off", "3"]);
    assert_eq!(code, Some(0), "{out}");
    std::thread::sleep(Duration::from_millis(100));
    let file = record(i, "lines", "0.1", &csv);
    let bits = &file.groups["/loop"].values["lines"];
    assert!(bits.iter().all(|&b| b == 0.0), "off: the line stays low");
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn band_and_on_target_lines_agree_with_the_position_and_the_on_target_flag_cycle_for_cycle() {
    let (daemon, instance) = learning("band", "25");
    let i = instance.as_str();
    let set = |what: &[&str]| steer(i, what);
    let (code, out) = set(&["trigger-band", "4", "10", "10"]);
    assert_eq!(code, Some(2), "an empty band is refused: {out}");
    assert!(out.contains("min below max"), "{out}");
    for what in [&["triangle", "0"][..], &["trigger-band", "4", "-1000", "1000"], &["trigger-on-target", "5"]] {
        let (code, out) = set(what);
        assert_eq!(code, Some(0), "{what:?}: {out}");
    }
    let (code, out) = set(&["on-target", "5", "0.002"]);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("on-target line 5 too"), "the line follows the new window: {out}");
    std::thread::sleep(Duration::from_millis(400));

    // Held at 0, then a step to 2 µm while recording: out of the band, off
    // target while it ramps, on target again once settled.
    let dir = std::env::temp_dir().join(format!("piezod-test-{}-band", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("b.csv");
    let step = std::thread::spawn({
        let i = instance.clone();
        move || {
            std::thread::sleep(Duration::from_millis(50));
            steer(&i, &["setpoint", "2000"])
        }
    });
    let file = record(i, "y_nm,on_target,lines", "0.6", &csv);
    assert_eq!(step.join().unwrap().0, Some(0));
    let (y, on) = (&file.groups["/x"].values["y_nm"], &file.groups["/x"].values["on_target"]);
    let bits: Vec<u32> = file.groups["/loop"].values["lines"].iter().map(|&b| b as u32).collect();
    let edges = |line: u32| {
        let high: Vec<bool> = bits.iter().map(|b| b & (1 << line) != 0).collect();
        let rises = high.windows(2).filter(|w| !w[0] && w[1]).count();
        (rises, high.windows(2).filter(|w| w[0] && !w[1]).count(), high)
    };
    let (_, band_falls, band) = edges(4);
    let (target_rises, target_falls, target) = edges(5);
    for k in 0..y.len() {
        assert_eq!(band[k], (-1000.0..=1000.0).contains(&y[k]), "cycle {k}: the band line at y = {} nm", y[k]);
        assert_eq!(target[k], on[k] == 1.0, "cycle {k}: the on-target line and flag");
    }
    assert!(band_falls >= 1 && target_falls >= 1 && target_rises >= 1, "the step left the band and target");
    assert!(target[0] && target[y.len() - 1], "on target before and after the step");

    // A window tighter than the noise: the line follows it and stays low.
    assert_eq!(set(&["on-target", "0.001", "0.01"]).0, Some(0));
    std::thread::sleep(Duration::from_millis(50));
    let file = record(i, "on_target,lines", "0.1", &csv);
    let bits = &file.groups["/loop"].values["lines"];
    assert!(bits.iter().all(|&b| (b as u32) & 32 == 0), "never on target in 1 pm: the line stays low");
    assert!(file.groups["/x"].values["on_target"].iter().all(|&v| v == 0.0));
    for line in ["4", "5"] {
        assert_eq!(set(&["trigger-off", line]).0, Some(0));
    }
    std::thread::sleep(Duration::from_millis(50));
    let file = record(i, "lines", "0.05", &csv);
    assert!(file.groups["/loop"].values["lines"].iter().all(|&b| b == 0.0), "off: every line low");
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let report = common::json(&out);
    assert_eq!(report["rt_heap_allocations"], 0, "triggers and recordings on the RT thread: {report}");
    std::fs::remove_dir_all(&dir).unwrap();
}
