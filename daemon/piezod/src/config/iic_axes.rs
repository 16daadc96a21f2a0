//! What each IIC axis has of its own: `[iic.y]` and `[iic.z]`, the further
//! axes of a three-axis nanopositioner
//! scanning a raster. The trial is the station's (x's reference frequency
//! and periods per trial: one line per x period), and so are the
//! identification's MLS and trial count, the roll-back and stall rules and
//! the tuner switch, all in `[iic]`; each axis has its own loop and
//! learning gains here, and its own reference: y the raster's slow axis,
//! z a held height.

use control_core::iic::FeedbackControllerParams;
use profile_bounds::{Bound, Bounded};
use serde::{Deserialize, Serialize};

/// One further axis: its C_fb (eq. (25)'s form, its own numbers), its
/// learning gains and band, its identification amplitude and travel, and
/// its reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IicAxisConfig {
    pub feedback: FeedbackControllerParams,
    pub rho: f64,
    pub phi: f64,
    pub learning_cutoff_hz: f64,
    pub learning_bins: LearningBins,
    pub prbs_amplitude_v: f64,
    pub travel_nm: f64,
    /// The centre of the image (y) or the height held (z).
    pub offset_nm: f64,
    /// y: the raster's slow axis. Absent: the axis holds `offset_nm`.
    pub raster: Option<Raster>,
}

/// The range of each of its numbers.
impl Bounded for IicAxisConfig {
    const BOUNDS: &'static [Bound] = &[
        Bound::new("rho", -2.0, 2.0),
        Bound::new("phi", 0.0, 1.0),
        Bound::new("learning_cutoff_hz", 1e-3, 50_000.0),
        Bound::new("prbs_amplitude_v", 1e-6, 1000.0),
        Bound::new("travel_nm", 1.0, 1e7),
        Bound::new("offset_nm", -1e7, 1e7),
    ];
}

impl Default for IicAxisConfig {
    /// The paper's values for x (`[iic]` takes them from here), and no raster.
    fn default() -> Self {
        Self {
            feedback: FeedbackControllerParams::default(),
            rho: 0.6,
            phi: 1.0,
            // The paper stopped at 3700 Hz, where its stage converged; here the
            // identification's coherence test decides which bins are trusted,
            // and 9 kHz takes every trusted bin (docs/results.md: robust IIC).
            learning_cutoff_hz: 9000.0,
            learning_bins: LearningBins::ReferenceHarmonics,
            prbs_amplitude_v: 0.5,
            travel_nm: 9_000.0,
            offset_nm: 0.0,
            raster: None,
        }
    }
}

/// A bidirectional raster (`control_core::iic::raster_staircase_nm`):
/// `lines` lines `pitch_nm` apart, one per x period, up through the image
/// and back down through the next, so that a trial holds two images
/// (`iic.periods_per_trial = 2 · lines`) and repeats exactly. Each line
/// step is a raised cosine of `step_s`, centred on x's turn at its minimum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Raster {
    pub lines: usize,
    pub pitch_nm: f64,
    pub step_s: f64,
}

/// The range of each of its numbers.
impl Bounded for Raster {
    const BOUNDS: &'static [Bound] =
        &[Bound::new("lines", 2.0, 500.0), Bound::new("pitch_nm", 0.0, 1e6), Bound::new("step_s", 1e-5, 1.0)];
}

impl Raster {
    /// Half the image's height: the reference runs over `offset ± this`.
    pub fn half_height_nm(&self) -> f64 {
        self.lines.saturating_sub(1) as f64 * self.pitch_nm / 2.0
    }
}

/// Which DFT bins of a trial learn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LearningBins {
    /// Every usable bin, as the paper.
    All,
    /// Only the harmonics of the reference: a trial holds P periods, so
    /// the reference (and any error periodic in it) lives on every P-th
    /// bin; the others carry only sensor noise, which learning there would
    /// feed into the feed-forward. Learning on every P-th bin is learning
    /// from the error averaged over the trial's periods.
    ReferenceHarmonics,
}
