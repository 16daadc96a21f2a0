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
    CycleError(hal::ErrorKind),
    NonFiniteReading { what: &'static str },
    EncoderJump { delta_nm: f64, limit_nm: f64 },
    EncoderStuck { cycles: u64 },
    Overruns { consecutive: u64 },
}

impl fmt::Display for FaultReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultReason::EncoderError(k) => write!(f, "encoder error: {}", k.as_str()),
            FaultReason::CapacitiveError(k) => write!(f, "capacitive sensor error: {}", k.as_str()),
            FaultReason::DacError(k) => write!(f, "DAC error: {}", k.as_str()),
            FaultReason::CycleError(k) => write!(f, "process-image cycle error: {}", k.as_str()),
            FaultReason::NonFiniteReading { what } => write!(f, "non-finite reading from the {what}"),
            FaultReason::EncoderJump { delta_nm, limit_nm } => {
                write!(f, "encoder jumped {delta_nm:.1} nm in one cycle (limit {limit_nm:.1} nm)")
            }
            FaultReason::EncoderStuck { cycles } => {
                write!(f, "encoder count unchanged for {cycles} cycles while the legs move")
            }
            FaultReason::Overruns { consecutive } => write!(f, "{consecutive} consecutive cycle overruns"),
        }
    }
}
