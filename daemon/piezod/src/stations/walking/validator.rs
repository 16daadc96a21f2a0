//! Validation of the walking-piezo requests, off the RT thread: a request
//! reaches the loop only when it is in range, of the right length, keeps the
//! feedback loop stable and — for anything that changes Q, L, T or [m, M] —
//! satisfies criterion (8) with everything else as it runs. (Finiteness,
//! the layout version and the array length were checked when the
//! `Request` was decoded.)

use control_core::design::{
    ControllerKind, CriterionGrid, DelayRange, DiscreteTf, DvrcDesign, DvrcDesignParams, PiParams, feedback, zpetc,
};
use control_core::rt::{ControlChange, LearningFilter, MAX_Q_TAPS, QTaps, asymmetric_tap};

use protocol::{Compact, Reject, Rejection, WalkingRequest};

use super::change::WalkingChange;
use crate::error::Error;

/// What the validator knows of the running loop: the filters and ranges
/// the RT thread runs on, updated with every change it accepts.
#[derive(Debug)]
pub struct Validator {
    params: DvrcDesignParams,
    plant: DiscreteTf,
    kind: ControllerKind,
    /// Σ|wᵢ| of W: the factor criterion (4) puts on the RC/HORC curve.
    weight_gain: f64,
    t: DiscreteTf,
    /// The running L's preview and section count (T and L live on in `grid`).
    preview_samples: usize,
    learning_sections: usize,
    q_taps: Vec<f64>,
    grid: CriterionGrid,
    /// The checked delays: DVRC's [m, M], RC's [N, N]; `None` without RC.
    range: Option<DelayRange>,
    /// Largest N the preallocated memory holds.
    memory_samples: usize,
    max_velocity_um_s: f64,
    /// |velocity| the stage moves at now (a setpoint without a speed uses it).
    cruise_um_s: f64,
    /// |velocity| at start: RC and HORC fix N from it.
    start_um_s: f64,
    /// Soft travel limits: a setpoint must lie within them.
    travel_nm: (f64, f64),
}

/// What a validation may change: equal before and after every refused
/// request (the request fuzz test holds the validator to it).
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    feedback: PiParams,
    t: (Vec<f64>, Vec<f64>),
    preview_samples: usize,
    q_taps: Vec<f64>,
    range: Option<DelayRange>,
    cruise_um_s: f64,
}

/// Longest a new L may take to settle before it takes over.
const SETTLE_LIMIT_S: f64 = 10.0;

impl Validator {
    pub fn new(
        params: DvrcDesignParams,
        design: DvrcDesign,
        kind: ControllerKind,
        range: Option<DelayRange>,
        max_leg_frequency_hz: f64,
        velocity_um_s: f64,
        travel_nm: (f64, f64),
    ) -> Result<Self, Error> {
        let max_velocity_um_s = max_leg_frequency_hz * params.travel_per_period_nm() / 1e3;
        let weight_gain = match kind {
            ControllerKind::Horc => params.repetitive.high_order_weights.iter().map(|w| w.abs()).sum(),
            _ => 1.0,
        };
        let learning_sections =
            design.learning.filter.to_sos().map_err(|e| Error::design("learning filter L", e))?.sections().len();
        Ok(Self {
            plant: design.plant,
            t: design.closed_loop.t,
            preview_samples: design.learning.preview_samples,
            learning_sections,
            q_taps: design.q_taps,
            grid: design.criterion,
            params,
            kind,
            weight_gain,
            range,
            memory_samples: range.map_or(0, |r| r.max_samples),
            max_velocity_um_s,
            cruise_um_s: velocity_um_s.abs(),
            start_um_s: velocity_um_s.abs(),
            travel_nm,
        })
    }

    /// The state validations build on (see [`Baseline`]).
    pub fn baseline(&self) -> Baseline {
        Baseline {
            feedback: self.params.feedback,
            t: (self.t.num().coeffs().to_vec(), self.t.den().coeffs().to_vec()),
            preview_samples: self.preview_samples,
            q_taps: self.q_taps.clone(),
            range: self.range,
            cruise_um_s: self.cruise_um_s,
        }
    }

    /// The change to queue, or why not. Accepted changes become the new
    /// baseline for the next validation.
    pub fn validate(&mut self, r: &WalkingRequest) -> Result<WalkingChange, Rejection> {
        let control = |c| Ok(WalkingChange::Control(c));
        match *r {
            WalkingRequest::Feedback { k, f_zc_hz } => self.feedback_gain(k, f_zc_hz),
            WalkingRequest::Repetitive { enabled } => {
                self.repetitive_part()?;
                control(ControlChange::Repetitive { enabled })
            }
            WalkingRequest::DelayRange { min_samples, max_samples } => self.delay_range(min_samples, max_samples),
            WalkingRequest::Velocity { um_s } => self.velocity(um_s),
            WalkingRequest::MoveTo { nm, speed_um_s } => self.setpoint(nm, speed_um_s),
            WalkingRequest::QFilter { ref taps } => self.q_filter(taps),
            WalkingRequest::LearningFilter { ref num, ref den, preview_samples } => {
                self.learning_filter(num, den, preview_samples)
            }
        }
    }

    /// The shortest N the memory loop realises, `l_d + q_d + 1` (as
    /// `RepetitiveController::min_delay_samples`; neither changes while running).
    fn min_delay_samples(&self) -> usize {
        self.preview_samples + (self.q_taps.len() - 1) / 2 + 1
    }

    fn repetitive_part(&self) -> Result<DelayRange, Rejection> {
        self.range.ok_or_else(|| Rejection::new(Reject::NotApplicable, "no repetitive controller runs"))
    }

    /// Criterion (8) (for RC/HORC: (4) times Σ|wᵢ|) on `grid` with `q_taps`.
    fn check(&self, grid: &CriterionGrid, q_taps: &[f64], range: DelayRange, what: &str) -> Result<(), Rejection> {
        let report = grid
            .evaluate_scaled(Some(q_taps), range, self.weight_gain)
            .map_err(|e| Rejection::new(Reject::Criterion, e.to_string()))?;
        if report.holds {
            return Ok(());
        }
        Err(Rejection::new(
            Reject::Criterion,
            format!(
                "criterion (8) fails {what}: peak {:.1} dB at {:.0} Hz > bound {:.1} dB for [{}, {}]",
                report.peak_db, report.peak_hz, report.bound_db, range.min_samples, range.max_samples
            ),
        ))
    }

    /// New PI gains. With a repetitive part, L is redesigned as the ZPETC
    /// inverse of the new T (the old L would no longer invert it) and
    /// criterion (8) is checked with the new T and L; both switch together.
    fn feedback_gain(&mut self, k: f64, f_zc_hz: f64) -> Result<WalkingChange, Rejection> {
        let fs = self.params.sample_rate_hz;
        if !(k > 0.0 && f_zc_hz >= 0.0 && f_zc_hz < fs / 2.0) {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!("k = {} must be > 0 and f_zc = {} Hz in [0, f_s/2)", Compact(k), Compact(f_zc_hz)),
            ));
        }
        let kz = PiParams { k, f_zc_hz }.discrete(fs).map_err(|e| Rejection::new(Reject::OutOfRange, e.to_string()))?;
        let t = feedback(&self.plant, &kz).map_err(|e| Rejection::new(Reject::Unstable, e.to_string()))?.t;
        let Some(range) = self.range else {
            self.t = t;
            return Ok(WalkingChange::Control(ControlChange::FeedbackGain { k, f_zc_hz, learning: None }));
        };
        let l = zpetc(&t, self.params.learning)
            .map_err(|e| Rejection::new(Reject::Unstable, format!("L for the new T: {e}")))?;
        let (learning, grid) = self.learning_candidate(&t, &l.filter, l.preview_samples)?;
        self.check(&grid, &self.q_taps, range, "with the new T and its L")?;
        (self.t, self.grid) = (t, grid);
        Ok(WalkingChange::Control(ControlChange::FeedbackGain { k, f_zc_hz, learning: Some(learning) }))
    }

    /// L as the RT thread takes it, and the criterion grid with it, if its
    /// structure matches the running one (storage sized at start).
    fn learning_candidate(
        &self,
        t: &DiscreteTf,
        l: &DiscreteTf,
        preview_samples: usize,
    ) -> Result<(LearningFilter, CriterionGrid), Rejection> {
        if preview_samples != self.preview_samples {
            return Err(Rejection::new(
                Reject::NotApplicable,
                format!(
                    "L has preview {preview_samples}, the running loop compensates {}: restart with the new design",
                    self.preview_samples
                ),
            ));
        }
        let sos = l.to_sos().map_err(|e| Rejection::new(Reject::Unstable, format!("L: {e}")))?;
        if sos.sections().len() != self.learning_sections {
            return Err(Rejection::new(
                Reject::Length,
                format!("L has {} sections, the running L {}", sos.sections().len(), self.learning_sections),
            ));
        }
        let filter = LearningFilter::from_sos(&sos, self.settle_samples(l)?)
            .map_err(|e| Rejection::new(Reject::Length, e.to_string()))?;
        let grid =
            CriterionGrid::new(t, l, preview_samples, self.params.criterion_grid_points, self.params.q_filter.taps)
                .map_err(|e| Rejection::new(Reject::Unstable, e.to_string()))?;
        Ok((filter, grid))
    }

    /// How long a new L runs from rest beside the old one before it takes
    /// over: until its slowest pole has decayed to 10⁻⁹ and its FIR part
    /// is full. Longer than `SETTLE_LIMIT_S` is refused.
    fn settle_samples(&self, l: &DiscreteTf) -> Result<usize, Rejection> {
        let poles = l.poles().map_err(|e| Rejection::new(Reject::Unstable, format!("L: {e}")))?;
        let r = poles.iter().map(|p| p.norm()).fold(0.0, f64::max);
        let decay = if r < 1e-9 { 0.0 } else { (1e-9_f64).ln() / r.ln() };
        let samples = decay.ceil() + l.num().coeffs().len() as f64;
        let limit = SETTLE_LIMIT_S * self.params.sample_rate_hz;
        if samples.is_nan() || samples > limit {
            return Err(Rejection::new(
                Reject::Unstable,
                format!(
                    "L's slowest pole (|p| = {r}) needs {samples:.0} samples to settle, more than {SETTLE_LIMIT_S} s"
                ),
            ));
        }
        Ok(samples as usize)
    }

    /// A new Q: as many taps as the running one, symmetric, criterion (8).
    fn q_filter(&mut self, taps: &[f64]) -> Result<WalkingChange, Rejection> {
        let range = self.repetitive_part()?;
        let want = self.q_taps.len();
        if taps.len() != want {
            return Err(Rejection::new(
                Reject::Length,
                format!("Q has {} taps, the running Q {want} (storage sized at start)", taps.len()),
            ));
        }
        if let Some(i) = asymmetric_tap(taps) {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!("Q must be linear phase: tap {i} ≠ tap {}", taps.len() - 1 - i),
            ));
        }
        self.check(&self.grid, taps, range, "with the new Q")?;
        self.q_taps = taps.to_vec();
        let fixed = QTaps::from_slice(taps)
            .map_err(|_| Rejection::new(Reject::Length, format!("Q has more than {MAX_Q_TAPS} taps")))?;
        Ok(WalkingChange::Control(ControlChange::QFilter(fixed)))
    }

    /// A new L (ascending powers of z⁻¹) with its preview.
    fn learning_filter(&mut self, num: &[f64], den: &[f64], preview: usize) -> Result<WalkingChange, Rejection> {
        let range = self.repetitive_part()?;
        let l = DiscreteTf::new(num.to_vec(), den.to_vec(), self.t.ts_s())
            .map_err(|e| Rejection::new(Reject::OutOfRange, format!("L: {e}")))?;
        l.check_stable("L").map_err(|e| Rejection::new(Reject::Unstable, e.to_string()))?;
        let (learning, grid) = self.learning_candidate(&self.t, &l, preview)?;
        self.check(&grid, &self.q_taps, range, "with the new L")?;
        self.grid = grid;
        Ok(WalkingChange::Control(ControlChange::LearningFilter(learning)))
    }

    fn velocity(&mut self, v_um_s: f64) -> Result<WalkingChange, Rejection> {
        if matches!(self.kind, ControllerKind::Rc | ControllerKind::Horc) {
            return Err(Rejection::new(
                Reject::NotApplicable,
                "standard and high-order RC fix N from the velocity at start: restart with the new one, or run DVRC",
            ));
        }
        self.check_speed(v_um_s.abs())?;
        let delay_range = self.range_for(v_um_s.abs())?;
        self.cruise_um_s = v_um_s.abs();
        Ok(WalkingChange::Velocity { nm_s: v_um_s * 1e3, delay_range })
    }

    /// Move to `target_nm` at `speed_um_s` (`None`: at the current speed), then hold.
    fn setpoint(&mut self, target_nm: f64, speed_um_s: Option<f64>) -> Result<WalkingChange, Rejection> {
        let (lo, hi) = self.travel_nm;
        if !(lo..=hi).contains(&target_nm) {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!(
                    "setpoint {} nm lies beyond the travel limits [{}, {}] nm",
                    Compact(target_nm),
                    Compact(lo),
                    Compact(hi)
                ),
            ));
        }
        let speed = speed_um_s.unwrap_or(self.cruise_um_s);
        let fixed_n = matches!(self.kind, ControllerKind::Rc | ControllerKind::Horc);
        if fixed_n && (speed - self.start_um_s).abs() > 1e-9 * self.start_um_s {
            return Err(Rejection::new(
                Reject::NotApplicable,
                format!("RC and HORC move at the start speed {} µm/s (their N is fixed)", self.start_um_s),
            ));
        }
        self.check_speed(speed)?;
        let delay_range = self.range_for(speed)?;
        self.cruise_um_s = speed;
        Ok(WalkingChange::MoveTo { target_nm, speed_nm_s: speed * 1e3, delay_range })
    }

    fn check_speed(&self, speed_um_s: f64) -> Result<(), Rejection> {
        if speed_um_s > self.max_velocity_um_s || speed_um_s <= 0.0 {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!(
                    "speed {} µm/s must be non-zero and within {}",
                    Compact(speed_um_s),
                    Compact(self.max_velocity_um_s.round())
                ),
            ));
        }
        Ok(())
    }

    /// DVRC's [m, M] for a new speed: unchanged when it holds the new
    /// nominal N; else widened to take it, since N(α) moves from the old
    /// value to the new one while the stage changes speed — if the memory
    /// holds it and criterion (8) passes for the wider range.
    fn range_for(&mut self, speed_um_s: f64) -> Result<Option<(usize, usize)>, Rejection> {
        let (Some(range), ControllerKind::Dvrc) = (self.range, self.kind) else { return Ok(None) };
        // In floating point: a crawl gives an N no integer holds.
        let n = self.params.nominal_delay(speed_um_s * 1e3).round();
        if (range.min_samples as f64..=range.max_samples as f64).contains(&n) {
            return Ok(None);
        }
        let half = ((range.max_samples - range.min_samples) / 2) as f64;
        let lo = self.min_delay_samples();
        let (m, big_m) = ((n - half).min(range.min_samples as f64), (n + half).max(range.max_samples as f64));
        if m < lo as f64 || big_m > self.memory_samples as f64 {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!(
                    "N = {} at {} µm/s needs [{}, {}]; the memory holds [{lo}, {}]: a new profile",
                    Compact(n),
                    Compact(speed_um_s),
                    Compact(m),
                    Compact(big_m),
                    self.memory_samples
                ),
            ));
        }
        let moved = DelayRange::new(m as usize, big_m as usize)
            .map_err(|e| Rejection::new(Reject::OutOfRange, e.to_string()))?;
        self.check(&self.grid, &self.q_taps, moved, "for the range the speed change needs")?;
        self.range = Some(moved);
        Ok(Some((moved.min_samples, moved.max_samples)))
    }

    fn delay_range(&mut self, m: usize, big_m: usize) -> Result<WalkingChange, Rejection> {
        if self.kind != ControllerKind::Dvrc {
            return Err(Rejection::new(Reject::NotApplicable, "only DVRC has a delay range"));
        }
        let lo = self.min_delay_samples();
        let hi = self.memory_samples;
        if m < lo || big_m > hi || m > big_m {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!("[{m}, {big_m}] must be whole samples with {lo} ≤ m ≤ M ≤ {hi}"),
            ));
        }
        let range = DelayRange::new(m, big_m).map_err(|e| Rejection::new(Reject::OutOfRange, e.to_string()))?;
        self.check(&self.grid, &self.q_taps, range, "for the new range")?;
        self.range = Some(range);
        Ok(WalkingChange::Control(ControlChange::DelayRange {
            min_samples: range.min_samples,
            max_samples: range.max_samples,
        }))
    }
}
