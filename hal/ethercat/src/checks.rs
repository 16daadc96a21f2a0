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
    fn a_toggle_that_stands_still_goes_stale_after_the_limit() {
        let mut t = Toggle::default();
        assert!(!t.stale(1, 2));
        assert!(!t.stale(1, 2));
        assert!(!t.stale(1, 2));
        assert!(t.stale(1, 2));
        assert!(!t.stale(0, 2), "a flip is fresh");
    }
}
