/// Bins of 1 µs, as cyclictest's histogram.
pub const BINS_US: usize = 1000;

/// Latency histogram measured as cyclictest defines wake-up latency: wake
/// time minus the programmed absolute deadline. 1 µs bins up to 1 ms, an
/// overflow bin, the exact maximum. The bins live on the heap, allocated at
/// construction (8 KB would crowd the RT thread's stack); recording and
/// [`reset`](Self::reset) never allocate.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    bins: Box<[u64]>,
    overflow: u64,
    count: u64,
    max_ns: i64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self { bins: vec![0; BINS_US].into_boxed_slice(), overflow: 0, count: 0, max_ns: 0 }
    }
}

impl LatencyHistogram {
    #[inline]
    pub fn record(&mut self, ns: i64) {
        let ns = ns.max(0);
        let us = (ns / 1000) as usize;
        match self.bins.get_mut(us) {
            Some(b) => *b += 1,
            None => self.overflow += 1,
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn max_us(&self) -> f64 {
        self.max_ns as f64 / 1000.0
    }

    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    /// Upper edge (µs) of the bin holding quantile `q` (0..1); samples in the
    /// overflow bin report the maximum.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (us, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return (us + 1) as f64;
            }
        }
        self.max_us()
    }

    pub fn reset(&mut self) {
        self.bins.fill(0);
        self.overflow = 0;
        self.count = 0;
        self.max_ns = 0;
    }

    /// Non-empty bins as `(µs, count)`, for reports.
    pub fn nonzero_bins(&self) -> impl Iterator<Item = (usize, u64)> + '_ {
        self.bins.iter().enumerate().filter(|(_, n)| **n > 0).map(|(us, &n)| (us, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_overflow() {
        let mut h = LatencyHistogram::default();
        for i in 0..100 {
            h.record(i * 1000 + 500); // 0.5 µs, 1.5 µs, … 99.5 µs
        }
        h.record(5_000_000);
        assert_eq!(h.count(), 101);
        assert_eq!(h.quantile_us(0.5), 51.0);
        assert_eq!(h.overflow(), 1);
        assert_eq!(h.max_us(), 5000.0);
        assert_eq!(h.quantile_us(1.0), 5000.0);
        h.record(-3);
        assert_eq!(h.nonzero_bins().next(), Some((0, 2)));
    }
}
