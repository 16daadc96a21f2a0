//! The nanopositioner's robust IIC: the RT station ([`IicStation`]) plays
//! every axis's trial at 20 kHz (one [`player`] each); per axis a
//! [`Learner`] identifies G_m, updates the feed-forward per DFT bin between
//! trials and carries out the IIC requests, and [`Learners`] runs them
//! together (the identifications in turn); they exchange whole buffers
//! ([`link`]).

mod learner;
pub mod link;
mod player;
mod recorded;
mod station;

pub use learner::axes::Learners;
pub use learner::{Coupling, IicRequest, IicStats, Learner, LearnerParams, ModelHook};
pub use link::{FeedbackCoefficients, FromRt, IicLink, MAX_FEEDBACK_SECTIONS, ToAxis, ToRt};
pub use recorded::{ACQUIRE, LOAD, SPARE};
pub use station::IicStation;
