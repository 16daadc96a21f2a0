//! Helpers of the end-to-end tests, which start the real binaries of two
//! other packages: `cargo test --workspace` builds them (each package with
//! an integration test has its binaries built) next to this test's own
//! executable, where [`bin`] finds them.

#![allow(dead_code)] // each test file uses its own subset
#![allow(clippy::unwrap_used)]

pub mod notify;

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

pub const PROFILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/walking-piezo-dvrc.toml");
pub const IIC_PROFILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/nanopositioner-iic.toml");

/// The walking-piezo profile with a daemon instance name of its own (tests
/// run in parallel and must never share an iceoryx2 service), one key
/// replaced (`from` → `to`, so TOML sees no duplicate) and `extra` appended.
pub fn config_with(name: &str, from: &str, to: &str, extra: &str) -> PathBuf {
    profile_with(PROFILE, name, from, to, extra)
}

/// [`config_with`] for any shipped profile.
pub fn profile_with(profile: &str, name: &str, from: &str, to: &str, extra: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("piezod-test-{}-{name}.toml", std::process::id()));
    let base = std::fs::read_to_string(profile).unwrap();
    assert!(base.contains(from), "profile lacks {from}");
    let (head, tail) = base.split_once("\ninstance = ").expect("the profile names its instance");
    let rest = tail.split_once('\n').map_or("", |(_, r)| r);
    let unique = format!("{head}\ninstance = \"test-{}-{name}\"\n{rest}", std::process::id());
    let text = unique.replacen(from, to, 1);
    std::fs::write(&path, format!("{text}\n{extra}\n")).unwrap();
    path
}

pub fn config(name: &str, extra: &str) -> PathBuf {
    config_with(name, "", "", extra)
}

pub fn config_replacing(name: &str, from: &str, to: &str) -> PathBuf {
    config_with(name, from, to, "")
}

pub fn arg(path: &std::path::Path) -> &str {
    path.to_str().unwrap()
}

/// The binary `name` of this build (target/<profile>/<name>).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(|deps| deps.parent()).unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: `cargo test --workspace` (or `cargo build -p {name}`) builds it",
        path.display()
    );
    path
}

/// Where the tests' flight-recorder dumps go (never the user's state directory).
pub fn state_home() -> PathBuf {
    std::env::temp_dir().join(format!("piezod-test-state-{}", std::process::id()))
}

/// The binary `name`, its dumps under [`state_home`].
pub fn command(name: &str) -> Command {
    let mut c = Command::new(bin(name));
    c.env("XDG_STATE_HOME", state_home()).env_remove("LOGS_DIRECTORY");
    c
}

pub fn piezod(args: &[&str]) -> Output {
    command("piezod").args(args).output().unwrap()
}

pub fn piezoctl(args: &[&str]) -> Output {
    Command::new(bin("piezoctl")).args(args).output().unwrap()
}

pub fn json(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("no JSON summary ({e}) in:\n{stdout}"))
}

/// The `instance = "…"` a profile names.
pub fn instance_of(cfg: &std::path::Path) -> String {
    let text = std::fs::read_to_string(cfg).unwrap();
    let line = text.lines().find(|l| l.starts_with("instance = ")).expect("the profile names its instance");
    line.trim_start_matches("instance = ").split('"').nth(1).unwrap().to_owned()
}

/// `piezod` to run `cfg`, with a notify socket for its instance
/// ([`wait_until_up`] waits on it).
pub fn daemon_command(cfg: &std::path::Path) -> Command {
    let mut c = command("piezod");
    c.env("NOTIFY_SOCKET", notify::socket(&instance_of(cfg)));
    c
}

/// `piezod run --config cfg --duration seconds --json`, stdout piped for the
/// final JSON report.
pub fn spawn_run(cfg: &std::path::Path, seconds: &str) -> Child {
    daemon_command(cfg)
        .args(["run", "--config", arg(cfg), "--duration", seconds, "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Waits (at most 20 s: a loaded host may take seconds to bring a daemon
/// up) for the daemon of `instance`, started by [`daemon_command`], to say
/// READY=1 — which it says once its status is served. Nothing is asked
/// before; once ready, it returns at once.
pub fn wait_until_up(instance: &str) {
    notify::wait_for_line(instance, "READY=1", Duration::from_secs(20));
}

/// The instance's status as `piezoctl status --json` prints it; `None`
/// when nobody answers.
pub fn status(instance: &str) -> Option<serde_json::Value> {
    let out = piezoctl(&["status", "--instance", instance, "--json"]);
    out.status.success().then(|| serde_json::from_slice(&out.stdout).unwrap())
}

/// Once the daemon is up, watches its status (every 200 ms) until `until`
/// holds or `timeout` passes, and returns the last one (the caller asserts
/// on it). Every status must answer: a failed one is a failure, not asked
/// again.
pub fn wait_for_status(
    instance: &str,
    timeout: Duration,
    until: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    wait_until_up(instance);
    let start = Instant::now();
    loop {
        let s = status(instance).unwrap_or_else(|| panic!("{instance} is up but did not answer its status"));
        if until(&s) || start.elapsed() > timeout {
            return s;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The files of a flight-recorder dump, relative to it, sorted.
pub fn dump_files(dump: &std::path::Path) -> Vec<String> {
    let names = |d: &std::path::Path| -> Vec<String> {
        std::fs::read_dir(d).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect()
    };
    let mut all = names(dump);
    all.retain(|n| n != "changes");
    all.extend(names(&dump.join("changes")).into_iter().map(|n| format!("changes/{n}")));
    all.sort();
    all
}

/// A copy of a dump's files in `to` (to harm one of them).
pub fn copy_dump(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to.join("changes")).unwrap();
    for name in dump_files(from) {
        std::fs::copy(from.join(&name), to.join(&name)).unwrap();
    }
}

/// Until the background `piezoctl record` says its recording is armed
/// (its stderr, which must be piped): from then on a `trigger` reaches it,
/// so the caller triggers once and asserts the answer instead of retrying
/// a refusal. Its stderr is drained from here on, so it never blocks.
pub fn wait_armed(record: &mut Child) {
    use std::io::BufRead as _;
    let stderr = record.stderr.take().expect("the recorder's stderr is piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let (start, mut said) = (Instant::now(), Vec::new());
    while let Ok(line) = rx.recv_timeout(Duration::from_secs(30).saturating_sub(start.elapsed())) {
        if line.contains(" armed, trigger ") {
            return;
        }
        said.push(line);
    }
    panic!("the recording was never armed; piezoctl said: {said:?}");
}
