//! The nanopositioner's robust IIC: the RT station ([`IicStation`]) plays
//! the trial at 20 kHz; the [`Learner`] identifies G_m, updates the
//! feed-forward per DFT bin between trials and carries out the IIC
//! requests; they exchange whole buffers ([`link`]).

mod learner;
pub mod link;
mod station;

pub use learner::{IicRequest, IicStats, Learner, LearnerParams, ModelHook};
pub use link::{FeedbackCoefficients, FromRt, IicLink, MAX_FEEDBACK_SECTIONS, ToRt};
pub use station::IicStation;
