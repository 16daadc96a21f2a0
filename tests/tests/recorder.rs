//! The data recorder end to end: `piezoctl record --signals …` against a
//! running piezod (simulated stages), the files read back with their CRCs
//! checked. Each trigger kind, the pre-trigger part, every cycle present
//! once, losses never silent (a stalled disk's located), a full disk ending the file cleanly, a
//! corrupted chunk detected, a threshold's cycle checked against the
//! flight recorder. Against the simulator: the protocol and the
//! logic, not a real disk's or host's timing.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{arg, bin, piezoctl, profile_with, spawn_run, wait_for_status, wait_until_up};
use piezoctl::client::recording::read::{Recorded, read};

const THREE_AXIS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/nanopositioner-3axis.toml");

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("piezod-test-{}-{name}", std::process::id()))
}

/// `piezoctl record …` for `instance`: its exit code and JSON report.
fn record(instance: &str, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let mut all = vec!["record", "--instance", instance];
    all.extend_from_slice(args);
    report(piezoctl(&all))
}

/// A finished `piezoctl record`'s exit code and the JSON report it printed last.
fn report(out: std::process::Output) -> (Option<i32>, serde_json::Value) {
    let text = String::from_utf8_lossy(&out.stdout);
    let report = serde_json::from_str(text.lines().last().unwrap_or("null"))
        .unwrap_or_else(|_| panic!("no report: {text}{}", String::from_utf8_lossy(&out.stderr)));
    (out.status.code(), report)
}

/// Each group's k from `first` on, consecutive by `step`, `rows` of them.
fn assert_every_cycle_once(r: &Recorded, first: u64, step: u64, rows: usize) {
    for (topic, g) in &r.groups {
        assert_eq!(g.k.len(), rows, "{topic}");
        assert_eq!(g.k[0], first, "{topic}");
        assert!(g.k.windows(2).all(|w| w[1] == w[0] + step), "{topic}: a k missing or twice");
        assert!(g.t_ns.windows(2).all(|w| w[1] >= w[0]), "{topic}: time steps back");
    }
}

#[test]
fn three_axes_at_20_khz_every_cycle_once_a_threshold_with_its_pre_trigger_part_and_a_bad_crc_detected() {
    let cfg = profile_with(THREE_AXIS, "rec3", "", "", "");
    let instance = format!("test-{}-rec3", std::process::id());
    let mut daemon = spawn_run(&cfg, "40");
    wait_for_status(&instance, Duration::from_secs(20), |s| s["state"] == 2);

    // The command: 3 signals on every axis, to MCAP.
    let out = temp("rec3.mcap");
    let signals = "e_nm,y_nm,u_v,state,wake_us";
    let (code, r) = record(&instance, &["--duration", "3", "--signals", signals, "--out", arg(&out)]);
    println!("{r}");
    assert_eq!((code, r["lost"].as_u64(), &r["partial"]), (Some(0), Some(0), &serde_json::Value::Null), "{r}");
    assert_eq!(r["rows"], 60_000, "3 s of 20 kHz");
    let file = read(&out).unwrap();
    assert_eq!(file.groups.keys().collect::<Vec<_>>(), ["/loop", "/x", "/y", "/z"]);
    assert_eq!(file.groups["/y"].values.keys().collect::<Vec<_>>(), ["e_nm", "u_v", "y_nm"]);
    assert_every_cycle_once(&file, r["first_k"].as_u64().unwrap(), 1, 60_000);
    assert!(file.groups["/loop"].values["state"].iter().all(|&s| s == 2.0), "active throughout");
    assert_eq!(file.result("complete"), Some("true"));
    assert_eq!(file.result("lost"), Some("0"));
    let description = &file.metadata["piezod.recording"];
    assert_eq!(description["signals"], "x.e_nm,y.e_nm,z.e_nm,x.y_nm,y.y_nm,z.y_nm,x.u_v,y.u_v,z.u_v,state,wake_us");
    assert_eq!(description["period_ns"], "50000");
    // What the daemon said of its run: controller, build, design, profile.
    let run = &file.metadata["piezod.run"];
    assert_eq!((run["controller"].as_str(), run["backend"].as_str(), run["axes"].as_str()), ("robust-iic", "sim", "3"));
    assert_eq!(run["profile_fnv1a64"].len(), 16);
    assert!(run["design"].len() > 100 && run["build"].contains("\"commit\""), "{run:?}");

    // A threshold on x's reference (a 50 Hz triangle of ±2.5 µm): the
    // trigger is the first cycle at or above 1 µm after one below, and the
    // file starts 0.1 s (2000 cycles) before it, every 2nd cycle.
    let out = temp("rec3-threshold.mcap");
    let args = ["--trigger", "x.r_nm>1000", "--pre", "0.1", "--duration", "0.5", "--divide", "2"];
    let (code, r) = record(&instance, &[&args[..], &["--signals", "x.r_nm", "--out", arg(&out)]].concat());
    assert_eq!(code, Some(0), "{r}");
    let trigger_k = r["trigger_k"].as_u64().unwrap();
    let file = read(&out).unwrap();
    let x = &file.groups["/x"];
    let first = x.k[0];
    assert!(first >= trigger_k - 2000 && first < trigger_k - 2000 + 2, "first row {first}, trigger {trigger_k}");
    assert_every_cycle_once(&file, first, 2, x.k.len());
    assert!(*x.k.last().unwrap() >= trigger_k + 10_000 - 2 && *x.k.last().unwrap() < trigger_k + 10_000);
    // The first row at or after the trigger (the trigger's own cycle, or
    // the next on the divided grid: r rises 25 nm a cycle there) is above.
    let at = x.values["r_nm"][x.k.iter().position(|&j| j >= trigger_k).unwrap()];
    assert!(at >= 1000.0, "r at the trigger: {at}");
    let before: Vec<f64> =
        x.k.iter().zip(&x.values["r_nm"]).filter(|(k, _)| **k < trigger_k).map(|(_, v)| *v).collect();
    assert!(before.last().unwrap() < &1000.0, "the row before the trigger is below its level");

    // A threshold checked against the flight recorder, which keeps every
    // cycle's measurement on a path of its own (the device's reads, as the
    // replay uses them): on x's measured position, the file's values are
    // the dump's bit for bit, the trigger's cycle crossed the level, and no
    // cycle between the file's first row and it did.
    let out = temp("rec3-measured.mcap");
    let args = ["--trigger", "x.y_nm>1000", "--pre", "0.1", "--duration", "0.2", "--signals", "x.y_nm"];
    let (code, r) = record(&instance, &[&args[..], &["--out", arg(&out)]].concat());
    assert_eq!(code, Some(0), "{r}");
    let dump = temp("rec3.blackbox");
    let saved = piezoctl(&["blackbox", "save", "--instance", &instance, "--out", arg(&dump)]);
    assert!(saved.status.success(), "{saved:?}");
    let cycles = piezod::blackbox::dump::read(&dump).unwrap().cycles;
    let measured: std::collections::HashMap<u64, f64> = cycles.iter().map(|c| (c.k, c.io.sensor_nm[0])).collect();
    let x = &read(&out).unwrap().groups["/x"];
    for (k, y) in x.k.iter().zip(&x.values["y_nm"]) {
        assert_eq!(measured[k].to_bits(), y.to_bits(), "k {k}: the file and the flight recorder differ");
    }
    let trigger_k = r["trigger_k"].as_u64().unwrap();
    let crossed = |k: &u64| measured[&(k - 1)] < 1000.0 && measured[k] >= 1000.0;
    assert_eq!((x.k[0] + 1..=trigger_k).find(crossed), Some(trigger_k), "the first crossing since the file's start");
    let _ = std::fs::remove_dir_all(&dump);

    // One digit changed inside a chunk (uncompressed, so a message's JSON
    // stays valid: only the CRC can tell) fails the chunk's CRC.
    let plain = temp("rec3-plain.mcap");
    let (code, r) =
        record(&instance, &["--duration", "0.5", "--signals", "e_nm", "--no-compression", "--out", arg(&plain)]);
    assert_eq!(code, Some(0), "{r}");
    let mut bytes = std::fs::read(&plain).unwrap();
    let chunk = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes[0].clone();
    let data = chunk.compressed_data_offset().unwrap() as usize;
    let middle = data + chunk.compressed_size as usize / 2;
    let digit = middle + bytes[middle..].iter().position(u8::is_ascii_digit).unwrap();
    bytes[digit] ^= 0x01;
    let bad = temp("rec3-bad.mcap");
    std::fs::write(&bad, bytes).unwrap();
    let e = read(&bad).unwrap_err().to_string();
    assert!(e.to_lowercase().contains("crc"), "{e}");

    let _ = daemon.kill();
    let _ = daemon.wait();
}

/// A recording of `instance` in the background, until stopped.
fn spawn_record(instance: &str, args: &[&str]) -> std::process::Child {
    Command::new(bin("piezoctl"))
        .args(["record", "--instance", instance])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn a_command_trigger_record_stop_and_a_second_start_refused_on_the_walking_piezo() {
    let cfg = common::config("reccmd", "");
    let instance = common::instance_of(&cfg);
    let mut daemon = spawn_run(&cfg, "30");
    wait_until_up(&instance);
    let out = temp("reccmd.csv");
    let mut child = spawn_record(
        &instance,
        &["--signals", "e_nm,r_nm,state,alpha_rad,v1_v", "--trigger", "command", "--out", arg(&out)],
    );
    common::wait_armed(&mut child);
    let fired = piezoctl(&["trigger", "--instance", &instance]);
    assert!(fired.status.success(), "the armed recording takes its trigger: {fired:?}");
    // A second start is refused with its reason while this one runs.
    let busy = piezoctl(&["record", "--instance", &instance, "--signals", "e_nm", "--out", arg(&temp("busy.csv"))]);
    assert_eq!(busy.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&busy.stderr).contains("is running: end it first"), "{busy:?}");
    std::thread::sleep(Duration::from_millis(500));
    assert!(piezoctl(&["record-stop", "--instance", &instance]).status.success());
    let (code, r) = report(child.wait_with_output().unwrap());
    println!("{r}");
    assert_eq!(code, Some(0), "{r}");
    let trigger_k = r["trigger_k"].as_u64().unwrap();
    assert_eq!(r["first_k"].as_u64(), Some(trigger_k), "no pre-trigger part asked: the file starts at the trigger");
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("k,t_realtime_ns,x.e_nm,x.r_nm,state,x.alpha_rad,x.v1_v"));
    let ks: Vec<u64> = lines.map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(ks.len() as u64, r["rows"].as_u64().unwrap());
    assert!(ks.len() > 1000, "~0.5 s of 4 kHz after the trigger: {}", ks.len());
    assert!(ks.windows(2).all(|w| w[1] == w[0] + 1) && ks[0] == trigger_k);
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(temp("reccmd.csv.json")).unwrap()).unwrap();
    assert_eq!(sidecar["trigger_k"], r["trigger_k"]);
    assert!(sidecar["run"]["profile"]["toml"].as_str().unwrap().contains("[loop]"), "the profile as it runs");
    // With no recording running, a trigger and a stop are refused.
    assert_eq!(piezoctl(&["trigger", "--instance", &instance]).status.code(), Some(2));
    assert_eq!(piezoctl(&["record-stop", "--instance", &instance]).status.code(), Some(2));
    // A signal the stage lacks is refused before anything starts.
    let lacking = piezoctl(&["record", "--instance", &instance, "--signals", "y.e_nm", "--out", arg(&temp("no.csv"))]);
    assert_eq!(lacking.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&lacking.stderr).contains("has 1 axis(es), no y"), "{lacking:?}");
    let _ = daemon.kill();
    let _ = daemon.wait();
}

#[test]
fn a_fault_trigger_records_the_cycles_around_the_fault_with_its_code() {
    // Legs that cannot follow: the error grows at the ramp's 10 µm/s until
    // the following-error limit (raised to 30 µm: ~3 s) faults the loop.
    let cfg = common::config_replacing("recfault", "max_leg_frequency_hz = 1000.0", "max_leg_frequency_hz = 0.001");
    let text =
        std::fs::read_to_string(&cfg).unwrap().replacen("[daemon]", "[daemon]\nfollowing_error_limit_nm = 30000.0", 1);
    std::fs::write(&cfg, text).unwrap();
    let instance = common::instance_of(&cfg);
    let mut daemon = spawn_run(&cfg, "12");
    wait_until_up(&instance);
    let out = temp("recfault.mcap");
    let (code, r) = record(
        &instance,
        &[
            "--trigger",
            "fault",
            "--pre",
            "0.2",
            "--duration",
            "0.2",
            "--signals",
            "e_nm,state,fault,v1_v",
            "--out",
            arg(&out),
        ],
    );
    println!("{r}");
    assert_eq!(code, Some(0), "{r}");
    let file = read(&out).unwrap();
    let (lp, x) = (&file.groups["/loop"], &file.groups["/x"]);
    let trigger_k = r["trigger_k"].as_u64().unwrap();
    assert_every_cycle_once(&file, trigger_k - 800, 1, 1600);
    let i = lp.k.iter().position(|&k| k == trigger_k).unwrap();
    assert_eq!((lp.values["state"][i - 1], lp.values["state"][i]), (2.0, 3.0), "active, then the fault's first cycle");
    assert_eq!(lp.values["fault"][i - 1], 0.0);
    assert!(lp.values["fault"][i..].iter().all(|&f| f == 8.0), "following error (code 8) from the trigger on");
    assert!(x.values["e_nm"][..i].iter().all(|e| e.is_finite()), "measured while active");
    assert!(x.values["e_nm"][i..].iter().all(|e| e.is_nan()), "nothing measured in Fault: null in the file");
    assert!(x.values["v1_v"][i..].iter().all(|&v| v == 0.0), "the safe volts, as written");
    let _ = daemon.kill();
    let _ = daemon.wait();
}

/// A tmpfs of `mib` MiB at `dir` (the test runs as root, as CI does).
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, mib: u32) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mib}m"), "tmpfs", arg(dir)])
            .status()
            .unwrap();
        assert!(ok.success(), "mounting a small tmpfs needs root");
        Self(dir.to_owned())
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_ends_the_file_cleanly_marked_partial() {
    let cfg = common::config("recfull", "");
    let instance = common::instance_of(&cfg);
    let mut daemon = spawn_run(&cfg, "40");
    wait_until_up(&instance);
    let disk = SmallDisk::mount(&temp("small-disk"), 8);
    let out = disk.0.join("full.mcap");
    let signals = "e_nm,r_nm,y_nm,cap_nm,u_hz,w_nm,alpha_rad,v1_v,v2_v,v3_v,v4_v,wake_us,exec_us";
    let (code, r) =
        record(&instance, &["--duration", "30", "--no-compression", "--signals", signals, "--out", arg(&out)]);
    println!("{r}");
    assert_eq!(code, Some(2), "partial: {r}");
    assert!(r["partial"].as_str().unwrap().contains("disk is full"), "{r}");
    assert_eq!(r["lost"], 0, "nothing lost inside what the file holds");
    let file = read(&out).unwrap();
    let rows = r["rows"].as_u64().unwrap() as usize;
    assert!(rows > 4000, "over a second of rows before the disk filled: {rows}");
    assert_every_cycle_once(&file, r["first_k"].as_u64().unwrap(), 1, rows);
    assert_eq!(file.result("complete"), Some("false"));
    assert!(file.result("partial").unwrap().contains("disk is full"));
    drop(disk);
    let _ = daemon.kill();
    let _ = daemon.wait();
}

#[test]
fn a_stalled_disk_locates_its_losses_and_rows_and_losses_tile_the_cycles() {
    // 20 kHz: the queue's 2048 batches hold at most 6.5 s of rows whatever
    // the IPC thread's batch size (≤ 64 rows), so an 8 s stall overflows it
    // on a loaded host too (at 4 kHz, large batches held it all).
    let name = "recstall";
    let cfg = profile_with(common::IIC_PROFILE, name, "", "", "");
    let instance = format!("test-{}-{name}", std::process::id());
    let mut daemon = spawn_run(&cfg, "40");
    wait_until_up(&instance);
    // A disk that stalls: the CSV goes into a FIFO whose reader takes
    // nothing for 8 s from the moment the recording is armed, so the
    // writer blocks and its queue overflows.
    // What it could not take is counted and located (cause: writer), and
    // the rows the file holds and the losses cover every cycle once.
    let fifo = temp("stall.csv");
    let _ = std::fs::remove_file(&fifo);
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let (armed, when_armed) = std::sync::mpsc::channel::<()>();
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut f = std::fs::File::open(&fifo).unwrap();
            when_armed.recv().unwrap();
            std::thread::sleep(Duration::from_secs(8));
            let mut text = String::new();
            std::io::Read::read_to_string(&mut f, &mut text).unwrap();
            text
        })
    };
    let mut child = spawn_record(&instance, &["--duration", "10", "--signals", "e_nm,state", "--out", arg(&fifo)]);
    common::wait_armed(&mut child);
    armed.send(()).unwrap();
    let (code, r) = report(child.wait_with_output().unwrap());
    println!("{r}");
    let text = reader.join().unwrap();
    assert_eq!((code, &r["partial"]), (Some(2), &serde_json::Value::Null), "lossy, not partial: {r}");
    let losses = r["losses"].as_array().unwrap();
    assert!(!losses.is_empty() && losses.iter().all(|l| l["cause"] == "writer"), "{r}");
    assert!(losses.len() <= 3, "a stall is one loss, not one per batch: {r}");
    assert_eq!(r["reserve_unsupported"], true, "a FIFO keeps no reserve");
    let lost: u64 = losses.iter().map(|l| l["rows"].as_u64().unwrap()).sum();
    assert_eq!(r["lost"].as_u64(), Some(lost));
    let ks: Vec<u64> = text.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(ks.len() as u64, r["rows"].as_u64().unwrap(), "the file holds what the report says");
    let mut covered: Vec<(u64, u64)> = ks.iter().map(|&k| (k, k)).collect();
    covered.extend(losses.iter().map(|l| (l["first_k"].as_u64().unwrap(), l["last_k"].as_u64().unwrap())));
    covered.sort_unstable();
    let (first, last) = (r["trigger_k"].as_u64().unwrap(), ks.last().copied().unwrap());
    assert_eq!(covered[0].0, first);
    assert!(covered.windows(2).all(|w| w[1].0 == w[0].1 + 1), "rows and losses tile the cycles, none twice");
    assert_eq!(covered.last().unwrap().1, last);
    let _ = daemon.kill();
    let _ = daemon.wait();
}
