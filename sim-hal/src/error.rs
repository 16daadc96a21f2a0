use hal::ErrorKind;

/// A simulated device's error: its HAL kind and what caused it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimError {
    pub kind: ErrorKind,
    pub what: &'static str,
}

impl SimError {
    /// An injected `dac-error`: the DAC stops answering.
    pub const DAC_LINK_LOST: SimError = SimError { kind: ErrorKind::Disconnected, what: "DAC link lost" };

    /// `OutOfRange` unless every voltage lies within `(lo, hi)` (NaN never does).
    pub fn check_volts(volts: &[f64], (lo, hi): (f64, f64)) -> Result<(), SimError> {
        if volts.iter().all(|v| (lo..=hi).contains(v)) {
            Ok(())
        } else {
            Err(SimError { kind: ErrorKind::OutOfRange, what: "DAC voltage outside its limits" })
        }
    }
}

impl hal::Error for SimError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

impl core::fmt::Display for SimError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} ({})", self.what, self.kind.as_str())
    }
}
