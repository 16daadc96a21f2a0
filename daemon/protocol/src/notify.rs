//! systemd's notify protocol (`sd_notify`), without libsystemd: one datagram
//! per message to `$NOTIFY_SOCKET` (a path, or `@name` for the abstract
//! namespace). Outside systemd (and without a `NOTIFY_SOCKET` of a test's
//! or CI's own) every call is a no-op. piezod and piezod-bridge both say
//! `READY=1` with it, each when it serves.

use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

#[derive(Debug)]
pub struct Notifier {
    target: Option<(UnixDatagram, SocketAddr)>,
    watchdog: Option<Duration>,
}

impl Notifier {
    pub fn from_env() -> Self {
        let target = std::env::var("NOTIFY_SOCKET").ok().and_then(|path| {
            let addr = match path.strip_prefix('@') {
                Some(name) => SocketAddr::from_abstract_name(name.as_bytes()).ok()?,
                None => SocketAddr::from_pathname(&path).ok()?,
            };
            Some((UnixDatagram::unbound().ok()?, addr))
        });
        // WATCHDOG_USEC applies to us only when WATCHDOG_PID is ours or unset.
        let ours = std::env::var("WATCHDOG_PID").map_or(true, |pid| pid == std::process::id().to_string());
        let watchdog = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|us| us.parse::<u64>().ok())
            .filter(|_| ours)
            .map(Duration::from_micros);
        Self { target, watchdog }
    }

    /// The interval at which to ping: half the watchdog timeout.
    pub fn watchdog_ping_interval(&self) -> Option<Duration> {
        self.watchdog.map(|t| t / 2)
    }

    /// Sends one notify message (e.g. `READY=1`, `STATUS=…`). Failures are
    /// ignored: systemd being gone must not disturb the loop.
    pub fn send(&self, message: &str) {
        if let Some((socket, addr)) = &self.target {
            let _ = socket.send_to_addr(message.as_bytes(), addr);
        }
    }
}
