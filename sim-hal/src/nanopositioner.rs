//! The robust-IIC paper's nanopositioner at 20 kHz, with the plant
//! sim-hal/MODELLING.md specifies: DAC channel 1 (index 0) drives x's
//! amplifier, capacitive sensor channel 0 reads x. Optional piezo
//! hysteresis ([`crate::hysteresis`]) sits between x's amplifier and its
//! dynamics. A three-axis stage adds y and z ([`CrossAxisParams`]: DAC
//! channels 2 and 3, sensor channels 1 and 2), each with its own plant and
//! a fraction of x's motion on its sensor.

use control_core::design::{DesignError, DiscreteTf};
use control_core::iic::NanopositionerPlant;
use control_core::rt::Sos;
use hal::{
    CapacitiveSensors, CycleIo, DAC_CHANNELS, DigitalOutputs, ErrorKind, ErrorType, MAX_SENSOR_CHANNELS, PiezoDac,
};
use serde::{Deserialize, Serialize};

use profile_bounds::{Bound, Bounded};

use crate::fault::ScheduledFault;
use crate::hysteresis::{Hysteresis, HysteresisParams};
use crate::{Rng, SimError, SimFault, SimFaultKind};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NanopositionerSimParams {
    pub seed: u64,
    /// x's true plant (the controller identifies it; it is never told).
    pub plant: NanopositionerPlant,
    /// Every axis's sensor: resolution and noise.
    pub capacitive_resolution_nm: f64,
    pub capacitive_noise_nm: f64,
    /// Every DAC channel's range.
    pub dac_min_v: f64,
    pub dac_max_v: f64,
    /// Piezo hysteresis between x's amplifier and its dynamics (off by default).
    pub hysteresis: HysteresisParams,
    /// A device fault to inject (`nan-reading` on x's sensor, or
    /// `dac-error`), for testing the daemon's fault handling.
    pub fault: Option<SimFault>,
    /// y of a three-axis stage (absent: x alone, the paper's stage).
    pub y: Option<CrossAxisParams>,
    /// z of a three-axis stage (needs y).
    pub z: Option<CrossAxisParams>,
}

/// The range of each of its numbers.
impl Bounded for NanopositionerSimParams {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("seed", 0.0, i64::MAX as f64),
        Bound::new("capacitive_resolution_nm", 1e-3, 1e4),
        Bound::new("capacitive_noise_nm", 0.0, 1e4),
        Bound::new("dac_min_v", -1000.0, 1000.0),
        Bound::new("dac_max_v", -1000.0, 1000.0),
    ];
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
            y: None,
            z: None,
        }
    }
}

/// y or z of a three-axis stage: its own plant, and the cross-coupling
/// from x. The model: the axis's sensor reads `H_axis u_axis + c · x`, with
/// x the true x position, so x's motion reaches the axis statically and
/// through x's resonances (its 850 Hz mode) alike. y and z have no
/// hysteresis, and nothing of y or z reaches x (the fast axis dominates).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossAxisParams {
    /// Amplifier input (V) to position (nm), in the form of x's.
    pub plant: NanopositionerPlant,
    /// `c`: nm on this axis per nm of x (−30 dB: 0.0316).
    pub coupling_from_x: f64,
}

/// The range of each of its numbers.
impl Bounded for CrossAxisParams {
    const BOUNDS: &'static [Bound] = &[Bound::new("coupling_from_x", -1.0, 1.0)];
}

/// One simulated axis: its plant advanced by one sample (`step(u_k)`
/// returns the position at k+1), what was written, and its sensor.
#[derive(Debug, Clone)]
struct SimAxis {
    plant: Sos,
    position_nm: f64,
    pending_v: f64,
    latched_nm: f64,
    rng: Rng,
    coupling_from_x: f64,
}

impl SimAxis {
    fn new(plant: &NanopositionerPlant, coupling: f64, seed: u64, fs: f64) -> Result<Self, DesignError> {
        let h = plant.discrete(fs)?;
        let advanced = DiscreteTf::new(h.num().coeffs()[1..].to_vec(), h.den().coeffs().to_vec(), h.ts_s())?;
        Ok(Self {
            plant: advanced.to_sos()?,
            position_nm: 0.0,
            pending_v: 0.0,
            latched_nm: 0.0,
            rng: Rng::new(seed),
            coupling_from_x: coupling,
        })
    }
}

/// The simulated stage. Implements [`CycleIo`], [`CapacitiveSensors`], [`PiezoDac`].
#[derive(Debug, Clone)]
pub struct NanopositionerSim {
    /// x, then y and z when the stage has them.
    axes: heapless::Vec<SimAxis, MAX_SENSOR_CHANNELS>,
    hysteresis: Option<Hysteresis>,
    resolution_nm: f64,
    noise_nm: f64,
    limits_v: (f64, f64),
    fault: Option<ScheduledFault>,
    samples: u64,
    /// The digital outputs: written this cycle, committed at its end, and
    /// each line's rising edges so far (what a counter on the line would count).
    pending_lines: u32,
    lines: u32,
    rising_edges: [u64; SIM_OUTPUT_LINES as usize],
}

/// Digital output lines the simulated stage has (a controller's trigger connector).
pub const SIM_OUTPUT_LINES: u32 = 8;

/// Seeds y's and z's sensor noise apart from x's, so that x's noise (and
/// every single-axis figure) stays what it was.
const AXIS_SEED_STEP: u64 = 0x5851_F42D_4C95_7F2D;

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
        if p.z.is_some() && p.y.is_none() {
            return Err(bad("nanopositioner.z (needs nanopositioner.y)"));
        }
        let hysteresis = Hysteresis::new(&p.hysteresis, (p.dac_min_v + p.dac_max_v) / 2.0).map_err(bad)?;
        let mut axes = heapless::Vec::new();
        let x = SimAxis::new(&p.plant, 0.0, p.seed, sample_rate_hz)?;
        let _ = axes.push(x);
        for (i, a) in [&p.y, &p.z].into_iter().flatten().enumerate() {
            if !a.coupling_from_x.is_finite() {
                return Err(bad("nanopositioner.y/z.coupling_from_x"));
            }
            let seed = p.seed.wrapping_add((i as u64 + 1).wrapping_mul(AXIS_SEED_STEP));
            let _ = axes.push(SimAxis::new(&a.plant, a.coupling_from_x, seed, sample_rate_hz)?);
        }
        Ok(Self {
            axes,
            hysteresis,
            resolution_nm: p.capacitive_resolution_nm,
            noise_nm: p.capacitive_noise_nm,
            limits_v: (p.dac_min_v, p.dac_max_v),
            fault: p.fault.map(|f| f.in_samples(sample_rate_hz)),
            samples: 0,
            pending_lines: 0,
            lines: 0,
            rising_edges: [0; SIM_OUTPUT_LINES as usize],
        })
    }

    /// The digital outputs as committed at the last cycle's end.
    pub fn lines(&self) -> u32 {
        self.lines
    }

    /// Rising edges line `line` made so far (0 for a line it lacks).
    pub fn rising_edges(&self, line: u32) -> u64 {
        self.rising_edges.get(line as usize).copied().unwrap_or(0)
    }

    fn fault_now(&self, kind: SimFaultKind) -> bool {
        self.fault.and_then(|f| f.active(self.samples)).is_some_and(|(k, _)| k == kind)
    }

    /// True position of x (for tests and plots).
    pub fn position_nm(&self) -> f64 {
        self.axes[0].position_nm
    }

    /// True position of axis `i` (0 x, 1 y, 2 z), coupling included.
    pub fn axis_position_nm(&self, i: usize) -> Option<f64> {
        self.axes.get(i).map(|a| a.position_nm)
    }
}

impl ErrorType for NanopositionerSim {
    type Error = SimError;
}

impl CycleIo for NanopositionerSim {
    fn begin_cycle(&mut self) -> Result<(), SimError> {
        let nan = self.fault_now(SimFaultKind::NanReading);
        let (noise, resolution) = (self.noise_nm, self.resolution_nm);
        for (i, a) in self.axes.iter_mut().enumerate() {
            let noisy = a.position_nm + noise * a.rng.normal();
            a.latched_nm = if nan && i == 0 { f64::NAN } else { (noisy / resolution).round() * resolution };
        }
        Ok(())
    }

    fn end_cycle(&mut self) -> Result<(), SimError> {
        // x is always there (`new`); the `else` only keeps this panic-free.
        let Some((x, others)) = self.axes.split_first_mut() else { return Ok(()) };
        let v = match self.hysteresis.as_mut() {
            Some(h) => h.step(x.pending_v),
            None => x.pending_v,
        };
        x.position_nm = x.plant.step(v);
        for a in others {
            a.position_nm = a.plant.step(a.pending_v) + a.coupling_from_x * x.position_nm;
        }
        self.samples += 1;
        let rising = self.pending_lines & !self.lines;
        for (line, count) in self.rising_edges.iter_mut().enumerate() {
            *count += u64::from(rising >> line & 1);
        }
        self.lines = self.pending_lines;
        Ok(())
    }
}

impl CapacitiveSensors for NanopositionerSim {
    fn channels(&self) -> usize {
        self.axes.len()
    }

    fn displacement_nm_at(&mut self, channel: usize) -> Result<f64, SimError> {
        self.axes
            .get(channel)
            .map(|a| a.latched_nm)
            .ok_or(SimError { kind: ErrorKind::OutOfRange, what: "no such capacitive sensor channel" })
    }

    fn resolution_nm_at(&self, _channel: usize) -> f64 {
        self.resolution_nm
    }
}

impl PiezoDac for NanopositionerSim {
    /// Channel i (index i − 1) is axis i's amplifier input (x, y, z); the
    /// others are unused.
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), SimError> {
        if self.fault_now(SimFaultKind::DacError) {
            return Err(SimError::DAC_LINK_LOST);
        }
        SimError::check_volts(volts, self.limits_v)?;
        for (a, v) in self.axes.iter_mut().zip(volts) {
            a.pending_v = *v;
        }
        Ok(())
    }

    fn limits_v(&self) -> (f64, f64) {
        self.limits_v
    }
}

impl DigitalOutputs for NanopositionerSim {
    fn output_lines(&self) -> u32 {
        SIM_OUTPUT_LINES
    }

    /// Lines it lacks are ignored, as a connector without those pins would.
    fn write_lines(&mut self, bits: u32) -> Result<(), SimError> {
        self.pending_lines = bits & ((1 << SIM_OUTPUT_LINES) - 1);
        Ok(())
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
            if first_motion.is_none() && sim.displacement_nm_at(0).unwrap() != 0.0 {
                first_motion = Some(k);
            }
            sim.write_volts(&[1.0, 0.0, 0.0, 0.0]).unwrap();
            sim.end_cycle().unwrap();
        }
        assert!((sim.position_nm() - 1000.0).abs() < 1e-6, "{}", sim.position_nm());
        // Written in cycle 0: ZOH (1) + extra delay (1) → seen in cycle 2.
        assert_eq!(first_motion, Some(2));
        assert!(sim.write_volts(&[11.0, 0.0, 0.0, 0.0]).is_err());
        assert!(sim.displacement_nm_at(1).is_err(), "one axis: no y sensor");
    }

    fn three_axes() -> NanopositionerSimParams {
        let y = NanopositionerPlant { mode1_hz: 700.0, ..NanopositionerPlant::default() };
        let z = NanopositionerPlant { dc_gain_nm_per_v: 200.0, ..NanopositionerPlant::default() };
        NanopositionerSimParams {
            capacitive_noise_nm: 0.0,
            y: Some(CrossAxisParams { plant: y, coupling_from_x: 0.0316 }),
            z: Some(CrossAxisParams { plant: z, coupling_from_x: -0.01 }),
            ..NanopositionerSimParams::default()
        }
    }

    #[test]
    fn y_and_z_follow_their_own_channels_plus_a_fraction_of_x() {
        let mut sim = NanopositionerSim::new(&three_axes(), 20_000.0).unwrap();
        assert_eq!(sim.channels(), 3);
        for _ in 0..40_000 {
            sim.begin_cycle().unwrap();
            sim.write_volts(&[1.0, 0.5, 2.0, 0.0]).unwrap();
            sim.end_cycle().unwrap();
        }
        let at: Vec<f64> = (0..3).map(|i| sim.axis_position_nm(i).unwrap()).collect();
        assert!((at[0] - 1000.0).abs() < 1e-6);
        assert!((at[1] - (500.0 + 31.6)).abs() < 1e-6, "{}", at[1]);
        assert!((at[2] - (400.0 - 10.0)).abs() < 1e-6, "{}", at[2]);
        sim.begin_cycle().unwrap();
        assert!((sim.displacement_nm_at(1).unwrap() - at[1]).abs() <= 0.22, "quantised to 0.44 nm");
    }

    #[test]
    fn a_third_axis_leaves_x_exactly_as_it_was() {
        let one = NanopositionerSimParams::default();
        let three = NanopositionerSimParams { capacitive_noise_nm: 0.3, ..three_axes() };
        let (mut a, mut b) =
            (NanopositionerSim::new(&one, 20e3).unwrap(), NanopositionerSim::new(&three, 20e3).unwrap());
        for k in 0..2000 {
            let v = (k as f64 * 0.01).sin();
            for s in [&mut a, &mut b] {
                s.begin_cycle().unwrap();
                s.write_volts(&[v, -v, v, 0.0]).unwrap();
                s.end_cycle().unwrap();
            }
            assert_eq!(a.displacement_nm_at(0).unwrap().to_bits(), b.displacement_nm_at(0).unwrap().to_bits());
        }
        let z_alone = NanopositionerSimParams { y: None, ..three_axes() };
        assert!(NanopositionerSim::new(&z_alone, 20e3).is_err(), "z needs y");
    }

    #[test]
    fn an_injected_fault_lasts_its_duration() {
        let fault = SimFault { kind: SimFaultKind::NanReading, at_s: 0.001, jump_nm: 0.0, duration_s: Some(0.0005) };
        let p = NanopositionerSimParams { fault: Some(fault), ..NanopositionerSimParams::default() };
        let mut sim = NanopositionerSim::new(&p, 20_000.0).unwrap();
        let nan: Vec<bool> = (0..40)
            .map(|_| {
                sim.begin_cycle().unwrap();
                let v = sim.displacement_nm_at(0).unwrap();
                sim.end_cycle().unwrap();
                v.is_nan()
            })
            .collect();
        assert_eq!(nan.iter().position(|&b| b), Some(20));
        assert_eq!(nan.iter().filter(|&&b| b).count(), 10);
    }

    #[test]
    fn digital_lines_change_at_the_cycles_end_and_count_their_rising_edges() {
        let mut sim = NanopositionerSim::new(&NanopositionerSimParams::default(), 20_000.0).unwrap();
        sim.write_lines(0b101).unwrap();
        assert_eq!(sim.lines(), 0, "not before the commit");
        for bits in [0b101, 0b101, 0b000, 0b111, 0x0100_0001] {
            sim.write_lines(bits).unwrap();
            sim.end_cycle().unwrap();
            assert_eq!(sim.lines(), bits & 0xff, "a line it lacks is ignored");
        }
        assert_eq!((0..4).map(|l| sim.rising_edges(l)).collect::<Vec<_>>(), [2, 1, 2, 0]);
    }
}
