//! The backend against the emulator in process: the real ethercrab stack
//! (init, SII, PDO map, DC, OP, LRW with working counters) — protocol and
//! logic, not hardware timing.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use ecat_emu::{Rig, RigParams};
use hal::{CapacitiveSensor, CycleIo, Encoder, PiezoDac};
use hal_ethercat::{EthercatConfig, EthercatStage, Transport, Wire};
use sim_hal::{WalkingPiezoSim, WalkingPiezoSimParams};

struct RigWire(Rig);

impl Wire for RigWire {
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        self.0.pass(frame, now_ns).unwrap_or(false)
    }
}

fn rig(params: RigParams) -> Rig {
    let sim = WalkingPiezoSim::new(&WalkingPiezoSimParams::default(), 4000.0).unwrap();
    Rig::new(sim, params)
}

#[test]
fn the_stage_comes_up_in_op_and_reads_the_encoder_across_a_wrap() {
    // Preset near the top of the 16-bit counter: the first counts wrap it.
    let params = RigParams { encoder_preset_counts: 65530, ..RigParams::default() };
    let mut stage =
        EthercatStage::open(&EthercatConfig::default(), 250e-6, Transport::InProcess(Box::new(RigWire(rig(params)))))
            .unwrap();
    assert_eq!(stage.limits_v(), (0.0, 48.0));
    let mut last: Option<i64> = None;
    for k in 0..40000 {
        stage.begin_cycle().unwrap();
        let c = stage.counts().unwrap();
        let nm = stage.displacement_nm().unwrap();
        assert!(nm.is_finite());
        if let Some(l) = last {
            assert!((c - l).abs() < 100, "a jump of {} counts at cycle {k}", c - l);
        }
        last = Some(c);
        // Walk the legs: a slow rotation of α.
        let a = k as f64 * 2e-3;
        let v = [24.0 + 20.0 * a.sin(), 24.0 - 20.0 * a.sin(), 24.0 + 20.0 * a.cos(), 24.0 - 20.0 * a.cos()];
        stage.write_volts(&v).unwrap();
        stage.end_cycle().unwrap();
    }
}
