//! The nanopositioner's robust IIC: the RT station ([`IicStation`]) plays
//! every axis's trial at 20 kHz (one [`player`] each); per axis a
//! [`Learner`] identifies G_m, updates the feed-forward per DFT bin between
//! trials and carries out the IIC requests, and [`Learners`] runs them
//! together (the identifications in turn); they exchange whole buffers
//! ([`link`]).

mod distance;
mod learner;
mod line_trigger;
pub mod link;
mod player;
mod recorded;
mod station;

pub use distance::DistanceTrigger;
pub use learner::axes::Learners;
pub use learner::{Coupling, IicRequest, IicStats, Learner, LearnerOrder, LearnerParams, ModelHook};
pub use line_trigger::{BandTrigger, OnTargetTrigger, TriggerSpec};
pub use link::{FeedbackCoefficients, FromRt, IicLink, MAX_FEEDBACK_SECTIONS, ToAxis, ToRt};
pub use player::{FEEDFORWARD_FADE_S, Ramps};
pub use recorded::{ACQUIRE, LOAD, SPARE, TRIGGER};
pub use station::IicStation;
