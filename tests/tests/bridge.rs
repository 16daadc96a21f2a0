//! piezod beyond its host: a piezod-bridge relays an instance over Zenoh,
//! and piezoctl --zenoh (another process, its own Zenoh session) watches
//! and steers it through it. Loopback TCP only, multicast scouting off.
//! This proves the relaying and its recovery, not a network's timing.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::{IIC_PROFILE, bin, config, json, notify, profile_with, spawn_run, wait_until_up};

/// A port of this test process's own (tests run in parallel).
fn port(offset: u16) -> u16 {
    20_000 + (std::process::id() % 20_000) as u16 + offset
}

/// A child process ended when the test ends, passed or not.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The tests of this file one at a time: each runs a 20 kHz or 4 kHz
/// daemon, a bridge and a recorder, which on two cores is enough at once.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A running bridge (ended when the test ends) and what it tells systemd:
/// its notify socket is the test's own.
struct Bridge {
    _process: Guard,
    name: String,
}

impl Bridge {
    /// Until it says READY=1: it serves its instance, a peer reaches it.
    fn ready(&self) {
        notify::wait_for_line(&self.name, "READY=1", Duration::from_secs(20));
    }

    /// Until it says `STATUS=serving …` with exactly this.
    fn serving(&self, what: &str) {
        notify::wait_for_line(&self.name, &format!("STATUS=serving {what}"), Duration::from_secs(20));
    }
}

/// A bridge of `instance` listening on `port`, steering from loopback.
fn bridge(port: u16, instance: &str) -> Bridge {
    bridge_with(port, instance, &["--steer", "unauthenticated"])
}

fn bridge_with(port: u16, instance: &str, extra: &[&str]) -> Bridge {
    let listen = format!("tcp/127.0.0.1:{port}");
    spawn_bridge("test-host", instance, &[&["--listen", &listen, "--multicast", "off"][..], extra].concat())
}

/// A bridge of `instance` as `host` with these arguments, quiet.
fn spawn_bridge(host: &str, instance: &str, args: &[&str]) -> Bridge {
    static STARTED: AtomicUsize = AtomicUsize::new(0);
    let name = format!("bridge-{}-{}", std::process::id(), STARTED.fetch_add(1, Ordering::Relaxed));
    let process = Command::new(bin("piezod-bridge"))
        .args(["--host", host, "--instance", instance])
        .args(args)
        .env("NOTIFY_SOCKET", notify::socket(&name))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    Bridge { _process: Guard(process), name }
}

#[test]
fn a_bridge_is_read_only_unless_told_and_a_second_one_stands_by() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config("bridge-ro", "");
    let instance = format!("test-{}-bridge-ro", std::process::id());
    let daemon = spawn_run(&cfg, "30");
    wait_until_up(&instance);
    let (pa, pb) = (port(2), port(3));
    // A: read-only, attached first. B: steering, in the same Zenoh network.
    let a = bridge_with(pa, &instance, &[]);
    a.ready();
    remote_status(pa, "test-host", &instance);
    let set = |p| -> serde_json::Value {
        let out = remote(p, &["set", "--instance", &instance, "velocity", "11"]);
        serde_json::from_slice(&out.stdout).unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&out.stderr)))
    };
    let refused = set(pa);
    assert_eq!(refused["code"], 10, "{refused}");
    assert!(refused["reason"].as_str().unwrap().contains("read-only"), "{refused}");
    // B stands by while A holds the instance.
    let b = bridge_with(pb, &instance, &["--steer", "unauthenticated", "--connect", &format!("tcp/127.0.0.1:{pa}")]);
    std::thread::sleep(Duration::from_secs(2));
    // A third bridge names another host: a host-less set would reach both
    // and is refused before anything is sent, naming them.
    let listen = format!("tcp/127.0.0.1:{}", port(4));
    let endpoint = format!("tcp/127.0.0.1:{pa}");
    let c = spawn_bridge("other-host", &instance, &["--listen", &listen, "--multicast", "off", "--connect", &endpoint]);
    c.ready();
    // C declared its liveliness token before it said READY=1, and before
    // its first status; that status, seen through A, has crossed the C–A
    // link behind the token: A knows C serves the instance.
    remote_status(pa, "other-host", &instance);
    let out = Command::new(bin("piezoctl"))
        .args(["--zenoh", &endpoint, "set", "--instance", &instance, "velocity", "11"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(err.contains("several hosts") && err.contains("other-host") && err.contains("nothing was sent"), "{err}");
    drop(c);
    // A gone: B takes the instance over at its next scan (and only then
    // says READY=1) and steers.
    drop(a);
    b.ready();
    let accepted = remote_json(pb, &["set", "--instance", &instance, "velocity", "11"]);
    assert_eq!(accepted["accepted"], true, "{accepted}");
    drop(b);
    let _ = Command::new("kill").args(["-TERM", &daemon.id().to_string()]).status();
    let report = json(&daemon.wait_with_output().unwrap());
    assert_eq!(report["changes_applied"], 1, "the one accepted, applied once; the refused ones never: {report}");
}

fn remote(port: u16, args: &[&str]) -> std::process::Output {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    Command::new(bin("piezoctl")).args(["--zenoh", &endpoint, "--host", "test-host"]).args(args).output().unwrap()
}

/// [`remote`]'s answer as JSON; a failure names what the tool said.
fn remote_json(port: u16, args: &[&str]) -> serde_json::Value {
    let out = remote(port, args);
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| panic!("{args:?}: {:?}: {}", out.status, String::from_utf8_lossy(&out.stderr)))
}

/// The next status of `instance` on `host` through the bridge at `port`
/// (piezoctl waits up to 3 s; one comes every second): once the bridge is
/// ready it must answer.
fn remote_status(port: u16, host: &str, instance: &str) -> serde_json::Value {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = Command::new(bin("piezoctl"))
        .args(["--zenoh", &endpoint, "--host", host, "status", "--instance", instance, "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "no status over Zenoh: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// A 20 kHz nanopositioner `name` (for 60 s: long enough for a test on a
/// slow host; stopped by SIGTERM) and a steering bridge of it on
/// `port(offset)`, once a status has crossed: the daemon, the bridge, the
/// instance, the port.
fn iic_behind_a_bridge(name: &str, offset: u16) -> (Child, Bridge, String, u16) {
    let cfg = profile_with(IIC_PROFILE, name, "", "", "");
    let instance = format!("test-{}-{name}", std::process::id());
    let daemon = spawn_run(&cfg, "60");
    wait_until_up(&instance);
    let p = port(offset);
    let relay = bridge(p, &instance);
    relay.ready();
    remote_status(p, "test-host", &instance);
    (daemon, relay, instance, p)
}

#[test]
fn twenty_khz_telemetry_and_commands_cross_the_bridge() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (daemon, relay, instance, p) = iic_behind_a_bridge("bridge-iic", 0);
    // 10 s of 20 kHz telemetry at a subscriber in another process.
    let out = remote(p, &["record", "--instance", &instance, "--duration", "10"]);
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{r}");
    assert_eq!((r["sequence_gaps"].as_u64(), r["lost_samples"].as_u64()), (Some(0), Some(0)), "{r}");
    // Every sample the loop made reached the recorder (no gap, none lost);
    // how many cycles a loaded VM fits into 10 s is its scheduling, not the
    // bridge's: that it ran at all is what this bound says.
    assert!(r["samples"].as_u64().unwrap() > 100_000, "{r}");
    // A new subscription is routed within milliseconds, with batches in
    // flight: each recording starts after the bridge's sync answer, so
    // short ones in a row (the start is where the race was) have no gap.
    for _ in 0..5 {
        let out = remote(p, &["record", "--instance", &instance, "--duration", "1"]);
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!((r["sequence_gaps"].as_u64(), r["lost_samples"].as_u64()), (Some(0), Some(0)), "{r}");
        assert!(r["samples"].as_u64().unwrap() > 0, "{r}");
    }
    // A valid command is accepted and applied; a bad one refused with its code.
    let ok: serde_json::Value =
        serde_json::from_slice(&remote(p, &["set", "--instance", &instance, "setpoint", "100"]).stdout).unwrap();
    assert_eq!(ok["accepted"], true, "{ok}");
    let nan: serde_json::Value =
        serde_json::from_slice(&remote(p, &["set", "--instance", &instance, "setpoint", "NaN"]).stdout).unwrap();
    assert_eq!(nan["code"], 3, "{nan}");
    let no_axis: serde_json::Value =
        serde_json::from_slice(&remote(p, &["set", "--instance", &instance, "--axis", "y", "iic-reset"]).stdout)
            .unwrap();
    assert_eq!(no_axis["code"], 7, "{no_axis}");
    // A wave of 8000 points travels in two parts and is loaded; one beyond
    // the travel is refused with the daemon's reason; both over Zenoh.
    let dir = std::env::temp_dir().join(format!("piezod-test-{}-bridge-wave", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let points: Vec<String> =
        (0..8000).map(|k| format!("{:.6}", 100.0 * (std::f64::consts::TAU * k as f64 / 8000.0).sin())).collect();
    std::fs::write(dir.join("p.txt"), points.join("\n")).unwrap();
    let wave = dir.join("w.toml");
    std::fs::write(&wave, "[x]\nsegments = [{ kind = \"points\", file = \"p.txt\", dt_s = 5e-5 }]\n").unwrap();
    let out = remote(p, &["wave", "load", "--instance", &instance, "--file", wave.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{said} {}", String::from_utf8_lossy(&out.stderr));
    assert!(said.starts_with("loaded: x over 8000 cycles"), "{said}");
    std::fs::write(&wave, "[x]\nsegments = [{ kind = \"line\", from_nm = 0.0, to_nm = 20000.0, duration_s = 0.1 }]\n")
        .unwrap();
    let out = remote(p, &["wave", "load", "--instance", &instance, "--file", wave.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("outside the travel"), "{out:?}");
    let out = remote(p, &["wave", "show", "--instance", &instance]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("x over 8000 cycles"), "the refused one replaced nothing");
    std::fs::remove_dir_all(&dir).unwrap();
    drop(relay);
    let _ = Command::new("kill").args(["-TERM", &daemon.id().to_string()]).status();
    let out = daemon.wait_with_output().unwrap();
    let report = json(&out);
    assert_eq!(out.status.code(), Some(0), "a safe stop: {report}");
}

#[test]
fn the_data_recorder_crosses_the_bridge_and_a_killed_remote_tool_releases_it() {
    use piezoctl::client::recording::read::read;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (daemon, relay, instance, p) = iic_behind_a_bridge("bridge-rec", 6);
    // The command at 20 kHz, the file written on the tool's side.
    let out = std::env::temp_dir().join(format!("piezod-test-{}-bridge-rec.mcap", std::process::id()));
    let path = out.to_str().unwrap();
    let run =
        remote(p, &["record", "--instance", &instance, "--duration", "2", "--signals", "e_nm,y_nm,u_v", "--out", path]);
    let r: serde_json::Value = serde_json::from_slice(&run.stdout)
        .unwrap_or_else(|_| panic!("{:?}: {}", run.status, String::from_utf8_lossy(&run.stderr)));
    println!("{r}");
    assert_eq!(run.status.code(), Some(0), "{r}");
    assert_eq!((r["rows"].as_u64(), r["lost"].as_u64()), (Some(40_000), Some(0)), "2 s of 20 kHz, nothing lost: {r}");
    let file = read(&out).unwrap();
    let x = &file.groups["/x"];
    assert_eq!(x.k.len(), 40_000);
    assert!(x.k.windows(2).all(|w| w[1] == w[0] + 1), "every cycle once");
    assert_eq!(
        file.metadata["piezod.run"]["controller"], "robust-iic",
        "the run's description came through the bridge"
    );
    // A remote tool killed while its recording is armed: the bridge lets
    // go of the stream, the daemon's lease ends the recording, and a new
    // one on the daemon's host is accepted within seconds (not "running").
    let mut armed = Command::new(bin("piezoctl"))
        .args(["--zenoh", &format!("tcp/127.0.0.1:{p}"), "--host", "test-host", "record", "--instance", &instance])
        .args(["--signals", "e_nm", "--trigger", "command", "--out", &format!("{path}.armed.mcap")])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    common::wait_armed(&mut armed);
    // Asked by `trigger`, which subscribes to nothing (a tool that
    // subscribed would itself hold the daemon's lease): accepted while the
    // remote recording runs, refused with "no recording is running" after.
    let trigger = || Command::new(bin("piezoctl")).args(["trigger", "--instance", &instance]).output().unwrap();
    let fired = trigger();
    assert!(fired.status.success(), "the armed remote recording takes its trigger: {fired:?}");
    let local = || {
        Command::new(bin("piezoctl"))
            .args(["record", "--instance", &instance, "--signals", "e_nm", "--duration", "0.1"])
            .args(["--out", &format!("{path}.local.csv")])
            .output()
            .unwrap()
    };
    let refused = local();
    assert_eq!(refused.status.code(), Some(2), "the remote recording holds the recorder: {refused:?}");
    armed.kill().unwrap();
    let _ = armed.wait();
    let killed = Instant::now();
    loop {
        let t = trigger();
        if !t.status.success() {
            assert!(String::from_utf8_lossy(&t.stderr).contains("no recording is running"), "{t:?}");
            break;
        }
        assert!(killed.elapsed() < Duration::from_secs(15), "the recorder stayed held after its remote tool died");
        std::thread::sleep(Duration::from_millis(100));
    }
    let freed = killed.elapsed();
    assert!(local().status.success(), "a new recording is accepted once the dead tool's ended");
    println!("the recorder was free again {freed:?} after the remote tool was killed");
    drop(relay);
    let _ = Command::new("kill").args(["-TERM", &daemon.id().to_string()]).status();
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "a safe stop: {}", json(&out));
}

#[test]
fn a_stopped_remote_subscriber_costs_the_others_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = profile_with(IIC_PROFILE, "bridge-slow", "", "", "");
    let instance = format!("test-{}-bridge-slow", std::process::id());
    let daemon = spawn_run(&cfg, "90");
    wait_until_up(&instance);
    let p = port(5);
    let relay = bridge(p, &instance);
    relay.ready();
    // Learning (identified and designed), so that the learner answers a set
    // at once: each status must answer, learning takes its time.
    let start = Instant::now();
    while remote_status(p, "test-host", &instance)["iic_state"] != 1 {
        assert!(start.elapsed() < Duration::from_secs(40), "the IIC never started learning");
        std::thread::sleep(Duration::from_millis(300));
    }
    // A subscriber of 20 s that stops reading (SIGSTOP) for about 7 of
    // them: its socket buffers fill within a second or two at 20 kHz, and
    // its batches are dropped from then on. (Stopped past Zenoh's 10 s
    // lease, it would lose its session instead, and nothing would be
    // congested any more.)
    let endpoint = format!("tcp/127.0.0.1:{p}");
    let slow = Command::new(bin("piezoctl"))
        .args(["--zenoh", &endpoint, "--host", "test-host", "record", "--instance", &instance, "--duration", "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let signal = |name: &str| Command::new("kill").args([name, &slow.id().to_string()]).status().unwrap();
    assert!(signal("-STOP").success());
    std::thread::sleep(Duration::from_secs(1));
    // Meanwhile another subscriber gets every batch, and commands are answered.
    let r = remote_json(p, &["record", "--instance", &instance, "--duration", "4"]);
    println!("beside a stopped subscriber: {r}");
    assert_eq!((r["sequence_gaps"].as_u64(), r["lost_samples"].as_u64()), (Some(0), Some(0)), "{r}");
    assert!(r["samples"].as_u64().unwrap() > 0, "{r}");
    let ok = remote_json(p, &["set", "--instance", &instance, "setpoint", "100"]);
    assert_eq!(ok["accepted"], true, "{ok}");
    // The stopped one lost its own batches while it was stopped, and counts
    // them when it reads on.
    assert!(signal("-CONT").success());
    let out = slow.wait_with_output().unwrap();
    let lost: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| panic!("{:?}: {}", out.status, String::from_utf8_lossy(&out.stderr)));
    println!("the stopped subscriber: {lost}");
    assert!(lost["sequence_gaps"].as_u64().unwrap() > 0, "it was never congested: the test proves nothing: {lost}");
    drop(relay);
    let _ = Command::new("kill").args(["-TERM", &daemon.id().to_string()]).status();
    assert_eq!(daemon.wait_with_output().unwrap().status.code(), Some(0));
}

#[test]
fn a_restarted_bridge_and_a_restarted_daemon_are_picked_up_again() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config("bridge-restart", "");
    let instance = format!("test-{}-bridge-restart", std::process::id());
    let p = port(1);
    let mut first = Guard(spawn_run(&cfg, "30"));
    wait_until_up(&instance);
    let relay = bridge(p, &instance);
    relay.ready();
    remote_status(p, "test-host", &instance);
    // A remote recorder across a bridge restart resumes by itself.
    let endpoint = format!("tcp/127.0.0.1:{p}");
    let recorder = Command::new(bin("piezoctl"))
        .args(["--zenoh", &endpoint, "--host", "test-host", "record", "--instance", &instance, "--duration", "8"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    drop(relay);
    std::thread::sleep(Duration::from_secs(1));
    let relay = bridge(p, &instance);
    let r: serde_json::Value = serde_json::from_slice(&recorder.wait_with_output().unwrap().stdout).unwrap();
    println!("across the bridge restart: {r}");
    // 8 s at 4 kHz; the second or so without a bridge is missing, and counted.
    let samples = r["samples"].as_u64().unwrap();
    assert!(samples > 4_000 * 4, "the recorder must have resumed after the restart: {r}");
    assert!(r["lost_samples"].as_u64().unwrap() > 0, "the gap is counted: {r}");
    // The daemon restarts (a new run, a new prefix): the bridge attaches to it by itself.
    let _ = Command::new("kill").args(["-TERM", &first.0.id().to_string()]).status();
    let _ = first.0.wait();
    let second = spawn_run(&cfg, "15");
    wait_until_up(&instance);
    // This bridge attached to the first run once; the new run is its second.
    relay.serving(&format!("{instance} (attachment 2)"));
    let s = remote_status(p, "test-host", &instance);
    assert_eq!(s["state"], 2, "the new run is active: {s}");
    let fleet = remote(p, &["fleet", "--json"]);
    let rows: serde_json::Value = serde_json::from_slice(&fleet.stdout).unwrap();
    assert!(
        rows.as_array().unwrap().iter().any(|r| r["instance"] == instance.as_str() && r["host"] == "test-host"),
        "{rows}"
    );
    // Through the bridge to the new run: a valid change reaches the loop,
    // a bad one is refused at the bridge and changes nothing.
    let ok: serde_json::Value =
        serde_json::from_slice(&remote(p, &["set", "--instance", &instance, "velocity", "12"]).stdout).unwrap();
    assert_eq!(ok["accepted"], true, "{ok}");
    let bad: serde_json::Value =
        serde_json::from_slice(&remote(p, &["set", "--instance", &instance, "velocity", "inf"]).stdout).unwrap();
    assert_eq!(bad["code"], 3, "{bad}");
    drop(relay);
    let out = second.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(json(&out)["changes_applied"], 1, "exactly the valid change was applied");
}

/// piezoctl through a bridge as the user of a client configuration.
fn as_user(config: &std::path::Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(bin("piezoctl"))
        .args(["--zenoh-config", common::arg(config), "--host", "test-host"])
        .args(args)
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| serde_json::json!({ "stderr": String::from_utf8_lossy(&out.stderr) }))
}

#[test]
fn an_authenticating_bridge_lets_operators_steer_viewers_watch_and_strangers_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config("bridge-auth", "");
    let instance = format!("test-{}-bridge-auth", std::process::id());
    let daemon = spawn_run(&cfg, "60");
    wait_until_up(&instance);
    let p = port(4);
    let creds = std::env::temp_dir().join(format!("piezod-test-{}-zenoh", std::process::id()));
    let _ = std::fs::remove_dir_all(&creds);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/zenoh/make-credentials.sh");
    let made = Command::new(script)
        .args([common::arg(&creds), &format!("tcp/127.0.0.1:{p}"), "operator:alice", "viewer:bob"])
        .output()
        .unwrap();
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let (bridge_cfg, operators) = (creds.join("bridge.json5"), creds.join("operators"));
    let relay = spawn_bridge(
        "test-host",
        &instance,
        &[
            "--zenoh-config",
            common::arg(&bridge_cfg),
            "--steer",
            "authenticated",
            "--operators",
            common::arg(&operators),
        ],
    );
    let (alice, bob) = (creds.join("alice.json5"), creds.join("bob.json5"));
    relay.ready();
    let seen = as_user(&bob, &["status", "--instance", &instance, "--json"]);
    assert_eq!(seen["state"], 2, "the viewer sees the active loop: {seen}");
    // The viewer watches, without a gap, and is told why it may not steer.
    let r = as_user(&bob, &["record", "--instance", &instance, "--duration", "1"]);
    assert_eq!((r["sequence_gaps"].as_u64(), r["lost_samples"].as_u64()), (Some(0), Some(0)), "{r}");
    let refused = as_user(&bob, &["set", "--instance", &instance, "velocity", "11"]);
    assert_eq!(refused["code"], 10, "{refused}");
    assert!(refused["reason"].as_str().unwrap().contains("'bob' may watch"), "{refused}");
    // The operator steers.
    let accepted = as_user(&alice, &["set", "--instance", &instance, "velocity", "11"]);
    assert_eq!(accepted["accepted"], true, "{accepted}");
    // Without credentials, or with a wrong password, nothing at all.
    let stranger = remote(p, &["status", "--instance", &instance]);
    assert!(!stranger.status.success(), "a peer without credentials saw a status");
    let text = std::fs::read_to_string(&alice).unwrap();
    let password = text.split("\"password\": \"").nth(1).unwrap().split('"').next().unwrap();
    let forged = creds.join("forged.json5");
    std::fs::write(&forged, text.replace(password, "guessed")).unwrap();
    let guessed = as_user(&forged, &["set", "--instance", &instance, "velocity", "12"]);
    assert!(guessed["stderr"].is_string(), "a wrong password reached the bridge: {guessed}");
    drop(relay);
    let _ = Command::new("kill").args(["-TERM", &daemon.id().to_string()]).status();
    let report = json(&daemon.wait_with_output().unwrap());
    assert_eq!(report["changes_applied"], 1, "the operator's change alone: {report}");
}
