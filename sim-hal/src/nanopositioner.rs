//! The x axis of the robust-IIC paper's nanopositioner at 20 kHz, with the
//! plant sim-hal/MODELLING.md specifies: DAC channel 1 (index 0) drives the amplifier,
//! the capacitive sensor reads the position. Optional piezo hysteresis
//! ([`crate::hysteresis`]) sits between the amplifier and the dynamics.

use control_core::design::{DesignError, DiscreteTf};
use control_core::iic::NanopositionerPlant;
use control_core::rt::Sos;
use hal::{CapacitiveSensor, CycleIo, DAC_CHANNELS, ErrorType, PiezoDac};
use serde::{Deserialize, Serialize};

use crate::fault::ScheduledFault;
use crate::hysteresis::{Hysteresis, HysteresisParams};
use crate::{Rng, SimError, SimFault, SimFaultKind};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NanopositionerSimParams {
    pub seed: u64,
    /// The true plant (the controller identifies it; it is never told).
    pub plant: NanopositionerPlant,
    pub capacitive_resolution_nm: f64,
    pub capacitive_noise_nm: f64,
    pub dac_min_v: f64,
    pub dac_max_v: f64,
    /// Piezo hysteresis between the amplifier and the dynamics (off by default).
    pub hysteresis: HysteresisParams,
    /// A device fault to inject (`nan-reading` or `dac-error`), for testing
    /// the daemon's fault handling.
    pub fault: Option<SimFault>,
}

impl Default for NanopositionerSimParams {
    fn default() -> Self {
        Self {
            seed: 1,
            plant: NanopositionerPlant::default(),
            capacitive_resolution_nm: 0.44,
            capacitive_noise_nm: 0.3,
            dac_min_v: -10.0,
            dac_max_v: 10.0,
            hysteresis: HysteresisParams::default(),
            fault: None,
        }
    }
}

/// The simulated axis. Implements [`CycleIo`], [`CapacitiveSensor`], [`PiezoDac`].
#[derive(Debug, Clone)]
pub struct NanopositionerSim {
    /// H advanced by one sample: `step(u_k)` returns the position at k+1.
    plant: Sos,
    hysteresis: Option<Hysteresis>,
    position_nm: f64,
    pending_v: f64,
    latched_nm: f64,
    rng: Rng,
    resolution_nm: f64,
    noise_nm: f64,
    limits_v: (f64, f64),
    fault: Option<ScheduledFault>,
    samples: u64,
}

impl NanopositionerSim {
    pub fn new(p: &NanopositionerSimParams, sample_rate_hz: f64) -> Result<Self, DesignError> {
        let bad = |name: &'static str| DesignError::InvalidParameter { name, reason: "out of range".into() };
        if !(p.capacitive_resolution_nm.is_finite() && p.capacitive_resolution_nm > 0.0) {
            return Err(bad("nanopositioner.capacitive_resolution_nm"));
        }
        if !(p.capacitive_noise_nm.is_finite() && p.capacitive_noise_nm >= 0.0) {
            return Err(bad("nanopositioner.capacitive_noise_nm"));
        }
        if !(p.dac_min_v.is_finite() && p.dac_max_v.is_finite() && p.dac_min_v < p.dac_max_v) {
            return Err(bad("nanopositioner.dac_min_v/dac_max_v"));
        }
        let hysteresis = Hysteresis::new(&p.hysteresis, (p.dac_min_v + p.dac_max_v) / 2.0).map_err(bad)?;
        let h = p.plant.discrete(sample_rate_hz)?;
        let advanced = DiscreteTf::new(h.num().coeffs()[1..].to_vec(), h.den().coeffs().to_vec(), h.ts_s())?;
        Ok(Self {
            plant: advanced.to_sos()?,
            hysteresis,
            position_nm: 0.0,
            pending_v: 0.0,
            latched_nm: 0.0,
            rng: Rng::new(p.seed),
            resolution_nm: p.capacitive_resolution_nm,
            noise_nm: p.capacitive_noise_nm,
            limits_v: (p.dac_min_v, p.dac_max_v),
            fault: p.fault.map(|f| f.in_samples(sample_rate_hz)),
            samples: 0,
        })
    }

    fn fault_now(&self, kind: SimFaultKind) -> bool {
        self.fault.and_then(|f| f.active(self.samples)).is_some_and(|(k, _)| k == kind)
    }

    /// True position (for tests and plots).
    pub fn position_nm(&self) -> f64 {
        self.position_nm
    }
}

impl ErrorType for NanopositionerSim {
    type Error = SimError;
}

impl CycleIo for NanopositionerSim {
    fn begin_cycle(&mut self) -> Result<(), SimError> {
        let noisy = self.position_nm + self.noise_nm * self.rng.normal();
        self.latched_nm = if self.fault_now(SimFaultKind::NanReading) {
            f64::NAN
        } else {
            (noisy / self.resolution_nm).round() * self.resolution_nm
        };
        Ok(())
    }

    fn end_cycle(&mut self) -> Result<(), SimError> {
        let v = match self.hysteresis.as_mut() {
            Some(h) => h.step(self.pending_v),
            None => self.pending_v,
        };
        self.position_nm = self.plant.step(v);
        self.samples += 1;
        Ok(())
    }
}

impl CapacitiveSensor for NanopositionerSim {
    fn displacement_nm(&mut self) -> Result<f64, SimError> {
        Ok(self.latched_nm)
    }

    fn resolution_nm(&self) -> f64 {
        self.resolution_nm
    }
}

impl PiezoDac for NanopositionerSim {
    /// Channel 1 (index 0) is the amplifier input; the others are unused.
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), SimError> {
        if self.fault_now(SimFaultKind::DacError) {
            return Err(SimError::DAC_LINK_LOST);
        }
        SimError::check_volts(volts, self.limits_v)?;
        self.pending_v = volts[0];
        Ok(())
    }

    fn limits_v(&self) -> (f64, f64) {
        self.limits_v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_gain_is_one_micrometre_per_volt_after_the_delays() {
        let p = NanopositionerSimParams { capacitive_noise_nm: 0.0, ..NanopositionerSimParams::default() };
        let mut sim = NanopositionerSim::new(&p, 20_000.0).unwrap();
        let mut first_motion = None;
        for k in 0..40_000 {
            sim.begin_cycle().unwrap();
            if first_motion.is_none() && sim.displacement_nm().unwrap() != 0.0 {
                first_motion = Some(k);
            }
            sim.write_volts(&[1.0, 0.0, 0.0, 0.0]).unwrap();
            sim.end_cycle().unwrap();
        }
        assert!((sim.position_nm() - 1000.0).abs() < 1e-6, "{}", sim.position_nm());
        // Written in cycle 0: ZOH (1) + extra delay (1) → seen in cycle 2.
        assert_eq!(first_motion, Some(2));
        assert!(sim.write_volts(&[11.0, 0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn an_injected_fault_lasts_its_duration() {
        let fault = SimFault { kind: SimFaultKind::NanReading, at_s: 0.001, jump_nm: 0.0, duration_s: Some(0.0005) };
        let p = NanopositionerSimParams { fault: Some(fault), ..NanopositionerSimParams::default() };
        let mut sim = NanopositionerSim::new(&p, 20_000.0).unwrap();
        let nan: Vec<bool> = (0..40)
            .map(|_| {
                sim.begin_cycle().unwrap();
                let v = sim.displacement_nm().unwrap();
                sim.end_cycle().unwrap();
                v.is_nan()
            })
            .collect();
        assert_eq!(nan.iter().position(|&b| b), Some(20));
        assert_eq!(nan.iter().filter(|&&b| b).count(), 10);
    }
}
