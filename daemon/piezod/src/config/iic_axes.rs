//! `[iic.y]` and `[iic.z]`: the further axes of a three-axis nanopositioner
//! scanning a raster. The trial is the station's (x's reference frequency
//! and periods per trial: one line per x period), and so are the
//! identification's MLS and trial count, the roll-back and stall rules and
//! the tuner switch, all in `[iic]`; each axis has its own loop and
//! learning gains here, and its own reference: y the raster's slow axis,
//! z a held height.

use control_core::iic::FeedbackControllerParams;
use protocol::{Axis, Compact};
use serde::{Deserialize, Serialize};

use super::iic::{IicConfig, LearningBins};
use crate::error::{Error, ensure};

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

impl Default for IicAxisConfig {
    fn default() -> Self {
        let x = IicConfig::default();
        Self {
            feedback: x.feedback,
            rho: x.rho,
            phi: x.phi,
            learning_cutoff_hz: x.learning_cutoff_hz,
            learning_bins: x.learning_bins,
            prbs_amplitude_v: x.prbs_amplitude_v,
            travel_nm: x.travel_nm,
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

impl Raster {
    /// Half the image's height: the reference runs over `offset ± this`.
    pub fn half_height_nm(&self) -> f64 {
        self.lines.saturating_sub(1) as f64 * self.pitch_nm / 2.0
    }
}

impl IicConfig {
    /// The axes the profile controls: x, then y and z when it has them.
    pub fn axes(&self) -> Vec<Axis> {
        let more = [(Axis::Y, self.y.is_some()), (Axis::Z, self.z.is_some())];
        std::iter::once(Axis::X).chain(more.into_iter().filter(|(_, on)| *on).map(|(a, _)| a)).collect()
    }

    /// What one axis's learner runs on: `[iic]` with the axis's own
    /// numbers in x's places (a raster's half height as the amplitude),
    /// and the axis's raster. `None` for an axis the profile lacks.
    pub fn for_axis(&self, axis: Axis) -> Option<(IicConfig, Option<Raster>)> {
        let a = match axis {
            Axis::X => return Some((IicConfig { y: None, z: None, ..self.clone() }, None)),
            Axis::Y => self.y.as_ref()?,
            Axis::Z => self.z.as_ref()?,
        };
        let own = IicConfig {
            feedback: a.feedback.clone(),
            rho: a.rho,
            phi: a.phi,
            learning_cutoff_hz: a.learning_cutoff_hz,
            learning_bins: a.learning_bins,
            prbs_amplitude_v: a.prbs_amplitude_v,
            travel_nm: a.travel_nm,
            offset_nm: a.offset_nm,
            amplitude_nm: a.raster.map_or(0.0, |r| r.half_height_nm()),
            y: None,
            z: None,
            ..self.clone()
        };
        Some((own, a.raster))
    }
}

/// The rules of the further axes (`[iic]`'s own are in `rules.rs`): z
/// needs y; each axis learns below Nyquist and stays within its travel; a
/// raster fills the trial with its two images, one line per x period, and
/// steps within half a period.
pub(super) fn check(c: &IicConfig, sample_rate_hz: f64) -> Result<(), Error> {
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

    #[test]
    fn an_axis_runs_on_its_own_numbers_and_the_stations_trial() {
        let raster = Raster { lines: 5, pitch_nm: 200.0, step_s: 0.002 };
        let y = IicAxisConfig { rho: 0.3, offset_nm: 50.0, raster: Some(raster), ..IicAxisConfig::default() };
        let c = IicConfig { y: Some(y), periods_per_trial: 10, ..IicConfig::default() };
        assert_eq!(c.axes(), [Axis::X, Axis::Y]);
        let (own, r) = c.for_axis(Axis::Y).unwrap();
        assert_eq!((own.rho, own.offset_nm, own.amplitude_nm, own.periods_per_trial), (0.3, 50.0, 400.0, 10));
        assert_eq!(r, Some(raster));
        assert!(own.y.is_none() && c.for_axis(Axis::Z).is_none());
        assert_eq!(c.for_axis(Axis::X).unwrap().0.rho, c.rho);
        check(&c, 20_000.0).unwrap();
    }

    #[test]
    fn a_raster_that_does_not_fill_the_trial_or_leaves_the_travel_is_refused() {
        let raster = Raster { lines: 4, pitch_nm: 200.0, step_s: 0.002 };
        let y = IicAxisConfig { raster: Some(raster), ..IicAxisConfig::default() };
        let c = IicConfig { y: Some(y.clone()), periods_per_trial: 10, ..IicConfig::default() };
        let e = check(&c, 20_000.0).unwrap_err().to_string();
        assert!(e.contains("iic.periods_per_trial must be 8, not 10"), "{e}");
        let far = IicAxisConfig { offset_nm: 8900.0, ..y.clone() };
        let c = IicConfig { y: Some(far), periods_per_trial: 8, ..IicConfig::default() };
        assert!(check(&c, 20_000.0).unwrap_err().to_string().contains("must stay within ±iic.y.travel_nm"));
        let slow = Raster { step_s: 0.02, ..raster };
        let c = IicConfig { y: Some(IicAxisConfig { raster: Some(slow), ..y }), periods_per_trial: 8, ..c };
        assert!(check(&c, 20_000.0).unwrap_err().to_string().contains("half an x period"));
        let z_alone = IicConfig { z: Some(IicAxisConfig::default()), ..IicConfig::default() };
        assert!(check(&z_alone, 20_000.0).unwrap_err().to_string().contains("iic.z needs iic.y"));
    }
}
