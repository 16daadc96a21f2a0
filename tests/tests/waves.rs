//! Wave tables learned by robust IIC on the simulated nanopositioner, in
//! virtual time through piezod's own station and learners
//! (`piezoctl simulate --wave`): a raster's clocks count exactly, the
//! error at its pixel pulses falls by the same factor as the paper's
//! triangle, and a wave beyond the stage's limits is refused before it
//! reaches the loop, naming its segment.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use std::path::Path;

use piezoctl::sim::nanopositioner::IicSpec;
use piezoctl::sim::wave::simulate_wave;
use piezod::config::{Config, NanopositionerProfile};

fn root(path: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn profile(path: &str) -> NanopositionerProfile {
    Config::load(&root(path)).unwrap().check().unwrap().nanopositioner().unwrap()
}

const SPEC: IicSpec = IicSpec { iterations: 30, mismatch: None, auto_tune: true };

#[test]
fn a_64_by_64_raster_gives_4096_pixel_and_64_line_pulses_a_frame_and_learns_its_pixels_to_the_noise() {
    let p = profile("deploy/nanopositioner-iic.toml");
    let file = piezoctl::wave_file::read(&root("examples/waves/raster-64.toml")).unwrap();
    let wave = p.iic.wave(&file, p.common.rate.hz()).unwrap();
    let r = simulate_wave(&p, &wave, &SPEC).unwrap();
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    // One axis: x plays the raster's lines, a line a period, ten lines a trial.
    assert_eq!((r.period_samples, r.trial_samples), (384, 3840));
    assert!(r.notes[0].contains("no y"), "{:?}", r.notes);
    let c = r.raster.unwrap();
    assert_eq!((c.pixel_pulses_per_frame, c.line_pulses_per_frame), (Some(4096), Some(64)));
    assert!(c.frames >= 2, "{} frames", c.frames);
    assert_eq!(c.pixel_pulses, 64 * c.line_pulses, "every line, whole or cut by the run's end, starts with its pulse");
    // The triangle of the paper falls ~3 decades (iic_paper.rs); its pixels here by at least 2.5.
    assert!(c.pixel_error_rms_nm < 10f64.powf(-2.5) * c.pixel_error_rms_unlearned_nm, "{c:?}");
    assert_eq!(r.final_state, "learning");
}

#[test]
fn a_wave_beyond_the_travel_or_the_speed_limit_or_a_trial_is_refused_naming_the_limit() {
    let p = profile("deploy/nanopositioner-iic.toml");
    let refuse = |toml: &str| {
        let file: wave::WaveFile = toml::from_str(toml).unwrap();
        p.iic.wave(&file, p.common.rate.hz()).unwrap_err().to_string()
    };
    let e = refuse(
        "[x]\nsegments = [{ kind = \"line\", from_nm = 0.0, to_nm = 0.0, duration_s = 0.01 },\n\
         { kind = \"sine\", amplitude_nm = 9500.0, frequency_hz = 10.0, duration_s = 0.1 }]",
    );
    assert!(e.starts_with("x segment 2 (sine): reaches ") && e.contains("outside the travel -9000 to 9000 nm"), "{e}");
    // 8 µm in 1 ms: 8·10⁶ nm/s against iic.wave_max_speed_nm_s = 5·10⁶.
    let e = refuse(
        "[x]\nsegments = [{ kind = \"line\", from_nm = 0.0, to_nm = 8000.0, duration_s = 0.001 },\n\
         { kind = \"line\", from_nm = 8000.0, to_nm = 0.0, duration_s = 0.1 }]",
    );
    assert!(e.starts_with("x segment 1 (line): moves at 8.0000e6 nm/s"), "{e}");
    let e = refuse("[y]\nsegments = [{ kind = \"line\", from_nm = 0.0, to_nm = 0.0, duration_s = 0.01 }]");
    assert_eq!(e, "y: the stage has no such axis");
    // Two images of 64 lines on three axes: 49152 cycles, beyond iic.max_trial_samples = 8000.
    let p3 = profile("deploy/nanopositioner-3axis.toml");
    let file = piezoctl::wave_file::read(&root("examples/waves/raster-64.toml")).unwrap();
    let e = p3.iic.wave(&file, p3.common.rate.hz()).unwrap_err().to_string();
    assert!(
        e.contains("49152 cycles or more, beyond the stage's longest trial of 8000 (iic.max_trial_samples)"),
        "{e}"
    );
}
