//! A bound on how long a verb may take. iceoryx2 waits on shared memory
//! other processes can reach; one whose segments were damaged (the global
//! management segment is writable by every local user, see
//! deploy/SECURITY.md) can make its calls spin. The tool then gives up
//! after its deadline instead of hanging its caller; so it does when a
//! bridge does not answer.

use std::sync::mpsc::{RecvTimeoutError, Sender, channel};
use std::time::Duration;

/// Disarmed when dropped; if it lives past its time, the process exits 1.
#[derive(Debug)]
pub struct Deadline {
    _disarm: Sender<()>,
}

impl Deadline {
    /// Ends the process with a message naming `instance` unless dropped
    /// within `limit`; `remote`: the verb goes through a bridge, whose
    /// advice differs from the local one.
    pub fn arm(limit: Duration, instance: &str, remote: bool) -> Self {
        let (disarm, armed) = channel::<()>();
        let advice = if remote {
            "is its bridge running, reachable and not overloaded? docs/bridge.md"
        } else {
            "its iceoryx2 files may be damaged; restarting the daemon renews them, see deploy/SECURITY.md"
        };
        let instance = instance.to_owned();
        let _ = std::thread::Builder::new().name("piezoctl-deadline".into()).spawn(move || {
            if armed.recv_timeout(limit) == Err(RecvTimeoutError::Timeout) {
                piezod::console::error(&format!(
                    "piezoctl: gave up after {limit:?}: instance '{instance}' did not answer ({advice})"
                ));
                std::process::exit(1);
            }
        });
        Self { _disarm: disarm }
    }
}
