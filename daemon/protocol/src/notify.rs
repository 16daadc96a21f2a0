//! systemd's notify protocol (`sd_notify`), without libsystemd: one datagram
//! per message to `$NOTIFY_SOCKET` (a path, or `@name` for the abstract
//! namespace). Outside systemd (and without a `NOTIFY_SOCKET` of a test's
//! or CI's own) every call is a no-op. piezod and piezod-bridge both say
//! `READY=1` with it, each when it serves.
//!
//! The socket is non-blocking: a reader that does not read (a supervisor
//! that stalls, a test that stopped listening) fills its queue — ten
//! datagrams by Linux's default `net.unix.max_dgram_qlen` — and a blocking
//! send would then stop the daemon's main thread, which also runs the
//! stop. A message that does not fit is dropped instead.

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
        let target = std::env::var("NOTIFY_SOCKET").ok().and_then(|path| Self::target(&path));
        // WATCHDOG_USEC applies to us only when WATCHDOG_PID is ours or unset.
        let ours = std::env::var("WATCHDOG_PID").map_or(true, |pid| pid == std::process::id().to_string());
        let watchdog = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|us| us.parse::<u64>().ok())
            .filter(|_| ours)
            .map(Duration::from_micros);
        Self { target, watchdog }
    }

    /// The socket a `NOTIFY_SOCKET` value names, non-blocking.
    fn target(path: &str) -> Option<(UnixDatagram, SocketAddr)> {
        let addr = match path.strip_prefix('@') {
            Some(name) => SocketAddr::from_abstract_name(name.as_bytes()).ok()?,
            None => SocketAddr::from_pathname(path).ok()?,
        };
        let socket = UnixDatagram::unbound().ok()?;
        socket.set_nonblocking(true).ok()?;
        Some((socket, addr))
    }

    /// The interval at which to ping: half the watchdog timeout.
    pub fn watchdog_ping_interval(&self) -> Option<Duration> {
        self.watchdog.map(|t| t / 2)
    }

    /// Sends one notify message (e.g. `READY=1`, `STATUS=…`). Failures are
    /// ignored, a full queue included: systemd being gone or slow must not
    /// disturb the daemon.
    pub fn send(&self, message: &str) {
        if let Some((socket, addr)) = &self.target {
            let _ = socket.send_to_addr(message.as_bytes(), addr);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reader_that_never_reads_does_not_stall_the_sender() {
        let path = std::env::temp_dir().join(format!("notify-test-{}.sock", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let reader = UnixDatagram::bind(&path).unwrap();
        let notifier = Notifier { target: Notifier::target(path.to_str().unwrap()), watchdog: None };
        let (done_tx, done) = std::sync::mpsc::channel();
        // Far more than the queue holds; a blocking send would stop at the
        // eleventh and never say done.
        std::thread::spawn(move || {
            for i in 0..1000 {
                notifier.send(&format!("STATUS={i}"));
            }
            done_tx.send(()).unwrap();
        });
        assert!(done.recv_timeout(Duration::from_secs(30)).is_ok(), "sending to a full queue blocked");
        // What fit is there, first message first.
        let mut buf = [0u8; 64];
        let n = reader.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"STATUS=0");
        let _ = std::fs::remove_file(&path);
    }
}
