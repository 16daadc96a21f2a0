//! piezod's wire contract, shared by the daemon and every tool: the
//! `#[repr(C)]` iceoryx2 payloads with their versions and type names
//! ([`messages`]), the wire enums ([`State`], [`LearnerState`], [`Axis`]),
//! the typed [`Request`] (and [`Addressed`]: a request with its axis) with
//! its [`Reject`] codes, sorted per stage ([`routed`]), the data recorder's signals and triggers ([`signals`]), how to reach a daemon's services: on the host
//! ([`iox`]) and beyond it through `piezod-bridge` ([`remote`]), and its runtime files
//! ([`runtime`], read with [`bounded_file`]). A C header (`examples/c/piezod_messages.h`) and the
//! Python mirrors are checked against this crate.

pub mod bounded_file;
pub mod iox;
pub mod messages;
pub mod notify;
pub mod number;
pub mod remote;
pub mod request;
pub mod routed;
pub mod runtime;
pub mod shm;
pub mod signals;
mod state;

pub use number::Compact;
pub use request::{Addressed, BandSpec, CommandKind, DistanceSpec, Reject, Rejection, Request, WAVE_PARTS};
pub use routed::{LoopRequest, NanopositionerRequest, Recording, Routed, StageRequest, WalkingRequest};
pub use state::{Axis, LearnerState, State, UnknownValue};
