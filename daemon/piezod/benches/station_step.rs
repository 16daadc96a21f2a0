//! ns per RT cycle of the nanopositioner's station, one axis against three.
//!
//! `cargo bench -p piezod`. The cycle as the RT thread runs it on the
//! simulator: latch, read every capacitive sensor, check it, play every
//! axis's trial (C_fb + feed-forward, capture), write the DAC, advance the
//! simulated stage. No learner is attached, so the figure is the per-sample
//! path alone (the learners' buffer exchanges are counted, for allocations,
//! in `tests/tests/rt_no_alloc.rs`). The simulator's physics (one plant per
//! axis) is part of it; on hardware the backend's exchange takes its place.
//! Each figure is the best of several repetitions of 10⁶ cycles. Target:
//! three axes cost at most 3× one.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use piezod::assemble::{NanopositionerParts, Simulator, prepare_nanopositioner};
use piezod::config::Config;
use piezod::rt::RtStation;

const CYCLES: usize = 1_000_000;
const REPEATS: usize = 5;

fn ns_per_cycle(profile: &str) -> f64 {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy").join(profile);
    let cfg = Config::load(&path).expect("profile");
    let profile = cfg.check().expect("a valid profile").nanopositioner().expect("a nanopositioner");
    let NanopositionerParts { mut station, .. } =
        prepare_nanopositioner(&profile, &Simulator, false).expect("prepared").parts;
    let mut best = f64::INFINITY;
    for _ in 0..REPEATS {
        let start = Instant::now();
        for k in 0..CYCLES {
            black_box(station.run_cycle(k as i64).expect("no fault"));
        }
        best = best.min(start.elapsed().as_secs_f64() * 1e9 / CYCLES as f64);
    }
    best
}

fn main() {
    let one = ns_per_cycle("nanopositioner-iic.toml");
    let three = ns_per_cycle("nanopositioner-3axis.toml");
    println!("{:<44} {one:>8.1} ns/cycle", "IIC station, one axis (x)");
    println!("{:<44} {three:>8.1} ns/cycle", "IIC station, three axes (x, y, z)");
    let ratio = three / one;
    let verdict = if ratio <= 3.0 { "met" } else { "NOT met" };
    println!("{:<44} {ratio:>8.2} × (target ≤ 3×: {verdict}; 50 µs period at 20 kHz)", "three axes / one");
}
