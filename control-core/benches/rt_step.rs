//! ns per `step` of the run-time filters at the DVRC design's sizes.
//!
//! `cargo bench -p control-core`. Each figure is the best of several
//! repetitions of 2·10⁶ steps (the best run is the one least disturbed by the
//! rest of the machine). Targets: the 101-tap Q FIR under 100 ns per step;
//! the whole DVRC control step under 1 µs (0.4 % of the 250 µs period); the
//! delay estimator's cost independent of N.

use std::hint::black_box;
use std::time::Instant;

use control_core::C64;
use control_core::design::{ActuatorParams, ControllerKind, build_walking_controller};
use control_core::design::{DvrcDesign, DvrcDesignParams};
use control_core::iic::{FeedbackControllerParams, IicTrial, IicUpdater};
use control_core::rt::{DelayEstimator, DelayLine, Fir, StateSpace};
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

/// Cost per update of the delay estimator at a given N: α advancing by
/// 2π/N per sample with a ±30 % wobble, so the pointer really moves.
fn bench_estimator(n: usize) {
    let mut est = DelayEstimator::new(2.0 * std::f64::consts::PI, n - n / 10, n + n / 10).expect("estimator");
    let step = 2.0 * std::f64::consts::PI / n as f64;
    let mut alpha = 0.0;
    let mut k = 0u32;
    bench(&format!("DelayEstimator, N = {n}"), |x| {
        k = k.wrapping_add(1);
        alpha += step * (1.0 + 0.6 * x);
        est.update(alpha).samples().unwrap_or(0) as f64
    });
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

    bench_estimator(2000);
    bench_estimator(20_000);

    // The whole DVRC control step: PI + delay estimate + smoother + RC
    // (L, Q, memory) + actuator table, fed a ramp with a small error. Open
    // loop the memory integrates that error for ever, so the supervisor bound
    // is lifted: the benchmark must time the RC path, not a tripped RC.
    let velocity_nm_s = 10_000.0;
    let mut open_loop = params.clone();
    open_loop.repetitive.memory_bound_nm = f64::MAX;
    let (mut dvrc, _) =
        build_walking_controller(&open_loop, &design, &ActuatorParams::default(), ControllerKind::Dvrc, velocity_nm_s)
            .expect("DVRC controller");
    let ts = 1.0 / params.sample_rate_hz;
    let mut k = 0u64;
    bench("DVRC control step (feedback+RC+actuator)", |x| {
        k += 1;
        let r = velocity_nm_s * k as f64 * ts;
        dvrc.step(r, r + x).map(|o| o.u_hz).unwrap_or(0.0)
    });
    // IIC at 20 kHz: feedback C_fb (eq. (25)) plus trial playback and capture.
    let n = 4000;
    let cfb = FeedbackControllerParams::default().discrete(20_000.0).expect("C_fb").to_sos().expect("SOS");
    let mut trial = IicTrial::new(cfb, n).expect("trial");
    bench("IIC run-time step (C_fb + playback)", |x| trial.step(x));
    let bins = n / 2 + 1;
    let g_m: Vec<C64> = (0..bins).map(|k| C64::from_polar(1000.0, -0.001 * k as f64)).collect();
    let mut updater = IicUpdater::new(n, &g_m, &vec![0.6; bins], &vec![1.0; bins], f64::MAX).expect("updater");
    let error: Vec<f64> = (0..n).map(|k| (k as f64 * 0.05).sin()).collect();
    let mut best = f64::INFINITY;
    for _ in 0..200 {
        let start = Instant::now();
        black_box(updater.update(black_box(&error)).expect("update"));
        best = best.min(start.elapsed().as_secs_f64() * 1e6);
    }
    println!("{:<40} {best:>8.1} µs/update (N = {n})", "IIC between-trial update");

    // The figure only counts if RC was in the loop all along.
    let rc = dvrc.repetitive_controller().expect("DVRC has an RC");
    assert_eq!(rc.trip(), None, "RC tripped during the benchmark: {:?}", rc.trip());
}
