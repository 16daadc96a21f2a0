//! ns per `step` of the run-time filters at the DVRC design's sizes.
//!
//! `cargo bench -p control-core`. Each figure is the best of several
//! repetitions of 2·10⁶ steps (the best run is the one least disturbed by the
//! rest of the machine). Target: the 101-tap Q FIR under 100 ns per step.

use std::hint::black_box;
use std::time::Instant;

use control_core::design::{DvrcDesign, DvrcDesignParams};
use control_core::rt::{DelayLine, Fir, StateSpace};
use nalgebra::{DMatrix, DVector};

const STEPS: usize = 2_000_000;
const REPEATS: usize = 7;

fn bench(name: &str, mut step: impl FnMut(f64) -> f64) {
    let inputs: Vec<f64> = (0..4096).map(|k| ((k * 7919) % 4096) as f64 / 4096.0 - 0.5).collect();
    let mut best = f64::INFINITY;
    for _ in 0..REPEATS {
        let start = Instant::now();
        let mut acc = 0.0;
        for k in 0..STEPS {
            acc += step(black_box(inputs[k & 4095]));
        }
        black_box(acc);
        best = best.min(start.elapsed().as_secs_f64() * 1e9 / STEPS as f64);
    }
    println!("{name:<40} {best:>8.1} ns/step");
}

fn main() {
    let params = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
    let design = DvrcDesign::new(&params).expect("paper design");

    let mut fir = Fir::new(&design.q_taps).expect("Q taps");
    bench("Fir, 101 taps (Q filter)", |x| fir.step(x));

    let mut pi = params.feedback.runtime(params.sample_rate_hz).expect("PI");
    bench("Pi (Tustin, k = 2.8e-3, 5 Hz)", |x| pi.step(x));

    let mut l = design.learning.filter.to_sos().expect("L as SOS");
    let name = format!("ZPETC L as Sos ({} sections)", l.sections().len());
    bench(&name, |x| l.step(x));

    let mut delay = DelayLine::new(2020, 2200).expect("delay line");
    bench("DelayLine, 2020 samples", |x| delay.step(x));

    let n = 9;
    let a = DMatrix::from_fn(n, n, |i, j| if i == j { 0.5 } else { 0.01 * (i as f64 - j as f64) });
    let mut ss =
        StateSpace::new(&a, &DVector::from_element(n, 1.0), &DVector::from_element(n, 0.1), 0.0).expect("state space");
    bench("StateSpace, 9 states", |x| ss.step(x));
}
