//! Cost of one EtherCAT cycle on the RT thread: ethercrab's `tx_rx_dc`
//! (LRW + FRMW + 4 AL-status reads in one frame), the backend's checks and
//! decoding, and — in process — the emulator's pass with the simulator's
//! step, which a real rig does not spend on the host. The emulator's share
//! is timed inside the wire and reported apart. `cargo bench -p hal-ethercat`.
//! The round trip over a real NIC is not here: `piezod probe --exchange`.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ecat_emu::{Rig, RigParams};
use hal::{CycleIo, PiezoDac};
use hal_ethercat::{EthercatConfig, EthercatStage, Transport, Wire};
use sim_hal::{WalkingPiezoSim, WalkingPiezoSimParams};

const CYCLES: usize = 200_000;

/// The rig, with the time spent inside it added up.
struct Timed {
    rig: Rig,
    inside: Arc<Mutex<Duration>>,
}

impl Wire for Timed {
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        let start = Instant::now();
        let ok = self.rig.pass(frame, now_ns).unwrap_or(false);
        *self.inside.lock().expect("timer") += start.elapsed();
        ok
    }
}

fn main() {
    let sim = WalkingPiezoSim::new(&WalkingPiezoSimParams::default(), 4000.0).expect("simulator");
    let inside = Arc::new(Mutex::new(Duration::ZERO));
    // The terminals' sync check off: this measures the exchange's cost, and
    // a preempted benchmark must not end in a sync error.
    let params = RigParams { sync_error_limit: 0, ..RigParams::default() };
    let wire = Timed { rig: Rig::new(sim, params), inside: Arc::clone(&inside) };
    let mut stage = EthercatStage::open(&EthercatConfig::default(), 250e-6, Transport::InProcess(Box::new(wire)))
        .expect("bring-up");
    stage.start().expect("OP");
    let mut cycle = |k: usize| {
        let (s, c) = (k as f64 * 0.002).sin_cos();
        stage.begin_cycle().expect("begin");
        stage.write_volts(&[24.0 + 20.0 * s, 24.0 - 20.0 * s, 24.0 + 20.0 * c, 24.0 - 20.0 * c]).expect("dac");
        stage.end_cycle().expect("exchange");
    };
    (0..10_000).for_each(&mut cycle);
    *inside.lock().expect("timer") = Duration::ZERO;
    let start = Instant::now();
    (0..CYCLES).for_each(&mut cycle);
    let total = start.elapsed().as_secs_f64() * 1e9 / CYCLES as f64;
    let emulator = inside.lock().expect("timer").as_secs_f64() * 1e9 / CYCLES as f64;
    println!("EtherCAT cycle in process, {CYCLES} cycles:");
    println!("  whole cycle                       {total:>8.0} ns");
    println!("  of which emulator + simulator     {emulator:>8.0} ns");
    println!("  ethercrab + backend (RT thread)   {:>8.0} ns", total - emulator);
}
