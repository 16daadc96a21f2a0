//! Run-time filters and controllers: sized at construction, allocation-free and panic-free `step`.
//!
//! State handling is uniform: `reset()` sets the state to zero (the filter's
//! output for zero input history), `reset_to(x)` sets it to the steady state
//! reached after a constant input `x` for ever, so a filter switched in while
//! a signal is already flowing starts without a jump.
//!
//! Non-finite input is not checked here (that is a per-sample branch every
//! caller would pay for twice); it propagates to the output, where the
//! supervisors of the loop see it. Construction rejects non-finite coefficients.

mod actuator;
mod delay;
mod delay_estimator;
mod delay_smoother;
mod error;
mod fir;
mod pi;
mod repetitive;
mod sos;
mod state_space;
mod walking_controller;

pub use actuator::{LegActuator, WaveformTable};
pub use delay::DelayLine;
pub use delay_estimator::{AlphaAnomalies, DelayEstimate, DelayEstimator, DelayResolution};
pub use delay_smoother::DelaySmoother;
pub use error::FilterError;
pub use fir::{Fir, asymmetric_tap};
pub use pi::Pi;
pub use repetitive::{
    LearningFilter, LearningPosition, MAX_LEARNING_SECTIONS, MAX_ORDER, MAX_Q_TAPS, QTaps, RcState, RcTrip,
    RepetitiveController,
};
pub use sos::{Biquad, Sos};
pub use state_space::StateSpace;
pub use walking_controller::{ControlChange, ControlOutput, Repetition, StepError, WalkingPiezoController};

/// Rejects empty or non-finite coefficient sets with a message naming `what`.
pub(crate) fn check_coefficients(what: &'static str, c: &[f64]) -> Result<(), FilterError> {
    if c.is_empty() {
        return Err(FilterError::Empty(what));
    }
    if let Some(i) = c.iter().position(|v| !v.is_finite()) {
        return Err(FilterError::NonFinite { what, index: i });
    }
    Ok(())
}
