//! Simulated stages behind the HAL traits, deterministic for a seed and far
//! faster than real time, so the daemon and its tests run on any laptop or
//! CI machine. Physical parameters default to `sim-hal/MODELLING.md`.

mod error;
mod fault;
mod hysteresis;
mod nanopositioner;
mod rng;
mod walking_piezo;

pub use error::SimError;
pub use fault::{SimFault, SimFaultKind};
pub use hysteresis::{
    HysteresisParams, MAX_FRACTION as MAX_HYSTERESIS_FRACTION, MAX_OPERATORS as MAX_HYSTERESIS_OPERATORS,
};
pub use nanopositioner::{CrossAxisParams, NanopositionerSim, NanopositionerSimParams, SIM_OUTPUT_LINES};
pub use rng::Rng;
pub use walking_piezo::{WalkingPiezoSim, WalkingPiezoSimParams};
