//! The bottom floor of piezod: what runs on the real-time thread. The
//! periodic loop ([`rt_loop`]) drives any [`RtStation`]; it shares with the
//! rest of the process only atomics and bounded lock-free queues
//! ([`RtShared`]). Nothing here knows the profile, the IPC server or the
//! learner: they sit above and hand in what the loop needs.

pub mod alloc_counter;
mod blackbox;
mod change_log;
mod cycle;
mod events;
mod histogram;
mod lifecycle;
pub mod on_target;
mod os;
pub mod recording;
mod rt_loop;
mod shared;
mod station;

pub use blackbox::{
    BlackboxRing, Call, CycleRecord, FLAG_LATE_FAULT, FLAG_OVERRUN_FAULT, FLAG_STOP_SEEN, IO_CALLS, IoRecord, NOT_READ,
    RECOVERING, STALE_INPUTS, status_code, status_kind,
};
pub use change_log::{CLEAR_FAULT, ChangeLog, ChangeRecord, Recorded};
pub use cycle::{Lifecycle, LifecycleLimits, LifecycleState, Step};
pub use events::{EventKind, EventRing, RtEvent};
pub use histogram::LatencyHistogram;
pub use lifecycle::FaultReason;
pub use os::{RtSetupError, hold_dma_latency_zero, lock_memory, monotonic_ns, set_fifo_priority};
pub use rt_loop::{OverrunPolicy, RtOutcome, RtParams, run};
pub use shared::{Interval, RtShared};
pub use station::{LoopCommand, RtStation};
