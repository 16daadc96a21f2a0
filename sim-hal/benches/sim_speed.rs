//! Speed of the walking-piezo simulator, as a multiple of real time, alone
//! and closed with the DVRC controller. `cargo bench -p sim-hal`.

use std::hint::black_box;
use std::time::Instant;

use control_core::design::{ActuatorParams, ControllerKind, DvrcDesign, DvrcDesignParams, build_walking_controller};
use hal::{CycleIo, Encoder, PiezoDac};
use sim_hal::{WalkingPiezoSim, WalkingPiezoSimParams};

const SIMULATED_S: f64 = 600.0;

/// Runs `samples` cycles of `step` and prints the speed as a multiple of real time.
fn timed(label: &str, samples: usize, mut step: impl FnMut(usize)) {
    let start = Instant::now();
    for k in 0..samples {
        step(k);
    }
    let took = start.elapsed().as_secs_f64();
    println!("{label:<34} {:>8.0}× real time ({:.0} ns/sample)", SIMULATED_S / took, took * 1e9 / samples as f64);
}

fn main() {
    let params = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
    let fs = params.sample_rate_hz;
    let samples = (SIMULATED_S * fs) as usize;

    let mut stage = WalkingPiezoSim::new(&WalkingPiezoSimParams::default(), fs).expect("simulator");
    timed("walking-piezo simulator alone", samples, |k| {
        let (s, c) = (k as f64 * 0.002).sin_cos();
        stage.begin_cycle().expect("cycle");
        black_box(stage.counts().expect("encoder"));
        stage.write_volts(&[24.0 + 20.0 * s, 24.0 - 20.0 * s, 24.0 + 20.0 * c, 24.0 - 20.0 * c]).expect("dac");
        stage.end_cycle().expect("cycle");
    });

    let design = DvrcDesign::new(&params).expect("design");
    let v = 10_000.0;
    let (mut ctl, _) = build_walking_controller(&params, &design, &ActuatorParams::default(), ControllerKind::Dvrc, v)
        .expect("controller");
    let mut stage = WalkingPiezoSim::new(&WalkingPiezoSimParams::default(), fs).expect("simulator");
    timed("simulator + DVRC closed loop", samples, |k| {
        stage.begin_cycle().expect("cycle");
        let y = stage.counts().expect("encoder") as f64 * stage.nm_per_count();
        let out = ctl.step(v * k as f64 / fs, y).expect("step");
        stage.write_volts(&out.volts).expect("dac");
        stage.end_cycle().expect("cycle");
    });
}
