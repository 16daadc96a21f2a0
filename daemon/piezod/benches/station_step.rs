//! ns per RT cycle of the nanopositioner's station, one axis against three,
//! and each with a raster's scan clocks driving the digital lines.
//!
//! `cargo bench -p piezod`. The cycle as the RT thread runs it on the
//! simulator: latch, read every capacitive sensor, check it, play every
//! axis's trial (C_fb + feed-forward, capture), write the DAC, advance the
//! simulated stage. No learner is attached, so the figure is the per-sample
//! path alone (the learners' buffer exchanges are counted, for allocations,
//! in `tests/tests/rt_no_alloc.rs`). The simulator's physics (one plant per
//! axis) is part of it; on hardware the backend's exchange takes its place.
//! Each figure is the best of several repetitions of 10⁶ cycles. Target:
//! three axes cost at most 3× one. With clocks, x's reference is a trial of
//! zeros carrying raster-64's clocks (what `wave start` loads): the wave's
//! playback is the reference array the trial always plays, so the
//! difference is the clocks' arithmetic and the lines' write.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use piezod::assemble::{NanopositionerParts, Simulator, prepare_nanopositioner};
use piezod::config::Config;
use piezod::rt::RtStation;
use piezod::stations::nanopositioner::{ToAxis, ToRt};
use protocol::Axis;
use wave::ScanClocks;

const CYCLES: usize = 1_000_000;
const REPEATS: usize = 5;

/// raster-64's clocks: 64 pixels of 3 cycles, 64 lines, one-cycle pulses.
const CLOCKS: ScanClocks = ScanClocks { pixels: 64, lines: 64, pixel_samples: 3, width_samples: 1 };

fn ns_per_cycle(profile: &str, clocks: Option<ScanClocks>) -> f64 {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy").join(profile);
    let cfg = Config::load(&path).expect("profile");
    let profile = cfg.check().expect("a valid profile").nanopositioner().expect("a nanopositioner");
    let NanopositionerParts { mut station, .. } =
        prepare_nanopositioner(&profile, &Simulator, false).expect("prepared").parts;
    if clocks.is_some() {
        let (n, capacity) = (profile.iic.trial_samples, profile.iic.capacity);
        let load = ToRt::Load {
            feedforward: vec![0.0; capacity],
            reference: Some(vec![0.0; capacity]),
            clocks,
            feedback: None,
            trial_samples: n,
            generation: 1,
        };
        station.apply(ToAxis { axis: Axis::X, message: load }).expect("taken");
        // The load takes effect at the trial's end.
        for k in 0..n {
            station.run_cycle(k as i64).expect("no fault");
        }
    }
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
    let one = ns_per_cycle("nanopositioner-iic.toml", None);
    let three = ns_per_cycle("nanopositioner-3axis.toml", None);
    let one_clocked = ns_per_cycle("nanopositioner-iic.toml", Some(CLOCKS));
    let three_clocked = ns_per_cycle("nanopositioner-3axis.toml", Some(CLOCKS));
    println!("{:<44} {one:>8.1} ns/cycle", "IIC station, one axis (x)");
    println!("{:<44} {three:>8.1} ns/cycle", "IIC station, three axes (x, y, z)");
    println!("{:<44} {one_clocked:>8.1} ns/cycle", "one axis, a raster's clocks on the lines");
    println!("{:<44} {three_clocked:>8.1} ns/cycle", "three axes, a raster's clocks on the lines");
    println!("{:<44} {:>8.1} ns/cycle", "the clocks and the lines' write, three axes", three_clocked - three);
    let ratio = three / one;
    let verdict = if ratio <= 3.0 { "met" } else { "NOT met" };
    println!("{:<44} {ratio:>8.2} × (target ≤ 3×: {verdict}; 50 µs period at 20 kHz)", "three axes / one");
}
