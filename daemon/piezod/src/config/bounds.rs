//! The range of every number a profile holds, as one table. Nothing is
//! built or allocated before each value is inside its bound, so no profile
//! can crash, hang or exhaust memory, and no protective limit can be
//! switched off by an absurd value: where switching one off makes sense it
//! takes one explicit value ([`Bound::off`]) and is reported as a warning.
//!
//! The table is checked against the profile as serialised (every default
//! included), and a test proves that every number of both stages has an
//! entry. Cross-field rules (min below max, within the device, below
//! Nyquist) are checked where the fields meet: `Config::check` and
//! the start-up in `assemble`.

use protocol::Compact;
use toml::Value;

use super::profile::Config;
use crate::error::Error;

/// The range of one key (`a.b.c`; an array's bound holds for each element).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    pub key: &'static str,
    pub min: f64,
    pub max: f64,
    /// The value that switches this protective limit off, and what is then off.
    pub off: Option<(f64, &'static str)>,
}

const fn b(key: &'static str, min: f64, max: f64) -> Bound {
    Bound { key, min, max, off: None }
}

const fn off(key: &'static str, min: f64, max: f64, value: f64, what: &'static str) -> Bound {
    Bound { key, min, max, off: Some((value, what)) }
}

/// The walking piezo's plant bounds, for `[plant]` and `[sim.plant]` alike.
macro_rules! walking_plant {
    ($p:literal) => {
        [
            b(concat!($p, ".c"), -1e13, 1e13),
            b(concat!($p, ".f_p1_hz"), 1.0, 1e5),
            b(concat!($p, ".b_p1"), 1e-4, 10.0),
            b(concat!($p, ".f_z1_hz"), 1.0, 1e5),
            b(concat!($p, ".b_z1"), 1e-4, 10.0),
            b(concat!($p, ".f_p2_hz"), 1.0, 1e5),
            b(concat!($p, ".b_p2"), 1e-4, 10.0),
            b(concat!($p, ".io_delay_samples"), 0.0, 64.0),
        ]
    };
}

/// A simulator's injected fault.
macro_rules! sim_fault {
    ($p:literal) => {
        [
            b(concat!($p, ".at_s"), 0.0, 1e6),
            b(concat!($p, ".jump_nm"), -1e9, 1e9),
            b(concat!($p, ".duration_s"), 0.0, 1e6),
        ]
    };
}

const WALKING_PLANT: [Bound; 8] = walking_plant!("plant");
const SIM_PLANT: [Bound; 8] = walking_plant!("sim.plant");
const SIM_FAULT: [Bound; 3] = sim_fault!("sim.fault");
const NANO_FAULT: [Bound; 3] = sim_fault!("nanopositioner.fault");

/// A nanopositioner axis's plant, for x, y and z alike.
macro_rules! nano_plant {
    ($p:literal) => {
        [
            b(concat!($p, ".dc_gain_nm_per_v"), -1e6, 1e6),
            b(concat!($p, ".mode1_hz"), 1.0, 1e5),
            b(concat!($p, ".mode1_zeta"), 1e-4, 10.0),
            b(concat!($p, ".zero_hz"), 1.0, 1e5),
            b(concat!($p, ".zero_zeta"), 1e-4, 10.0),
            b(concat!($p, ".pole_hz"), 1.0, 1e5),
            b(concat!($p, ".pole_zeta"), 1e-4, 10.0),
            b(concat!($p, ".mode3_hz"), 1.0, 1e5),
            b(concat!($p, ".mode3_zeta"), 1e-4, 10.0),
            b(concat!($p, ".extra_delay_samples"), 0.0, 64.0),
        ]
    };
}

/// What every IIC axis has of its own, for `[iic]` (x) and `[iic.y]`, `[iic.z]`.
macro_rules! iic_axis {
    ($p:literal) => {
        [
            b(concat!($p, ".feedback.gain"), 1e-12, 1e3),
            b(concat!($p, ".feedback.zeros"), -10.0, 10.0),
            b(concat!($p, ".feedback.poles"), -10.0, 10.0),
            b(concat!($p, ".feedback.error_unit_nm"), 1e-3, 1e9),
            b(concat!($p, ".rho"), -2.0, 2.0),
            b(concat!($p, ".phi"), 0.0, 1.0),
            b(concat!($p, ".learning_cutoff_hz"), 1e-3, 50_000.0),
            b(concat!($p, ".prbs_amplitude_v"), 1e-6, 1000.0),
            b(concat!($p, ".travel_nm"), 1.0, 1e7),
            b(concat!($p, ".offset_nm"), -1e7, 1e7),
        ]
    };
}

const NANO_PLANTS: [[Bound; 10]; 3] =
    [nano_plant!("nanopositioner.plant"), nano_plant!("nanopositioner.y.plant"), nano_plant!("nanopositioner.z.plant")];
const IIC_AXES: [[Bound; 10]; 3] = [iic_axis!("iic"), iic_axis!("iic.y"), iic_axis!("iic.z")];
/// The cross-coupling and the raster of a three-axis stage.
const MORE_AXES: &[Bound] = &[
    b("nanopositioner.y.coupling_from_x", -1.0, 1.0),
    b("nanopositioner.z.coupling_from_x", -1.0, 1.0),
    b("iic.y.raster.lines", 2.0, 500.0),
    b("iic.y.raster.pitch_nm", 0.0, 1e6),
    b("iic.y.raster.step_s", 1e-5, 1.0),
    b("iic.z.raster.lines", 2.0, 500.0),
    b("iic.z.raster.pitch_nm", 0.0, 1e6),
    b("iic.z.raster.step_s", 1e-5, 1.0),
];

/// One terminal entry of `[ethercat]`: position, vendor, product.
macro_rules! terminal {
    ($p:literal) => {
        [
            b(concat!($p, ".position"), 0.0, 15.0),
            b(concat!($p, ".vendor_id"), 0.0, 4_294_967_295.0),
            b(concat!($p, ".product_id"), 0.0, 4_294_967_295.0),
        ]
    };
}

const COUPLER: [Bound; 3] = terminal!("ethercat.coupler");
const DAC: [Bound; 3] = terminal!("ethercat.dac");
const ENCODER: [Bound; 3] = terminal!("ethercat.encoder");
const SENSOR: [Bound; 3] = terminal!("ethercat.sensor");

/// The EtherCAT rig and its emulator (cross-field rules, e.g. the frame
/// timeout below the period, are `EthercatConfig::validate`'s).
const ETHERCAT: &[Bound] = &[
    b("ethercat.cycle_shift_us", 0.0, 1e5),
    b("ethercat.frame_timeout_us", 1.0, 1e5),
    b("ethercat.stale_cycles", 1.0, 1000.0),
    b("ethercat.dc_tolerance_ns", 100.0, 1e7),
    b("ethercat.watchdog_ms", 0.1, 6553.5),
    b("ethercat.dac.channel_offsets", 0.0, 62.0),
    b("ethercat.dac.full_scale_v", 0.1, 100.0),
    b("ethercat.dac.amplifier_gain_v_per_v", 1e-3, 1e3),
    b("ethercat.dac.amplifier_offset_v", -1e3, 1e3),
    b("ethercat.dac.amplifier_min_v", -1e3, 1e3),
    b("ethercat.dac.amplifier_max_v", -1e3, 1e3),
    b("ethercat.encoder.status_offset", 0.0, 63.0),
    b("ethercat.encoder.counter_offset", 0.0, 63.0),
    b("ethercat.encoder.counter_bits", 16.0, 32.0),
    b("ethercat.encoder.nm_per_count", 1e-6, 1e6),
    b("ethercat.encoder.toggle_mask", 0.0, 255.0),
    b("ethercat.sensor.status_offset", 0.0, 63.0),
    b("ethercat.sensor.value_offset", 0.0, 63.0),
    b("ethercat.sensor.full_scale_v", 0.1, 100.0),
    b("ethercat.sensor.nm_per_v", -1e9, 1e9),
    b("ethercat.sensor.offset_nm", -1e9, 1e9),
    b("ethercat.sensor.toggle_mask", 0.0, 255.0),
    b("ethercat.sensor.error_mask", 0.0, 255.0),
    b("emulator.encoder_preset_counts", 0.0, 65535.0),
    b("emulator.fault.at_s", 0.0, 1e6),
    b("emulator.fault.position", 0.0, 15.0),
    b("emulator.fault.for_s", 1e-3, 1e6),
    b("emulator.foreign_frames", 0.0, 8.0),
];

const OTHER: &[Bound] = &[
    b("loop.sample_rate_hz", 100.0, 100_000.0),
    b("feedback.k", 1e-9, 1.0),
    b("feedback.f_zc_hz", 0.0, 1000.0),
    b("learning.min_zero_damping", 0.0, 1.0),
    b("q_filter.taps", 1.0, 4001.0),
    b("q_filter.cutoff_hz", 0.01, 50_000.0),
    b("repetitive.period_rad", 1e-3, 1e3),
    b("repetitive.delay_variation_samples", 0.0, 100_000.0),
    b("repetitive.delay_min_samples", 1.0, 1e6),
    b("repetitive.delay_max_samples", 1.0, 1e6),
    b("repetitive.high_order_weights", -10.0, 10.0),
    b("repetitive.delay_smoothing_hz", 0.0, 100.0),
    b("repetitive.memory_bound_nm", 1.0, 1e6),
    b("repetitive.fade_out_s", 1e-3, 10.0),
    b("reference.velocity_um_s", -10_000.0, 10_000.0),
    b("reference.min_position_nm", -1e9, 1e9),
    b("reference.max_position_nm", -1e9, 1e9),
    b("actuator.offset_v", -1000.0, 1000.0),
    b("actuator.amplitude_v", 1e-3, 1000.0),
    b("actuator.table_points", 16.0, 65_536.0),
    b("actuator.min_v", -1000.0, 1000.0),
    b("actuator.max_v", -1000.0, 1000.0),
    b("actuator.max_leg_frequency_hz", 1e-3, 50_000.0),
    b("design.criterion_grid_points", 2.0, control_core::design::MAX_GRID_POINTS as f64),
    b("daemon.rt_priority", 1.0, 99.0),
    b("daemon.rt_cpu", 0.0, 1023.0),
    b("daemon.rt_stack_kib", 256.0, 65_536.0),
    b("daemon.max_consecutive_overruns", 1.0, 10_000.0),
    b("daemon.max_lateness_periods", 1.0, 100_000.0),
    b("daemon.encoder_jump_limit_nm", 1.0, 1e6),
    off("daemon.encoder_stuck_cycles", 0.0, 1e7, 0.0, "the stuck-encoder fault"),
    b("daemon.following_error_limit_nm", 1.0, 1e6),
    b("daemon.safe_v", -1000.0, 1000.0),
    // The systemd units stop with TimeoutStopSec=5s: the ramp and the
    // teardown must fit (a test reads the units).
    b("daemon.stop_ramp_s", 0.0, MAX_STOP_RAMP_S),
    b("daemon.dead_link_s", 0.01, 10.0),
    b("daemon.summary_interval_s", 0.1, 3600.0),
    b("blackbox.seconds", 0.0, 60.0),
    b("blackbox.max_dumps", 1.0, 10_000.0),
    b("blackbox.max_bytes", 1e6, 1e13),
    b("sim.seed", 0.0, i64::MAX as f64),
    b("sim.encoder_resolution_nm", 1e-3, 1e4),
    b("sim.encoder_noise_nm", 0.0, 1e4),
    b("sim.capacitive_resolution_nm", 1e-3, 1e4),
    b("sim.capacitive_noise_nm", 0.0, 1e4),
    b("sim.gain_variation", -0.49, 0.49),
    b("sim.gain_variation_wavelength_um", 1e-3, 1e6),
    b("sim.disturbance_harmonics", 1.0, 64.0),
    b("sim.disturbance_amplitude_nm", 0.0, 1e5),
    b("sim.housing_coupling", 0.0, 10.0),
    b("sim.io_delay_samples", 0.0, 64.0),
    b("sim.dac_min_v", -1000.0, 1000.0),
    b("sim.dac_max_v", -1000.0, 1000.0),
    b("iic.reference_frequency_hz", 0.01, 10_000.0),
    b("iic.periods_per_trial", 1.0, 1000.0),
    b("iic.amplitude_nm", 0.0, 1e7),
    b("iic.prbs_bits", 3.0, 16.0),
    b("iic.identification_trials", 2.0, 200.0),
    b("iic.min_coherence", 0.0, 0.999),
    b("iic.divergence_factor", 1.01, 1000.0),
    b("iic.stall_iterations", 2.0, 10_000.0),
    b("iic.max_trial_samples", 16.0, 1e6),
    b("iic.min_gain_margin_db", 0.0, 60.0),
    b("iic.setpoint_speed_nm_s", 1e2, 1e8),
    b("nanopositioner.seed", 0.0, i64::MAX as f64),
    b("nanopositioner.capacitive_resolution_nm", 1e-3, 1e4),
    b("nanopositioner.capacitive_noise_nm", 0.0, 1e4),
    b("nanopositioner.dac_min_v", -1000.0, 1000.0),
    b("nanopositioner.dac_max_v", -1000.0, 1000.0),
    b("nanopositioner.hysteresis.fraction", 0.0, sim_hal::MAX_HYSTERESIS_FRACTION),
    b("nanopositioner.hysteresis.full_stroke_v", 1e-3, 2000.0),
    b("nanopositioner.hysteresis.operators", 1.0, sim_hal::MAX_HYSTERESIS_OPERATORS as f64),
];

/// Longest stop ramp: well inside the units' `TimeoutStopSec=5s`.
pub const MAX_STOP_RAMP_S: f64 = 2.0;

/// Every bound, in the order checked.
pub const BOUNDS: [&[Bound]; 17] = [
    &WALKING_PLANT,
    &SIM_PLANT,
    &SIM_FAULT,
    &NANO_FAULT,
    &NANO_PLANTS[0],
    &NANO_PLANTS[1],
    &NANO_PLANTS[2],
    &IIC_AXES[0],
    &IIC_AXES[1],
    &IIC_AXES[2],
    MORE_AXES,
    OTHER,
    &COUPLER,
    &DAC,
    &ENCODER,
    &SENSOR,
    ETHERCAT,
];

/// Longest arrays (`key`, most elements).
pub const LENGTHS: &[(&str, usize)] = &[
    ("repetitive.high_order_weights", 8),
    ("sim.disturbance_harmonics", 32),
    ("iic.feedback.zeros", 32),
    ("iic.feedback.poles", 32),
    ("iic.y.feedback.zeros", 32),
    ("iic.y.feedback.poles", 32),
    ("iic.z.feedback.zeros", 32),
    ("iic.z.feedback.poles", 32),
];

/// The bound of `key`, if the table has one.
pub fn bound(key: &str) -> Option<&'static Bound> {
    BOUNDS.iter().flat_map(|t| t.iter()).find(|b| b.key == key)
}

/// Checks every number of `cfg` against its bound; the warnings name the
/// protective limits switched off.
pub(super) fn check(cfg: &Config) -> Result<Vec<String>, Error> {
    let value = Value::try_from(cfg).map_err(|e| Error::Invalid(format!("profile: {e}")))?;
    let mut warnings = Vec::new();
    let mut failure = None;
    visit("", &value, &mut |key, v| {
        if failure.is_some() {
            return;
        }
        match check_one(key, v) {
            Ok(Some(w)) => warnings.push(w),
            Ok(None) => {}
            Err(e) => failure = Some(e),
        }
    });
    match failure {
        Some(e) => Err(e),
        None => Ok(warnings),
    }
}

/// Calls `f` with every number's key and value (array elements under the array's key).
pub fn visit(prefix: &str, value: &Value, f: &mut impl FnMut(&str, &Value)) {
    match value {
        Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                visit(&key, v, f);
            }
        }
        Value::Array(items) => {
            f(prefix, value);
            items.iter().for_each(|v| visit(prefix, v, f));
        }
        _ => f(prefix, value),
    }
}

fn check_one(key: &str, v: &Value) -> Result<Option<String>, Error> {
    let x = match v {
        Value::Integer(i) => *i as f64,
        Value::Float(x) => *x,
        Value::Array(items) => {
            let limit = LENGTHS.iter().find(|(k, _)| *k == key).map(|(_, n)| *n);
            return match limit {
                Some(n) if items.len() > n => {
                    Err(Error::Invalid(format!("{key} has {} elements, at most {n} are allowed", items.len())))
                }
                _ => Ok(None),
            };
        }
        _ => return Ok(None),
    };
    let Some(bound) = bound(key) else {
        return Err(Error::Invalid(format!("{key}: no range is known for this key (a piezod bug: please report)")));
    };
    if let Some((value, what)) = bound.off
        && x == value
    {
        return Ok(Some(format!("{key} = {}: {what} is OFF", Compact(x))));
    }
    if !(bound.min..=bound.max).contains(&x) {
        return Err(Error::Invalid(format!(
            "{key} = {} is out of range: it must lie in [{}, {}]",
            Compact(x),
            Compact(bound.min),
            Compact(bound.max)
        )));
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::profile::StageKind;

    /// Both stages' profiles with every optional key set.
    fn complete_profiles() -> Vec<Config> {
        let mut walking = Config::default();
        walking.repetitive.delay_min_samples = Some(3000);
        walking.repetitive.delay_max_samples = Some(3200);
        walking.daemon.rt_cpu = Some(0);
        walking.daemon.following_error_limit_nm = Some(1e4);
        let fault = sim_hal::SimFault {
            kind: sim_hal::SimFaultKind::NanReading,
            at_s: 1.0,
            jump_nm: 0.0,
            duration_s: Some(1.0),
        };
        walking.sim.fault = Some(fault);
        walking.emulator.fault = Some(crate::config::profile::EmulatedFault {
            at_s: 1.0,
            kind: crate::config::profile::EmulatedFaultKind::Silence,
            position: 2,
            for_s: Some(1.0),
        });
        let mut nano = walking.clone();
        nano.stage = StageKind::Nanopositioner;
        nano.nanopositioner.fault = Some(fault);
        let mut three = nano.clone();
        let axis = sim_hal::CrossAxisParams { plant: Default::default(), coupling_from_x: 0.03 };
        (three.nanopositioner.y, three.nanopositioner.z) = (Some(axis.clone()), Some(axis));
        let raster = crate::config::Raster { lines: 5, pitch_nm: 200.0, step_s: 0.002 };
        let y = crate::config::IicAxisConfig { raster: Some(raster), ..Default::default() };
        (three.iic.y, three.iic.z) = (Some(y.clone()), Some(y));
        vec![walking, nano, three]
    }

    #[test]
    fn every_number_of_both_stages_has_a_bound_and_the_defaults_lie_inside() {
        for cfg in complete_profiles() {
            let mut unbounded = Vec::new();
            visit("", &Value::try_from(&cfg).unwrap(), &mut |key, v| {
                if matches!(v, Value::Integer(_) | Value::Float(_)) && bound(key).is_none() {
                    unbounded.push(key.to_owned());
                }
            });
            assert!(unbounded.is_empty(), "numbers without a bound: {unbounded:?}");
            assert_eq!(check(&cfg).unwrap(), Vec::<String>::new());
        }
    }

    #[test]
    fn every_bound_names_a_real_key() {
        let mut keys = Vec::new();
        for cfg in complete_profiles() {
            visit("", &Value::try_from(&cfg).unwrap(), &mut |key, _| keys.push(key.to_owned()));
        }
        for b in BOUNDS.iter().flat_map(|t| t.iter()) {
            assert!(keys.iter().any(|k| k == b.key), "{} is not a key of the profile", b.key);
            assert!(b.min <= b.max, "{}", b.key);
        }
    }

    #[test]
    fn absurd_values_of_protective_limits_are_refused_naming_the_key() {
        type Mutation = fn(&mut Config);
        let cases: [(&str, Mutation); 8] = [
            ("daemon.encoder_jump_limit_nm", |c| c.daemon.encoder_jump_limit_nm = 1e308),
            ("repetitive.memory_bound_nm", |c| c.repetitive.memory_bound_nm = 1e308),
            ("repetitive.fade_out_s", |c| c.repetitive.fade_out_s = 1e308),
            ("daemon.max_consecutive_overruns", |c| c.daemon.max_consecutive_overruns = i64::MAX as u64),
            ("iic.divergence_factor", |c| c.iic.divergence_factor = f64::INFINITY),
            ("actuator.max_leg_frequency_hz", |c| c.actuator.max_leg_frequency_hz = f64::INFINITY),
            ("actuator.max_v", |c| c.actuator.max_v = 1e308),
            ("iic.travel_nm", |c| c.iic.travel_nm = f64::INFINITY),
        ];
        for (key, set) in cases {
            let mut cfg = Config::default();
            set(&mut cfg);
            let e = check(&cfg).unwrap_err().to_string();
            assert!(e.starts_with(key) && e.contains("out of range"), "{key}: {e}");
        }
        let mut cfg = Config::default();
        cfg.iic.prbs_amplitude_v = f64::NAN;
        assert!(check(&cfg).unwrap_err().to_string().contains("iic.prbs_amplitude_v = NaN"));
    }

    #[test]
    fn a_limit_switched_off_is_a_warning() {
        let mut cfg = Config::default();
        cfg.daemon.encoder_stuck_cycles = 0;
        assert_eq!(check(&cfg).unwrap(), ["daemon.encoder_stuck_cycles = 0: the stuck-encoder fault is OFF"]);
    }

    #[test]
    fn the_longest_stop_ramp_fits_the_units_stop_timeout() {
        for unit in ["piezod.service", "piezod@.service"] {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy").join(unit);
            let text = std::fs::read_to_string(&path).unwrap();
            let line = text.lines().find_map(|l| l.strip_prefix("TimeoutStopSec=")).unwrap();
            let timeout_s: f64 = line.trim_end_matches('s').parse().unwrap();
            // Ramp, then thread joins and the report: a second is plenty.
            assert!(MAX_STOP_RAMP_S + 1.0 < timeout_s, "{unit}: TimeoutStopSec={line}");
        }
    }

    #[test]
    fn long_arrays_are_refused() {
        let mut cfg = Config::default();
        cfg.iic.feedback.poles = vec![0.5; 1000];
        assert!(check(&cfg).unwrap_err().to_string().contains("iic.feedback.poles has 1000 elements"));
    }
}
