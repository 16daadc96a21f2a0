//! A full `/dev/shm` is an error, never a SIGBUS: each run gets a tmpfs of
//! its own as `/dev/shm` in a private mount namespace (`unshare`), too small
//! for the daemon's segments, or filled while it runs. Needs root, as CI
//! runs; as another user it says so and checks nothing.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::Command;

use common::{IIC_PROFILE, arg, bin, profile_with, state_home};

/// Runs `script` with `/dev/shm` a fresh tmpfs of `size` in a mount
/// namespace of its own (`$PIEZOD`, `$PIEZOCTL`, `$CFG` and `$INSTANCE` set);
/// its stdout and stderr together. `None` when not root.
fn in_small_shm(name: &str, size: &str, script: &str) -> Option<String> {
    // SAFETY: geteuid only reads the process's id.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("shared_memory: needs root to mount a tmpfs (CI runs as root); nothing checked");
        return None;
    }
    let cfg = profile_with(IIC_PROFILE, name, "", "", "");
    let out = Command::new("unshare")
        .args(["--mount", "--propagation", "private", "sh", "-c"])
        .arg(format!("mount -t tmpfs -o size={size} tmpfs /dev/shm && {script}"))
        .env("PIEZOD", bin("piezod"))
        .env("PIEZOCTL", bin("piezoctl"))
        .env("CFG", arg(&cfg))
        .env("INSTANCE", format!("test-{}-{name}", std::process::id()))
        .env("XDG_STATE_HOME", state_home())
        .output()
        .unwrap();
    Some(format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn a_daemon_without_room_for_its_segments_refuses_to_start() {
    // 100 MiB: more than the tools' floor, less than the 20 kHz telemetry
    // segment (≈ 203 MB). Before the check it ended with SIGBUS (rc 135).
    let Some(out) = in_small_shm("shm-small", "100m", r#"$PIEZOD run --config "$CFG" --duration 5; echo "rc=$?""#)
    else {
        return;
    };
    assert!(out.contains("rc=1"), "{out}");
    assert!(out.contains("shared memory is exhausted: /dev/shm has 100 MiB free"), "{out}");
}

#[test]
fn a_dev_shm_filled_while_the_daemon_runs_stops_the_tools_with_an_error_and_not_the_daemon() {
    // 400 MiB: room for the daemon (300 MiB stopped holding it when the
    // telemetry sample grew by the digital lines' 8 bytes); then filled to the last byte. The
    // daemon's segments were written whole when made, so it runs on and
    // stops safely; a tool refuses before it maps anything.
    let script = r#"
        $PIEZOD run --config "$CFG" --duration 60 > /dev/null 2>&1 &
        d=$!
        for i in $(seq 100); do $PIEZOCTL status --instance "$INSTANCE" > /dev/null 2>&1 && break; sleep 0.2; done
        dd if=/dev/zero of=/dev/shm/filler bs=1M 2> /dev/null
        echo "free=$(df --output=avail /dev/shm | tail -1 | tr -d " ")"
        $PIEZOCTL status --instance "$INSTANCE"; echo "status=$?"
        sleep 2
        kill -TERM $d; wait $d; echo "daemon=$?"
    "#;
    let Some(out) = in_small_shm("shm-filled", "400m", script) else { return };
    assert!(out.contains("free=0"), "the filler must fill it: {out}");
    assert!(out.contains("status=1") && out.contains("shared memory is exhausted"), "{out}");
    assert!(out.contains("daemon=0"), "a safe stop, not SIGBUS (daemon=135): {out}");
}
