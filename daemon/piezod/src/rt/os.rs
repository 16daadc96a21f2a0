//! The Linux real-time calls, each wrapped once, safely, with an error that
//! names the call and the OS reason.

use std::fs::File;
use std::io::Write;

/// A real-time setting the OS refused: the call and its reason. The loop
/// runs degraded (and says so) unless `--require-rt` was asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtSetupError(String);

impl std::fmt::Display for RtSetupError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RtSetupError {}

fn last_os_error(call: &str) -> RtSetupError {
    RtSetupError(format!("{call}: {}", std::io::Error::last_os_error()))
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page of the process may be
/// swapped out or faulted in lazily once the loop runs.
pub fn lock_memory() -> Result<(), RtSetupError> {
    // SAFETY: mlockall takes flags only and touches no Rust-managed memory.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 { Ok(()) } else { Err(last_os_error("mlockall")) }
}

/// SCHED_FIFO at `priority` for the calling thread.
pub fn set_fifo_priority(priority: i32) -> Result<(), RtSetupError> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: `param` is a valid sched_param for the duration of the call;
    // pthread_self() is always a valid handle for the calling thread.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(RtSetupError(format!(
            "pthread_setschedparam(SCHED_FIFO, {priority}): {}",
            std::io::Error::from_raw_os_error(rc)
        )))
    }
}

/// The one CPU the calling thread may run on, if its affinity allows
/// exactly one (pinned by `daemon.rt_cpu`, or inherited from the unit's
/// `CPUAffinity=`).
pub fn single_cpu() -> Option<usize> {
    // SAFETY: cpu_set_t is plain data, zero is a valid empty set that
    // sched_getaffinity fills; CPU_ISSET reads indices below CPU_SETSIZE;
    // pid 0 means the calling thread.
    let set = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        set
    };
    let mut allowed = (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) });
    match (allowed.next(), allowed.next()) {
        (Some(cpu), None) => Some(cpu),
        _ => None,
    }
}

/// Pins the calling thread to one CPU.
pub fn pin_to_cpu(cpu: usize) -> Result<(), RtSetupError> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(RtSetupError(format!("CPU {cpu} is beyond CPU_SETSIZE")));
    }
    // SAFETY: cpu_set_t is plain data, zero is a valid empty set; CPU_SET is
    // given an index below CPU_SETSIZE; pid 0 means the calling thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 { Ok(()) } else { Err(last_os_error(&format!("sched_setaffinity(CPU {cpu})"))) }
}

/// CLOCK_MONOTONIC in ns.
#[inline]
pub fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns`
/// (`clock_nanosleep` with TIMER_ABSTIME, restarted after signals).
#[inline]
pub fn sleep_until(deadline_ns: i64) {
    let ts = libc::timespec { tv_sec: deadline_ns / 1_000_000_000, tv_nsec: deadline_ns % 1_000_000_000 };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be
        // null with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Holds `/dev/cpu_dma_latency` at 0 µs while alive: the CPU stays out of
/// deep idle states whose exit latency would show up as wake-up latency.
#[derive(Debug)]
pub struct DmaLatencyGuard {
    _file: File,
}

pub fn hold_dma_latency_zero() -> Result<DmaLatencyGuard, RtSetupError> {
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .map_err(|e| RtSetupError(format!("open /dev/cpu_dma_latency: {e}")))?;
    file.write_all(&0i32.to_ne_bytes()).map_err(|e| RtSetupError(format!("write /dev/cpu_dma_latency: {e}")))?;
    Ok(DmaLatencyGuard { _file: file })
}

/// Touches `bytes` of stack so its pages are mapped (and, after mlockall,
/// locked) before the loop starts.
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 8 * 1024;
    fn touch(remaining: usize) {
        let buf = [0u8; CHUNK];
        std::hint::black_box(&buf);
        if remaining > CHUNK {
            touch(remaining - CHUNK);
        }
    }
    touch(bytes);
}
