//! The range of every number a profile holds. Each section's type states
//! its own beside its fields (`profile_bounds::Bounded`, in the crate that
//! owns the type); this module composes them under the sections' keys
//! ([`SECTIONS`]). Nothing is built or allocated before each value is
//! inside its bound, so no profile can crash, hang or exhaust memory, and
//! no protective limit can be switched off by an absurd value: where
//! switching one off makes sense it takes one explicit value
//! ([`Bound::off`]) and is reported as a warning.
//!
//! The bounds are checked against the profile as serialised (every default
//! included), and a test proves that every number of both stages has an
//! entry and every entry a number. Cross-field rules (min below max, within the device, below
//! Nyquist) are checked where the fields meet: `Config::check` and
//! the start-up in `assemble`.

use control_core::design::{
    ActuatorParams, PiParams, QFilterParams, RepetitiveParams, WalkingPiezoPlant, ZpetcOptions,
};
use control_core::iic::{FeedbackControllerParams, NanopositionerPlant};
use hal_ethercat::EthercatConfig;
use hal_ethercat::config::{DacTerminal, EncoderTerminal, SensorTerminal, Terminal};
pub use profile_bounds::Bound;
use profile_bounds::Bounded;
use protocol::Compact;
use sim_hal::{CrossAxisParams, HysteresisParams, NanopositionerSimParams, SimFault, WalkingPiezoSimParams};
use toml::Value;

use super::blackbox::BlackboxConfig;
use super::iic::IicConfig;
use super::iic_axes::{IicAxisConfig, Raster};
use super::profile::{Config, DaemonConfig, DesignConfig, EmulatedFault, EmulatorConfig, LoopConfig, ReferenceConfig};
use crate::error::Error;

/// The bounds of one section of the profile: its type's, under its key.
#[derive(Debug, Clone, Copy)]
pub struct Section {
    pub key: &'static str,
    pub bounds: &'static [Bound],
    pub lengths: &'static [(&'static str, usize)],
}

impl Section {
    const fn of<T: Bounded>(key: &'static str) -> Self {
        Self { key, bounds: T::BOUNDS, lengths: T::LENGTHS }
    }

    /// The full key of `b`, one of this section's bounds.
    pub fn key_of(&self, b: &Bound) -> String {
        if self.key.is_empty() { b.key.to_owned() } else { format!("{}.{}", self.key, b.key) }
    }

    /// `key` relative to this section, when it lies in it.
    fn relative<'k>(&self, key: &'k str) -> Option<&'k str> {
        key.strip_prefix(self.key)?.strip_prefix('.')
    }
}

/// Every section of both stages' profiles with numbers in it. `[iic]` is
/// x's axis as well as the station's trial: it has both types' numbers.
pub const SECTIONS: &[Section] = &[
    Section::of::<LoopConfig>("loop"),
    Section::of::<WalkingPiezoPlant>("plant"),
    Section::of::<PiParams>("feedback"),
    Section::of::<ZpetcOptions>("learning"),
    Section::of::<QFilterParams>("q_filter"),
    Section::of::<RepetitiveParams>("repetitive"),
    Section::of::<ActuatorParams>("actuator"),
    Section::of::<ReferenceConfig>("reference"),
    Section::of::<DesignConfig>("design"),
    Section::of::<DaemonConfig>("daemon"),
    Section::of::<BlackboxConfig>("blackbox"),
    Section::of::<WalkingPiezoSimParams>("sim"),
    Section::of::<WalkingPiezoPlant>("sim.plant"),
    Section::of::<SimFault>("sim.fault"),
    Section::of::<EthercatConfig>("ethercat"),
    Section::of::<Terminal>("ethercat.coupler"),
    Section::of::<DacTerminal>("ethercat.dac"),
    Section::of::<EncoderTerminal>("ethercat.encoder"),
    Section::of::<SensorTerminal>("ethercat.sensor"),
    Section::of::<EmulatorConfig>("emulator"),
    Section::of::<EmulatedFault>("emulator.fault"),
    Section::of::<IicConfig>("iic"),
    Section::of::<IicAxisConfig>("iic"),
    Section::of::<FeedbackControllerParams>("iic.feedback"),
    Section::of::<IicAxisConfig>("iic.y"),
    Section::of::<FeedbackControllerParams>("iic.y.feedback"),
    Section::of::<Raster>("iic.y.raster"),
    Section::of::<IicAxisConfig>("iic.z"),
    Section::of::<FeedbackControllerParams>("iic.z.feedback"),
    Section::of::<Raster>("iic.z.raster"),
    Section::of::<NanopositionerSimParams>("nanopositioner"),
    Section::of::<NanopositionerPlant>("nanopositioner.plant"),
    Section::of::<SimFault>("nanopositioner.fault"),
    Section::of::<HysteresisParams>("nanopositioner.hysteresis"),
    Section::of::<CrossAxisParams>("nanopositioner.y"),
    Section::of::<NanopositionerPlant>("nanopositioner.y.plant"),
    Section::of::<CrossAxisParams>("nanopositioner.z"),
    Section::of::<NanopositionerPlant>("nanopositioner.z.plant"),
];

/// The bound of `key`, if a section has one.
pub fn bound(key: &str) -> Option<&'static Bound> {
    SECTIONS.iter().find_map(|s| {
        let rel = s.relative(key)?;
        s.bounds.iter().find(|b| b.key == rel)
    })
}

/// The longest the array `key` may be, if it is limited.
fn length(key: &str) -> Option<usize> {
    SECTIONS.iter().find_map(|s| {
        let rel = s.relative(key)?;
        s.lengths.iter().find(|(k, _)| *k == rel).map(|(_, n)| *n)
    })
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
            return match length(key) {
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
        let fault =
            SimFault { kind: sim_hal::SimFaultKind::NanReading, at_s: 1.0, jump_nm: 0.0, duration_s: Some(1.0) };
        walking.sim.fault = Some(fault);
        let e = &mut walking.ethercat;
        (e.coupler.revision, e.dac.revision, e.encoder.revision, e.sensor.revision) =
            (Some(1), Some(2), Some(3), Some(4));
        walking.emulator.fault = Some(EmulatedFault {
            at_s: 1.0,
            kind: crate::config::profile::EmulatedFaultKind::Silence,
            position: 2,
            for_s: Some(1.0),
            frames: Some(2),
        });
        let mut nano = walking.clone();
        nano.stage = StageKind::Nanopositioner;
        nano.nanopositioner.fault = Some(fault);
        let mut three = nano.clone();
        let axis = CrossAxisParams { plant: Default::default(), coupling_from_x: 0.03 };
        (three.nanopositioner.y, three.nanopositioner.z) = (Some(axis.clone()), Some(axis));
        let raster = Raster { lines: 5, pitch_nm: 200.0, step_s: 0.002 };
        let y = IicAxisConfig { raster: Some(raster), ..Default::default() };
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
        for s in SECTIONS {
            for b in s.bounds {
                let key = s.key_of(b);
                assert!(keys.contains(&key), "{key} is not a key of the profile");
                assert!(b.min <= b.max, "{key}");
            }
            for (k, _) in s.lengths {
                assert!(keys.iter().any(|key| *key == format!("{}.{k}", s.key)), "{}.{k} is not a key", s.key);
            }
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
            assert!(crate::config::profile::MAX_STOP_RAMP_S + 1.0 < timeout_s, "{unit}: TimeoutStopSec={line}");
        }
    }

    #[test]
    fn long_arrays_are_refused() {
        let mut cfg = Config::default();
        cfg.iic.feedback.poles = vec![0.5; 1000];
        assert!(check(&cfg).unwrap_err().to_string().contains("iic.feedback.poles has 1000 elements"));
    }
}
