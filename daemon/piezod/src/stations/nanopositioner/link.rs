//! The nanopositioner's two threads exchange whole buffers, never share
//! them: each axis's learner sends [`ToRt`] messages through the RT loop's
//! change queue (addressed to its axis: [`ToAxis`], the station's change),
//! the RT thread swaps what it is given with what it holds and hands the
//! old buffers back as [`FromRt`] through the axis's [`IicLink`], so it
//! never allocates or frees.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use wave::ScanClocks;

use super::line_trigger::TriggerSpec;

use control_core::rt::Biquad;
use crossbeam_queue::ArrayQueue;
use protocol::Axis;

/// Most second-order sections of a C_fb a running loop takes.
pub const MAX_FEEDBACK_SECTIONS: usize = 8;

/// C_fb's coefficients in fixed storage: dropped on the RT thread, they free nothing.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeedbackCoefficients {
    pub gain: f64,
    pub sections: heapless::Vec<Biquad, MAX_FEEDBACK_SECTIONS>,
}

/// Learner → RT thread: the nanopositioner station's change type. Every
/// buffer is `capacity` samples long.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // C_fb inline on purpose: see `FeedbackCoefficients`
pub enum ToRt {
    /// From the next trial boundary on: play `feedforward` (and follow
    /// `reference` with its `clocks`, and run `feedback` as C_fb, when given) with
    /// `trial_samples` per trial.
    Load {
        feedforward: Vec<f64>,
        reference: Option<Vec<f64>>,
        /// With a reference: the scan clocks it carries (a raster wave's, on x), or none.
        clocks: Option<ScanClocks>,
        feedback: Option<FeedbackCoefficients>,
        trial_samples: usize,
        generation: u64,
    },
    /// Storage the next measured trial's error is handed back in.
    Spare(Vec<f64>),
    /// Acquire the plant input and output (the identification's experiment)
    /// over `u.len()` samples, from the
    /// start of the `skip_trials + 1`-th trial after the last load took effect.
    Acquire { u: Vec<f64>, y: Vec<f64>, skip_trials: u32 },
    /// A trigger output on digital line `line` from this axis's position
    /// (`None`: the line's trigger off); from the server, not a learner.
    Trigger { line: u32, trigger: Option<TriggerSpec> },
}

/// The station's change: a learner's (or the server's) message for its axis.
#[derive(Debug)]
pub struct ToAxis {
    pub axis: Axis,
    pub message: ToRt,
}

/// RT thread → learner.
#[derive(Debug)]
pub enum FromRt {
    /// A measured trial's error, of the feed-forward of `generation`.
    Captured { error: Vec<f64>, trial_samples: usize, generation: u64 },
    /// An acquisition's plant input and output, complete.
    Acquired { u: Vec<f64>, y: Vec<f64> },
    /// A buffer the RT thread no longer holds.
    Spent(Vec<f64>),
    /// A load the RT thread could not take (a learner bug), its buffers back.
    Refused { feedforward: Vec<f64>, reference: Option<Vec<f64>>, reason: &'static str },
}

/// The RT thread's way back to the learner, and the learner's state the
/// RT thread puts into its telemetry flags.
#[derive(Debug)]
pub struct IicLink {
    /// Holds what the RT thread can hand back for every message the change
    /// queue holds (≤ 2 each) and more, so it is never full in practice.
    pub from_rt: ArrayQueue<FromRt>,
    /// Buffers leaked because `from_rt` was full after all (freeing them
    /// here would call the allocator on the RT thread).
    pub leaked: AtomicU64,
    pub identifying: AtomicBool,
    pub learning_off: AtomicBool,
}

impl ToRt {
    /// A short name for the event log.
    pub fn name(&self) -> &'static str {
        match self {
            ToRt::Load { .. } => "feed-forward load",
            ToRt::Spare(_) => "capture buffer",
            ToRt::Acquire { .. } => "identification acquisition",
            ToRt::Trigger { trigger: Some(t), .. } => t.name(),
            ToRt::Trigger { trigger: None, .. } => "trigger off",
        }
    }

    /// Gives every buffer the message holds to `f`.
    pub fn into_buffers(self, mut f: impl FnMut(Vec<f64>)) {
        match self {
            ToRt::Load { feedforward, reference, .. } => {
                f(feedforward);
                reference.into_iter().for_each(f);
            }
            ToRt::Spare(b) => f(b),
            ToRt::Acquire { u, y, .. } => {
                f(u);
                f(y);
            }
            ToRt::Trigger { .. } => {}
        }
    }
}

impl Default for IicLink {
    fn default() -> Self {
        Self {
            from_rt: ArrayQueue::new(64),
            leaked: AtomicU64::new(0),
            identifying: AtomicBool::new(true),
            learning_off: AtomicBool::new(false),
        }
    }
}

impl IicLink {
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    pub(super) fn hand_back(&self, m: FromRt) {
        if let Err(m) = self.from_rt.push(m) {
            std::mem::forget(m);
            self.leaked.fetch_add(1, Ordering::Relaxed);
        }
    }
}
