//! The flight recorder end to end: piezod records every cycle in every
//! state, dumps on a fault and at a clean stop, and `piezoctl replay`
//! re-runs the recording bit for bit — through changes applied mid-run, a
//! fault, a cleared fault and the stop ramp. The simulator's physics is
//! stepped per cycle, so these runs prove the recorder and replay logic,
//! not a real device's timing.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{IIC_PROFILE, arg, config, json, piezoctl, profile_with, spawn_run};

fn dumps_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("piezod-test-dumps-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn blackbox_section(dir: &Path) -> String {
    window_section(dir, 20.0)
}

/// A recorder keeping `seconds`, dumping at the stop too.
fn window_section(dir: &Path, seconds: f64) -> String {
    format!("[blackbox]\nseconds = {seconds}\ndump_on_stop = true\ndir = \"{}\"\n", dir.display())
}

fn set(instance: &str, what: &[&str]) {
    let out = piezoctl(&[&["set", "--instance", instance], what].concat());
    assert!(out.status.success(), "set {what:?}: {}", String::from_utf8_lossy(&out.stdout));
}

fn replay(dump: &str, extra: &[&str]) -> (Option<i32>, serde_json::Value) {
    let out = piezoctl(&[&["replay", dump, "--json"], extra].concat());
    (out.status.code(), json(&out))
}

fn instance(name: &str) -> String {
    format!("test-{}-{name}", std::process::id())
}

/// A 7 s walking-piezo run: a velocity and a gain change, a NaN on the
/// sensor at 3 s (a fault), cleared at 4.5 s, then the stop ramp.
fn walking_run(name: &str) -> (serde_json::Value, PathBuf) {
    let dir = dumps_dir(name);
    let fault = "[sim.fault]\nkind = \"nan-reading\"\nat_s = 3.0\nduration_s = 0.2\n";
    let cfg = config(name, &format!("{fault}{}", blackbox_section(&dir)));
    let child = spawn_run(&cfg, "9");
    let instance = instance(name);
    // On the run's own clock, not the wall's: a loaded host starts late and
    // skips stalled periods.
    common::wait_until_up(&instance);
    std::thread::sleep(Duration::from_millis(500));
    set(&instance, &["velocity", "12"]);
    set(&instance, &["feedback-gain", "3.0e-3"]);
    let s = common::wait_for_status(&instance, Duration::from_secs(8), |s| s["state"] == 3);
    assert_eq!(s["state"], 3, "no fault at 3 s: {s}");
    std::thread::sleep(Duration::from_millis(300));
    set(&instance, &["clear-fault"]);
    std::thread::sleep(Duration::from_millis(500));
    let copy = dir.join("saved.blackbox");
    let saved = piezoctl(&["blackbox", "save", "--instance", &instance, "--out", arg(&copy)]);
    assert!(saved.status.success(), "{}", String::from_utf8_lossy(&saved.stderr));
    let out = child.wait_with_output().unwrap();
    (json(&out), copy)
}

#[test]
fn a_run_with_changes_a_fault_and_a_stop_replays_identical() {
    let (s, saved) = walking_run("bb-walk");
    assert_eq!(s["final_state"], "stopped", "{s}");
    assert_eq!(s["faults_cleared"], 1);
    assert_eq!(s["rt_heap_allocations"], 0, "the RT thread allocated with the recorder on");
    assert_eq!(s["blackbox_incomplete_from"], serde_json::Value::Null);
    let dumps: Vec<&str> = s["blackbox_dumps"].as_array().unwrap().iter().map(|d| d.as_str().unwrap()).collect();
    assert_eq!(dumps.len(), 3, "the fault's dump, the one asked for and the stop's: {dumps:?}");
    let tags = ["-fault.blackbox", "-request.blackbox", "-stop.blackbox"];
    assert!(dumps.iter().zip(tags).all(|(d, t)| d.ends_with(t)), "{dumps:?}");
    // The stop's dump holds the whole run: Active, Fault, Active again, Stopping.
    let changes: serde_json::Value =
        serde_json::from_slice(&std::fs::read(Path::new(dumps[2]).join("changes.json")).unwrap()).unwrap();
    let kinds: Vec<&str> = changes.as_array().unwrap().iter().map(|c| c["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["walking", "walking", "clear-fault"], "{changes}");
    let stop_dump = dumps[2].to_owned();
    for dump in dumps.into_iter().chain([arg(&saved)]) {
        let (code, r) = replay(dump, &[]);
        println!("{dump}: {}", r["verdict"]);
        assert_eq!(code, Some(0), "{r}");
        assert_eq!(r["identical"], true, "{r}");
        assert!(r["cycles"].as_u64().unwrap() > 3 * 4000, "{r}");
    }
    // The stop's dump exported to MCAP: every cycle on its channel, and the
    // export replays to the dump's own verdict.
    let exported = dumps_dir("bb-walk-export").with_extension("mcap");
    let out = piezoctl(&["blackbox", "export", &stop_dump, "--out", arg(&exported)]);
    assert!(out.status.success(), "{out:?}");
    let (code, r) = replay(arg(&exported), &[]);
    let (_, from_dir) = replay(&stop_dump, &[]);
    assert_eq!((code, &r["verdict"]), (Some(0), &from_dir["verdict"]), "{r}");
    let bytes = std::fs::read(&exported).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let cycle = summary.channels.values().find(|c| c.topic == "/blackbox/cycle").unwrap().id;
    let header: serde_json::Value =
        serde_json::from_slice(&std::fs::read(Path::new(&stop_dump).join("header.json")).unwrap()).unwrap();
    assert_eq!(summary.stats.unwrap().channel_message_counts[&cycle], header["cycles"].as_u64().unwrap());
}

#[test]
fn a_flipped_bit_in_a_recorded_input_diverges_at_that_cycle() {
    let name = "bb-flip";
    let dir = dumps_dir(name);
    let cfg = config(name, &blackbox_section(&dir));
    let out = spawn_run(&cfg, "2").wait_with_output().unwrap();
    let s = json(&out);
    let dump = PathBuf::from(s["blackbox_dumps"][0].as_str().unwrap());
    let (code, r) = replay(dump.to_str().unwrap(), &[]);
    assert_eq!((code, &r["identical"]), (Some(0), &serde_json::json!(true)), "{r}");
    // Flip the lowest bit of the encoder count at cycle 5000 (the header
    // says where the rows start; `counts` follows 40 bytes of stamps and 4 of codes).
    let copy = dir.join("flipped.blackbox");
    common::copy_dump(&dump, &copy);
    let mut npy = std::fs::read(copy.join("cycles.npy")).unwrap();
    let header = 10 + usize::from(u16::from_le_bytes([npy[8], npy[9]]));
    let row = piezod::blackbox::npy::row_bytes();
    npy[header + 5000 * row + 40] ^= 1;
    std::fs::write(copy.join("cycles.npy"), npy).unwrap();
    // The header's hash of cycles.npy names the change as damage...
    let out = piezoctl(&["replay", copy.to_str().unwrap(), "--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("cycles.npy") && stderr.contains("damaged"), "{stderr}");
    // ...and without the hashes (a dump of an earlier build) the replay
    // itself finds where the recording stops making sense.
    let path = copy.join("header.json");
    let mut h: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    h.as_object_mut().unwrap().remove("files");
    std::fs::write(&path, serde_json::to_vec(&h).unwrap()).unwrap();
    let (code, r) = replay(copy.to_str().unwrap(), &[]);
    println!("{}", r["verdict"]);
    assert_eq!(code, Some(2), "a divergence exits non-zero: {r}");
    assert_eq!(r["divergence"]["k"], 5000, "{r}");
    assert!(r["divergence"]["channel"].as_str().unwrap().starts_with("volts"), "{r}");
}

#[test]
fn the_same_seed_and_profile_record_the_same_cycles() {
    // Two runs: their recordings agree in every input, output, call and
    // state, cycle for cycle, until the stop (which the wall clock times).
    let record = |name: &str| {
        let dir = dumps_dir(name);
        let s = json(&spawn_run(&config(name, &blackbox_section(&dir)), "2").wait_with_output().unwrap());
        let dump = piezod::blackbox::dump::read(Path::new(s["blackbox_dumps"][0].as_str().unwrap())).unwrap();
        dump.cycles.into_iter().take_while(|c| c.flags == 0).collect::<Vec<_>>()
    };
    let (a, b) = (record("bb-same-a"), record("bb-same-b"));
    let n = a.len().min(b.len());
    assert!(n > 6000, "{} and {} cycles before the stops", a.len(), b.len());
    for (x, y) in a[..n].iter().zip(&b[..n]) {
        assert_eq!((x.k, x.state, x.fault, x.changes), (y.k, y.state, y.fault, y.changes));
        assert_eq!(x.io.counts, y.io.counts, "cycle {}", x.k);
        assert_eq!(x.io.sensor_nm.map(f64::to_bits), y.io.sensor_nm.map(f64::to_bits), "cycle {}", x.k);
        assert_eq!(x.io.volts.map(f64::to_bits), y.io.volts.map(f64::to_bits), "cycle {}", x.k);
        assert_eq!((x.io.calls, x.io.writes_hash), (y.io.calls, y.io.writes_hash), "cycle {}", x.k);
    }
    assert!(a[..n].iter().zip(&b[..n]).any(|(x, y)| x.wake_ns != y.wake_ns), "the wall-clock stamps are the runs' own");
}

#[test]
fn a_run_longer_than_the_window_replays_from_its_checkpoint() {
    // 1 s kept of a 4 s run with a change and a fault: the dumps start after
    // cycle 0 and carry the controller's state there, from the recorder's shadow.
    let name = "bb-window";
    let dir = dumps_dir(name);
    let fault = "[sim.fault]\nkind = \"nan-reading\"\nat_s = 3.0\n";
    let child = spawn_run(&config(name, &format!("{fault}{}", window_section(&dir, 1.0))), "6");
    common::wait_until_up(&instance(name));
    std::thread::sleep(Duration::from_millis(500));
    set(&instance(name), &["velocity", "12"]);
    let s = json(&child.wait_with_output().unwrap());
    assert_eq!(s["final_state"], "fault", "{s}");
    let dump = s["blackbox_dumps"][0].as_str().unwrap();
    let header: serde_json::Value =
        serde_json::from_slice(&std::fs::read(Path::new(dump).join("header.json")).unwrap()).unwrap();
    let first = header["first_k"].as_u64().unwrap();
    assert!(first > 8000, "the window starts late: {header}");
    assert_eq!(header["checkpoint_k"], first, "{header}");
    let (code, r) = replay(dump, &[]);
    println!("{}", r["verdict"]);
    assert_eq!((code, &r["identical"]), (Some(0), &serde_json::json!(true)), "{r}");
    assert_eq!((&r["from_checkpoint"], &r["cycles"]), (&serde_json::json!(first), &serde_json::json!(4000)), "{r}");
}

#[test]
fn the_nanopositioner_with_its_learner_replays_identical_and_another_profile_runs_open_loop() {
    // 3 s kept of 8.25: the learner's loads in the window, the rest in the checkpoint.
    let name = "bb-iic";
    let dir = dumps_dir(name);
    let fault = "[nanopositioner.fault]\nkind = \"nan-reading\"\nat_s = 8.0\n";
    let cfg = profile_with(IIC_PROFILE, name, "", "", &format!("{fault}{}", window_section(&dir, 3.0)));
    // The fault comes at cycle 160,000; a VM that stalls (stalls are
    // skipped, not replayed) needs more than 8 s of wall time to get there.
    let out = spawn_run(&cfg, "14").wait_with_output().unwrap();
    let s = json(&out);
    assert_eq!(s["final_state"], "fault", "{s}");
    assert!(s["fault"].as_str().unwrap().contains("black box: "), "the fault names its dump: {s}");
    let dump = s["blackbox_dumps"][0].as_str().unwrap();
    let changes: serde_json::Value =
        serde_json::from_slice(&std::fs::read(Path::new(dump).join("changes.json")).unwrap()).unwrap();
    let loads = changes.as_array().unwrap().iter().filter(|c| c["kind"] == "iic-load").count();
    assert!(loads >= 1, "the learner's loads are recorded: {changes}");
    let (code, r) = replay(dump, &[]);
    println!("{}", r["verdict"]);
    assert_eq!((code, &r["identical"]), (Some(0), &serde_json::json!(true)), "{r}");
    assert!(r["from_checkpoint"].as_u64().unwrap() > 100_000, "{r}");
    // Two thirds of the C_fb gain, open loop on the same inputs: it runs, says so, and differs.
    let other = profile_with(IIC_PROFILE, "bb-iic-other", "gain = 6.1078e-6", "gain = 4.0e-6", "");
    let (code, r) = replay(dump, &["--profile", arg(&other)]);
    println!("{}", r["verdict"]);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["open_loop"], true);
    assert!(r["verdict"].as_str().unwrap().contains("the real stage would have reacted"), "{r}");
    assert!(r["differing_cycles"].as_u64().unwrap() > 0, "{r}");
}

#[test]
fn a_writer_that_cannot_keep_up_marks_the_dump_incomplete_from_the_first_lost_cycle() {
    use std::sync::Arc;
    use std::sync::atomic::Ordering;

    use piezod::assemble::{Simulator, WalkingParts, prepare_walking};
    use piezod::blackbox::header::Device;
    use piezod::blackbox::{Context, Order, Recorder, design, dump, spawn};
    use piezod::config::Config;

    let cfg = Config::load(Path::new(common::PROFILE)).unwrap();
    let profile = cfg.check().unwrap().walking().unwrap();
    let prepared = prepare_walking(&profile, &Simulator, false).unwrap();
    let WalkingParts { station, shared, .. } = prepared.parts;
    let device = Device { backend: "sim".into(), seed: Some(cfg.sim.seed), info: station.device_info() };
    let context = Context::new(&profile.common, "dvrc", device, design::walking(&profile));
    let recorder = Recorder::new(context, profile.common.blackbox().cycles(profile.common.rate));
    let (orders, inbox) = std::sync::mpsc::channel();
    // The RT ring holds a quarter second; a writer that drains every 0.6 s loses cycles.
    let writer = spawn(recorder, Arc::clone(&shared), inbox, Duration::from_millis(600)).unwrap();
    let rt = {
        let (shared, params) = (Arc::clone(&shared), prepared.rt);
        std::thread::spawn(move || piezod::rt::run(*station, params, shared))
    };
    std::thread::sleep(Duration::from_millis(1500));
    shared.stop.store(true, Ordering::Release);
    let outcome = rt.join().unwrap();
    let path = dumps_dir("bb-throttled").join("throttled.blackbox");
    orders.send(Order::Finish { dump: Some((path.clone(), "test".into())) }).unwrap();
    assert_eq!(writer.join().unwrap(), std::slice::from_ref(&path));
    let d = dump::read(&path).unwrap();
    let lost = d.header.incomplete_from.expect("the dump says it is incomplete");
    println!("{} cycles run, the recording whole up to cycle {lost}", outcome.cycles);
    assert_eq!(shared.blackbox.incomplete_from(), Some(lost));
    assert!(lost >= 1000 && lost < outcome.cycles, "lost from {lost} of {}", outcome.cycles);
    assert!(d.cycles.iter().take_while(|c| c.k < lost).enumerate().all(|(i, c)| c.k == i as u64));
    let (code, r) = replay(arg(&path), &[]);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["cycles"], lost, "replayed up to the first lost cycle: {r}");
    assert!(r["stopped"].as_str().unwrap().contains(&format!("incomplete from cycle {lost}")), "{r}");
}
