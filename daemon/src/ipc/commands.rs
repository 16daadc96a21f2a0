//! Validation of commands, off the RT thread: a command reaches the loop
//! only when it is finite, in range, keeps the feedback loop stable and —
//! for anything that changes T or [m, M] — satisfies criterion (8).

use control_core::design::{
    ControllerKind, CriterionGrid, DelayRange, DvrcDesign, DvrcDesignParams, PiParams, feedback,
};
use control_core::rt::ControlChange;

use super::messages::*;
use crate::runtime::StationChange;

/// What the validator knows of the running loop.
#[derive(Debug)]
pub struct Validator {
    params: DvrcDesignParams,
    design: DvrcDesign,
    kind: ControllerKind,
    feedback: PiParams,
    grid: CriterionGrid,
    range: Option<DelayRange>,
    /// What the preallocated memory can realise: `[l_d + q_d + 1, M at start]`.
    capacity: Option<(usize, usize)>,
    max_velocity_um_s: f64,
}

type Rejection = (u32, String);

impl Validator {
    pub fn new(
        params: DvrcDesignParams,
        design: DvrcDesign,
        kind: ControllerKind,
        range: Option<DelayRange>,
        max_leg_frequency_hz: f64,
    ) -> Self {
        let capacity = range.map(|r| (design.learning.preview_samples + design.q_delay_samples + 1, r.max_samples));
        let max_velocity_um_s =
            max_leg_frequency_hz * params.repetitive.period_rad * params.plant.travel_per_rad_nm() / 1e3;
        Self {
            feedback: params.feedback,
            grid: design.criterion.clone(),
            params,
            design,
            kind,
            range,
            capacity,
            max_velocity_um_s,
        }
    }

    /// The change to queue, or why not. Accepted changes become the new
    /// baseline for the next validation.
    pub fn validate(&mut self, c: &Command) -> Result<StationChange, Rejection> {
        if c.version != VERSION {
            return Err((REJECT_VERSION, format!("command version {} ≠ {VERSION}", c.version)));
        }
        if let Some(i) = c.args.iter().position(|a| !a.is_finite()) {
            return Err((REJECT_NOT_FINITE, format!("argument {i} is not finite")));
        }
        match c.kind {
            CMD_FEEDBACK_GAIN => self.feedback_gain(c.args[0], c.args[1]),
            CMD_REPETITIVE => match self.kind {
                ControllerKind::None => Err((REJECT_NOT_APPLICABLE, "no repetitive controller runs".into())),
                _ => Ok(StationChange::Control(ControlChange::Repetitive { enabled: c.args[0] != 0.0 })),
            },
            CMD_DELAY_RANGE => self.delay_range(c.args[0], c.args[1]),
            CMD_VELOCITY => {
                let v = c.args[0];
                if v.abs() > self.max_velocity_um_s || v == 0.0 {
                    return Err((
                        REJECT_OUT_OF_RANGE,
                        format!("velocity {v} µm/s must be non-zero and within ±{:.0}", self.max_velocity_um_s),
                    ));
                }
                Ok(StationChange::Velocity { nm_s: v * 1e3 })
            }
            CMD_CLEAR_FAULT => Ok(StationChange::ClearFault),
            k => Err((REJECT_UNKNOWN, format!("unknown command kind {k}"))),
        }
    }

    fn feedback_gain(&mut self, k: f64, f_zc_hz: f64) -> Result<StationChange, Rejection> {
        let fs = self.params.sample_rate_hz;
        let candidate = PiParams { k, f_zc_hz };
        if !(k > 0.0 && f_zc_hz >= 0.0 && f_zc_hz < fs / 2.0) {
            return Err((REJECT_OUT_OF_RANGE, format!("k = {k} must be > 0 and f_zc = {f_zc_hz} Hz in [0, f_s/2)")));
        }
        let kz = candidate.discrete(fs).map_err(|e| (REJECT_OUT_OF_RANGE, e.to_string()))?;
        let loop_ = feedback(&self.design.plant, &kz).map_err(|e| (REJECT_UNSTABLE, e.to_string()))?;
        let grid = CriterionGrid::new(
            &loop_.t,
            &self.design.learning.filter,
            self.design.learning.preview_samples,
            self.params.criterion_grid_points,
        )
        .map_err(|e| (REJECT_UNSTABLE, e.to_string()))?;
        if let Some(range) = self.range {
            let report =
                grid.evaluate(Some(&self.design.q_taps), range).map_err(|e| (REJECT_CRITERION, e.to_string()))?;
            if !report.holds {
                return Err((
                    REJECT_CRITERION,
                    format!(
                        "criterion (8) fails with the new T: peak {:.1} dB at {:.0} Hz > bound {:.1} dB",
                        report.peak_db, report.peak_hz, report.bound_db
                    ),
                ));
            }
        }
        self.feedback = candidate;
        self.grid = grid;
        Ok(StationChange::Control(ControlChange::FeedbackGain { k, f_zc_hz }))
    }

    fn delay_range(&mut self, m: f64, big_m: f64) -> Result<StationChange, Rejection> {
        let Some((lo, hi)) = self.capacity else {
            return Err((REJECT_NOT_APPLICABLE, "only DVRC has a delay range".into()));
        };
        if m.fract() != 0.0 || big_m.fract() != 0.0 || m < lo as f64 || big_m > hi as f64 || m > big_m {
            return Err((
                REJECT_OUT_OF_RANGE,
                format!("[{m}, {big_m}] must be whole samples with {lo} ≤ m ≤ M ≤ {hi}"),
            ));
        }
        let range = DelayRange::new(m as usize, big_m as usize).map_err(|e| (REJECT_OUT_OF_RANGE, e.to_string()))?;
        let report =
            self.grid.evaluate(Some(&self.design.q_taps), range).map_err(|e| (REJECT_CRITERION, e.to_string()))?;
        if !report.holds {
            return Err((
                REJECT_CRITERION,
                format!(
                    "criterion (8) fails for [{m}, {big_m}]: peak {:.1} dB > bound {:.1} dB",
                    report.peak_db, report.bound_db
                ),
            ));
        }
        self.range = Some(range);
        Ok(StationChange::Control(ControlChange::DelayRange {
            min_samples: range.min_samples,
            max_samples: range.max_samples,
        }))
    }
}
