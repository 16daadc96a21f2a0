//! The per-cycle checks that need memory: a TxPDO toggle that must move,
//! and the DC time that must stay consistent with the host clock.

/// A TxPDO toggle's history: cycles it has stood still.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Toggle {
    last: Option<u8>,
    pub(crate) still: u32,
}

impl Toggle {
    /// Whether the inputs are stale after this cycle's toggle `bit`.
    pub(crate) fn stale(&mut self, bit: u8, limit: u32) -> bool {
        if self.last == Some(bit) {
            self.still += 1;
        } else {
            self.still = 0;
        }
        self.last = Some(bit);
        self.still > limit
    }
}

/// Lost or late frames: how many in a row, and how many in the last second
/// (ten buckets of a tenth of a second each, so the count is exact to a
/// tenth and costs no allocation).
#[derive(Debug, Clone, Copy)]
pub(crate) struct MissedFrames {
    in_row: u32,
    buckets: [u32; 10],
    bucket: usize,
    cycles_in_bucket: u32,
    cycles_per_bucket: u32,
}

/// A miss one too many.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Breach {
    /// This many in a row.
    InRow(u32),
    /// This many within the last second.
    PerSecond(u32),
}

impl MissedFrames {
    /// For a loop of `cycles_per_s` cycles a second.
    pub(crate) fn new(cycles_per_s: u32) -> Self {
        MissedFrames {
            in_row: 0,
            buckets: [0; 10],
            bucket: 0,
            cycles_in_bucket: 0,
            cycles_per_bucket: (cycles_per_s / 10).max(1),
        }
    }

    /// A frame came back.
    pub(crate) fn passed(&mut self) {
        self.in_row = 0;
        self.tick();
    }

    /// A frame was lost or late: `Ok` rides through it, `Err` is one too
    /// many (in a row beyond `max_in_row`, or within the second beyond
    /// `max_per_s`).
    pub(crate) fn missed(&mut self, max_in_row: u32, max_per_s: u32) -> Result<(), Breach> {
        self.in_row += 1;
        self.buckets[self.bucket] += 1;
        self.tick();
        let in_second = self.buckets.iter().sum();
        if self.in_row > max_in_row {
            Err(Breach::InRow(self.in_row))
        } else if in_second > max_per_s {
            Err(Breach::PerSecond(in_second))
        } else {
            Ok(())
        }
    }

    fn tick(&mut self) {
        self.cycles_in_bucket += 1;
        if self.cycles_in_bucket >= self.cycles_per_bucket {
            self.bucket = (self.bucket + 1) % self.buckets.len();
            self.buckets[self.bucket] = 0;
            self.cycles_in_bucket = 0;
        }
    }
}

/// Where DC system time − host clock lies, as far as the cycles so far tell.
/// Each cycle gives an interval, [dc − after, dc − before] (the reference
/// clock was read while the frame was out); successive intervals must
/// overlap, widened by the clocks' drift per cycle and the tolerance. No
/// estimate is involved, so a slow or preempted exchange only widens its own
/// interval and is never a false fault; a jump or a stopped clock is caught.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct DcWindow {
    window: Option<(i64, i64)>,
}

impl DcWindow {
    /// Takes this cycle's interval; `Err(off)` when it lies `off` ns beyond
    /// the tolerance of the window so far (the window restarts from it).
    pub(crate) fn check(&mut self, lo_k: i64, hi_k: i64, drift_ns: i64, tolerance_ns: i64) -> Result<(), i64> {
        let Some((lo, hi)) = self.window else {
            self.window = Some((lo_k, hi_k));
            return Ok(());
        };
        let (lo, hi) = (lo - drift_ns, hi + drift_ns);
        let off = if lo_k > hi {
            lo_k - hi
        } else if hi_k < lo {
            hi_k - lo
        } else {
            0
        };
        if off.abs() > tolerance_ns {
            self.window = Some((lo_k, hi_k));
            return Err(off);
        }
        let (nlo, nhi) = (lo.max(lo_k), hi.min(hi_k));
        self.window = Some(if nlo <= nhi { (nlo, nhi) } else { (lo_k, hi_k) });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dc_jump_beyond_the_tolerance_is_caught_and_a_slow_exchange_is_not() {
        let mut w = DcWindow::default();
        assert!(w.check(100, 200, 10, 1000).is_ok());
        // A slow exchange: a wide interval that still overlaps.
        assert!(w.check(-5000, 150, 10, 1000).is_ok());
        // 1 ms later than anything seen: a jump.
        // The window is now [90, 150]; widened by the drift, [80, 160].
        assert_eq!(w.check(1_000_300, 1_000_400, 10, 1000), Err(1_000_300 - 160));
    }

    #[test]
    fn two_missed_frames_in_a_row_ride_through_and_a_third_or_too_many_in_a_second_do_not() {
        let mut m = MissedFrames::new(4000);
        assert_eq!(m.missed(2, 40), Ok(()));
        assert_eq!(m.missed(2, 40), Ok(()));
        assert_eq!(m.missed(2, 40), Err(Breach::InRow(3)));
        let mut m = MissedFrames::new(4000);
        // One in every 50 cycles: 80 a second, never two in a row.
        let mut first = None;
        for k in 0..4000 {
            if k % 50 == 0 {
                if let Err(b) = m.missed(2, 40) {
                    first = first.or(Some((k, b)));
                }
            } else {
                m.passed();
            }
        }
        assert_eq!(first, Some((2000, Breach::PerSecond(41))));
        // Spread over more than a second, the old ones age out.
        let mut m = MissedFrames::new(4000);
        for k in 0..40_000 {
            if k % 200 == 0 {
                assert_eq!(m.missed(2, 40), Ok(()), "cycle {k}: 20 a second");
            } else {
                m.passed();
            }
        }
    }

    #[test]
    fn a_toggle_that_stands_still_goes_stale_after_the_limit() {
        let mut t = Toggle::default();
        assert!(!t.stale(1, 2));
        assert!(!t.stale(1, 2));
        assert!(!t.stale(1, 2));
        assert!(t.stale(1, 2));
        assert!(!t.stale(0, 2), "a flip is fresh");
    }
}
