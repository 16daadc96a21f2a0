//! The stations the RT loop drives: a stage (any HAL backend) with its
//! controller. Each is generic over the traits it needs, so the simulator
//! and a real backend run the same code.

pub mod io;
pub mod nanopositioner;
pub mod walking;

use hal::{CapacitiveSensor, CapacitiveSensors, CycleIo, DAC_CHANNELS, DigitalOutputs, Encoder, Error as _, PiezoDac};

use crate::rt::FaultReason;
pub use io::{DeviceInfo, ReplayStage, SetStage, Tap};

/// What the walking piezo's station needs of a backend.
pub trait WalkingStage: CycleIo + Encoder + CapacitiveSensor + PiezoDac {}
impl<T: CycleIo + Encoder + CapacitiveSensor + PiezoDac> WalkingStage for T {}

/// What the nanopositioner's station needs of a backend: a capacitive
/// sensor per axis, a DAC channel per axis.
pub trait NanopositionerStage: CycleIo + CapacitiveSensors + PiezoDac + DigitalOutputs {}
impl<T: CycleIo + CapacitiveSensors + PiezoDac + DigitalOutputs> NanopositionerStage for T {}

/// One process-image cycle that only writes `volts` (the safe values, or a
/// step of the stop ramp), for every stage. Whatever the previous exchange
/// returned, this cycle writes and sends: a backend that reports a failed
/// exchange again at `begin_cycle` (stale inputs, a lost frame) must not keep
/// the outputs off the wire. Inputs do not matter to a hold, so the latch's
/// error is not returned; the write's or the commit's is. `last_volts` takes
/// `volts` only when both held: it is what reached the device, never what was
/// intended. `also` writes the stage's other outputs (a nanopositioner's
/// digital lines, low) in the same cycle.
#[inline]
fn hold_cycle<S: CycleIo + PiezoDac>(
    stage: &mut S,
    volts: [f64; DAC_CHANNELS],
    last_volts: &mut [f64; DAC_CHANNELS],
    also: impl FnOnce(&mut S) -> Result<(), FaultReason>,
) -> Result<(), FaultReason> {
    let _ = stage.begin_cycle();
    let written = stage.write_volts(&volts).map_err(|e| FaultReason::DacError(e.kind())).and(also(stage));
    let sent = stage.end_cycle().map_err(|e| FaultReason::CycleError(e.kind(), e.site()));
    if written.is_ok() && sent.is_ok() {
        *last_volts = volts;
    }
    written.and(sent)
}
