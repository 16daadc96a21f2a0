//! The DVRC design of the walking-piezo paper (Sect. 5): plant Ĝ, PI
//! feedback K, closed loop T, ZPETC learning filter L, Q filter and
//! criterion (8). Parameter defaults are the paper's values.

use serde::{Deserialize, Serialize};

use profile_bounds::{Bound, Bounded};

use super::error::positive;
use super::{
    ClosedLoop, ContinuousTf, CriterionGrid, CriterionReport, DelayRange, DesignError, DiscreteTf, Peak,
    RepetitiveParams, Window, Zpetc, ZpetcOptions, Zpk, bandwidth_hz, feedback, log_grid, lowpass_fir, peak, tustin,
    zoh, zpetc,
};
use crate::C64;
use crate::rt::{FilterError, Pi};

/// Ĝ(s) from leg frequency f_α (Hz) to stage position (nm), Sect. 5.2:
/// `(2π/s) · c/(s² + 2πf_p1 b_p1 s + (2πf_p1)²) · (s² + 2πf_z1 b_z1 s + (2πf_z1)²)/(s² + 2πf_p2 b_p2 s + (2πf_p2)²)`,
/// damping read literally (ζ = b/2), then ZOH and `io_delay_samples` of delay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkingPiezoPlant {
    pub c: f64,
    pub f_p1_hz: f64,
    pub b_p1: f64,
    pub f_z1_hz: f64,
    pub b_z1: f64,
    pub f_p2_hz: f64,
    pub b_p2: f64,
    /// Measured 0.75 ms of calculation, sampling and quantisation delay: 3 samples at 4 kHz.
    pub io_delay_samples: usize,
}

/// The range of each of its numbers.
impl Bounded for WalkingPiezoPlant {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("c", -1e13, 1e13),
        Bound::new("f_p1_hz", 1.0, 1e5),
        Bound::new("b_p1", 1e-4, 10.0),
        Bound::new("f_z1_hz", 1.0, 1e5),
        Bound::new("b_z1", 1e-4, 10.0),
        Bound::new("f_p2_hz", 1.0, 1e5),
        Bound::new("b_p2", 1e-4, 10.0),
        Bound::new("io_delay_samples", 0.0, 64.0),
    ];
}

impl Default for WalkingPiezoPlant {
    fn default() -> Self {
        Self {
            c: 14.9e9,
            f_p1_hz: 527.0,
            b_p1: 0.033,
            f_z1_hz: 624.0,
            b_z1: 0.02,
            f_p2_hz: 650.0,
            b_p2: 0.175,
            io_delay_samples: 3,
        }
    }
}

impl WalkingPiezoPlant {
    fn validate(&self) -> Result<(), DesignError> {
        if !(self.c.is_finite() && self.c != 0.0) {
            return Err(DesignError::param("plant.c", format!("{} must be finite and non-zero", self.c)));
        }
        positive("plant.f_p1_hz", self.f_p1_hz)?;
        positive("plant.f_z1_hz", self.f_z1_hz)?;
        positive("plant.f_p2_hz", self.f_p2_hz)?;
        positive("plant.b_p1", self.b_p1)?;
        positive("plant.b_z1", self.b_z1)?;
        positive("plant.b_p2", self.b_p2)?;
        Ok(())
    }

    pub fn continuous(&self) -> Result<ContinuousTf, DesignError> {
        let mut zpk = self.mechanics_zpk()?;
        zpk.poles.push(C64::new(0.0, 0.0));
        zpk.gain = 2.0 * std::f64::consts::PI * self.c;
        zpk.to_tf()
    }

    /// The mechanics alone, from drive displacement to stage position,
    /// normalised to unit DC gain: `Ĝ(s) = (2π/s) · K0 · H_m(s)` with
    /// `K0 = travel_per_rad_nm()`. The simulator drives it.
    pub fn mechanics_unit_dc(&self) -> Result<ContinuousTf, DesignError> {
        let mut zpk = self.mechanics_zpk()?;
        zpk.gain = self.c / self.travel_per_rad_nm();
        zpk.to_tf()
    }

    /// Zeros and poles of the mechanics; the gain is set by the callers.
    fn mechanics_zpk(&self) -> Result<Zpk, DesignError> {
        self.validate()?;
        let [p1a, p1b] = Zpk::paper_quadratic_roots(self.f_p1_hz, self.b_p1);
        let [p2a, p2b] = Zpk::paper_quadratic_roots(self.f_p2_hz, self.b_p2);
        Ok(Zpk {
            zeros: Zpk::paper_quadratic_roots(self.f_z1_hz, self.b_z1).to_vec(),
            poles: vec![p1a, p1b, p2a, p2b],
            gain: 1.0,
        })
    }

    pub fn discrete(&self, sample_rate_hz: f64) -> Result<DiscreteTf, DesignError> {
        zoh(&self.continuous()?, 1.0 / positive("sample_rate_hz", sample_rate_hz)?, self.io_delay_samples)
    }

    /// Static stage travel per radian of leg angle α: the mechanics' DC gain.
    pub fn travel_per_rad_nm(&self) -> f64 {
        let w = |f: f64| (2.0 * std::f64::consts::PI * f).powi(2);
        self.c * w(self.f_z1_hz) / (w(self.f_p1_hz) * w(self.f_p2_hz))
    }
}

/// PI feedback `K(s) = k (s + 2π f_zc)/s`, Tustin-discretised (Sect. 5.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PiParams {
    /// Gain in Hz of leg frequency per nm of error.
    pub k: f64,
    pub f_zc_hz: f64,
}

/// The range of each of its numbers.
impl Bounded for PiParams {
    const BOUNDS: &'static [Bound] = &[Bound::new("k", 1e-9, 1.0), Bound::new("f_zc_hz", 0.0, 1000.0)];
}

impl Default for PiParams {
    fn default() -> Self {
        Self { k: 2.8e-3, f_zc_hz: 5.0 }
    }
}

impl PiParams {
    pub fn discrete(&self, sample_rate_hz: f64) -> Result<DiscreteTf, DesignError> {
        self.runtime(sample_rate_hz)?;
        let w = 2.0 * std::f64::consts::PI * self.f_zc_hz;
        let k = ContinuousTf::new(vec![self.k * w, self.k], vec![0.0, 1.0])?;
        tustin(&k, 1.0 / sample_rate_hz, None)
    }

    pub fn runtime(&self, sample_rate_hz: f64) -> Result<Pi, FilterError> {
        Pi::new(self.k, self.f_zc_hz, 1.0 / sample_rate_hz)
    }
}

/// Linear-phase low-pass Q filter (Sect. 5.3: 220 Hz; 101 taps instead of the
/// paper's 100 so that q_d is a whole 50 samples, see sim-hal/MODELLING.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QFilterParams {
    pub taps: usize,
    pub cutoff_hz: f64,
    pub window: Window,
}

/// The range of each of its numbers.
impl Bounded for QFilterParams {
    const BOUNDS: &'static [Bound] = &[Bound::new("taps", 1.0, 4001.0), Bound::new("cutoff_hz", 0.01, 50_000.0)];
}

impl Default for QFilterParams {
    fn default() -> Self {
        Self { taps: 101, cutoff_hz: 220.0, window: Window::Hamming }
    }
}

impl QFilterParams {
    pub fn design(&self, sample_rate_hz: f64) -> Result<Vec<f64>, DesignError> {
        lowpass_fir(self.taps, self.cutoff_hz, sample_rate_hz, self.window)
    }

    /// `q_d = (taps − 1)/2`.
    pub fn delay_samples(&self) -> usize {
        self.taps.saturating_sub(1) / 2
    }
}

/// Everything the DVRC design needs.
#[derive(Debug, Clone, PartialEq)]
pub struct DvrcDesignParams {
    pub sample_rate_hz: f64,
    pub plant: WalkingPiezoPlant,
    pub feedback: PiParams,
    pub learning: ZpetcOptions,
    pub q_filter: QFilterParams,
    /// The memory loop: delay range, supervisor (`delay_variation_samples`
    /// is the worst-case `M − m` the design is checked for).
    pub repetitive: RepetitiveParams,
    /// Points of the linear DC-to-Nyquist grid for criterion (8).
    pub criterion_grid_points: usize,
}

impl DvrcDesignParams {
    /// Stage travel in one period of the repetitive variable: `period · K0`.
    pub fn travel_per_period_nm(&self) -> f64 {
        self.repetitive.period_rad * self.plant.travel_per_rad_nm()
    }

    /// Samples per period at a constant speed, unrounded: a crawl gives a
    /// figure no integer holds, which callers must be able to refuse.
    pub fn nominal_delay(&self, velocity_nm_s: f64) -> f64 {
        self.travel_per_period_nm() * self.sample_rate_hz / velocity_nm_s.abs()
    }

    /// The memory-loop delay N at a constant speed: samples per period.
    pub fn nominal_delay_samples(&self, velocity_nm_s: f64) -> usize {
        self.nominal_delay(velocity_nm_s).round() as usize
    }
}

impl Default for DvrcDesignParams {
    /// The paper's design: 4 kHz, its plant and K, ZPETC, 101-tap 220 Hz Q, M − m = 180.
    fn default() -> Self {
        Self {
            sample_rate_hz: 4000.0,
            plant: WalkingPiezoPlant::default(),
            feedback: PiParams::default(),
            learning: ZpetcOptions::default(),
            q_filter: QFilterParams::default(),
            repetitive: RepetitiveParams::default(),
            criterion_grid_points: 20_001,
        }
    }
}

/// The designed filters and the figures a user checks before running.
#[derive(Debug, Clone)]
pub struct DvrcDesign {
    pub plant: DiscreteTf,
    pub controller: DiscreteTf,
    pub closed_loop: ClosedLoop,
    pub learning: Zpetc,
    pub q_taps: Vec<f64>,
    pub q_delay_samples: usize,
    pub criterion: CriterionGrid,
    pub with_q: CriterionReport,
    pub without_q: CriterionReport,
    pub t_bandwidth_hz: Option<f64>,
    pub t_peak: Peak,
}

impl DvrcDesign {
    pub fn new(p: &DvrcDesignParams) -> Result<Self, DesignError> {
        let fs = positive("sample_rate_hz", p.sample_rate_hz)?;
        let plant = p.plant.discrete(fs)?;
        let controller = p.feedback.discrete(fs)?;
        let closed_loop = feedback(&plant, &controller)?;
        let learning = zpetc(&closed_loop.t, p.learning)?;
        let q_taps = p.q_filter.design(fs)?;
        let criterion = CriterionGrid::new(
            &closed_loop.t,
            &learning.filter,
            learning.preview_samples,
            p.criterion_grid_points,
            q_taps.len(),
        )?;
        let range = DelayRange::new(0, p.repetitive.delay_variation_samples)?;
        let with_q = criterion.evaluate(Some(&q_taps), range)?;
        let without_q = criterion.evaluate(None, range)?;
        let t_grid = log_grid(0.1, fs / 2.0, 4000)?;
        Ok(Self {
            t_bandwidth_hz: bandwidth_hz(&closed_loop.t, &t_grid),
            t_peak: peak(&closed_loop.t, &t_grid),
            plant,
            controller,
            closed_loop,
            learning,
            q_delay_samples: p.q_filter.delay_samples(),
            q_taps,
            criterion,
            with_q,
            without_q,
        })
    }
}
