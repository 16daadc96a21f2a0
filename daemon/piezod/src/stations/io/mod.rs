//! A station's device as the flight recorder sees it: [`Tap`], the live
//! device with every call's result noted, and [`ReplayStage`], the device
//! of a replay, which answers with those notes. Side by side because each
//! is the other's mirror: what one records, the other plays back.

mod replayed;
mod tap;

pub use replayed::ReplayStage;
pub use tap::{DeviceInfo, SetStage, Tap};
