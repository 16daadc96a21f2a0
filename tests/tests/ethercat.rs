//! piezod on the EtherCAT path: `--hal ethercat-emulated` runs the real
//! ethercrab stack (init, SII, PDO map, DC SYNC0, OP, LRW + working
//! counters) against the in-process emulator with the simulated stage
//! behind its terminals. These prove protocol and logic, never hardware
//! timing: the emulator answers in process and CI is no real-time host.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::{arg, bin, json, piezod, profile_with, spawn_run};

const ECAT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/walking-piezo-ethercat.toml");

/// The EtherCAT profile on the emulator, with its own instance.
fn emulated(name: &str, extra: &str) -> std::path::PathBuf {
    profile_with(ECAT, name, "hal = \"ethercat\"", "hal = \"ethercat-emulated\"", extra)
}

#[test]
fn dvrc_through_ethercrab_and_the_emulator_tracks_as_the_direct_simulator_does() {
    // Both runs at once, 8 s each (DVRC has converged after ~3 s).
    let ecat = spawn_run(&emulated("rms", ""), "8");
    let sim = spawn_run(&common::config("ecat-rms-sim", ""), "8");
    let (e, s) = (json(&ecat.wait_with_output().unwrap()), json(&sim.wait_with_output().unwrap()));
    assert_eq!(e["backend"], "ethercat-emulated");
    assert_eq!(e["fault"], serde_json::Value::Null, "{e}");
    assert_eq!(e["rt_heap_allocations"], 0);
    let (rms_e, rms_s) =
        (e["rms_error_last_interval_nm"].as_f64().unwrap(), s["rms_error_last_interval_nm"].as_f64().unwrap());
    println!("last-second rms: EtherCAT emulated {rms_e:.3} nm, direct simulator {rms_s:.3} nm");
    // The bound (README "The EtherCAT rig"): the EL4134's 16-bit LSB is
    // 1.46 mV on the legs; as white noise (σ = LSB/√12) on 20 V sinusoids
    // it moves α by ≈ 1.5e-5 rad rms ≈ 0.02 nm of stage; the encoder counts
    // are the same integers; the loop delay is the same 3 samples (2 in the
    // emulated stage + 1 fieldbus cycle). So the two agree within the
    // interval-to-interval spread: 1.1 × + 0.3 nm, both ways.
    assert!(rms_e <= 1.1 * rms_s + 0.3, "{rms_e} vs {rms_s}");
    assert!(rms_s <= 1.1 * rms_e + 0.3, "{rms_e} vs {rms_s}");
}

/// Runs the emulated rig with a fault injected at 2 s; returns the report.
fn faulted(name: &str, kind: &str, position: u16) -> serde_json::Value {
    let cfg = emulated(name, &format!("[emulator.fault]\nat_s = 2.0\nkind = \"{kind}\"\nposition = {position}\n"));
    let out = spawn_run(&cfg, "4").wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "a fault exits 3");
    json(&out)
}

#[test]
fn each_injected_fieldbus_fault_ends_in_fault_naming_the_subdevice() {
    let cases = [
        ("silence", 2, "subdevice 2 (encoder, EL5101): does not answer"),
        ("lose-mapping", 2, "working counter of the process data (got 3, expected 6)"),
        ("leave-op", 1, "subdevice 1 (DAC, EL4134): left OP"),
        ("freeze-inputs", 3, "subdevice 3 (sensor, EL3102): stale inputs"),
        ("freeze-inputs", 2, "subdevice 2 (encoder, EL5101): stale inputs"),
        ("lose-frames", 0, "frame lost"),
        ("clock-jump", 0, "subdevice 0 (DC reference, EK1100): distributed clock lost sync"),
    ];
    for (kind, position, says) in cases {
        let r = faulted(&format!("fault-{kind}-{position}"), kind, position);
        let reason = r["fault"].as_str().unwrap();
        assert!(reason.contains(says), "{kind} at {position}: {reason}");
        assert_eq!(r["final_state"], "fault");
        assert_eq!(r["rt_heap_allocations"], 0);
    }
}

#[test]
fn a_wrong_product_id_is_refused_at_start_up_naming_the_position_and_both_ids() {
    let cfg = profile_with(ECAT, "wrong-id", "product_id = 0x13ed3052", "product_id = 0x13ec3052", "");
    let cfg = std::fs::read_to_string(&cfg).unwrap().replace("hal = \"ethercat\"", "hal = \"ethercat-emulated\"");
    let path = std::env::temp_dir().join(format!("piezod-test-{}-wrong-id-e.toml", std::process::id()));
    std::fs::write(&path, cfg).unwrap();
    let out = piezod(&["run", "--config", arg(&path), "--duration", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("position 2"), "{stderr}");
    assert!(stderr.contains("0x13ec3052") && stderr.contains("0x13ed3052"), "{stderr}");
}

#[test]
fn sigterm_ramps_the_emulated_outputs_to_safe_v() {
    let mut child = common::command("piezod")
        .args(["run", "--config", arg(&emulated("term", "")), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    // SAFETY: kill(2) on the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let _ = child.stdin.take();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let r = json(&out);
    assert_eq!(r["final_state"], "stopped");
    let volts: Vec<f64> = r["final_volts"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(volts, [0.0; 4], "the last outputs sent are daemon.safe_v");
}

#[test]
fn probe_lists_the_four_terminals_of_the_emulated_rig() {
    let out = piezod(&["probe", "--emulated", "--config", ECAT]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.starts_with("4 subdevice(s)"), "{stdout}");
    let terminals =
        [("EK1100", "0x044c2c52"), ("EL4134", "0x10263052"), ("EL5101", "0x13ed3052"), ("EL3102", "0x0c1e3052")];
    for (position, (name, product)) in terminals.iter().enumerate() {
        let line = stdout.lines().find(|l| l.starts_with(&format!("{position} "))).unwrap();
        assert!(line.contains(product) && line.contains("Pre-Operational") && line.ends_with(name), "{line}");
    }
    // The PDO layouts from each SII, as `ethercat pdos` lists them.
    assert!(stdout.contains("TxPDO 0x1a00 (SM1): 0x6000:01 8 bit, 0x6000:11 16 bit, 0x6000:12 16 bit"), "{stdout}");
    assert_eq!(stdout.matches("RxPDO 0x16").count(), 5, "4 EL4134 channels + the EL5101's control: {stdout}");
}

/// The profile for a veth pair: piezod on `ecatA`, its RT thread (which
/// sends and receives the frames) on CPU 1, the emulator on CPU 0.
fn veth_profile() -> std::path::PathBuf {
    let base = std::fs::read_to_string(ECAT).unwrap();
    let text = base
        .replace("interface = \"eth1\"", "interface = \"ecatA\"")
        .replace("frame_timeout_us = 200.0", "frame_timeout_us = 240.0")
        .replace("# rt_cpu = 3", "rt_cpu = 1\n#")
        .replace("instance = \"walking-piezo-ecat\"", &format!("instance = \"test-{}-veth\"", std::process::id()));
    let path = std::env::temp_dir().join(format!("piezod-test-{}-veth.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn over_a_veth_pair_the_raw_socket_transport_brings_the_emulator_to_op() {
    // The real transport path: ethercrab's AF_PACKET socket on one end of a
    // veth pair in a network namespace this test creates, the emulator as a
    // process of its own on the other. Round trips are recorded, never
    // gated: this VM is no real-time host.
    // SAFETY: geteuid only reads the process's id.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("veth: needs root for a network namespace (CI runs as root); nothing checked");
        return;
    }
    let cfg = veth_profile();
    let script = format!(
        "ip link add ecatA type veth peer name ecatB && ip link set ecatA up && ip link set ecatB up && \
         ({piezod} probe --interface ecatA 2>&1; echo \"alone=$?\") && \
         (chrt -f 70 taskset -c 0 {emu} --interface ecatB --config {cfg} & echo $! > {pid}) && sleep 0.3 && \
         {piezod} probe --interface ecatA --config {cfg} --exchange 4000 && \
         {piezod} run --config {cfg} --duration 4 --json; echo \"exit=$?\"; kill $(cat {pid})",
        emu = bin("ecat-emu").display(),
        piezod = bin("piezod").display(),
        cfg = cfg.display(),
        pid = std::env::temp_dir().join(format!("piezod-test-{}-veth.pid", std::process::id())).display(),
    );
    let out = Command::new("unshare").args(["-n", "sh", "-c", &script]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Before the emulator starts: nothing answers, and probe says where to look.
    assert!(stdout.contains("no reply from the segment on \"ecatA\" within 10 s"), "{stdout}\n{stderr}");
    assert!(stdout.contains("alone=1"), "{stdout}");
    // probe: all four terminals over the raw socket, then the round trips.
    assert!(stdout.contains("4 subdevice(s) on ecatA"), "{stdout}\n{stderr}");
    let rtt = stdout.lines().find(|l| l.starts_with("4000 exchanges")).unwrap_or_else(|| panic!("{stdout}\n{stderr}"));
    println!("veth: {rtt}");
    // A reply later than frame_timeout_us is this host's scheduling; any
    // other failure (working counter, state, DC, refused frame) is not.
    let other = stdout.lines().find(|l| l.starts_with("first failure other than lateness"));
    assert!(other.is_none(), "{other:?}");
    // run: OP and process data; a fault, if any, only for this host's timing.
    let report = stdout.lines().find(|l| l.starts_with('{')).unwrap_or_else(|| panic!("{stdout}\n{stderr}"));
    let r: serde_json::Value = serde_json::from_str(report).unwrap();
    assert_eq!(r["backend"], "ethercat");
    assert_eq!(r["rt_heap_allocations"], 0);
    println!(
        "veth run: {} cycles, exec time (compute + round trip) p99 {} µs max {} µs, fault {}",
        r["cycles"], r["exec_time_p99_us"], r["exec_time_max_us"], r["fault"]
    );
    if let Some(f) = r["fault"].as_str() {
        assert!(
            f.contains("frame late") || f.contains("overruns") || f.contains("periods late"),
            "not a timing fault: {f}"
        );
    } else {
        assert!(stdout.contains("exit=0"), "{stdout}");
    }
}
