use std::fmt;

/// The daemon's lifecycle (as ros2_control's managed nodes, with a fault state).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum State {
    /// Config not yet loaded or rejected.
    Unconfigured = 0,
    /// Designed and checked, hardware open, outputs safe, loop not yet running.
    Inactive = 1,
    /// The loop controls the stage.
    Active = 2,
    /// A fault drove the outputs safe; the reason is kept. Left by restart
    /// (a clear-fault command comes with the IPC services).
    Fault = 3,
    /// Ramping the outputs to their safe values before exit.
    Stopping = 4,
}

impl State {
    pub fn from_u8(v: u8) -> State {
        match v {
            1 => State::Inactive,
            2 => State::Active,
            3 => State::Fault,
            4 => State::Stopping,
            _ => State::Unconfigured,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            State::Unconfigured => "unconfigured",
            State::Inactive => "inactive",
            State::Active => "active",
            State::Fault => "fault",
            State::Stopping => "stopping",
        }
    }
}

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
