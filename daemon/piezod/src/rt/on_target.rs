//! On target, as PI, Aerotech and nPoint mean it ("on target", "in
//! position"): an axis whose reference has held still, and whose measured
//! position has stayed within a window of it, for a settling time. Worked
//! out on the RT thread from each Active cycle's sample, for every axis the
//! stage has: the bits go into the sample's flags (so telemetry and the
//! data recorder carry them, `FLAG_ON_TARGET_X << axis`) and into
//! [`OnTargetShared::bits`] for the status. A moving reference (a ramp, a
//! triangle, a wave) is never on target; a cycle outside the window starts
//! the settling time over. The settling time is counted in the loop's
//! cycles (`sample.k`), not in wake-up times, so a late wake-up cannot move
//! the flag by a cycle and a nanopositioner's on-target trigger line, which
//! runs the same [`Settling`], agrees with it cycle for cycle. The window
//! and settling time of each axis are atomics the IPC thread sets (the
//! profile's at start, then requests), read each cycle: nothing the
//! stage's outputs depend on (the trigger line gets its copy through the
//! change queue), so a replay of the flight recorder is unaffected.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use protocol::messages::{FLAG_ON_TARGET_X, TelemetrySample};

/// Axes the stage may have.
const AXES: usize = 3;

/// Each axis's window and settling time, and the latest bits.
#[derive(Debug, Default)]
pub struct OnTargetShared {
    axes: AtomicU32,
    /// The loop's rate, f64 bits (Hz).
    rate_hz: AtomicU64,
    /// f64 bits, nm and s.
    window_nm: [AtomicU64; AXES],
    settle_s: [AtomicU64; AXES],
    /// The settling time in whole cycles (rounded up), what the rule counts.
    settle_cycles: [AtomicU32; AXES],
    /// Bit i: axis i on target after the latest cycle (0 outside Active).
    pub bits: AtomicU32,
}

impl OnTargetShared {
    /// The stage's axes, each with `window_nm` and `settle_s` (the
    /// profile's), at the loop's `rate_hz`.
    pub fn configure(&self, axes: usize, window_nm: f64, settle_s: f64, rate_hz: f64) {
        self.axes.store(axes.min(AXES) as u32, Ordering::Relaxed);
        self.rate_hz.store(rate_hz.to_bits(), Ordering::Relaxed);
        for axis in 0..AXES {
            self.set(axis, window_nm, settle_s);
        }
    }

    /// One axis's window and settling time (checked by the caller: finite, > 0 and ≥ 0).
    pub fn set(&self, axis: usize, window_nm: f64, settle_s: f64) {
        if axis < AXES {
            self.window_nm[axis].store(window_nm.to_bits(), Ordering::Relaxed);
            self.settle_s[axis].store(settle_s.to_bits(), Ordering::Relaxed);
            let rate_hz = f64::from_bits(self.rate_hz.load(Ordering::Relaxed));
            self.settle_cycles[axis].store(settle_cycles(settle_s, rate_hz), Ordering::Relaxed);
        }
    }

    /// The stage's axes.
    pub fn axes(&self) -> usize {
        self.axes.load(Ordering::Relaxed) as usize
    }

    /// Axis `axis`'s window (nm) and settling time (s).
    pub fn settings(&self, axis: usize) -> (f64, f64) {
        let axis = axis.min(AXES - 1);
        let window = f64::from_bits(self.window_nm[axis].load(Ordering::Relaxed));
        (window, f64::from_bits(self.settle_s[axis].load(Ordering::Relaxed)))
    }
}

/// A settling time in the loop's cycles: at least `settle_s`.
pub fn settle_cycles(settle_s: f64, rate_hz: f64) -> u32 {
    // The tolerance keeps 0.01 s × 20 kHz at 200 cycles despite rounding.
    (settle_s * rate_hz - 1e-6).ceil().max(0.0) as u32
}

/// One axis's rule: since when its position has stayed inside the window
/// of a still reference. Also what a nanopositioner's on-target trigger
/// output runs (in cycles rather than nanoseconds), so line and flag agree.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Settling {
    inside_since: Option<i64>,
    last_r_nm: f64,
}

impl Default for Settling {
    fn default() -> Self {
        Self { inside_since: None, last_r_nm: f64::NAN }
    }
}

impl Settling {
    /// At time `t` (in the unit of `settle`), reference `r_nm` and
    /// position `y_nm`: whether the axis is on target.
    #[inline]
    pub fn step(&mut self, t: i64, r_nm: f64, y_nm: f64, window_nm: f64, settle: i64) -> bool {
        let still = r_nm == self.last_r_nm;
        self.last_r_nm = r_nm;
        if still && (r_nm - y_nm).abs() <= window_nm {
            let since = *self.inside_since.get_or_insert(t);
            t - since >= settle
        } else {
            self.inside_since = None;
            false
        }
    }
}

/// The RT thread's side: each axis's [`Settling`], in cycles.
#[derive(Debug, Clone, Copy, Default)]
pub struct OnTarget {
    axes: [Settling; AXES],
}

impl OnTarget {
    /// Sets `sample`'s on-target flags and publishes them.
    #[inline]
    pub fn update(&mut self, sample: &mut TelemetrySample, shared: &OnTargetShared) {
        let mut bits = 0;
        for axis in 0..shared.axes() {
            let a = sample.axis(axis);
            let window = f64::from_bits(shared.window_nm[axis].load(Ordering::Relaxed));
            let settle = i64::from(shared.settle_cycles[axis].load(Ordering::Relaxed));
            if self.axes[axis].step(sample.k as i64, a.r_nm, a.y_nm, window, settle) {
                bits |= 1 << axis;
            }
        }
        sample.flags |= bits * FLAG_ON_TARGET_X;
        shared.bits.store(bits, Ordering::Relaxed);
    }

    /// A cycle that controlled nothing (Fault, Stopping): no axis is on
    /// target, and the settling time starts over.
    #[inline]
    pub fn clear(&mut self, shared: &OnTargetShared) {
        *self = Self::default();
        shared.bits.store(0, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(k: u64, r: f64, y: f64) -> TelemetrySample {
        TelemetrySample { k, r_nm: r, y_nm: y, ..TelemetrySample::default() }
    }

    #[test]
    fn on_target_after_the_settling_time_inside_the_window_of_a_still_reference() {
        let shared = OnTargetShared::default();
        // 1 ms at 10 kHz: 10 cycles.
        shared.configure(1, 10.0, 1e-3, 10_000.0);
        let mut t = OnTarget::default();
        let mut run = |k: u64, r: f64, y: f64| {
            let mut s = sample(k, r, y);
            t.update(&mut s, &shared);
            s.flags & FLAG_ON_TARGET_X != 0
        };
        // The reference moves: never on target, however close.
        assert!(!run(0, 0.0, 0.0) && !run(1, 1.0, 1.0) && !run(2, 2.0, 2.0));
        // Still from cycle 3 on, inside: on target 10 cycles after the first inside cycle.
        assert!(!run(3, 2.0, 5.0));
        assert!(!run(12, 2.0, -7.9));
        assert!(run(13, 2.0, 11.9));
        // A cycle outside starts the settling over.
        assert!(!run(14, 2.0, 12.5));
        assert!(!run(15, 2.0, 2.0));
        assert!(run(25, 2.0, 2.0));
        assert_eq!(shared.bits.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn each_axis_on_its_own_window_and_a_held_cycle_clears_them() {
        let shared = OnTargetShared::default();
        shared.configure(3, 1.0, 0.0, 20_000.0);
        shared.set(2, 100.0, 0.0);
        assert_eq!(shared.settings(2), (100.0, 0.0));
        assert_eq!((settle_cycles(0.01, 20_000.0), settle_cycles(1e-4 / 3.0, 20_000.0)), (200, 1));
        let mut t = OnTarget::default();
        let mut s = sample(0, 0.0, 0.5);
        s.more_axes[0].r_nm = 0.0;
        s.more_axes[0].y_nm = 5.0; // outside y's 1 nm
        s.more_axes[1].y_nm = 50.0; // inside z's 100 nm
        t.update(&mut s, &shared); // the first cycle: no reference before it
        let mut s2 = s;
        s2.k = 1;
        t.update(&mut s2, &shared);
        assert_eq!(s2.flags, FLAG_ON_TARGET_X | protocol::messages::FLAG_ON_TARGET_Z);
        t.clear(&shared);
        assert_eq!(shared.bits.load(Ordering::Relaxed), 0);
        let mut s3 = TelemetrySample { flags: 0, ..s2 };
        t.update(&mut s3, &shared);
        assert_eq!(s3.flags & FLAG_ON_TARGET_X, 0, "the reference's history starts over");
    }
}
