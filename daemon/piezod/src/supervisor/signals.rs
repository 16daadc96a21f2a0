//! Every signal that ends a process by default ends piezod through the
//! safe stop: SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGUSR1 and SIGUSR2 set one
//! flag, which the supervisor turns into a ramp to `daemon.safe_v`.
//! Installed first thing in `main`, so a signal during start-up stops the
//! start before the loop runs. A second signal, while the first is being
//! honoured, ends the process at once (exit 128 + signal), so a start-up or
//! stop that hangs can still be ended without SIGKILL. SIGPIPE stays
//! ignored (Rust's default): a closed stdout makes writes fail, which
//! [`crate::console`] drops.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM, SIGUSR1, SIGUSR2};

use crate::error::Error;

/// The signals that stop piezod safely.
pub const STOP_SIGNALS: [i32; 6] = [SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2];

/// Installs the handlers; the flag turns true at the first stop signal.
pub fn install() -> Result<Arc<AtomicBool>, Error> {
    let term = Arc::new(AtomicBool::new(false));
    for sig in STOP_SIGNALS {
        let setup = |e: std::io::Error| Error::Setup(format!("signal handler for {sig}: {e}"));
        // Order matters: the exit is armed by the flag a first signal set.
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&term)).map_err(setup)?;
        signal_hook::flag::register(sig, Arc::clone(&term)).map_err(setup)?;
    }
    Ok(term)
}
