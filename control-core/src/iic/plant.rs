//! The nanopositioner of the robust-IIC paper: the simulator's plant H
//! (sim-hal/MODELLING.md, since the paper shows only a measured FRF) and the feedback
//! controller C_fb of eq. (25).

use serde::{Deserialize, Serialize};

use profile_bounds::{Bound, Bounded};

use crate::C64;
use crate::design::{ContinuousTf, DesignError, DiscreteTf, Poly, Zpk, zoh};

/// x-axis plant H from amplifier input (V) to position (nm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NanopositionerPlant {
    pub dc_gain_nm_per_v: f64,
    pub mode1_hz: f64,
    pub mode1_zeta: f64,
    pub zero_hz: f64,
    pub zero_zeta: f64,
    pub pole_hz: f64,
    pub pole_zeta: f64,
    /// The paper's "third resonance".
    pub mode3_hz: f64,
    pub mode3_zeta: f64,
    /// Delay beyond the ZOH's, samples.
    pub extra_delay_samples: usize,
}

/// The range of each of its numbers.
impl Bounded for NanopositionerPlant {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("dc_gain_nm_per_v", -1e6, 1e6),
        Bound::new("mode1_hz", 1.0, 1e5),
        Bound::new("mode1_zeta", 1e-4, 10.0),
        Bound::new("zero_hz", 1.0, 1e5),
        Bound::new("zero_zeta", 1e-4, 10.0),
        Bound::new("pole_hz", 1.0, 1e5),
        Bound::new("pole_zeta", 1e-4, 10.0),
        Bound::new("mode3_hz", 1.0, 1e5),
        Bound::new("mode3_zeta", 1e-4, 10.0),
        Bound::new("extra_delay_samples", 0.0, 64.0),
    ];
}

impl Default for NanopositionerPlant {
    fn default() -> Self {
        Self {
            dc_gain_nm_per_v: 1000.0,
            mode1_hz: 850.0,
            mode1_zeta: 0.012,
            zero_hz: 1900.0,
            zero_zeta: 0.03,
            pole_hz: 2100.0,
            pole_zeta: 0.03,
            mode3_hz: 3050.0,
            mode3_zeta: 0.008,
            extra_delay_samples: 1,
        }
    }
}

impl NanopositionerPlant {
    pub fn continuous(&self) -> Result<ContinuousTf, DesignError> {
        for (name, v) in [
            ("plant.mode1_hz", self.mode1_hz),
            ("plant.zero_hz", self.zero_hz),
            ("plant.pole_hz", self.pole_hz),
            ("plant.mode3_hz", self.mode3_hz),
            ("plant.mode1_zeta", self.mode1_zeta),
            ("plant.zero_zeta", self.zero_zeta),
            ("plant.pole_zeta", self.pole_zeta),
            ("plant.mode3_zeta", self.mode3_zeta),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(DesignError::param(name, format!("{v} must be finite and > 0")));
            }
        }
        if !(self.dc_gain_nm_per_v.is_finite() && self.dc_gain_nm_per_v != 0.0) {
            return Err(DesignError::param("plant.dc_gain_nm_per_v", "must be finite and non-zero"));
        }
        let w2 = |f: f64| (2.0 * std::f64::consts::PI * f).powi(2);
        let mut poles = Zpk::quadratic_roots(self.mode1_hz, self.mode1_zeta).to_vec();
        poles.extend(Zpk::quadratic_roots(self.pole_hz, self.pole_zeta));
        poles.extend(Zpk::quadratic_roots(self.mode3_hz, self.mode3_zeta));
        let gain = self.dc_gain_nm_per_v * w2(self.mode1_hz) * w2(self.pole_hz) * w2(self.mode3_hz) / w2(self.zero_hz);
        Zpk { zeros: Zpk::quadratic_roots(self.zero_hz, self.zero_zeta).to_vec(), poles, gain }.to_tf()
    }

    pub fn discrete(&self, sample_rate_hz: f64) -> Result<DiscreteTf, DesignError> {
        zoh(&self.continuous()?, 1.0 / sample_rate_hz, self.extra_delay_samples)
    }
}

/// C_fb of eq. (25) in zero/pole/gain form in z; the paper's error is in µm,
/// ours in nm, hence `error_unit_nm` (1000: C_fb sees the error in µm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeedbackControllerParams {
    pub gain: f64,
    pub zeros: Vec<f64>,
    pub poles: Vec<f64>,
    pub error_unit_nm: f64,
}

/// The range of each of its numbers.
impl Bounded for FeedbackControllerParams {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("gain", 1e-12, 1e3),
        Bound::new("zeros", -10.0, 10.0),
        Bound::new("poles", -10.0, 10.0),
        Bound::new("error_unit_nm", 1e-3, 1e9),
    ];
    const LENGTHS: &'static [(&'static str, usize)] = &[("zeros", 32), ("poles", 32)];
}

impl Default for FeedbackControllerParams {
    fn default() -> Self {
        Self {
            gain: 6.1078e-6,
            zeros: vec![-1.0, -1.0, -1.0, -1.0, 0.9844],
            poles: vec![0.9099, 0.9099, 0.975, 1.0, 0.7007],
            error_unit_nm: 1000.0,
        }
    }
}

impl FeedbackControllerParams {
    /// `C(z) = g Π(z − zᵢ)/Π(z − pᵢ)`, as volts per nm of error.
    pub fn discrete(&self, sample_rate_hz: f64) -> Result<DiscreteTf, DesignError> {
        if self.zeros.len() > self.poles.len() {
            return Err(DesignError::Improper { num_degree: self.zeros.len(), den_degree: self.poles.len() });
        }
        if !(self.error_unit_nm.is_finite() && self.error_unit_nm > 0.0 && self.gain.is_finite()) {
            return Err(DesignError::param("feedback", "gain and error_unit_nm must be finite (unit > 0)"));
        }
        let roots = |r: &[f64]| r.iter().map(|&x| C64::new(x, 0.0)).collect::<Vec<_>>();
        // Π(z − r) over n poles is z^n Π(1 − r z⁻¹): the relative degree is a delay.
        let delay = self.poles.len() - self.zeros.len();
        let num = Poly::from_reciprocal_roots(&roots(&self.zeros))?.scale(self.gain / self.error_unit_nm).shift(delay);
        let den = Poly::from_reciprocal_roots(&roots(&self.poles))?;
        DiscreteTf::from_polys(&num, &den, 1.0 / sample_rate_hz)
    }
}
