//! The walking piezo stage of the DVRC paper, as sim-hal/MODELLING.md models it.
//!
//! Per sample (4 kHz): the four DAC volts written `io_delay_samples` cycles
//! ago are decoded into the leg angle α (atan2 of the two differential pairs,
//! unwrapped); the drive displacement advances by `K0 (1 + ε(x)) Δα`, with
//! ε(x) a slow position-dependent variation of the step size (this is what
//! makes the leg period vary in time); the repetitive disturbance
//! `d_r(α) = A Σ sin(hα + φ_h)` is added; the sum passes through the
//! mechanics H_m (unit DC gain, the resonances of Ĝ) to the stage. The
//! encoder reads the stage with white noise, quantised to its resolution; the
//! capacitive sensor reads the motor housing, which follows d_r.

use control_core::design::{DesignError, DiscreteTf, WalkingPiezoPlant, zoh};
use control_core::rt::Sos;
use hal::{CapacitiveSensor, CycleIo, DAC_CHANNELS, Encoder, ErrorKind, ErrorType, PiezoDac};
use serde::{Deserialize, Serialize};

use profile_bounds::{Bound, Bounded};

use crate::fault::ScheduledFault;
use crate::{Rng, SimError, SimFault, SimFaultKind};

/// Longest I/O delay the simulator models.
const MAX_IO_DELAY_SAMPLES: usize = 64;

/// Physical parameters of the simulated stage (sim-hal/MODELLING.md defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkingPiezoSimParams {
    pub seed: u64,
    /// The true plant; the controller's model is configured separately.
    pub plant: WalkingPiezoPlant,
    pub encoder_resolution_nm: f64,
    pub encoder_noise_nm: f64,
    pub capacitive_resolution_nm: f64,
    pub capacitive_noise_nm: f64,
    /// Amplitude of ε(x), the relative step-size variation along the stroke.
    pub gain_variation: f64,
    pub gain_variation_wavelength_um: f64,
    /// Harmonics of α in d_r.
    pub disturbance_harmonics: Vec<u32>,
    /// Amplitude of each harmonic of d_r. The default makes the feedback-only
    /// tracking error at 10 µm/s ≈ 109 nm rms with the paper's K (see the
    /// `walking_piezo_paper` tests).
    pub disturbance_amplitude_nm: f64,
    /// Housing motion per nm of d_r, seen by the capacitive sensor.
    pub housing_coupling: f64,
    pub io_delay_samples: usize,
    pub dac_min_v: f64,
    pub dac_max_v: f64,
    /// A device fault to inject, for testing the daemon's fault handling.
    pub fault: Option<SimFault>,
}

/// The range of each of its numbers.
impl Bounded for WalkingPiezoSimParams {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("seed", 0.0, i64::MAX as f64),
        Bound::new("encoder_resolution_nm", 1e-3, 1e4),
        Bound::new("encoder_noise_nm", 0.0, 1e4),
        Bound::new("capacitive_resolution_nm", 1e-3, 1e4),
        Bound::new("capacitive_noise_nm", 0.0, 1e4),
        Bound::new("gain_variation", -0.49, 0.49),
        Bound::new("gain_variation_wavelength_um", 1e-3, 1e6),
        Bound::new("disturbance_harmonics", 1.0, 64.0),
        Bound::new("disturbance_amplitude_nm", 0.0, 1e5),
        Bound::new("housing_coupling", 0.0, 10.0),
        Bound::new("io_delay_samples", 0.0, 64.0),
        Bound::new("dac_min_v", -1000.0, 1000.0),
        Bound::new("dac_max_v", -1000.0, 1000.0),
    ];
    const LENGTHS: &'static [(&'static str, usize)] = &[("disturbance_harmonics", 32)];
}

impl Default for WalkingPiezoSimParams {
    fn default() -> Self {
        Self {
            seed: 1,
            plant: WalkingPiezoPlant::default(),
            encoder_resolution_nm: 0.64,
            encoder_noise_nm: 1.0,
            capacitive_resolution_nm: 0.44,
            capacitive_noise_nm: 0.5,
            gain_variation: 0.006,
            gain_variation_wavelength_um: 100.0,
            disturbance_harmonics: vec![2, 3, 4, 5, 6],
            disturbance_amplitude_nm: 64.0,
            housing_coupling: 0.5,
            io_delay_samples: 3,
            dac_min_v: 0.0,
            dac_max_v: 48.0,
            fault: None,
        }
    }
}

/// The simulated stage. Implements [`CycleIo`], [`Encoder`],
/// [`CapacitiveSensor`] and [`PiezoDac`].
#[derive(Debug, Clone)]
pub struct WalkingPiezoSim {
    k0_nm_per_rad: f64,
    gain_variation: f64,
    wavenumber_per_nm: f64,
    harmonics: Vec<(f64, f64)>,
    disturbance_amplitude_nm: f64,
    housing_coupling: f64,
    encoder_resolution_nm: f64,
    encoder_noise_nm: f64,
    capacitive_resolution_nm: f64,
    capacitive_noise_nm: f64,
    dac_limits_v: (f64, f64),
    /// Mechanics advanced by one sample: `step(drive_k)` returns the stage at k+1.
    mechanics: Sos,
    dac_queue: [[f64; DAC_CHANNELS]; MAX_IO_DELAY_SAMPLES + 1],
    io_delay_samples: usize,
    queue_head: usize,
    pending_v: [f64; DAC_CHANNELS],
    alpha_rad: f64,
    wrapped_rad: f64,
    drive_nominal_nm: f64,
    stage_nm: f64,
    rng: Rng,
    latched_counts: i64,
    latched_capacitive_nm: f64,
    samples: u64,
    fault: Option<ScheduledFault>,
}

impl WalkingPiezoSim {
    pub fn new(p: &WalkingPiezoSimParams, sample_rate_hz: f64) -> Result<Self, DesignError> {
        let check = |name: &'static str, v: f64, ok: bool| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(DesignError::InvalidParameter { name, reason: format!("{v} is out of range") })
            }
        };
        check("sim.encoder_resolution_nm", p.encoder_resolution_nm, p.encoder_resolution_nm > 0.0)?;
        check("sim.capacitive_resolution_nm", p.capacitive_resolution_nm, p.capacitive_resolution_nm > 0.0)?;
        check("sim.encoder_noise_nm", p.encoder_noise_nm, p.encoder_noise_nm >= 0.0)?;
        check("sim.capacitive_noise_nm", p.capacitive_noise_nm, p.capacitive_noise_nm >= 0.0)?;
        check("sim.gain_variation", p.gain_variation, p.gain_variation.abs() < 0.5)?;
        check(
            "sim.gain_variation_wavelength_um",
            p.gain_variation_wavelength_um,
            p.gain_variation_wavelength_um > 0.0,
        )?;
        check("sim.disturbance_amplitude_nm", p.disturbance_amplitude_nm, true)?;
        check("sim.housing_coupling", p.housing_coupling, true)?;
        check("sim.dac_min_v", p.dac_min_v, p.dac_min_v < p.dac_max_v)?;
        check("sim.dac_max_v", p.dac_max_v, true)?;
        if p.io_delay_samples > MAX_IO_DELAY_SAMPLES {
            return Err(DesignError::InvalidParameter {
                name: "sim.io_delay_samples",
                reason: format!("{} exceeds {MAX_IO_DELAY_SAMPLES}", p.io_delay_samples),
            });
        }
        // ZOH of H_m is strictly proper; dropping the leading zero of its
        // numerator advances it by one sample.
        let h = zoh(&p.plant.mechanics_unit_dc()?, 1.0 / sample_rate_hz, 0)?;
        let advanced = DiscreteTf::new(h.num().coeffs()[1..].to_vec(), h.den().coeffs().to_vec(), h.ts_s())?;
        let mut rng = Rng::new(p.seed);
        let harmonics =
            p.disturbance_harmonics.iter().map(|&h| (h as f64, 2.0 * std::f64::consts::PI * rng.uniform())).collect();
        let mut sim = Self {
            k0_nm_per_rad: p.plant.travel_per_rad_nm(),
            gain_variation: p.gain_variation,
            wavenumber_per_nm: 2.0 * std::f64::consts::PI / (p.gain_variation_wavelength_um * 1e3),
            harmonics,
            disturbance_amplitude_nm: p.disturbance_amplitude_nm,
            housing_coupling: p.housing_coupling,
            encoder_resolution_nm: p.encoder_resolution_nm,
            encoder_noise_nm: p.encoder_noise_nm,
            capacitive_resolution_nm: p.capacitive_resolution_nm,
            capacitive_noise_nm: p.capacitive_noise_nm,
            dac_limits_v: (p.dac_min_v, p.dac_max_v),
            mechanics: advanced.to_sos()?,
            dac_queue: [[0.0; DAC_CHANNELS]; MAX_IO_DELAY_SAMPLES + 1],
            io_delay_samples: p.io_delay_samples,
            queue_head: 0,
            pending_v: [0.0; DAC_CHANNELS],
            alpha_rad: 0.0,
            wrapped_rad: 0.0,
            drive_nominal_nm: 0.0,
            stage_nm: 0.0,
            rng,
            latched_counts: 0,
            latched_capacitive_nm: 0.0,
            samples: 0,
            fault: p.fault.map(|f| f.in_samples(sample_rate_hz)),
        };
        // The stage starts at rest where the legs stand: mechanics settled
        // on the drive at α = 0 (d_r(0) is not zero in general).
        let rest = sim.disturbance_nm(0.0);
        sim.mechanics.reset_to(rest);
        sim.stage_nm = rest;
        Ok(sim)
    }

    /// True stage position (not available to a controller; for tests and plots).
    pub fn stage_nm(&self) -> f64 {
        self.stage_nm
    }

    /// The injected fault, once its time has come.
    fn active_fault(&self) -> Option<(SimFaultKind, f64)> {
        self.fault.and_then(|f| f.active(self.samples))
    }

    /// `d_r(α)`.
    fn disturbance_nm(&self, alpha: f64) -> f64 {
        self.disturbance_amplitude_nm * self.harmonics.iter().map(|(h, phi)| (h * alpha + phi).sin()).sum::<f64>()
    }

    fn quantise(x: f64, resolution: f64) -> f64 {
        (x / resolution).round() * resolution
    }

    /// Unwrapped α from the volts of the two differential pairs.
    fn decode_alpha(&mut self, v: &[f64; DAC_CHANNELS]) {
        let wrapped = (v[0] - v[1]).atan2(v[2] - v[3]);
        let mut delta = wrapped - self.wrapped_rad;
        if delta > std::f64::consts::PI {
            delta -= 2.0 * std::f64::consts::PI;
        } else if delta < -std::f64::consts::PI {
            delta += 2.0 * std::f64::consts::PI;
        }
        self.wrapped_rad = wrapped;
        self.alpha_rad += delta;
        let epsilon = self.gain_variation * (self.wavenumber_per_nm * self.drive_nominal_nm).sin();
        self.drive_nominal_nm += self.k0_nm_per_rad * (1.0 + epsilon) * delta;
    }
}

impl ErrorType for WalkingPiezoSim {
    type Error = SimError;
}

impl CycleIo for WalkingPiezoSim {
    fn begin_cycle(&mut self) -> Result<(), SimError> {
        let noisy = self.stage_nm + self.encoder_noise_nm * self.rng.normal();
        let counts = (noisy / self.encoder_resolution_nm).round() as i64;
        let housing =
            self.housing_coupling * self.disturbance_nm(self.alpha_rad) + self.capacitive_noise_nm * self.rng.normal();
        self.latched_capacitive_nm = Self::quantise(housing, self.capacitive_resolution_nm);
        match self.active_fault() {
            Some((SimFaultKind::StuckEncoder, _)) => {}
            Some((SimFaultKind::EncoderJump, jump_nm)) => {
                self.latched_counts = counts + (jump_nm / self.encoder_resolution_nm).round() as i64;
            }
            Some((SimFaultKind::NanReading, _)) => {
                self.latched_counts = counts;
                self.latched_capacitive_nm = f64::NAN;
            }
            _ => self.latched_counts = counts,
        }
        Ok(())
    }

    fn end_cycle(&mut self) -> Result<(), SimError> {
        let len = self.io_delay_samples + 1;
        self.dac_queue[self.queue_head] = self.pending_v;
        self.queue_head = (self.queue_head + 1) % len;
        // The oldest entry of the ring is the one written io_delay cycles ago.
        let applied = self.dac_queue[self.queue_head];
        if self.samples >= self.io_delay_samples as u64 {
            self.decode_alpha(&applied);
        }
        let drive = self.drive_nominal_nm + self.disturbance_nm(self.alpha_rad);
        self.stage_nm = self.mechanics.step(drive);
        self.samples += 1;
        Ok(())
    }
}

impl Encoder for WalkingPiezoSim {
    fn counts(&mut self) -> Result<i64, SimError> {
        match self.active_fault() {
            Some((SimFaultKind::EncoderDisconnect, _)) => {
                Err(SimError { kind: ErrorKind::Disconnected, what: "encoder does not answer" })
            }
            _ => Ok(self.latched_counts),
        }
    }

    fn nm_per_count(&self) -> f64 {
        self.encoder_resolution_nm
    }
}

impl CapacitiveSensor for WalkingPiezoSim {
    fn displacement_nm(&mut self) -> Result<f64, SimError> {
        Ok(self.latched_capacitive_nm)
    }

    fn resolution_nm(&self) -> f64 {
        self.capacitive_resolution_nm
    }
}

impl PiezoDac for WalkingPiezoSim {
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), SimError> {
        if let Some((SimFaultKind::DacError, _)) = self.active_fault() {
            return Err(SimError::DAC_LINK_LOST);
        }
        SimError::check_volts(volts, self.dac_limits_v)?;
        self.pending_v = *volts;
        Ok(())
    }

    fn limits_v(&self) -> (f64, f64) {
        self.dac_limits_v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet() -> WalkingPiezoSimParams {
        WalkingPiezoSimParams {
            encoder_noise_nm: 0.0,
            capacitive_noise_nm: 0.0,
            gain_variation: 0.0,
            disturbance_amplitude_nm: 0.0,
            ..WalkingPiezoSimParams::default()
        }
    }

    fn legs(alpha: f64) -> [f64; 4] {
        let (s, c) = alpha.sin_cos();
        [24.0 + 20.0 * s, 24.0 - 20.0 * s, 24.0 + 20.0 * c, 24.0 - 20.0 * c]
    }

    #[test]
    fn one_leg_cycle_moves_the_stage_k0_times_two_pi() {
        let mut sim = WalkingPiezoSim::new(&quiet(), 4000.0).unwrap();
        // 1 Hz leg frequency for 3 s, then hold for 1 s to settle the mechanics.
        for k in 0..16_000 {
            let alpha = 2.0 * std::f64::consts::PI * (k.min(12_000) as f64 / 4000.0);
            sim.begin_cycle().unwrap();
            sim.write_volts(&legs(alpha)).unwrap();
            sim.end_cycle().unwrap();
        }
        let expected = 3.0 * 2.0 * std::f64::consts::PI * WalkingPiezoPlant::default().travel_per_rad_nm();
        assert!((sim.stage_nm() - expected).abs() < 1e-6 * expected, "{} vs {expected}", sim.stage_nm());
        sim.begin_cycle().unwrap();
        let counts = sim.counts().unwrap();
        assert!(((counts as f64) * 0.64 - expected).abs() <= 0.32 + 1e-9);
    }

    #[test]
    fn volts_act_after_the_io_delay() {
        let mut sim = WalkingPiezoSim::new(&quiet(), 4000.0).unwrap();
        let mut first_motion = None;
        for k in 0..20 {
            sim.begin_cycle().unwrap();
            if sim.stage_nm().abs() > 0.0 && first_motion.is_none() {
                first_motion = Some(k);
            }
            sim.write_volts(&legs(if k >= 5 { 0.5 } else { 0.0 })).unwrap();
            sim.end_cycle().unwrap();
        }
        // Written at cycle 5, applied 3 cycles later, seen by the sensor one sample after (ZOH).
        assert_eq!(first_motion, Some(9));
    }

    #[test]
    fn same_seed_same_run() {
        let run = |seed| {
            let p = WalkingPiezoSimParams { seed, ..WalkingPiezoSimParams::default() };
            let mut sim = WalkingPiezoSim::new(&p, 4000.0).unwrap();
            (0..2000)
                .map(|k| {
                    sim.begin_cycle().unwrap();
                    sim.write_volts(&legs(k as f64 * 0.003)).unwrap();
                    sim.end_cycle().unwrap();
                    sim.counts().unwrap()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn dac_rejects_out_of_range_and_nan() {
        let mut sim = WalkingPiezoSim::new(&quiet(), 4000.0).unwrap();
        let e = sim.write_volts(&[0.0, 0.0, 0.0, 49.0]).unwrap_err();
        assert_eq!(hal::Error::kind(&e), ErrorKind::OutOfRange);
        assert!(sim.write_volts(&[f64::NAN, 0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn injected_faults_appear_at_their_time() {
        let fault = |kind, duration_s| SimFault { kind, at_s: 0.01, jump_nm: 1000.0, duration_s };
        let at = |kind| WalkingPiezoSimParams { fault: Some(fault(kind, None)), ..quiet() };
        let erring = |p: &WalkingPiezoSimParams| {
            let mut sim = WalkingPiezoSim::new(p, 4000.0).unwrap();
            (0..100)
                .filter(|_| {
                    sim.begin_cycle().unwrap();
                    let failed = sim.counts().is_err();
                    sim.end_cycle().unwrap();
                    failed
                })
                .count()
        };
        assert_eq!(erring(&at(SimFaultKind::EncoderDisconnect)), 60, "from sample 40 on, for good");
        let brief =
            WalkingPiezoSimParams { fault: Some(fault(SimFaultKind::EncoderDisconnect, Some(0.0025))), ..quiet() };
        assert_eq!(erring(&brief), 10, "samples 40 to 49 only");
        let mut sim = WalkingPiezoSim::new(&at(SimFaultKind::NanReading), 4000.0).unwrap();
        for _ in 0..41 {
            sim.end_cycle().unwrap();
        }
        sim.begin_cycle().unwrap();
        assert!(sim.displacement_nm().unwrap().is_nan());
        let mut sim = WalkingPiezoSim::new(&at(SimFaultKind::EncoderJump), 4000.0).unwrap();
        sim.begin_cycle().unwrap();
        let before = sim.counts().unwrap();
        for _ in 0..41 {
            sim.end_cycle().unwrap();
        }
        sim.begin_cycle().unwrap();
        assert_eq!(sim.counts().unwrap() - before, (1000.0_f64 / 0.64).round() as i64);
        let mut sim = WalkingPiezoSim::new(&at(SimFaultKind::DacError), 4000.0).unwrap();
        for _ in 0..41 {
            sim.end_cycle().unwrap();
        }
        assert!(sim.write_volts(&[24.0; 4]).is_err());
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let p = WalkingPiezoSimParams { encoder_resolution_nm: 0.0, ..WalkingPiezoSimParams::default() };
        assert!(WalkingPiezoSim::new(&p, 4000.0).is_err());
        let p = WalkingPiezoSimParams { io_delay_samples: 1000, ..WalkingPiezoSimParams::default() };
        assert!(WalkingPiezoSim::new(&p, 4000.0).is_err());
    }
}
