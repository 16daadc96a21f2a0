//! piezod on the EtherCAT path: `--hal ethercat-emulated` runs the real
//! ethercrab stack (init, SII, PDO map, DC SYNC0, OP, LRW + working
//! counters) against the in-process emulator with the simulated stage
//! behind its terminals. These prove protocol and logic, never hardware
//! timing: the emulator answers in process and CI is no real-time host.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::Command;
use std::time::Duration;

use common::{arg, bin, json, piezoctl, piezod, profile_with, spawn_run, wait_until_up};

const ECAT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/walking-piezo-ethercat.toml");

/// One piezod at a time in this file, each test's daemons one after
/// another. On the 2-core CI VM a second piezod starting up beside a
/// running emulated rig stalled a CPU for up to 100 ms, in about half of
/// the runs of this file with two tests at a time: a SCHED_FIFO 90 probe
/// pinned to that CPU stalled as long, so it is the host's, not piezod's
/// scheduling; two simulator daemons, or one rig alone, showed no stall
/// over 4 ms. The in-process terminals keep their SM watchdog (100 ms) and
/// SYNC0 count on the real clock, as hardware does, and such a stall trips
/// them: a fault the host made, in tests of logic, not timing.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The EtherCAT profile on the emulator, with its own instance.
fn emulated(name: &str, extra: &str) -> std::path::PathBuf {
    profile_with(ECAT, name, "hal = \"ethercat\"", "hal = \"ethercat-emulated\"", extra)
}

#[test]
fn dvrc_through_ethercrab_and_the_emulator_tracks_as_the_direct_simulator_does() {
    let _alone = one_at_a_time();
    // One run after the other, 8 s each (DVRC has converged after ~3 s).
    let e = json(&spawn_run(&emulated("rms", ""), "8").wait_with_output().unwrap());
    let s = json(&spawn_run(&common::config("ecat-rms-sim", ""), "8").wait_with_output().unwrap());
    assert_eq!(e["backend"], "ethercat-emulated");
    assert_eq!(e["fault"], serde_json::Value::Null, "{e}");
    assert_eq!(e["rt_heap_allocations"], 0);
    let (rms_e, rms_s) =
        (e["rms_error_last_interval_nm"].as_f64().unwrap(), s["rms_error_last_interval_nm"].as_f64().unwrap());
    println!("last-second rms: EtherCAT emulated {rms_e:.3} nm, direct simulator {rms_s:.3} nm");
    // The bound (hal/ethercat/README.md): the EL4134's 16-bit LSB is
    // 1.46 mV on the legs; as white noise (σ = LSB/√12) on 20 V sinusoids
    // it moves α by ≈ 1.5e-5 rad rms ≈ 0.02 nm of stage; the encoder counts
    // are the same integers; the loop delay is the same 3 samples (2 in the
    // emulated stage + 1 fieldbus cycle). So the two agree within the
    // interval-to-interval spread: 1.1 × + 0.3 nm, both ways.
    assert!(rms_e <= 1.1 * rms_s + 0.3, "{rms_e} vs {rms_s}");
    assert!(rms_s <= 1.1 * rms_e + 0.3, "{rms_e} vs {rms_s}");
}

/// One line of the emulator's wire log (`emulator.wire_log`): what the
/// terminals saw, written on their side of the wire.
#[derive(Debug, Clone)]
struct Wire {
    t_ns: u64,
    event: String,
    frame: u64,
    live: bool,
    legs_v: [f64; 4],
}

fn wire_log(path: &std::path::Path) -> Vec<Wire> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 12, "{l}");
            assert!(!f[1].starts_with("lost"), "the wire log lost entries: {l}");
            Wire {
                t_ns: f[0].parse().unwrap(),
                event: f[1].to_owned(),
                frame: f[2].parse().unwrap(),
                live: f[7] == "1",
                legs_v: std::array::from_fn(|i| f[8 + i].parse().unwrap()),
            }
        })
        .collect()
}

/// A profile on the emulator with a wire log, the EL4134's watchdog at
/// `watchdog_ms` and `extra`; returns it and the log's path. Where the
/// terminal's watchdog is not what a test watches, 1 s keeps a loaded CI
/// host (its real-time threads throttled for tens of ms) from tripping it.
fn logged(name: &str, watchdog_ms: u32, extra: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let log = std::env::temp_dir().join(format!("piezod-test-{}-{name}.wire.csv", std::process::id()));
    let cfg = profile_with(
        ECAT,
        name,
        "[emulator]                       # --hal ethercat-emulated only",
        &format!("[emulator]\nwire_log = \"{}\"", log.display()),
        extra,
    );
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("hal = \"ethercat\"", "hal = \"ethercat-emulated\"")
        .replace("watchdog_ms = 100.0", &format!("watchdog_ms = {watchdog_ms}.0"));
    std::fs::write(&cfg, text).unwrap();
    (cfg, log)
}

/// Watches the emulator's wire log (it appends as frames pass) until it
/// records `event`, at most 20 s (bring-up on a loaded host included). A
/// daemon that ended first fails the test with its report (why it ended:
/// a bring-up error, a fault before the injection), not with a timeout.
fn wait_for_wire_event(log: &std::path::Path, event: &str, daemon: &mut std::process::Child) {
    let needle = format!(",{event},");
    let start = std::time::Instant::now();
    while !std::fs::read_to_string(log).is_ok_and(|t| t.contains(&needle)) {
        if let Ok(Some(status)) = daemon.try_wait() {
            let mut report = String::new();
            if let Some(out) = daemon.stdout.as_mut() {
                let _ = std::io::Read::read_to_string(out, &mut report);
            }
            panic!("piezod ended ({status}) before the emulator logged {event}: {report}");
        }
        assert!(start.elapsed() < Duration::from_secs(20), "the emulator logged no {event} within 20 s");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The first frame from which every later frame carries 0 V (the profile's
/// `safe_v`) on all four legs, or the watchdog dropped them.
fn safe_from(wire: &[Wire]) -> Option<u64> {
    let last_unsafe = wire.iter().rposition(|w| w.event == "frame" && w.live && w.legs_v != [0.0; 4]);
    let after = last_unsafe.map_or(0, |i| i + 1);
    wire[after..].iter().find(|w| w.event == "frame" || w.event == "dropped").map(|w| w.frame)
}

/// Where a fault injected at 1 s leaves the legs, run for 3 s.
struct Case {
    kind: &'static str,
    position: u16,
    says: &'static str,
    /// Frames from the injection until the fault is seen (stale inputs:
    /// `ethercat.stale_cycles` + the frame in flight).
    seen_within: u64,
    /// The master loses the link for good: the run ends `daemon.dead_link_s`
    /// after the fault, the last outputs unconfirmed, and what makes the
    /// legs safe is the terminal (out of OP, or its watchdog) or the frames
    /// that still reach it.
    link_dead: bool,
    /// The EL4134's and EL5101's SM watchdog: 100 ms where the terminal's
    /// watchdog is what a case watches, else 1 s (a loaded CI host, its
    /// real-time threads throttled for tens of ms, must not trip it).
    watchdog_ms: u32,
}

#[test]
fn after_every_fieldbus_fault_the_wire_carries_the_safe_outputs_within_a_cycle() {
    let case = |kind, position, says, seen_within, link_dead, watchdog_ms| Case {
        kind,
        position,
        says,
        seen_within,
        link_dead,
        watchdog_ms,
    };
    let cases = [
        case("silence", 0, "frame lost", 0, true, 1000),
        case("silence", 1, "subdevice 1 (DAC, EL4134): does not answer", 0, true, 100),
        case("silence", 2, "subdevice 2 (encoder, EL5101): does not answer", 0, false, 1000),
        // A short working counter no terminal's state explains: who missed
        // the outputs is unknown, so none are confirmed (the DAC's frames
        // still carry 0 V) until the encoder terminal, whose SM events
        // stopped, leaves OP with a sync error (here within 100 ms, well
        // inside dead_link_s): from then on its state explains the count
        // and the DAC's 0 V are confirmed again.
        case("lose-mapping", 2, "working counter of the process data (got 3, expected 6)", 0, false, 1000),
        // The terminal's own reason comes with it (the emulator drops it
        // to SAFE-OP with 0x002C, as a DC-synchronous terminal does).
        case(
            "leave-op",
            1,
            "subdevice 1 (DAC, EL4134): left OP with AL status code 0x002c: Fatal Sync Error; AL state (got 4, expected 8)",
            0,
            true,
            1000,
        ),
        case("freeze-inputs", 3, "subdevice 3 (sensor, EL3102): stale inputs", 4, false, 1000),
        case("freeze-inputs", 2, "subdevice 2 (encoder, EL5101): stale inputs", 4, false, 1000),
        case("lose-frames", 0, "frame lost", 0, true, 100),
        case("clock-jump", 0, "subdevice 0 (DC reference, EK1100): distributed clock lost sync", 0, false, 1000),
    ];
    let _alone = one_at_a_time();
    for c in &cases {
        let name = format!("wire-{}-{}", c.kind, c.position);
        let fault = format!("[emulator.fault]\nat_s = 1.0\nkind = \"{}\"\nposition = {}\n", c.kind, c.position);
        let (cfg, log) = logged(&name, c.watchdog_ms, &fault);
        let out = spawn_run(&cfg, "3").wait_with_output().unwrap();
        let what = format!("{} at {}", c.kind, c.position);
        assert_eq!(out.status.code(), Some(3), "{what}: a fault exits 3");
        let r = json(&out);
        let reason = r["fault"].as_str().unwrap();
        assert!(reason.contains(c.says), "{what}: {reason}");
        assert_eq!(r["final_state"], "fault");
        assert_eq!(r["rt_heap_allocations"], 0, "{what}");
        let wire = wire_log(&log);
        let injected = wire.iter().find(|w| w.event == "fault-injected").unwrap_or_else(|| panic!("{what}"));
        let safe = safe_from(&wire).unwrap_or_else(|| panic!("{what}: the legs never reached 0 V on the wire"));
        let after: Vec<&Wire> = wire.iter().filter(|w| w.event == "frame" && w.t_ns > injected.t_ns).collect();
        if c.link_dead {
            // The terminal holds the legs at 0 V: out of OP, or its
            // watchdog (100 ms) — never the last live volts.
            let run_s = r["run_time_s"].as_f64().unwrap();
            assert!(run_s < 1.0 + 0.5 + 0.2, "{what}: a dead link ends the run after dead_link_s: {run_s} s");
            assert!(r["outputs_unconfirmed_cycles"].as_u64().unwrap() >= 2000, "{what}: {r}");
            let watchdog_ns = 100_000_000 + 1_000_000;
            let by = wire.iter().find(|w| w.frame >= safe && (w.event == "frame" || w.event == "dropped")).unwrap();
            assert!(
                safe <= injected.frame + 2 || by.t_ns <= injected.t_ns + watchdog_ns,
                "{what}: safe from frame {safe} at {} ns, injected at frame {} at {} ns",
                by.t_ns,
                injected.frame,
                injected.t_ns
            );
        } else {
            // The link lives: the safe outputs go out in the very cycle the
            // fault is seen, and a frame every cycle after.
            assert!(
                safe <= injected.frame + c.seen_within + 2,
                "{what}: 0 V on the wire from frame {safe}, injected at {}",
                injected.frame
            );
            // One frame per loop cycle, counted on the wire (however many
            // cycles this host managed in the 2 s).
            let cycles_after = r["cycles"].as_u64().unwrap().saturating_sub(injected.frame);
            assert!(
                after.len() as u64 + 3 >= cycles_after && cycles_after > 1000,
                "{what}: {} frames on the wire in the {cycles_after} cycles after the fault",
                after.len()
            );
            assert_eq!(r["outputs_unconfirmed_cycles"], 0, "{what}");
            let volts: Vec<f64> = r["final_volts"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert_eq!(volts, [0.0; 4], "{what}");
        }
        println!(
            "{what}: 0 V on the wire from frame {safe} (injected at {}), {} frames after",
            injected.frame,
            after.len()
        );
    }
}

#[test]
fn a_segment_that_lost_power_holds_the_legs_at_0_v_and_the_run_ends_saying_it_needs_a_new_bring_up() {
    let _alone = one_at_a_time();
    // The supply fails at 1 s for 0.2 s: every frame lost, the terminals
    // (the EL4134 with them) off, then back in INIT without addresses.
    let fault = "[emulator.fault]\nat_s = 1.0\nkind = \"power-cycle\"\nposition = 0\nfor_s = 0.2\n";
    let (cfg, log) = logged("wire-power", 1000, fault);
    let run = common::daemon_command(&cfg)
        .args(["run", "--config", arg(&cfg), "--duration", "3", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let out = run.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "a fault exits 3");
    let r = json(&out);
    assert!(r["fault"].as_str().unwrap().contains("frame lost"), "{r}");
    // This process does not bring the segment up again: the safe outputs
    // stay unconfirmed and the run ends after dead_link_s (0.5 s), saying
    // why the terminals that came back do not answer.
    let run_s = r["run_time_s"].as_f64().unwrap();
    assert!(run_s < 1.0 + 0.5 + 0.2, "a dead link ends the run after dead_link_s: {run_s} s");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let dead = stderr.lines().find(|l| l.contains("the link is dead")).unwrap_or_else(|| panic!("{stderr}"));
    assert!(dead.contains("subdevice 1 (DAC, EL4134): does not answer at its station address"), "{dead}");
    assert!(dead.contains("restart piezod"), "{dead}");
    // On the wire: the EL4134 dropped its outputs at the cut (the
    // emulator's clock thread cuts the power within its next millisecond;
    // 100 ms allows for a loaded host and is far below the 1 s watchdog
    // of this profile, which the drop is not) and drove nothing after it.
    let wire = wire_log(&log);
    let cut = wire.iter().position(|w| w.event == "fault-injected").unwrap();
    let dropped = wire[cut..].iter().find(|w| w.event == "dropped").expect("the EL4134 dropped its outputs");
    assert!(dropped.t_ns <= wire[cut].t_ns + 100_000_000, "{} ns after the cut", dropped.t_ns - wire[cut].t_ns);
    assert!(!wire[cut..].iter().any(|w| w.event == "frame" && w.live), "a live frame after the cut");
    assert!(wire[cut..].iter().any(|w| w.event == "fault-passed"), "the power came back within the run");
}

#[test]
fn clear_fault_after_the_fault_has_passed_drives_the_legs_again_and_the_stop_ramps_them_on_the_wire() {
    let _alone = one_at_a_time();
    let fault = "[emulator.fault]\nat_s = 1.0\nkind = \"freeze-inputs\"\nposition = 3\nfor_s = 0.3\n";
    let (cfg, log) = logged("wire-clear", 1000, fault);
    let mut child = spawn_run(&cfg, "30");
    let instance = format!("test-{}-wire-clear", std::process::id());
    // Bring-up takes a while: wait for the fault to pass on the wire.
    wait_for_wire_event(&log, "fault-passed", &mut child);
    std::thread::sleep(Duration::from_millis(200));
    let out = piezoctl(&["set", "--instance", &instance, "clear-fault"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: kill(2) on the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let _ = child.stdin.take();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let r = json(&out);
    assert_eq!((r["final_state"].as_str(), r["faults_cleared"].as_u64()), (Some("stopped"), Some(1)), "{r}");
    let wire = wire_log(&log);
    let frames: Vec<&Wire> = wire.iter().filter(|w| w.event == "frame").collect();
    let at = |event: &str| wire.iter().find(|w| w.event == event).unwrap().frame;
    let (injected, passed) = (at("fault-injected"), at("fault-passed"));
    // In Fault: 0 V on every frame until the clear; then live again.
    let zero = |w: &Wire| w.legs_v == [0.0; 4];
    let fault_frames: Vec<&Wire> =
        frames.iter().copied().filter(|w| w.frame > injected + 6 && w.frame <= passed).collect();
    assert!(
        fault_frames.len() > 1000 && fault_frames.iter().all(|w| zero(w)),
        "{} frames in fault",
        fault_frames.len()
    );
    let cleared =
        frames.iter().position(|w| w.frame > passed && !zero(w)).expect("the legs move again after clear-fault");
    assert!(frames[cleared].t_ns > wire.iter().find(|w| w.event == "fault-passed").unwrap().t_ns);
    // The stop: the legs ramp (stop_ramp_s = 0.1 s, 400 frames) to 0 V and
    // the last frame carries exactly 0 V.
    let last = frames.last().unwrap();
    assert_eq!(last.legs_v, [0.0; 4], "the last frame on the wire");
    let last_live = frames.len() - 1 - frames.iter().rev().position(|w| !zero(w)).unwrap();
    let ramp = &frames[last_live - 398..=last_live + 1];
    for pair in ramp.windows(2) {
        for leg in 0..4 {
            let (a, b) = (pair[0].legs_v[leg], pair[1].legs_v[leg]);
            assert!(b.abs() <= a.abs() + 1e-9, "the ramp moves toward 0 V: {a} then {b} on leg {leg}");
        }
    }
    // A ramp, not a drop: halfway through, the highest leg is about half
    // what it was when the ramp began.
    let high = |w: &Wire| w.legs_v.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (start, mid) = (high(ramp[0]), high(ramp[199]));
    assert!(start > 5.0 && (0.4 * start..=0.6 * start).contains(&mid), "ramp from {start} V, halfway {mid} V");
    println!(
        "wire: 0 V in fault over {} frames, live again {} frames after the fault passed, ramp {start:.2} → 0 V",
        fault_frames.len(),
        frames[cleared].frame - passed,
    );
}

#[test]
fn a_wrong_product_id_is_refused_at_start_up_naming_the_position_and_both_ids() {
    let _alone = one_at_a_time();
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
fn a_terminal_of_another_revision_than_the_profile_names_is_refused_and_the_named_one_runs() {
    let _alone = one_at_a_time();
    // The emulated EL5101 reports revision 0x03ff0000 (its SII).
    let run = |name: &str, revision: &str| {
        let to = format!("product_id = 0x13ed3052\nrevision = {revision}");
        let cfg = profile_with(ECAT, name, "product_id = 0x13ed3052", &to, "");
        let cfg = std::fs::read_to_string(&cfg).unwrap().replace("hal = \"ethercat\"", "hal = \"ethercat-emulated\"");
        let path = std::env::temp_dir().join(format!("piezod-test-{}-{name}-e.toml", std::process::id()));
        std::fs::write(&path, cfg).unwrap();
        piezod(&["run", "--config", arg(&path), "--duration", "1"])
    };
    let out = run("other-revision", "0x00120000");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("position 2 (encoder, EL5101): expected revision 0x00120000, found 0x03ff0000"),
        "{stderr}"
    );
    let out = run("same-revision", "0x03ff0000");
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn probe_lists_the_four_terminals_of_the_emulated_rig() {
    let _alone = one_at_a_time();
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
    // Beckhoff's sizes (EL4134 0/8, EL5101 MDP 511 6/4, EL3102 AI
    // Standard 8/0) and the mappings read over CoE, each entry's place.
    for (position, bytes) in [(1, "0/8"), (2, "6/4"), (3, "8/0")] {
        let line = stdout.lines().find(|l| l.starts_with(&format!("{position} "))).unwrap();
        assert!(line.contains(bytes), "{line}");
    }
    assert!(stdout.contains("0x1603: 0x7030:01 16 bit @6.0"), "{stdout}");
    assert!(stdout.contains("0x1602: 0x7010:01 1 bit @0.0") && stdout.contains("0x7010:11 16 bit @2.0"), "{stdout}");
    assert!(stdout.contains("0x6010:10 1 bit @1.7, 0x6010:11 16 bit @2.0, 0x6010:12 16 bit @4.0"), "{stdout}");
    assert!(stdout.contains("0x1802:09 1 bit @5.7, 0x6010:11 16 bit @6.0"), "{stdout}");
    assert_eq!(stdout.matches("read over CoE").count(), 4, "EL4134 Rx, EL5101 Rx + Tx, EL3102 Tx: {stdout}");
    assert_eq!(stdout.matches("firmware (0x100A): 03").count(), 3, "each CoE terminal's version: {stdout}");
    // Each terminal's link and error registers, read over the wire: a
    // fresh segment has no errors, the coupler's terminals hang on its
    // E-bus port 3, and the last terminal closes the line (a link on its
    // input port only).
    assert_eq!(stdout.matches("RX errors 0, lost links 0, watchdog expiries SM 0 PDI 0").count(), 4, "{stdout}");
    let links = |position: &str| stdout.lines().skip_while(|l| !l.starts_with(position)).nth(1).unwrap().trim_start();
    assert!(links("0 ").starts_with("link on ports [0, 3] (DL status"), "{}", links("0 "));
    assert!(links("1 ").starts_with("link on ports [0, 1] (DL status"), "{}", links("1 "));
    assert!(links("3 ").starts_with("link on ports [0] (DL status"), "{}", links("3 "));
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
    let _alone = one_at_a_time();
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
    let tmp = |what: &str| std::env::temp_dir().join(format!("piezod-test-{}-veth.{what}", std::process::id()));
    // tcpdump (as on a real rig's first power-up: hal/ethercat/README.md)
    // records the probe's frames both ways, for the replay below.
    let capture = tmp("pcap");
    let script = format!(
        "ip link add ecatA type veth peer name ecatB && ip link set ecatA up && ip link set ecatB up && \
         ({piezod} probe --interface ecatA 2>&1; echo \"alone=$?\") && \
         (chrt -f 70 taskset -c 0 {emu} --interface ecatB --config {cfg} & echo $! > {pid}) && sleep 0.3 && \
         (tcpdump -i ecatA -B 16384 -w {capture} -U -s 0 ether proto 0x88a4 >/dev/null 2>{dump_log} & \
          echo $! > {dump_pid}) && sleep 1 && \
         {piezod} probe --interface ecatA --config {cfg} --exchange 4000; \
         sleep 1.5; kill -INT $(cat {dump_pid}); \
         {piezod} run --config {cfg} --duration 4 --json; echo \"exit=$?\"; kill $(cat {pid})",
        emu = bin("ecat-emu").display(),
        piezod = bin("piezod").display(),
        cfg = cfg.display(),
        capture = capture.display(),
        pid = tmp("pid").display(),
        dump_pid = tmp("tcpdump-pid").display(),
        dump_log = tmp("tcpdump-log").display(),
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
    // The capture replayed (tcpdump dropped none: it says so on stop): the
    // same probe, in process, answered from it, brings the segment to OP
    // as the captured one did. When the captured exchanges all came back
    // in time, the replay sends every captured frame and no other. (A
    // reply its run gave up on because this host held the RT thread came
    // back fast on the wire: the capture cannot tell, and the replay takes
    // it.)
    let dumped = std::fs::read_to_string(tmp("tcpdump-log")).unwrap();
    assert!(dumped.lines().any(|l| l == "0 packets dropped by kernel"), "{dumped}");
    let out = piezod(&["probe", "--replay", arg(&capture), "--config", arg(&cfg), "--exchange", "4000"]);
    let replayed = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(replayed.contains("4000 exchanges"), "the replay reached OP: {replayed}\n{stderr}");
    let line = replayed.lines().find(|l| l.starts_with("replay: ")).unwrap();
    println!("veth {line}");
    if rtt.contains("; 0 beyond frame_timeout_us") && rtt.ends_with("; 0 failed") {
        assert!(out.status.success(), "{replayed}\n{stderr}");
        let n: Vec<usize> = line.split(' ').filter_map(|w| w.parse().ok()).collect();
        assert!(n.len() == 3 && n[0] == n[1] && n[1] == n[2], "every captured request, no other: {line}");
    }
}

#[test]
fn two_lost_frames_ride_through_flagged_in_telemetry_and_three_in_a_row_fault_naming_the_limit() {
    let _alone = one_at_a_time();
    let fault = |n: u32| format!("[emulator.fault]\nat_s = 3.0\nkind = \"lose-frames\"\nframes = {n}\n");
    let ride = spawn_run(&emulated("ride-2", &fault(2)), "5");
    // The telemetry of the run that rides through, from before the loss
    // (3 s into the run) to after it.
    let instance = format!("test-{}-ride-2", std::process::id());
    wait_until_up(&instance);
    let out = std::env::temp_dir().join(format!("piezod-test-{}-ride-2.csv", std::process::id()));
    let rec = piezoctl(&["record", "--instance", &instance, "--duration", "3.5", "--out", arg(&out)]);
    assert!(rec.status.success(), "{}", String::from_utf8_lossy(&rec.stderr));
    let r = json(&ride.wait_with_output().unwrap());
    let t = json(&spawn_run(&emulated("ride-3", &fault(3)), "5").wait_with_output().unwrap());
    assert_eq!(r["fault"], serde_json::Value::Null, "two lost frames ride through: {r}");
    assert_eq!(r["rt_heap_allocations"], 0);
    let reason = t["fault"].as_str().unwrap_or_default();
    assert!(reason.contains("frame lost, more in a row than ethercat.max_missed_frames (got 3, expected 2)"), "{t}");
    let text = std::fs::read_to_string(&out).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let flags = header.iter().position(|h| *h == "flags").unwrap();
    let held = text
        .lines()
        .skip(1)
        .filter(|l| {
            l.split(',').nth(flags).unwrap().parse::<u32>().unwrap() & protocol::messages::FLAG_INPUTS_HELD != 0
        })
        .count();
    assert!(text.lines().count() > 1000, "the recording covers the loss");
    assert_eq!(held, 2, "the two cycles after the lost frames ran on held inputs");
}

#[test]
fn clear_fault_brings_the_dac_terminal_back_from_safe_op_with_an_error_and_the_legs_move_again() {
    let _alone = one_at_a_time();
    // The EL4134 drops to SAFE-OP with 0x002C at 1 s; clear-fault must
    // acknowledge it and bring it back to OP before the loop resumes.
    let dumps = std::env::temp_dir().join(format!("piezod-test-{}-recover-op-dumps", std::process::id()));
    let _ = std::fs::remove_dir_all(&dumps);
    let fault = format!(
        "[emulator.fault]\nat_s = 1.0\nkind = \"leave-op\"\nposition = 1\n\
         [blackbox]\nseconds = 10.0\ndump_on_stop = true\ndir = \"{}\"\n",
        dumps.display()
    );
    let (cfg, log) = logged("recover-op", 1000, &fault);
    // A DAC terminal out of OP takes no write (it holds its default output,
    // 0 V by the start-up list), so its outputs stay unconfirmed and the
    // loop would end after dead_link_s (0.5 s) as for a dead link: give the
    // clear-fault room here.
    let text = std::fs::read_to_string(&cfg).unwrap().replace("dead_link_s = 0.5", "dead_link_s = 10.0");
    std::fs::write(&cfg, text).unwrap();
    let mut child = spawn_run(&cfg, "30");
    let instance = format!("test-{}-recover-op", std::process::id());
    wait_for_wire_event(&log, "fault-injected", &mut child);
    std::thread::sleep(Duration::from_millis(300));
    let out = piezoctl(&["set", "--instance", &instance, "clear-fault"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    std::thread::sleep(Duration::from_millis(2000));
    // SAFETY: kill(2) on the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let out = child.wait_with_output().unwrap();
    let r = json(&out);
    assert_eq!((r["final_state"].as_str(), r["faults_cleared"].as_u64()), (Some("stopped"), Some(1)), "{r}");
    let wire = wire_log(&log);
    let at = wire.iter().find(|w| w.event == "fault-injected").unwrap().frame;
    let dropped = wire.iter().any(|w| w.event == "dropped" && w.frame >= at);
    let live_again = wire.iter().any(|w| w.event == "frame" && w.frame > at + 800 && w.live && w.legs_v != [0.0; 4]);
    assert!(dropped && live_again, "the DAC dropped the legs, then drove them again after the clear");
    // The stop's flight-recorder dump holds the fault, the cycles the
    // recovery took (each `recover` answer recorded) and the run after:
    // its replay makes the same decisions, bit for bit.
    let stop_dump = r["blackbox_dumps"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|d| d.as_str())
        .find(|d| d.ends_with("-stop.blackbox"));
    let replayed = piezoctl(&["replay", stop_dump.expect("a dump at the stop"), "--json"]);
    let v = json(&replayed);
    assert_eq!((replayed.status.code(), &v["identical"]), (Some(0), &serde_json::Value::Bool(true)), "{v}");
}
