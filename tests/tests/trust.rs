//! The trust model of deploy/SECURITY.md, with users this test makes (it
//! needs root, as CI runs; as another user it says so and checks nothing):
//! a service user runs the daemon in its own runtime directory (0750, its
//! group the operators'); a local user outside the group can neither read,
//! steer, block the start, take the instance's name nor hang the tools;
//! the service user's tools (what an operator runs through the shipped sudo
//! rule) watch and steer.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::os::unix::fs::PermissionsExt as _;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{arg, bin, config};

const SERVICE: &str = "piezod-tsvc";
const OUTSIDER: &str = "piezod-tout";
const GROUP: &str = "piezod-tgrp";

fn run(program: &str, args: &[&str]) -> Output {
    Command::new(program).args(args).output().unwrap()
}

/// `useradd`/`groupadd` unless they exist (the names are the test's own).
fn ensure_accounts() {
    if !run("getent", &["group", GROUP]).status.success() {
        assert!(run("groupadd", &["--system", GROUP]).status.success());
    }
    for (user, group) in [(SERVICE, GROUP), (OUTSIDER, "nogroup")] {
        if !run("id", &[user]).status.success() {
            let out =
                run("useradd", &["--system", "--no-create-home", "--gid", group, "--shell", "/usr/sbin/nologin", user]);
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        }
    }
}

/// `program args` as `user` (with that user's groups), in the runtime directory `dir`.
fn as_user(user: &str, dir: &str, program: &std::path::Path, args: &[&str]) -> Command {
    let mut c = Command::new("setpriv");
    let group = if user == SERVICE { GROUP } else { "nogroup" };
    c.args([&format!("--reuid={user}"), &format!("--regid={group}"), "--init-groups", "--"])
        .arg(program)
        .args(args)
        .env("PIEZOD_RUNTIME_DIR", dir);
    c
}

fn output_as(user: &str, dir: &str, program: &str, args: &[&str]) -> (Option<i32>, String, Duration) {
    let start = Instant::now();
    let out = as_user(user, dir, &bin(program), args).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.code(), text, start.elapsed())
}

fn start_service(dir: &str, cfg: &std::path::Path, instance: &str) -> Child {
    let mut daemon =
        as_user(SERVICE, dir, &bin("piezod"), &["run", "--config", arg(cfg), "--duration", "30", "--json"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
    for _ in 0..100 {
        if output_as(SERVICE, dir, "piezoctl", &["status", "--instance", instance]).0 == Some(0) {
            return daemon;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = daemon.kill();
    let _ = daemon.wait();
    panic!("the service's daemon did not come up")
}

#[test]
fn outside_the_group_nothing_inside_it_everything() {
    // SAFETY: geteuid only reads the process's id.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("trust: needs root to create its users (CI runs as root); nothing checked");
        return;
    }
    ensure_accounts();
    let dir = std::env::temp_dir().join(format!("piezod-trust-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // As systemd's RuntimeDirectory=piezod, RuntimeDirectoryMode=0750 makes it.
    assert!(run("chown", &[&format!("{SERVICE}:{GROUP}"), arg(&dir)]).status.success());
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o750)).unwrap();
    let dir = arg(&dir).to_owned();
    let cfg = config("trust", "");
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    let instance = format!("test-{}-trust", std::process::id());

    // The outsider cannot take the name first, so cannot block the start.
    let (code, text, _) = output_as(OUTSIDER, &dir, "piezod", &["run", "--config", arg(&cfg), "--duration", "5"]);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("permission denied") && text.contains(GROUP), "{text}");
    // Nor by planting files where the daemon's shared memory will be: each
    // run's prefix is random, so no planted name is the one it uses.
    let planted = format!("/dev/shm/piezod.{instance}.0000000000000000.planted");
    std::fs::write(&planted, b"garbage").unwrap();
    std::fs::set_permissions(&planted, std::fs::Permissions::from_mode(0o666)).unwrap();

    let daemon = start_service(&dir, &cfg, &instance);
    let _ = std::fs::remove_file(&planted);

    // Outside the group: neither read nor steer; the message says why.
    for args in [&["status", "--instance", &instance][..], &["set", "--instance", &instance, "velocity", "5"]] {
        let (code, text, _) = output_as(OUTSIDER, &dir, "piezoctl", args);
        assert_eq!(code, Some(1), "{args:?}: {text}");
        assert!(text.contains("permission denied") && text.contains(GROUP), "{args:?}: {text}");
    }
    // Inside: the service user's tools watch and steer.
    let (code, text, _) = output_as(SERVICE, &dir, "piezoctl", &["status", "--instance", &instance]);
    assert_eq!(code, Some(0), "{text}");
    let (code, text, _) = output_as(SERVICE, &dir, "piezoctl", &["set", "--instance", &instance, "velocity", "12"]);
    assert_eq!(code, Some(0), "{text}");

    // The one segment iceoryx2 leaves writable by everyone: damaging it
    // makes the tools give up after their deadline, not hang.
    let mgmt = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.starts_with(&format!("piezod.{instance}.")) && name.ends_with("global_mgmt")
        })
        .expect("the daemon's global management segment");
    let truncate =
        as_user(OUTSIDER, &dir, std::path::Path::new("/usr/bin/truncate"), &["-s", "0", arg(&mgmt)]).output().unwrap();
    assert!(truncate.status.success(), "the residual risk SECURITY.md names: it is world-writable");
    let (code, text, took) = output_as(SERVICE, &dir, "piezoctl", &["status", "--instance", &instance]);
    assert_ne!(code, Some(0), "{text}");
    assert!(took < Duration::from_secs(15) && text.contains("gave up"), "{took:?}: {text}");

    // The loop itself ran on, untouched: SIGTERM still stops it safely.
    assert!(run("kill", &["-TERM", &daemon.id().to_string()]).status.success());
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let s = common::json(&out);
    assert_eq!(s["final_volts"], serde_json::json!([0.0, 0.0, 0.0, 0.0]), "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}
