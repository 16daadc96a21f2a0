//! What a learner trades with the RT thread: its pool of trial buffers
//! (every buffer it hands over has the capacity the RT thread was built
//! for, and comes back to the pool), and the sends through the change queue.

use std::sync::atomic::Ordering;
use wave::ScanClocks;

use super::Learner;
use crate::config::{POOL_BUFFERS, SPARE_BUFFERS};
use crate::rt::LoopCommand;
use crate::stations::nanopositioner::link::{FeedbackCoefficients, ToAxis, ToRt};

impl Learner {
    /// Hands the RT thread this axis's capture buffers.
    pub(super) fn hand_spares(&mut self) {
        for _ in 0..SPARE_BUFFERS {
            let spare = self.buffer();
            self.send(ToRt::Spare(spare));
        }
    }

    /// Everything the RT thread handed back. Never blocks.
    pub(super) fn poll_link(&mut self) {
        let leaked = self.link.leaked.load(Ordering::Relaxed);
        if leaked > self.leaked {
            tracing::warn!(axis = %self.p.axis, leaked, "the RT thread leaked IIC buffers: its return queue was full");
            self.leaked = leaked;
        }
        while let Some(m) = self.link.from_rt.pop() {
            self.receive(m);
        }
    }

    pub(super) fn buffer(&mut self) -> Vec<f64> {
        self.pool.pop().unwrap_or_else(|| vec![0.0; self.p.capacity])
    }

    pub(super) fn buffer_from(&mut self, data: &[f64]) -> Vec<f64> {
        let mut b = self.buffer();
        b[..data.len()].copy_from_slice(data);
        b[data.len()..].fill(0.0);
        b
    }

    pub(super) fn recycle(&mut self, b: Vec<f64>) {
        if b.len() == self.p.capacity && self.pool.len() < POOL_BUFFERS {
            self.pool.push(b);
        }
    }

    /// Spares and acquisitions: the RT thread takes every change at its next
    /// cycle, so the queue fills only when the loop has ended, and requests
    /// are refused before that (`request`).
    pub(super) fn send(&self, m: ToRt) {
        let change = ToAxis { axis: self.p.axis, message: m };
        let _ = self.rt.submit(LoopCommand::Station(change));
    }

    /// A load of the next generation; the generation advances only if the
    /// RT thread will see it, so its captures keep matching.
    pub(super) fn send_load(
        &mut self,
        feedforward: Vec<f64>,
        reference: Option<(Vec<f64>, Option<ScanClocks>)>,
        feedback: Option<FeedbackCoefficients>,
        trial_samples: usize,
    ) -> bool {
        let generation = self.generation + 1;
        let (reference, clocks) = reference.map_or((None, None), |(r, c)| (Some(r), c));
        let load = ToRt::Load { feedforward, reference, clocks, feedback, trial_samples, generation };
        let change = ToAxis { axis: self.p.axis, message: load };
        match self.rt.submit(LoopCommand::Station(change)) {
            Ok(()) => {
                self.generation = generation;
                self.stats.trial_samples.store(trial_samples as u64, Ordering::Relaxed);
                true
            }
            Err(LoopCommand::Station(ToAxis { message, .. })) => {
                tracing::warn!(axis = %self.p.axis, "the RT thread takes no changes: IIC load dropped");
                message.into_buffers(|b| self.recycle(b));
                false
            }
            Err(_) => false,
        }
    }
}
