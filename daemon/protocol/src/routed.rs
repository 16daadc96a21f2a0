//! Requests sorted by who carries them out, once: the loop's own (clearing
//! a fault, a flight-recorder dump), or the stage's, in the stage's own
//! terms. A request for the other stage is refused here, so each stage's
//! handler matches only what it can do.

use crate::request::{BandSpec, DistanceSpec, Reject, Rejection, Request};
use crate::signals::{Signal, Trigger};

/// What the loop does for any stage: on axis x, but for the on-target
/// window, which is the addressed axis's.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopRequest {
    /// Leave the Fault state: start over from where the stage stands.
    ClearFault,
    /// Write the flight recorder's window to a dump now.
    BlackboxSave,
    /// The data recorder's.
    Record(Recording),
    /// The addressed axis's on-target window and settling time.
    OnTarget { window_nm: f64, settle_s: f64 },
}

/// A data-recorder request.
#[derive(Debug, Clone, PartialEq)]
pub enum Recording {
    Start { signals: Vec<Signal>, divider: u32, trigger: Trigger },
    Stop,
    Trigger,
}

/// The loop's part of a request (the kinds each stage's `route` hands it).
fn loop_request(r: Request) -> Result<LoopRequest, Rejection> {
    Ok(match r {
        Request::ClearFault => LoopRequest::ClearFault,
        Request::BlackboxSave => LoopRequest::BlackboxSave,
        Request::RecordStart { signals, divider, trigger } => {
            LoopRequest::Record(Recording::Start { signals, divider, trigger })
        }
        Request::RecordStop => LoopRequest::Record(Recording::Stop),
        Request::RecordTrigger => LoopRequest::Record(Recording::Trigger),
        Request::OnTarget { window_nm, settle_s } => LoopRequest::OnTarget { window_nm, settle_s },
        other => {
            return Err(Rejection::new(Reject::NotApplicable, format!("{} is not the loop's", other.kind().name())));
        }
    })
}

/// A walking piezo's requests.
#[derive(Debug, Clone, PartialEq)]
pub enum WalkingRequest {
    /// The PI feedback k (s + 2π f_zc)/s.
    Feedback { k: f64, f_zc_hz: f64 },
    /// The repetitive controller on (rearmed, clean memory) or off.
    Repetitive { enabled: bool },
    /// DVRC's delay range [m, M] in samples.
    DelayRange { min_samples: usize, max_samples: usize },
    /// Ramp velocity, continuing from where the reference stands.
    Velocity { um_s: f64 },
    /// Move to `nm` at `speed_um_s` (`None`: the current speed), then hold.
    MoveTo { nm: f64, speed_um_s: Option<f64> },
    /// A new Q: as many taps as the running one, symmetric.
    QFilter { taps: Vec<f64> },
    /// A new learning filter L (ascending powers of z⁻¹) with its preview.
    LearningFilter { num: Vec<f64>, den: Vec<f64>, preview_samples: usize },
}

/// A nanopositioner axis's requests.
#[derive(Debug, Clone, PartialEq)]
pub enum NanopositionerRequest {
    /// C_fb's gain (its zeros and poles stay).
    FeedbackGain {
        k: f64,
    },
    /// Learning on or off (the feed-forward stays).
    Learning {
        enabled: bool,
    },
    /// Feed-forward to zero, learning anew on the model.
    Reset,
    /// ρ on each of the trial's N/2 + 1 DFT bins.
    Rho {
        rho: Vec<f64>,
    },
    /// φ on each bin.
    Phi {
        phi: Vec<f64>,
    },
    /// The triangle's amplitude, and its frequency (`None` keeps it).
    Triangle {
        amplitude_nm: f64,
        frequency_hz: Option<f64>,
    },
    /// Triangle periods per trial.
    Trial {
        periods: usize,
    },
    /// The centre of the reference.
    Centre {
        nm: f64,
    },
    /// A part of a wave table's upload (see [`Request::WaveLoad`]).
    WaveLoad {
        part: u32,
        parts: u32,
        token: u32,
        data: Vec<f64>,
    },
    WaveStart,
    WaveStop,
    WaveShow,
    /// A position-distance trigger on a digital line (`None`: the line's trigger off).
    TriggerDistance {
        line: u32,
        spec: Option<DistanceSpec>,
    },
    /// A line high while the position is inside (or outside) a band.
    TriggerBand {
        line: u32,
        spec: BandSpec,
    },
    /// A line high while the axis is on target.
    TriggerOnTarget {
        line: u32,
    },
}

/// A request sorted for a stage whose own requests are `S`.
#[derive(Debug, Clone, PartialEq)]
pub enum Routed<S> {
    Loop(LoopRequest),
    Stage(S),
}

/// A stage's own requests: how a decoded [`Request`] becomes one of them,
/// or the not-applicable refusal.
pub trait StageRequest: Sized {
    fn route(r: Request) -> Result<Routed<Self>, Rejection>;
}

impl StageRequest for WalkingRequest {
    /// Every variant is named, so a new request must be placed here.
    fn route(r: Request) -> Result<Routed<Self>, Rejection> {
        let kind = r.kind();
        Ok(Routed::Stage(match r {
            r @ (Request::ClearFault
            | Request::BlackboxSave
            | Request::RecordStart { .. }
            | Request::RecordStop
            | Request::RecordTrigger
            | Request::OnTarget { .. }) => return loop_request(r).map(Routed::Loop),
            Request::FeedbackGain { k, f_zc_hz } => Self::Feedback { k, f_zc_hz },
            Request::Repetitive { enabled } => Self::Repetitive { enabled },
            Request::DelayRange { min_samples, max_samples } => Self::DelayRange { min_samples, max_samples },
            Request::Velocity { um_s } => Self::Velocity { um_s },
            Request::Setpoint { nm, speed_um_s } => Self::MoveTo { nm, speed_um_s },
            Request::QFilter { taps } => Self::QFilter { taps },
            Request::LearningFilter { num, den, preview_samples } => Self::LearningFilter { num, den, preview_samples },
            Request::IicLearning { .. }
            | Request::IicReset
            | Request::IicRho { .. }
            | Request::IicPhi { .. }
            | Request::Triangle { .. }
            | Request::Trial { .. } => {
                return Err(Rejection::new(
                    Reject::NotApplicable,
                    format!("{} applies to nanopositioner profiles", kind.name()),
                ));
            }
            Request::WaveLoad { .. } | Request::WaveStart | Request::WaveStop | Request::WaveShow => {
                return Err(Rejection::new(
                    Reject::NotApplicable,
                    format!(
                        "{}: wave tables play on nanopositioner profiles; a walking piezo follows its ramp or setpoint",
                        kind.name()
                    ),
                ));
            }
            Request::TriggerDistance { .. } | Request::TriggerBand { .. } | Request::TriggerOnTarget { .. } => {
                return Err(Rejection::new(
                    Reject::NotApplicable,
                    "trigger outputs drive the nanopositioner's digital lines; the walking piezo's terminals have none",
                ));
            }
        }))
    }
}

impl StageRequest for NanopositionerRequest {
    /// A setpoint's speed and a feedback gain's zero crossing are the
    /// walking piezo's; the nanopositioner ramps at its profile's speed
    /// and keeps C_fb's zeros. Every variant is named, as for the walking piezo.
    fn route(r: Request) -> Result<Routed<Self>, Rejection> {
        let kind = r.kind();
        Ok(Routed::Stage(match r {
            r @ (Request::ClearFault
            | Request::BlackboxSave
            | Request::RecordStart { .. }
            | Request::RecordStop
            | Request::RecordTrigger
            | Request::OnTarget { .. }) => return loop_request(r).map(Routed::Loop),
            Request::FeedbackGain { k, .. } => Self::FeedbackGain { k },
            Request::IicLearning { enabled } => Self::Learning { enabled },
            Request::IicReset => Self::Reset,
            Request::IicRho { rho } => Self::Rho { rho },
            Request::IicPhi { phi } => Self::Phi { phi },
            Request::Triangle { amplitude_nm, frequency_hz } => Self::Triangle { amplitude_nm, frequency_hz },
            Request::Trial { periods } => Self::Trial { periods },
            Request::Setpoint { nm, .. } => Self::Centre { nm },
            Request::WaveLoad { part, parts, token, data } => Self::WaveLoad { part, parts, token, data },
            Request::WaveStart => Self::WaveStart,
            Request::WaveStop => Self::WaveStop,
            Request::WaveShow => Self::WaveShow,
            Request::TriggerDistance { line, spec } => Self::TriggerDistance { line, spec },
            Request::TriggerBand { line, spec } => Self::TriggerBand { line, spec },
            Request::TriggerOnTarget { line } => Self::TriggerOnTarget { line },
            Request::Repetitive { .. }
            | Request::DelayRange { .. }
            | Request::Velocity { .. }
            | Request::QFilter { .. }
            | Request::LearningFilter { .. } => {
                return Err(Rejection::new(
                    Reject::NotApplicable,
                    format!("{} applies to a walking piezo, not to a nanopositioner", kind.name()),
                ));
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_stage_takes_its_own_and_refuses_the_others() {
        let reset = Request::IicReset;
        assert_eq!(NanopositionerRequest::route(reset.clone()), Ok(Routed::Stage(NanopositionerRequest::Reset)));
        let e = WalkingRequest::route(reset).unwrap_err();
        assert_eq!(
            (e.code, e.reason.as_str()),
            (Reject::NotApplicable, "iic-reset applies to nanopositioner profiles")
        );
        let e = NanopositionerRequest::route(Request::Velocity { um_s: 5.0 }).unwrap_err();
        assert_eq!(e.code, Reject::NotApplicable);
        assert!(e.reason.starts_with("velocity applies to a walking piezo"), "{}", e.reason);
        for r in [Request::ClearFault, Request::BlackboxSave, Request::RecordStop, Request::RecordTrigger] {
            assert!(matches!(WalkingRequest::route(r.clone()), Ok(Routed::Loop(_))));
            assert!(matches!(NanopositionerRequest::route(r), Ok(Routed::Loop(_))));
        }
        let setpoint = Request::Setpoint { nm: 10.0, speed_um_s: Some(2.0) };
        assert_eq!(
            NanopositionerRequest::route(setpoint.clone()),
            Ok(Routed::Stage(NanopositionerRequest::Centre { nm: 10.0 }))
        );
        assert_eq!(
            WalkingRequest::route(setpoint),
            Ok(Routed::Stage(WalkingRequest::MoveTo { nm: 10.0, speed_um_s: Some(2.0) }))
        );
    }
}
