//! The loop's sample rate and what follows from it: the period, and how
//! many cycles a time holds. Read from the profile in one place
//! (`Config::rate`) and passed on, so every part of the daemon turns
//! seconds into cycles by the same rule.

/// The rate the RT loop runs at. Within its bound (`loop.sample_rate_hz`,
/// 100 Hz … 100 kHz) once the profile's check passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rate {
    hz: f64,
}

impl Rate {
    /// The rate of a loop at `hz` (a profile's, or a dump header's).
    pub const fn from_hz(hz: f64) -> Self {
        Self { hz }
    }

    pub fn hz(self) -> f64 {
        self.hz
    }

    pub fn period_s(self) -> f64 {
        1.0 / self.hz
    }

    /// The period to the nanosecond, as the RT thread's clock counts it.
    pub fn period_ns(self) -> i64 {
        (1e9 / self.hz).round() as i64
    }

    /// Cycles that last `seconds`, to the nearest: how long a ramp, a
    /// timeout or a step is.
    pub fn cycles(self, seconds: f64) -> u64 {
        (seconds * self.hz).round() as u64
    }

    /// Samples a buffer needs to hold `seconds`: rounded up, never short.
    pub fn samples_in(self, seconds: f64) -> usize {
        (seconds * self.hz).ceil() as usize
    }

    /// The time of cycle `k` since the loop started.
    pub fn time_s(self, k: u64) -> f64 {
        k as f64 / self.hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_round_and_buffers_round_up() {
        let r = Rate::from_hz(20_000.0);
        assert_eq!(r.period_ns(), 50_000);
        assert_eq!(r.cycles(0.1), 2000);
        assert_eq!(r.cycles(1.00004), 20_001);
        assert_eq!(r.samples_in(1.00001), 20_001);
        assert_eq!(Rate::from_hz(3000.0).period_ns(), 333_333);
        assert_eq!(r.time_s(30_000), 1.5);
    }
}
