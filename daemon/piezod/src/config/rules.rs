//! The rules between fields, checked after every value is within its
//! bound (`bounds.rs`) and before anything is built: what the device
//! does not know (the device's own limits are checked when it is opened).

use control_core::design::ControllerKind;
use control_core::rt::LearningPosition;
use protocol::Compact;

use super::iic::{IicConfig, MIN_PERIOD_SAMPLES};
use super::profile::{Config, HalBackend};
use crate::error::{Error, ensure};

/// Longest instance name: it becomes a file name and an iceoryx2 service prefix.
pub const MAX_INSTANCE_CHARS: usize = 64;

/// The rules every stage's profile follows; each stage's own are
/// [`walking`] and [`nanopositioner`].
pub(super) fn check(cfg: &Config) -> Result<(), Error> {
    daemon(cfg)
}

/// The EtherCAT backends drive the walking piezo's rig only: the
/// nanopositioner's 20 kHz loop is below the 125 µs cycle Beckhoff's
/// terminals need.
fn backend_drives_the_nanopositioner(cfg: &Config) -> Result<(), Error> {
    ensure(cfg.daemon.hal == HalBackend::Sim, || {
        "the nanopositioner runs at 20 kHz, below the 125 µs cycle EtherCAT terminals need: run it with --hal sim"
            .to_string()
    })
}

/// Combinations of the walking piezo that run but are known to perform
/// badly, one sentence each (shown with the warnings of limits switched off).
pub(super) fn walking_warnings(cfg: &Config) -> Vec<String> {
    let rep = &cfg.repetitive;
    let raw_after_memory = rep.controller == ControllerKind::Dvrc
        && rep.learning_filter_position == LearningPosition::AfterMemory
        && rep.delay_smoothing_hz == 0.0;
    if raw_after_memory {
        vec![
            "repetitive.learning_filter_position = \"after-memory\" with the raw N (repetitive.delay_smoothing_hz = 0): \
             L's gain on the noise reaches α and N, a loop the stability proof does not cover (docs/results.md: 6.6–7.1 nm at \
             10 µm/s, faded out at 15.6 µm/s); use \"before-memory\" or a tracker"
                .into(),
        ]
    } else {
        Vec::new()
    }
}

fn daemon(cfg: &Config) -> Result<(), Error> {
    let name = &cfg.daemon.instance;
    let valid = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
    ensure(!name.is_empty() && name.chars().count() <= MAX_INSTANCE_CHARS && name.chars().all(valid), || {
        format!(
            "daemon.instance = {name:?}: 1 to {MAX_INSTANCE_CHARS} characters of letters, digits, '-' and '_' \
             (it names files and IPC services)"
        )
    })?;
    if let Some(cpu) = cfg.daemon.rt_cpu {
        let cpus = online_cpus();
        ensure(cpu < cpus, || format!("daemon.rt_cpu = {cpu}: this host has CPUs 0 to {}", cpus - 1))?;
    }
    // A relative path would depend on the working directory of whoever
    // starts piezod.
    for (field, path) in [("blackbox.dir", &cfg.blackbox.dir), ("emulator.wire_log", &cfg.emulator.wire_log)] {
        if let Some(p) = path {
            ensure(p.is_absolute(), || format!("{field} = {p:?}: an absolute path"))?;
        }
    }
    // A save's answer is the dump's path: it must never be cut.
    let longest = cfg.blackbox.longest_dump_path(name);
    let room = protocol::messages::TEXT_BYTES - 1;
    ensure(cfg.blackbox.seconds == 0.0 || longest <= room, || {
        format!(
            "blackbox.dir {} with daemon.instance {name:?}: a dump's path would be {longest} bytes, and a save's answer \
             holds {room}; choose a shorter blackbox.dir or instance",
            cfg.blackbox.directory().display()
        )
    })?;
    emulator_fault(cfg)
}

/// Keys only the other stage reads (`theirs`, the sections of `other`),
/// set anyway: refused, each named, rather than ignored (a nanopositioner
/// profile with `stage = "walking-piezo"` would otherwise run DVRC at its
/// rate and drop its `[iic]` without a word).
pub(super) fn other_stage_sections(cfg: &Config, theirs: &[&str], other: &str) -> Result<(), Error> {
    let d = Config::default();
    let (ours, defaults) = (toml::Value::try_from(cfg), toml::Value::try_from(&d));
    let (Ok(ours), Ok(defaults)) = (ours, defaults) else { return Ok(()) };
    let mut set = Vec::new();
    for name in theirs {
        differing(name, ours.get(name), defaults.get(name), &mut set);
    }
    ensure(set.is_empty(), || {
        format!(
            "{} set, but only {other} reads {}: refused rather than ignored (is `stage` right?)",
            set.join(", "),
            if set.len() == 1 { "it" } else { "them" }
        )
    })
}

/// The dotted keys under `at` where `a` differs from `b` (tables compared
/// key by key, anything else as a whole).
fn differing(at: &str, a: Option<&toml::Value>, b: Option<&toml::Value>, out: &mut Vec<String>) {
    match (a, b) {
        (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                differing(&format!("{at}.{k}"), x.get(k), y.get(k), out);
            }
        }
        (a, b) if a != b => out.push(at.to_owned()),
        _ => {}
    }
}

/// A fault with a duration must be one that can pass by itself; a count
/// of frames is lost frames'.
fn emulator_fault(cfg: &Config) -> Result<(), Error> {
    use super::profile::EmulatedFaultKind::{ClockJump, LeaveOp, LoseFrames};
    let Some(f) = cfg.emulator.fault else { return Ok(()) };
    ensure(f.for_s.is_none() || !matches!(f.kind, LeaveOp | ClockJump), || {
        "emulator.fault.for_s: a terminal out of OP, or a clock that jumped, stays so until the master \
         re-initialises it; only lose-frames, silence, lose-mapping and freeze-inputs pass by themselves"
            .to_string()
    })?;
    ensure(f.frames.is_none() || (f.kind == LoseFrames && f.for_s.is_none()), || {
        "emulator.fault.frames: a count of lost frames is for kind = \"lose-frames\", without for_s".to_string()
    })
}

/// CPUs the kernel has configured (ids run from 0).
fn online_cpus() -> usize {
    // SAFETY: sysconf only reads a system value.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// The walking piezo's rules.
pub(super) fn walking(cfg: &Config) -> Result<(), Error> {
    let (a, fs, r) = (&cfg.actuator, cfg.rt_loop.sample_rate_hz, &cfg.reference);
    let nyquist = fs / 2.0;
    ensure(a.min_v < a.max_v, || {
        format!("actuator.min_v = {} V must be below actuator.max_v = {} V", Compact(a.min_v), Compact(a.max_v))
    })?;
    let (lo, hi) = (a.offset_v - a.amplitude_v, a.offset_v + a.amplitude_v);
    ensure(a.min_v <= lo && hi <= a.max_v, || {
        format!(
            "actuator.offset_v ± amplitude_v = [{}, {}] V exceeds [actuator.min_v, actuator.max_v] = [{}, {}] V: \
             the legs would be clipped",
            Compact(lo),
            Compact(hi),
            Compact(a.min_v),
            Compact(a.max_v)
        )
    })?;
    ensure(a.max_leg_frequency_hz <= fs / 4.0, || {
        format!(
            "actuator.max_leg_frequency_hz = {} must be at most f_s/4 = {} Hz (four samples per leg period)",
            Compact(a.max_leg_frequency_hz),
            Compact(fs / 4.0)
        )
    })?;
    ensure(cfg.q_filter.cutoff_hz < nyquist, || {
        format!(
            "q_filter.cutoff_hz = {} must be below Nyquist, {} Hz",
            Compact(cfg.q_filter.cutoff_hz),
            Compact(nyquist)
        )
    })?;
    ensure(r.velocity_um_s != 0.0, || "reference.velocity_um_s must not be 0 (the ramp the stage starts on)".into())?;
    ensure(r.min_position_nm < r.max_position_nm, || {
        format!(
            "reference.min_position_nm = {} must be below reference.max_position_nm = {}",
            Compact(r.min_position_nm),
            Compact(r.max_position_nm)
        )
    })?;
    let rep = &cfg.repetitive;
    if let (Some(m), Some(big_m)) = (rep.delay_min_samples, rep.delay_max_samples) {
        ensure(m <= big_m, || {
            format!("repetitive.delay_min_samples = {m} must not exceed repetitive.delay_max_samples = {big_m}")
        })?;
    }
    ensure(cfg.sim.dac_min_v < cfg.sim.dac_max_v, || "sim.dac_min_v must be below sim.dac_max_v".into())
}

/// The nanopositioner's rules.
pub(super) fn nanopositioner(cfg: &Config) -> Result<(), Error> {
    backend_drives_the_nanopositioner(cfg)?;
    let (c, nyquist) = (&cfg.iic, cfg.rt_loop.sample_rate_hz / 2.0);
    ensure(c.learning_cutoff_hz < nyquist, || {
        format!(
            "iic.learning_cutoff_hz = {} must be below Nyquist, {} Hz",
            Compact(c.learning_cutoff_hz),
            Compact(nyquist)
        )
    })?;
    ensure(c.offset_nm.abs() + c.amplitude_nm <= c.travel_nm, || {
        format!(
            "iic.offset_nm ± iic.amplitude_nm = {} ± {} nm must stay within ±iic.travel_nm = {} nm",
            Compact(c.offset_nm),
            Compact(c.amplitude_nm),
            Compact(c.travel_nm)
        )
    })?;
    let period = cfg.rt_loop.sample_rate_hz / c.reference_frequency_hz;
    ensure(period >= MIN_PERIOD_SAMPLES as f64, || {
        format!(
            "iic.reference_frequency_hz = {}: a period must be at least {MIN_PERIOD_SAMPLES} samples",
            Compact(c.reference_frequency_hz)
        )
    })?;
    further_axes(c, cfg.rt_loop.sample_rate_hz)?;
    let sim = &cfg.nanopositioner;
    ensure(sim.z.is_none() || sim.y.is_some(), || "nanopositioner.z needs nanopositioner.y".into())?;
    ensure(sim.dac_min_v < sim.dac_max_v, || "nanopositioner.dac_min_v must be below nanopositioner.dac_max_v".into())?;
    travel_within_reach(cfg)
}

/// Each axis's travel within what its actuator reaches at DC, the DAC's
/// range times the plant's gain: a travel beyond it is never a limit (the
/// output saturates first, and the following error faults the stage).
fn travel_within_reach(cfg: &Config) -> Result<(), Error> {
    let (iic, sim) = (&cfg.iic, &cfg.nanopositioner);
    let axes = [
        ("iic", Some(iic.travel_nm), "nanopositioner.plant", Some(&sim.plant)),
        ("iic.y", iic.y.as_ref().map(|a| a.travel_nm), "nanopositioner.y.plant", sim.y.as_ref().map(|y| &y.plant)),
        ("iic.z", iic.z.as_ref().map(|a| a.travel_nm), "nanopositioner.z.plant", sim.z.as_ref().map(|z| &z.plant)),
    ];
    for (name, travel, plant_name, plant) in axes {
        let (Some(travel), Some(plant)) = (travel, plant) else { continue };
        let g = plant.dc_gain_nm_per_v;
        let (a, b) = (g * sim.dac_min_v, g * sim.dac_max_v);
        let (lo, hi) = (a.min(b), a.max(b));
        ensure(-travel >= lo && travel <= hi, || {
            format!(
                "{name}.travel_nm = {} nm is beyond reach: nanopositioner.dac_min_v/dac_max_v = {}…{} V × \
                 {plant_name}.dc_gain_nm_per_v = {} reach {}…{} nm",
                Compact(travel),
                Compact(sim.dac_min_v),
                Compact(sim.dac_max_v),
                Compact(g),
                Compact(lo),
                Compact(hi)
            )
        })?;
    }
    Ok(())
}

/// The rules of the further axes (`[iic]`'s own are in `rules.rs`): z
/// needs y; each axis learns below Nyquist and stays within its travel; a
/// raster fills the trial with its two images, one line per x period, and
/// steps within half a period.
fn further_axes(c: &IicConfig, sample_rate_hz: f64) -> Result<(), Error> {
    ensure(c.y.is_some() || c.z.is_none(), || "iic.z needs iic.y: the axes are x, x-y or x-y-z".into())?;
    let period = sample_rate_hz / c.reference_frequency_hz;
    for (name, a) in [("iic.y", &c.y), ("iic.z", &c.z)] {
        let Some(a) = a else { continue };
        ensure(a.learning_cutoff_hz < sample_rate_hz / 2.0, || {
            format!("{name}.learning_cutoff_hz = {} must be below Nyquist", Compact(a.learning_cutoff_hz))
        })?;
        let half = a.raster.map_or(0.0, |r| r.half_height_nm());
        ensure(a.offset_nm.abs() + half <= a.travel_nm, || {
            format!(
                "{name}: the centre {} nm ± half the image, {} nm, must stay within ±{name}.travel_nm = {} nm",
                Compact(a.offset_nm),
                Compact(half),
                Compact(a.travel_nm)
            )
        })?;
        let Some(r) = a.raster else { continue };
        ensure(c.periods_per_trial == 2 * r.lines, || {
            format!(
                "{name}.raster: a trial holds two images of {} lines, one per x period: iic.periods_per_trial must be {}, not {}",
                r.lines,
                2 * r.lines,
                c.periods_per_trial
            )
        })?;
        ensure(r.step_s * sample_rate_hz <= period / 2.0, || {
            format!(
                "{name}.raster.step_s = {} s: a line step must fit half an x period ({} s)",
                Compact(r.step_s),
                Compact(period / 2.0 / sample_rate_hz)
            )
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{IicAxisConfig, Raster};
    use protocol::Axis;

    #[test]
    fn a_dump_path_that_would_not_fit_a_saves_answer_is_refused() {
        let mut cfg = Config::parse(include_str!("../../../../deploy/walking-piezo-dvrc.toml")).unwrap();
        cfg.daemon.instance = "i".repeat(MAX_INSTANCE_CHARS);
        cfg.blackbox.dir = Some("/var/log/piezod/blackbox".into());
        daemon(&cfg).unwrap();
        cfg.blackbox.dir = Some(format!("/{}", "d".repeat(40)).into());
        let e = daemon(&cfg).unwrap_err().to_string();
        assert!(e.contains("a dump's path would be 144 bytes") && e.contains("holds 127"), "{e}");
        cfg.blackbox.seconds = 0.0;
        daemon(&cfg).unwrap();
    }

    #[test]
    fn an_axis_runs_on_its_own_numbers_and_the_stations_trial() {
        let raster = Raster { lines: 5, pitch_nm: 200.0, step_s: 0.002 };
        let y = IicAxisConfig { rho: 0.3, offset_nm: 50.0, raster: Some(raster), ..IicAxisConfig::default() };
        let c = IicConfig { y: Some(y), periods_per_trial: 10, ..IicConfig::default() };
        assert_eq!(c.axes(), [Axis::X, Axis::Y]);
        let own = c.axis(Axis::Y).unwrap();
        assert_eq!((own.rho, own.offset_nm, own.amplitude_nm, c.trial().periods_per_trial), (0.3, 50.0, 400.0, 10));
        assert_eq!(own.raster, Some(raster));
        assert!(c.axis(Axis::Z).is_none());
        assert_eq!(c.axis(Axis::X).unwrap().rho, c.rho);
        further_axes(&c, 20_000.0).unwrap();
    }

    #[test]
    fn a_raster_that_does_not_fill_the_trial_or_leaves_the_travel_is_refused() {
        let raster = Raster { lines: 4, pitch_nm: 200.0, step_s: 0.002 };
        let y = IicAxisConfig { raster: Some(raster), ..IicAxisConfig::default() };
        let c = IicConfig { y: Some(y.clone()), periods_per_trial: 10, ..IicConfig::default() };
        let e = further_axes(&c, 20_000.0).unwrap_err().to_string();
        assert!(e.contains("iic.periods_per_trial must be 8, not 10"), "{e}");
        let far = IicAxisConfig { offset_nm: 8900.0, ..y.clone() };
        let c = IicConfig { y: Some(far), periods_per_trial: 8, ..IicConfig::default() };
        assert!(further_axes(&c, 20_000.0).unwrap_err().to_string().contains("must stay within ±iic.y.travel_nm"));
        let slow = Raster { step_s: 0.02, ..raster };
        let c = IicConfig { y: Some(IicAxisConfig { raster: Some(slow), ..y }), periods_per_trial: 8, ..c };
        assert!(further_axes(&c, 20_000.0).unwrap_err().to_string().contains("half an x period"));
        let z_alone = IicConfig { z: Some(IicAxisConfig::default()), ..IicConfig::default() };
        assert!(further_axes(&z_alone, 20_000.0).unwrap_err().to_string().contains("iic.z needs iic.y"));
    }

    #[test]
    fn the_nanopositioner_on_ethercat_is_refused_with_the_reason() {
        let nano = Config::parse("stage = \"nanopositioner\"\n[loop]\nsample_rate_hz = 20000.0\n").unwrap();
        let mut cfg = nano.clone();
        cfg.check().unwrap();
        cfg.daemon.hal = HalBackend::EthercatEmulated;
        let e = cfg.check().unwrap_err().to_string();
        assert!(e.contains("below the 125 µs cycle EtherCAT terminals need"), "{e}");
        let mut cfg = Config::default();
        cfg.daemon.hal = HalBackend::EthercatEmulated;
        cfg.check().unwrap();
    }

    #[test]
    fn a_travel_beyond_the_dacs_reach_through_the_plant_is_refused() {
        // The rule reads [iic] and [nanopositioner] only.
        let mut cfg = Config::default();
        travel_within_reach(&cfg).unwrap();
        cfg.iic.travel_nm = 1e6;
        let e = travel_within_reach(&cfg).unwrap_err().to_string();
        assert!(e.contains("iic.travel_nm = 1e6 nm is beyond reach") && e.contains("reach -10000…10000 nm"), "{e}");
        // A unipolar amplifier reaches one side of zero only.
        cfg.iic.travel_nm = 9000.0;
        cfg.nanopositioner.dac_min_v = 0.0;
        assert!(travel_within_reach(&cfg).unwrap_err().to_string().contains("reach 0…10000 nm"));
    }
}
