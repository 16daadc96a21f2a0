use super::{
    DelayEstimate, DelayEstimator, DelayResolution, DelaySmoother, LearningFilter, LegActuator, Pi, QTaps,
    RepetitiveController,
};
use hal::DAC_CHANNELS;

/// How the repetitive controller gets its delay N, if there is one.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub enum Repetition {
    /// Feedback only.
    None,
    /// Fixed N: standard RC (W = 1) or high-order RC (W = 2 − z^{−N}).
    Fixed { rc: RepetitiveController, delay_samples: usize },
    /// DVRC: N(α_k) estimated on line from the leg angle; `direction` (±1)
    /// makes the repetitive variable `direction·α` increasing for either
    /// direction of motion (footnote 1 of the paper).
    /// `smoother`, when present, tracks N with a low bandwidth before use;
    /// `resolution` says whether N is whole samples or interpolated.
    Varying {
        rc: RepetitiveController,
        estimator: DelayEstimator,
        smoother: Option<DelaySmoother>,
        direction: f64,
        resolution: DelayResolution,
    },
}

/// A parameter change for the running controller, validated beforehand
/// (stability, criterion (8)) and applied between two samples. Fixed-size:
/// dropping one on the RT thread frees nothing.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[allow(clippy::large_enum_variant)] // boxing the taps would put the heap back on the RT thread
pub enum ControlChange {
    /// New PI gains and, when the repetitive part has one, the L redesigned
    /// for the new T: both switch in the same sample.
    FeedbackGain {
        k: f64,
        f_zc_hz: f64,
        learning: Option<LearningFilter>,
    },
    Repetitive {
        enabled: bool,
    },
    DelayRange {
        min_samples: usize,
        max_samples: usize,
    },
    QFilter(QTaps),
    LearningFilter(LearningFilter),
}

/// Everything one control step produced, for the HAL and for telemetry.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControlOutput {
    pub e_nm: f64,
    /// Output of the repetitive controller, added to the error before K.
    pub w_nm: f64,
    /// Leg frequency commanded.
    pub u_hz: f64,
    pub alpha_rad: f64,
    /// The memory-loop delay used this sample.
    pub delay: Option<DelayEstimate>,
    pub volts: [f64; DAC_CHANNELS],
}

/// A control step refused its input; the controller's state is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum StepError {
    /// The reference or the measurement was NaN or infinite.
    NonFiniteInput { r_nm: f64, y_nm: f64 },
}

impl core::fmt::Display for StepError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StepError::NonFiniteInput { r_nm, y_nm } => {
                write!(f, "non-finite input: reference {r_nm} nm, measurement {y_nm} nm")
            }
        }
    }
}

/// The walking-piezo control law of Fig. 1: `u = K(e + M(e))`, then the
/// leg actuator turns the leg frequency u into α and four volts.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct WalkingPiezoController {
    feedback: Pi,
    /// PI gains waiting for their L to take over.
    pending_gain: Option<(f64, f64)>,
    /// Whether the user wants the repetitive part on.
    rc_wanted: bool,
    /// Direction of the reference's motion (0: holding), see `set_motion`.
    motion: i8,
    /// Leg frequency per reference velocity: the stage's `1/(period · K0)`.
    hz_per_nm_s: f64,
    repetition: Repetition,
    actuator: LegActuator,
}

impl WalkingPiezoController {
    /// `hz_per_nm_s`: the leg frequency that moves the stage at 1 nm/s.
    pub fn new(feedback: Pi, repetition: Repetition, actuator: LegActuator, hz_per_nm_s: f64) -> Self {
        let motion = match &repetition {
            Repetition::Varying { direction, .. } => *direction as i8,
            _ => 1,
        };
        Self { feedback, pending_gain: None, rc_wanted: true, motion, hz_per_nm_s, repetition, actuator }
    }

    pub fn repetition(&self) -> &Repetition {
        &self.repetition
    }

    pub fn repetitive_controller(&self) -> Option<&RepetitiveController> {
        match &self.repetition {
            Repetition::None => None,
            Repetition::Fixed { rc, .. } | Repetition::Varying { rc, .. } => Some(rc),
        }
    }

    fn repetitive_controller_mut(&mut self) -> Option<&mut RepetitiveController> {
        match &mut self.repetition {
            Repetition::None => None,
            Repetition::Fixed { rc, .. } | Repetition::Varying { rc, .. } => Some(rc),
        }
    }

    pub fn actuator(&self) -> &LegActuator {
        &self.actuator
    }

    /// Applies a change between two samples. Allocation-free. On `Err`
    /// nothing changed.
    pub fn apply(&mut self, change: &ControlChange) -> Result<(), &'static str> {
        let ts = self.actuator.ts_s();
        match (change, self.repetitive_controller_mut()) {
            (ControlChange::FeedbackGain { k, f_zc_hz, learning: None }, _) => {
                self.pending_gain = None;
                self.feedback.retune(*k, *f_zc_hz, ts)
            }
            (ControlChange::FeedbackGain { k, f_zc_hz, learning: Some(l) }, Some(rc)) => {
                // T changes with the gain, and L must invert the new T: the
                // gain waits until the new L takes over, then both switch.
                Pi::check_gains(*k, *f_zc_hz, ts)?;
                rc.stage_learning(l)?;
                self.pending_gain = Some((*k, *f_zc_hz));
                Ok(())
            }
            (ControlChange::QFilter(taps), Some(rc)) => rc.set_q_taps(taps),
            // A gain waiting for its L now waits for this one.
            (ControlChange::LearningFilter(l), Some(rc)) => rc.stage_learning(l),
            (ControlChange::Repetitive { .. } | ControlChange::DelayRange { .. }, _) => self.apply_repetition(change),
            (_, None) => Err("this controller has no repetitive part"),
        }
    }

    fn apply_repetition(&mut self, change: &ControlChange) -> Result<(), &'static str> {
        match *change {
            ControlChange::Repetitive { .. } if matches!(self.repetition, Repetition::None) => {
                Err("this controller has no repetitive part")
            }
            ControlChange::Repetitive { enabled } => {
                self.rc_wanted = enabled;
                self.relearn();
                Ok(())
            }
            ControlChange::DelayRange { min_samples, max_samples } => match &mut self.repetition {
                Repetition::Varying { estimator, rc, .. }
                    if min_samples >= rc.min_delay_samples() && max_samples <= rc.max_delay_samples() =>
                {
                    estimator.set_range(min_samples, max_samples).map_err(|_| "delay range beyond the estimator")
                }
                Repetition::Varying { .. } => Err("delay range beyond what the memory holds"),
                _ => Err("only DVRC has a delay range"),
            },
            _ => Err("not a change of the repetition"),
        }
    }

    /// Starts over after a fault: the repetitive controller rearmed with a
    /// clean memory, the delay estimate warming up anew. The feedback keeps
    /// its integrator (the last good state: faults are caught before the
    /// control step), so the restart is bumpless; the leg angle carries on.
    pub fn restart(&mut self) {
        self.relearn();
    }

    /// Tells the controller how the reference moves (0 while it holds a
    /// setpoint). The disturbance is periodic in α; while α stands still
    /// there is no period to learn, and after a reversal the memory holds
    /// the other direction's sequence: the repetitive part is off while
    /// holding and learns anew when motion (re)starts. A start or reversal
    /// presets the leg frequency for the new velocity — α, and with it the
    /// volts, stay continuous — so the stage is at speed when learning starts.
    pub fn set_motion(&mut self, velocity_nm_s: f64) {
        let direction = if velocity_nm_s > 0.0 {
            1
        } else if velocity_nm_s < 0.0 {
            -1
        } else {
            0
        };
        if direction == self.motion {
            return;
        }
        self.motion = direction;
        if direction != 0 {
            self.preset_leg_frequency(velocity_nm_s * self.hz_per_nm_s);
        }
        if let Repetition::Varying { direction: d, .. } = &mut self.repetition
            && direction != 0
        {
            *d = f64::from(direction);
        }
        self.relearn();
    }

    /// The repetitive part from a clean memory, on when the user wants it
    /// and the stage moves; the delay estimate warms up anew.
    fn relearn(&mut self) {
        let on = self.rc_wanted && self.motion != 0;
        match &mut self.repetition {
            Repetition::None => {}
            Repetition::Fixed { rc, .. } | Repetition::Varying { rc, .. } if !on => rc.disable(),
            Repetition::Fixed { rc, .. } => rc.rearm(),
            Repetition::Varying { rc, estimator, smoother, .. } => {
                rc.rearm();
                estimator.reset();
                if let Some(s) = smoother.as_mut() {
                    s.reset();
                }
            }
        }
    }

    /// Presets the feedback integrator so that the first output is `u_hz`
    /// (bumpless start at a known leg frequency, e.g. a ramp's feed-forward).
    pub fn preset_leg_frequency(&mut self, u_hz: f64) {
        self.feedback.reset_to_output(u_hz);
    }

    /// One sample. O(taps), no allocation, no panic.
    #[inline]
    pub fn step(&mut self, r_nm: f64, y_nm: f64) -> Result<ControlOutput, StepError> {
        if !(r_nm.is_finite() && y_nm.is_finite()) {
            return Err(StepError::NonFiniteInput { r_nm, y_nm });
        }
        let e = r_nm - y_nm;
        let alpha = self.actuator.alpha_rad();
        let l_switched = self.repetitive_controller_mut().is_some_and(RepetitiveController::take_switched);
        let (w, delay) = match &mut self.repetition {
            Repetition::None => (0.0, None),
            Repetition::Fixed { rc, delay_samples } => {
                (rc.step(e, Some(*delay_samples as f64)), Some(DelayEstimate::InRange(*delay_samples)))
            }
            Repetition::Varying { rc, estimator, smoother, direction, resolution } => {
                let mut d = estimator.update(*direction * alpha);
                let (m, big_m) = estimator.range();
                let used = d.samples().map(|n| {
                    let raw = match resolution {
                        DelayResolution::NearestSample => n as f64,
                        DelayResolution::Interpolated => estimator.interpolated_samples(),
                    };
                    let tracked = smoother.as_mut().map_or(raw, |s| s.update(raw));
                    let tracked = match resolution {
                        DelayResolution::NearestSample => tracked.round(),
                        DelayResolution::Interpolated => tracked,
                    };
                    tracked.clamp(m as f64, big_m as f64)
                });
                if let (Some(_), Some(n)) = (smoother.as_ref(), used) {
                    d = DelayEstimate::InRange(n.round() as usize);
                }
                (rc.step(e, used), Some(d))
            }
        };
        if l_switched && let Some((k, f_zc_hz)) = self.pending_gain.take() {
            // Checked when staged; the new L is in use from this sample on.
            let _ = self.feedback.retune(k, f_zc_hz, self.actuator.ts_s());
        }
        let u = self.feedback.step(e + w);
        let volts = self.actuator.step(u);
        Ok(ControlOutput { e_nm: e, w_nm: w, u_hz: u, alpha_rad: self.actuator.alpha_rad(), delay, volts })
    }
}
