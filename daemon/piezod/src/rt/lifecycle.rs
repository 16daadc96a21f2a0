//! Why the loop left Active for Fault. The states themselves are the wire
//! enum [`protocol::State`]; the loop (`rt_loop`) makes the transitions.

use std::fmt;

/// Why the loop went to Fault. `Copy` and allocation-free: the RT thread
/// creates it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultReason {
    EncoderError(hal::ErrorKind),
    CapacitiveError(hal::ErrorKind),
    DacError(hal::ErrorKind),
    CycleError(hal::ErrorKind, Option<hal::ErrorSite>),
    NonFiniteReading {
        what: &'static str,
    },
    EncoderJump {
        delta_nm: f64,
        limit_nm: f64,
    },
    EncoderStuck {
        cycles: u64,
    },
    /// |reference − position| beyond the limit (LinuxCNC's FERROR), on
    /// `axis` of a stage with several ("": the stage's one axis).
    FollowingError {
        axis: &'static str,
        error_nm: f64,
        limit_nm: f64,
    },
    /// The stage stands outside its soft travel limits.
    OutsideTravel {
        position_nm: f64,
        min_nm: f64,
        max_nm: f64,
    },
    Overruns {
        consecutive: u64,
    },
    /// One wake-up this many periods late (a stall of the host).
    Late {
        periods: u64,
    },
}

impl FaultReason {
    /// A number per kind of fault, for the flight recorder (0 is none).
    pub fn code(&self) -> u8 {
        match self {
            FaultReason::EncoderError(_) => 1,
            FaultReason::CapacitiveError(_) => 2,
            FaultReason::DacError(_) => 3,
            FaultReason::CycleError(..) => 4,
            FaultReason::NonFiniteReading { .. } => 5,
            FaultReason::EncoderJump { .. } => 6,
            FaultReason::EncoderStuck { .. } => 7,
            FaultReason::FollowingError { .. } => 8,
            FaultReason::OutsideTravel { .. } => 9,
            FaultReason::Overruns { .. } => 10,
            FaultReason::Late { .. } => 11,
        }
    }
}

impl fmt::Display for FaultReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultReason::EncoderError(k) => write!(f, "encoder error: {}", k.as_str()),
            FaultReason::CapacitiveError(k) => write!(f, "capacitive sensor error: {}", k.as_str()),
            FaultReason::DacError(k) => write!(f, "DAC error: {}", k.as_str()),
            FaultReason::CycleError(k, None) => write!(f, "process-image cycle error: {}", k.as_str()),
            FaultReason::CycleError(k, Some(site)) => write!(f, "process-image cycle error: {}: {site}", k.as_str()),
            FaultReason::NonFiniteReading { what } => write!(f, "non-finite reading from the {what}"),
            FaultReason::EncoderJump { delta_nm, limit_nm } => {
                write!(f, "encoder jumped {delta_nm:.1} nm in one cycle (limit {limit_nm:.1} nm)")
            }
            FaultReason::EncoderStuck { cycles } => {
                write!(f, "encoder count unchanged for {cycles} cycles while the legs move")
            }
            FaultReason::FollowingError { axis, error_nm, limit_nm } => {
                let on = if axis.is_empty() { String::new() } else { format!(" of {axis}") };
                write!(f, "following error{on} {error_nm:.1} nm exceeds the limit {limit_nm:.1} nm")
            }
            FaultReason::OutsideTravel { position_nm, min_nm, max_nm } => {
                write!(f, "stage at {position_nm:.1} nm lies outside the travel limits [{min_nm:.1}, {max_nm:.1}] nm")
            }
            FaultReason::Overruns { consecutive } => write!(f, "{consecutive} consecutive cycle overruns"),
            FaultReason::Late { periods } => write!(f, "a wake-up {periods} periods late (the host stalled)"),
        }
    }
}
