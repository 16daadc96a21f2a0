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

/// `useradd`/`groupadd` unless they exist (the names are the test's own);
/// once at a time, as the tests run in parallel.
fn ensure_accounts() {
    static ONCE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = ONCE.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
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
            .env("NOTIFY_SOCKET", common::notify::socket(&common::instance_of(cfg)))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
    common::wait_until_up(instance);
    let (code, text, _) = output_as(SERVICE, dir, "piezoctl", &["status", "--instance", instance]);
    if code != Some(0) {
        let _ = daemon.kill();
        let _ = daemon.wait();
        panic!("the service's daemon is up but its user's status failed: {text}");
    }
    daemon
}

/// As root (else `None`: it says so and the test checks nothing): the
/// accounts, a runtime directory `piezod-<name>-<pid>` of the service's as
/// systemd's RuntimeDirectory=piezod, RuntimeDirectoryMode=0750 makes it, a
/// profile everyone can read, and the instance's name.
fn service_setup(name: &str) -> Option<(std::path::PathBuf, std::path::PathBuf, String)> {
    // SAFETY: geteuid only reads the process's id.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("trust: needs root to create its users (CI runs as root); nothing checked");
        return None;
    }
    ensure_accounts();
    let dir = std::env::temp_dir().join(format!("piezod-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    assert!(run("chown", &[&format!("{SERVICE}:{GROUP}"), arg(&dir)]).status.success());
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o750)).unwrap();
    let cfg = config(name, "");
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    Some((dir, cfg, format!("test-{}-{name}", std::process::id())))
}

#[test]
fn outside_the_group_nothing_inside_it_everything() {
    let Some((dir, cfg, instance)) = service_setup("trust") else { return };
    let dir = arg(&dir).to_owned();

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

/// `piezod run` as root with `env` (the runtime directory's variables
/// cleared first), its exit code and output.
fn root_run(cfg: &std::path::Path, env: &[(&str, &str)], seconds: &str) -> (Option<i32>, String) {
    let mut c = common::command("piezod");
    c.args(["run", "--config", arg(cfg), "--duration", seconds])
        .env_remove("PIEZOD_RUNTIME_DIR")
        .env_remove("XDG_RUNTIME_DIR")
        .envs(env.iter().copied());
    let out = c.output().unwrap();
    (out.status.code(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn a_planted_runtime_directory_is_refused_naming_its_owner() {
    // SAFETY: geteuid only reads the process's id.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("trust: needs root to create its users (CI runs as root); nothing checked");
        return;
    }
    if std::path::Path::new("/run/piezod").exists() {
        eprintln!("trust: /run/piezod exists on this host, so the fallback is never used; nothing checked");
        return;
    }
    ensure_accounts();
    // A temporary directory like /tmp (sticky, world-writable): the
    // fallback <tmp>/piezod-0 is where any local user can get first.
    let tmp = std::env::temp_dir().join(format!("piezod-plant-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let fallback = tmp.join("piezod-0");
    let cfg = config("planted", "");
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    let env = [("TMPDIR", arg(&tmp))];
    let plant = |args: &[&str]| {
        let out = as_user(OUTSIDER, "", std::path::Path::new(args[0]), &args[1..]).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    // A directory of the outsider's, open to all, and one closed to all.
    for mode in ["777", "700"] {
        plant(&["/bin/mkdir", "-m", mode, arg(&fallback)]);
        let (code, text) = root_run(&cfg, &env, "1");
        assert_eq!(code, Some(1), "{text}");
        assert!(text.contains(&format!("belongs to user {OUTSIDER}")) && text.contains("planted"), "{text}");
        assert!(run("rm", &["-rf", arg(&fallback)]).status.success());
    }
    // A symlink to root's own directory.
    let victim = tmp.join("victim");
    std::fs::create_dir_all(&victim).unwrap();
    plant(&["/bin/ln", "-s", arg(&victim), arg(&fallback)]);
    let (code, text) = root_run(&cfg, &env, "1");
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("symlink"), "{text}");
    assert_eq!(std::fs::read_dir(&victim).unwrap().count(), 0, "nothing was written through the link");
    assert!(run("rm", &["-f", arg(&fallback)]).status.success());
    // Nothing planted: piezod makes it, root's, 0750, and runs.
    let (code, text) = root_run(&cfg, &env, "1");
    assert_eq!(code, Some(0), "{text}");
    let meta = std::fs::symlink_metadata(&fallback).unwrap();
    assert!(meta.is_dir() && std::os::unix::fs::MetadataExt::uid(&meta) == 0);
    assert_eq!(meta.permissions().mode() & 0o777, 0o750);
    let _ = std::fs::remove_dir_all(&tmp);
}

#[test]
fn the_lock_can_be_neither_held_by_the_group_nor_broken_by_deleting_it() {
    let Some((dir, cfg, instance)) = service_setup("lock") else { return };
    let dir_s = arg(&dir).to_owned();
    let daemon = start_service(&dir_s, &cfg, &instance);
    let lock = dir.join(format!("{instance}.lock"));
    assert_eq!(std::fs::metadata(&lock).unwrap().permissions().mode() & 0o777, 0o600, "the owner's alone");
    // A member of the group cannot open the lock, so cannot hold it.
    let member = Command::new("setpriv")
        .args([&format!("--reuid={OUTSIDER}"), &format!("--regid={GROUP}"), "--clear-groups", "--", "flock", "-n"])
        .arg(&lock)
        .arg("true")
        .output()
        .unwrap();
    assert!(!member.status.success(), "a group member took the lock");
    // Deleted under the running daemon: a second daemon started at once is
    // refused by the pid file, which names the first, before it touches
    // the lock path; within a second the first has put its lock back,
    // which refuses the next one as usual.
    std::fs::remove_file(&lock).unwrap();
    let args = ["run", "--config", arg(&cfg), "--duration", "2"];
    let (code, text, _) = output_as(SERVICE, &dir_s, "piezod", &args);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("is already running (pid"), "{text}");
    std::thread::sleep(Duration::from_millis(1500));
    assert!(lock.exists(), "the running daemon put its lock file back");
    let (code, text, _) = output_as(SERVICE, &dir_s, "piezod", &args);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("already running"), "{text}");
    assert!(run("kill", &["-TERM", &daemon.id().to_string()]).status.success());
    let out = daemon.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let _ = std::fs::remove_dir_all(&dir);
}
