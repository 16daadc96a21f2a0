//! Readiness as systemd hears it: a `NOTIFY_SOCKET` of the test's own per
//! started process (daemon or bridge), read for the lines it says. A test
//! waits for `READY=1` (or a `STATUS=` line) instead of asking the process
//! until an answer stops failing: nothing is tried twice.
//!
//! Nobody reads a socket between two waits; the sender's queue fills and
//! its later lines are dropped (the notifier does not block: see
//! `protocol::notify`). The lines a test waits for come early or rarely.

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One bound socket: whose it is, and every line heard on it so far.
struct Listener {
    name: String,
    socket: UnixDatagram,
    heard: Vec<String>,
}

static LISTENERS: Mutex<Vec<Listener>> = Mutex::new(Vec::new());

/// A socket bound for `name` (an instance, a bridge), to be its process's
/// `NOTIFY_SOCKET`; a socket bound before for `name` is replaced.
pub fn socket(name: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("piezod-{name}.notify"));
    let _ = std::fs::remove_file(&path);
    let socket = UnixDatagram::bind(&path).unwrap();
    // A daemon run as another user (the trust tests) must reach it too.
    std::fs::set_permissions(&path, std::os::unix::fs::PermissionsExt::from_mode(0o777)).unwrap();
    let mut listeners = LISTENERS.lock().unwrap();
    listeners.retain(|l| l.name != name);
    listeners.push(Listener { name: name.to_owned(), socket, heard: Vec::new() });
    path
}

/// Waits until `name`'s process has said the line `line` (now or before),
/// at most `timeout`; panics naming what it did say.
pub fn wait_for_line(name: &str, line: &str, timeout: Duration) {
    let mut listeners = LISTENERS.lock().unwrap();
    let l = listeners.iter_mut().find(|l| l.name == name);
    let l = l.unwrap_or_else(|| panic!("{name} was started without a notify socket"));
    let deadline = Instant::now() + timeout;
    let mut buf = [0u8; 4096];
    while !l.heard.iter().any(|h| h == line) {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "{name} did not say {line} within {timeout:?}; it said {:?}", l.heard);
        l.socket.set_read_timeout(Some(left)).unwrap();
        match l.socket.recv(&mut buf) {
            Ok(n) => l.heard.extend(String::from_utf8_lossy(&buf[..n]).lines().map(str::to_owned)),
            Err(e) => panic!("{name} did not say {line} within {timeout:?} ({e}); it said {:?}", l.heard),
        }
    }
}
