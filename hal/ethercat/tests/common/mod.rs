//! The in-process rig the backend's tests drive: the emulator behind a
//! shared lock as the wire, the segment opened or started, a cycle.

#![allow(dead_code)] // each test file uses its own subset
#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};

use ecat_emu::{Rig, RigParams};
use hal::{CycleIo, PiezoDac};
use hal_ethercat::{EcError, EthercatConfig, EthercatStage, Transport, Wire};
use sim_hal::{WalkingPiezoSim, WalkingPiezoSimParams};

/// The rig, shared between the wire and the test.
#[derive(Clone)]
pub struct Shared(pub Arc<Mutex<Rig>>);

impl Wire for Shared {
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        self.0.lock().unwrap().pass(frame, now_ns).unwrap_or(false)
    }
}

/// The rigs' settings: the sync check off (`emulated.rs` says why).
pub fn params() -> RigParams {
    RigParams { sync_error_limit: 0, ..RigParams::default() }
}

pub fn rig(params: RigParams) -> Rig {
    Rig::new(WalkingPiezoSim::new(&WalkingPiezoSimParams::default(), 4000.0).unwrap(), params)
}

/// The segment opened with `cfg` (SAFE-OP, OP requested), not started, or
/// why not.
pub fn opened_with(
    cfg: &EthercatConfig,
    params: RigParams,
    change: impl FnOnce(&mut Rig),
) -> (Result<EthercatStage, String>, Shared) {
    let mut rig = rig(params);
    change(&mut rig);
    let shared = Shared(Arc::new(Mutex::new(rig)));
    (EthercatStage::open(cfg, 250e-6, Transport::InProcess(Box::new(shared.clone()))), shared)
}

/// The segment opened with the default profile.
pub fn opened(params: RigParams, change: impl FnOnce(&mut Rig)) -> (EthercatStage, Shared) {
    let (stage, shared) = opened_with(&EthercatConfig::default(), params, change);
    (stage.unwrap(), shared)
}

/// The segment in OP, ready for its first cycle.
pub fn open(params: RigParams, change: impl FnOnce(&mut Rig)) -> (EthercatStage, Shared) {
    let (mut stage, rig) = opened(params, change);
    stage.start().unwrap();
    (stage, rig)
}

/// One cycle with the legs at `v` volts.
pub fn cycle(stage: &mut EthercatStage, v: [f64; 4]) -> Result<(), EcError> {
    stage.begin_cycle()?;
    stage.write_volts(&v)?;
    stage.end_cycle()
}

pub fn walk(k: usize) -> [f64; 4] {
    let a = k as f64 * 2e-3;
    [24.0 + 20.0 * a.sin(), 24.0 - 20.0 * a.sin(), 24.0 + 20.0 * a.cos(), 24.0 - 20.0 * a.cos()]
}

/// Whether the legs are driven.
pub fn driven(rig: &Rig) -> bool {
    rig.applied_v().iter().any(|&v| v > 1.0)
}

pub fn ethercrab_now() -> u64 {
    hal_ethercat::link::now_ns()
}
