//! The flight recorder's cost on the RT thread, and its dumps.
//!
//! `cargo bench -p piezod --bench recorder`. Per cycle the RT thread pays
//! for the [`Tap`] around the device (a few stores per call) and for one
//! `CycleRecord` pushed into the recorder's ring; both are timed here over
//! 10⁶ cycles (best of 5). Then 10 s of records at 4 and 20 kHz are dumped, as a
//! fault would: the time to copy the window and write it, and its size.

use std::hint::black_box;
use std::time::Instant;

use hal::{CapacitiveSensors, CycleIo, PiezoDac};
use piezod::blackbox::header::Device;
use piezod::blackbox::{Context, Recorder, dump};
use piezod::config::Config;
use piezod::rt::{CycleRecord, RtShared};
use piezod::stations::{DeviceInfo, Tap};
use sim_hal::{NanopositionerSim, NanopositionerSimParams};

const CYCLES: usize = 1_000_000;
const REPEATS: usize = 5;

fn best_ns(mut f: impl FnMut()) -> f64 {
    (0..REPEATS)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e9 / CYCLES as f64
        })
        .fold(f64::INFINITY, f64::min)
}

/// One nanopositioner cycle's device calls: latch, read, write, commit.
fn cycle<S: CycleIo + CapacitiveSensors + PiezoDac>(stage: &mut S, k: usize) {
    let _ = stage.begin_cycle();
    let y = stage.displacement_nm_at(0).unwrap_or(0.0);
    let _ = stage.write_volts(&[(k % 7) as f64 * 0.1 - y * 1e-6, 0.0, 0.0, 0.0]);
    let _ = stage.end_cycle();
}

fn sim() -> NanopositionerSim {
    NanopositionerSim::new(&NanopositionerSimParams::default(), 20_000.0).expect("simulator")
}

fn dump_figures(sample_rate_hz: f64, label: &str) {
    let mut cfg = Config::default();
    cfg.rt_loop.sample_rate_hz = sample_rate_hz;
    let common = cfg.check().expect("a valid profile").common().clone();
    let shared = RtShared::<()>::new(1, common.blackbox().ring_cycles(common.rate));
    let info =
        DeviceInfo { nm_per_count: Some(1.0), resolution_nm: vec![0.1], limits_v: (-10.0, 10.0), output_lines: 0 };
    let device = Device { backend: "bench".into(), seed: None, info };
    let cycles = common.blackbox().cycles(common.rate);
    let mut recorder = Recorder::new(Context::new(&common, "bench", device, serde_json::Value::Null), cycles);
    for k in 0..cycles as u64 {
        let mut r = CycleRecord { k, wake_ns: k as i64 * 50_000, state: 2, ..CycleRecord::default() };
        r.io.sensor_nm[0] = (k as f64).sin();
        r.io.volts[0] = (k as f64).cos();
        shared.blackbox.push(r);
        // The ring holds a quarter second (≥ 1000 cycles): drained in time, nothing is lost.
        if k % 1000 == 999 {
            recorder.drain(&shared);
        }
    }
    recorder.drain(&shared);
    let dir = std::env::temp_dir().join(format!("piezod-bench-{}-{label}.blackbox", std::process::id()));
    let start = Instant::now();
    let d = recorder.snapshot("bench", None);
    dump::write(&dir, &d).expect("dump written");
    let seconds = start.elapsed().as_secs_f64();
    let bytes: u64 = ["header.json", "cycles.npy", "changes.json"]
        .iter()
        .map(|f| std::fs::metadata(dir.join(f)).map_or(0, |m| m.len()))
        .sum();
    println!(
        "{:<44} {:>8.0} ms, {:.1} MB ({} cycles)",
        format!("dump of 10 s at {label}"),
        seconds * 1e3,
        bytes as f64 / 1e6,
        d.header.cycles
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn main() {
    let mut bare = sim();
    let without = best_ns(|| (0..CYCLES).for_each(|k| cycle(black_box(&mut bare), k)));
    let mut tapped = Tap::new(sim());
    let with = best_ns(|| {
        (0..CYCLES).for_each(|k| {
            cycle(black_box(&mut tapped), k);
            black_box(tapped.take([0.0; 4]));
        })
    });
    println!("{:<44} {without:>8.1} ns/cycle", "simulator cycle, bare");
    println!("{:<44} {with:>8.1} ns/cycle (+{:.1} ns)", "simulator cycle through the Tap", with - without);

    // A ring with room for every record (piezod's writer keeps it from
    // filling; its drain, on its own thread, is not timed here).
    let push = (0..REPEATS)
        .map(|_| {
            let shared = RtShared::<()>::new(1, CYCLES);
            let start = Instant::now();
            for k in 0..CYCLES as u64 {
                shared.blackbox.push(black_box(CycleRecord { k, ..CycleRecord::default() }));
            }
            let ns = start.elapsed().as_secs_f64() * 1e9 / CYCLES as f64;
            assert_eq!(shared.blackbox.incomplete_from(), None);
            ns
        })
        .fold(f64::INFINITY, f64::min);
    println!("{:<44} {push:>8.1} ns/cycle", "cycle record into the ring");
    println!(
        "{:<44} {:>8.1} ns/cycle (of 250 µs at 4 kHz, 50 µs at 20 kHz)",
        "recorder on the RT thread",
        with - without + push
    );
    dump_figures(4000.0, "4 kHz");
    dump_figures(20_000.0, "20 kHz");
}
