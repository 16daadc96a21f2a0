use super::FilterError;

/// Integer delay line with a fixed capacity and a delay that may vary per
/// sample up to that capacity (the memory loop of repetitive control).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct DelayLine {
    buf: Vec<f64>,
    /// Index of the most recently pushed sample.
    head: usize,
    delay: usize,
}

impl DelayLine {
    /// A line delaying by `delay_samples`, able to hold up to
    /// `max_delay_samples` of history (`delay_samples ≤ max_delay_samples`).
    pub fn new(delay_samples: usize, max_delay_samples: usize) -> Result<Self, FilterError> {
        if delay_samples > max_delay_samples {
            return Err(FilterError::Invalid {
                what: "delay line",
                reason: format!("delay {delay_samples} samples exceeds capacity {max_delay_samples}"),
            });
        }
        Ok(Self { buf: vec![0.0; max_delay_samples + 1], head: 0, delay: delay_samples })
    }

    /// The bytes [`new`](Self::new) allocates for `max_delay_samples`.
    pub const fn bytes(max_delay_samples: usize) -> u64 {
        (max_delay_samples as u64 + 1) * size_of::<f64>() as u64
    }

    pub fn max_delay_samples(&self) -> usize {
        self.buf.len() - 1
    }

    pub fn delay_samples(&self) -> usize {
        self.delay
    }

    /// Stores `x` as the newest sample.
    #[inline]
    pub fn push(&mut self, x: f64) {
        self.head += 1;
        if self.head == self.buf.len() {
            self.head = 0;
        }
        self.buf[self.head] = x;
    }

    /// The sample pushed `d` pushes ago (`d = 0`: the newest). `d` is clamped
    /// to the capacity, so a bad delay gives the oldest sample, not a panic.
    #[inline]
    pub fn delayed(&self, d: usize) -> f64 {
        let len = self.buf.len();
        let d = d.min(len - 1);
        let idx = if self.head >= d { self.head - d } else { self.head + len - d };
        self.buf[idx]
    }

    /// Pushes `x` and returns the input from `delay_samples()` steps ago.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        self.push(x);
        self.delayed(self.delay)
    }

    pub fn reset(&mut self) {
        self.reset_to(0.0);
    }

    /// History as if `x` had been pushed for ever.
    pub fn reset_to(&mut self, x: f64) {
        self.buf.fill(x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_by_the_configured_samples() {
        let mut d = DelayLine::new(3, 5).unwrap();
        let out: Vec<f64> = (1..=8).map(|k| d.step(k as f64)).collect();
        assert_eq!(out, [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(d.delayed(0), 8.0);
        assert_eq!(d.delayed(5), 3.0);
        assert_eq!(d.delayed(99), 3.0, "clamped to capacity");
    }

    #[test]
    fn zero_delay_passes_through() {
        let mut d = DelayLine::new(0, 0).unwrap();
        assert_eq!(d.step(7.0), 7.0);
    }

    #[test]
    fn rejects_delay_beyond_capacity() {
        assert!(DelayLine::new(6, 5).is_err());
        let line = DelayLine::new(0, 5).unwrap();
        assert_eq!(
            DelayLine::bytes(5),
            (line.buf.capacity() * size_of::<f64>()) as u64,
            "bytes states what new allocates"
        );
    }
}
