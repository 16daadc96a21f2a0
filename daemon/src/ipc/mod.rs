//! iceoryx2 services of piezod: telemetry batches and status out.
//! Message layouts in [`messages`], shared with the tools.

pub mod commands;
pub mod messages;
pub mod publisher;
pub mod subscriber;
