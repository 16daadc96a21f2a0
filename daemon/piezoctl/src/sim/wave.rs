//! A wave table learned by robust IIC in virtual time (`piezoctl simulate
//! --wave`): the same station and learners as piezod, the wave preloaded
//! so its first identification is on the wave's bins. For a raster, the
//! station's digital lines are counted as a counter on each would (every
//! cycle's `lines`, as the device took them), and the error is read at
//! each pixel pulse of the first and the last measured trial.

use piezod::config::NanopositionerProfile;
use serde::Serialize;
use wave::Compiled;

use super::nanopositioner::{IicSpec, LineCounts, run};
use crate::error::Error;

/// The figures of a wave's run (`--json`).
#[derive(Debug, Clone, Serialize)]
pub struct WaveReport {
    pub period_samples: usize,
    pub period_s: f64,
    /// Whole periods in the profile's trial: what the IIC learns over.
    pub trial_samples: usize,
    /// x's measured trials: iteration 0 has no feed-forward.
    pub rms_per_iteration_nm: Vec<f64>,
    pub max_error_nm: f64,
    /// Per further axis its rms per iteration.
    pub more_axes_rms_per_iteration_nm: Vec<(&'static str, Vec<f64>)>,
    pub final_state: &'static str,
    pub notes: Vec<String>,
    /// A raster's clocks as the station drove them, and the error at the
    /// pixel pulses (top-level keys of the JSON; absent without a raster).
    #[serde(flatten)]
    pub raster: Option<RasterFigures>,
    pub speed_x_realtime: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct RasterFigures {
    /// Rising edges of each clock the station drove.
    pub pixel_pulses: u64,
    pub line_pulses: u64,
    /// Complete frames (each followed by the next one's pulse).
    pub frames: u64,
    /// Per complete frame: the same in every one, or the run fails (none: no whole frame played).
    pub pixel_pulses_per_frame: Option<u64>,
    pub line_pulses_per_frame: Option<u64>,
    /// |e| at the pixel pulses of the last measured trial (converged), and
    /// of the first (no feed-forward: the error without learning).
    pub pixel_error_rms_nm: f64,
    pub pixel_error_max_nm: f64,
    pub pixel_error_rms_unlearned_nm: f64,
}

pub fn simulate_wave(p: &NanopositionerProfile, wave: &Compiled, spec: &IicSpec) -> Result<WaveReport, Error> {
    let period = wave.period_samples();
    let r = run(p, spec, period, Some(wave))?;
    let x = &r.errors[0];
    let (first, last) = (x.first().cloned().unwrap_or_default(), x.last().cloned().unwrap_or_default());
    let raster = wave.clocks.map(|_| raster_figures(&r.lines, &first, &last)).transpose()?;
    let more = r.learners.axes().iter().zip(&r.errors).skip(1);
    Ok(WaveReport {
        period_samples: period,
        period_s: period as f64 / wave.rate_hz,
        trial_samples: r.trial_samples,
        rms_per_iteration_nm: x.iter().map(|e| control_core::rms(e)).collect(),
        max_error_nm: last.iter().fold(0.0, |m: f64, v| m.max(v.abs())),
        more_axes_rms_per_iteration_nm: more
            .map(|(l, e)| (l.axis().name(), e.iter().map(|e| control_core::rms(e)).collect()))
            .collect(),
        final_state: r.learners.axes()[0].stats().state().name(),
        notes: wave.notes.clone(),
        raster,
        speed_x_realtime: r.speed_x_realtime,
    })
}

/// The figures of the station's digital lines, and the error at the pixel
/// pulses of the last trial — and, at the same places, of the first
/// measured one (no feed-forward yet).
fn raster_figures(c: &LineCounts, first: &[f64], last: &[f64]) -> Result<RasterFigures, Error> {
    if let Some(f) = c.per_frame.iter().find(|f| **f != c.per_frame[0]) {
        return Err(Error::Invalid(format!("frames differ: {:?} and {f:?} pixel and line pulses", c.per_frame[0])));
    }
    let at = |e: &[f64]| -> Vec<f64> { c.pixel_at.iter().filter_map(|&j| e.get(j).copied()).collect() };
    let (unlearned, learned) = (at(first), at(last));
    Ok(RasterFigures {
        pixel_pulses: c.pixels,
        line_pulses: c.lines,
        frames: c.per_frame.len() as u64,
        pixel_pulses_per_frame: c.per_frame.first().map(|f| f.0),
        line_pulses_per_frame: c.per_frame.first().map(|f| f.1),
        pixel_error_rms_nm: control_core::rms(&learned),
        pixel_error_max_nm: learned.iter().fold(0.0, |m: f64, v| m.max(v.abs())),
        pixel_error_rms_unlearned_nm: control_core::rms(&unlearned),
    })
}
