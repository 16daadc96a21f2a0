//! What the RT thread has to say, as fixed-size records: it never calls
//! `tracing` (formatting allocates, subscribers lock). It pushes an
//! [`RtEvent`] into a preallocated ring and goes on; a thread above turns
//! the records into structured log events. A full ring drops the record
//! and counts it, never waits.

use std::sync::atomic::{AtomicU64, Ordering};

use control_core::rt::RcTrip;
use crossbeam_queue::ArrayQueue;
use protocol::State;

use super::lifecycle::FaultReason;

/// What happened. `Copy`, no heap: built on the RT thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    /// The lifecycle moved.
    State { from: State, to: State },
    /// The loop went to Fault for this reason; `safe_written`: the safe
    /// outputs reached the device in the same cycle.
    Fault { reason: FaultReason, safe_written: bool },
    /// The safe write of a fault or stop did not reach the device (it is
    /// retried every cycle).
    SafeWriteFailed(FaultReason),
    /// A retried safe write reached the device after `cycles` failed cycles.
    SafeWriteRecovered { cycles: u64 },
    /// The safe outputs were not confirmed for `cycles` cycles in a row (the
    /// last failure: `reason`): the link is dead and the loop ends.
    LinkDead { cycles: u64, reason: FaultReason },
    /// A clear-fault request found the stage not ready to run: the loop
    /// stays in Fault and asks it again each cycle.
    Recovering,
    /// The stage did not come back within `cycles` cycles of a clear-fault
    /// request (the last answer's failure, if it failed): the loop stays in
    /// Fault until the next request.
    RecoveryGaveUp { cycles: u64, reason: Option<FaultReason> },
    /// A wake-up `periods` periods late: those cycles were skipped.
    Stalled { periods: u64 },
    /// A run of consecutive overruns ended after `cycles` cycles.
    OverrunBurst { cycles: u64 },
    /// A validated change took effect (`what` names it).
    ChangeApplied { what: &'static str },
    /// A change the station refused after all (a validator bug); nothing changed.
    ChangeRefused { what: &'static str, reason: &'static str },
    /// The repetitive controller's supervisor faded it out.
    RcTripped(RcTrip),
}

/// One record: the cycle it happened in and CLOCK_MONOTONIC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RtEvent {
    pub k: u64,
    pub t_ns: i64,
    pub kind: EventKind,
}

/// The bounded ring between the RT thread and the logger.
#[derive(Debug)]
pub struct EventRing {
    queue: ArrayQueue<RtEvent>,
    dropped: AtomicU64,
}

impl EventRing {
    pub fn new(capacity: usize) -> Self {
        Self { queue: ArrayQueue::new(capacity.max(1)), dropped: AtomicU64::new(0) }
    }

    /// Wait-free; a full ring counts the record as dropped.
    #[inline]
    pub fn push(&self, event: RtEvent) {
        if self.queue.push(event).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn pop(&self) -> Option<RtEvent> {
        self.queue.pop()
    }

    /// Records the ring had no room for, since start.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_drops_and_counts_instead_of_waiting() {
        let ring = EventRing::new(2);
        let e = |k| RtEvent { k, t_ns: 0, kind: EventKind::OverrunBurst { cycles: 3 } };
        (0..5).for_each(|k| ring.push(e(k)));
        assert_eq!(ring.dropped(), 3);
        assert_eq!(ring.pop().map(|e| e.k), Some(0));
        assert_eq!(ring.pop().map(|e| e.k), Some(1));
        assert_eq!(ring.pop(), None);
    }
}
