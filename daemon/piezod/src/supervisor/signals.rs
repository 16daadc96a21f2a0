//! Every signal that ends a process by default and can be caught ends
//! piezod through the safe stop: each sets one flag, which the supervisor
//! turns into the ramp to `daemon.safe_v`. That is the usual stop signals
//! (TERM, INT, HUP, QUIT), the user's (USR1, USR2), the timers' (ALRM,
//! VTALRM, PROF), a UPS daemon's PWR, the resource limits' XCPU, IO, STKFLT,
//! SYS, TRAP and every real-time signal. SIGXFSZ is caught and does nothing:
//! a write beyond `LimitFSIZE=` then fails with EFBIG, which the writer
//! reports like any other write error. SIGPIPE stays ignored (Rust's
//! default): a closed stdout makes writes fail, which [`crate::console`]
//! drops.
//!
//! Installed first thing in `main`, so a signal during start-up stops the
//! start before the loop runs. A second stop signal changes nothing: the
//! ramp (at most `daemon.stop_ramp_s` ≤ 2 s) and every start-up step are
//! bounded, so nothing needs cutting short, and a double Ctrl-C must not
//! leave the legs mid-ramp. Only SIGKILL (and SIGSTOP) end or freeze piezod
//! without the ramp; the synchronous faults SIGSEGV, SIGBUS, SIGILL, SIGFPE
//! and SIGABRT are the process's own crash, not a request, and are left to
//! their default (the EtherCAT terminals' watchdog is what holds then).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use libc::{SIGPWR, SIGSTKFLT};
use signal_hook::consts::{
    SIGALRM, SIGHUP, SIGINT, SIGIO, SIGPROF, SIGQUIT, SIGSYS, SIGTERM, SIGTRAP, SIGUSR1, SIGUSR2, SIGVTALRM, SIGXCPU,
    SIGXFSZ,
};

use crate::error::Error;

/// The named signals that stop piezod safely.
pub const STOP_SIGNALS: [i32; 15] = [
    SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2, SIGALRM, SIGVTALRM, SIGPROF, SIGPWR, SIGXCPU, SIGIO, SIGSTKFLT,
    SIGSYS, SIGTRAP,
];

/// Every signal that stops piezod safely: the named ones and the real-time
/// signals SIGRTMIN…SIGRTMAX (those the C library keeps for itself lie
/// below SIGRTMIN and are not touched).
pub fn stop_signals() -> impl Iterator<Item = i32> {
    STOP_SIGNALS.into_iter().chain(libc::SIGRTMIN()..=libc::SIGRTMAX())
}

/// Installs the handlers; the flag turns true at the first stop signal.
pub fn install() -> Result<Arc<AtomicBool>, Error> {
    let term = Arc::new(AtomicBool::new(false));
    let setup = |sig: i32, e: std::io::Error| Error::Setup(format!("signal handler for {sig}: {e}"));
    for sig in stop_signals() {
        signal_hook::flag::register(sig, Arc::clone(&term)).map_err(|e| setup(sig, e))?;
    }
    // Caught, so the kernel's default (a core dump) never happens; the
    // write that exceeded the limit fails instead.
    signal_hook::flag::register(SIGXFSZ, Arc::new(AtomicBool::new(false))).map_err(|e| setup(SIGXFSZ, e))?;
    Ok(term)
}
