//! On target, as PI, Aerotech and nPoint mean it ("on target", "in
//! position"): an axis whose reference has held still, and whose measured
//! position has stayed within a window of it, for a settling time. Worked
//! out on the RT thread from each Active cycle's sample, for every axis the
//! stage has: the bits go into the sample's flags (so telemetry and the
//! data recorder carry them, `FLAG_ON_TARGET_X << axis`) and into
//! [`OnTargetShared::bits`] for the status. A moving reference (a ramp, a
//! triangle, a wave) is never on target; a cycle outside the window starts
//! the settling time over. The window and settling time of each axis are
//! atomics the IPC thread sets (the profile's at start, then requests),
//! read each cycle: nothing the stage's outputs depend on, so a replay of
//! the flight recorder is unaffected.

use std::sync::atomic::{AtomicI64, AtomicU32, AtomicU64, Ordering};

use protocol::messages::{FLAG_ON_TARGET_X, TelemetrySample};

/// Axes the stage may have.
const AXES: usize = 3;

/// Each axis's window and settling time, and the latest bits.
#[derive(Debug, Default)]
pub struct OnTargetShared {
    axes: AtomicU32,
    /// f64 bits, nm.
    window_nm: [AtomicU64; AXES],
    settle_ns: [AtomicI64; AXES],
    /// Bit i: axis i on target after the latest cycle (0 outside Active).
    pub bits: AtomicU32,
}

impl OnTargetShared {
    /// The stage's axes, each with `window_nm` and `settle_s` (the profile's).
    pub fn configure(&self, axes: usize, window_nm: f64, settle_s: f64) {
        self.axes.store(axes.min(AXES) as u32, Ordering::Relaxed);
        for axis in 0..AXES {
            self.set(axis, window_nm, settle_s);
        }
    }

    /// One axis's window and settling time (checked by the caller: finite, > 0 and ≥ 0).
    pub fn set(&self, axis: usize, window_nm: f64, settle_s: f64) {
        if axis < AXES {
            self.window_nm[axis].store(window_nm.to_bits(), Ordering::Relaxed);
            self.settle_ns[axis].store((settle_s * 1e9).round() as i64, Ordering::Relaxed);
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
        (window, self.settle_ns[axis].load(Ordering::Relaxed) as f64 * 1e-9)
    }
}

/// The RT thread's side: since when each axis has been inside its window.
#[derive(Debug, Clone, Copy)]
pub struct OnTarget {
    inside_since_ns: [Option<i64>; AXES],
    last_r_nm: [f64; AXES],
}

impl Default for OnTarget {
    fn default() -> Self {
        Self { inside_since_ns: [None; AXES], last_r_nm: [f64::NAN; AXES] }
    }
}

impl OnTarget {
    /// Sets `sample`'s on-target flags and publishes them.
    #[inline]
    pub fn update(&mut self, sample: &mut TelemetrySample, shared: &OnTargetShared) {
        let mut bits = 0;
        for axis in 0..shared.axes() {
            let a = sample.axis(axis);
            let window = f64::from_bits(shared.window_nm[axis].load(Ordering::Relaxed));
            let settle_ns = shared.settle_ns[axis].load(Ordering::Relaxed);
            let still = a.r_nm == self.last_r_nm[axis];
            self.last_r_nm[axis] = a.r_nm;
            if still && (a.r_nm - a.y_nm).abs() <= window {
                let since = *self.inside_since_ns[axis].get_or_insert(sample.t_ns);
                if sample.t_ns - since >= settle_ns {
                    bits |= 1 << axis;
                }
            } else {
                self.inside_since_ns[axis] = None;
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

    fn sample(t_ns: i64, r: f64, y: f64) -> TelemetrySample {
        TelemetrySample { t_ns, r_nm: r, y_nm: y, ..TelemetrySample::default() }
    }

    #[test]
    fn on_target_after_the_settling_time_inside_the_window_of_a_still_reference() {
        let shared = OnTargetShared::default();
        shared.configure(1, 10.0, 1e-3);
        let mut t = OnTarget::default();
        let mut run = |t_ns: i64, r: f64, y: f64| {
            let mut s = sample(t_ns, r, y);
            t.update(&mut s, &shared);
            s.flags & FLAG_ON_TARGET_X != 0
        };
        // The reference moves: never on target, however close.
        assert!(!run(0, 0.0, 0.0) && !run(100_000, 1.0, 1.0) && !run(200_000, 2.0, 2.0));
        // Still from 300 µs on, inside: on target 1 ms after the first inside cycle.
        assert!(!run(300_000, 2.0, 5.0));
        assert!(!run(1_200_000, 2.0, -7.9));
        assert!(run(1_300_000, 2.0, 11.9));
        // A cycle outside starts the settling over.
        assert!(!run(1_400_000, 2.0, 12.5));
        assert!(!run(1_500_000, 2.0, 2.0));
        assert!(run(2_500_000, 2.0, 2.0));
        assert_eq!(shared.bits.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn each_axis_on_its_own_window_and_a_held_cycle_clears_them() {
        let shared = OnTargetShared::default();
        shared.configure(3, 1.0, 0.0);
        shared.set(2, 100.0, 0.0);
        assert_eq!(shared.settings(2), (100.0, 0.0));
        let mut t = OnTarget::default();
        let mut s = sample(0, 0.0, 0.5);
        s.more_axes[0].r_nm = 0.0;
        s.more_axes[0].y_nm = 5.0; // outside y's 1 nm
        s.more_axes[1].y_nm = 50.0; // inside z's 100 nm
        t.update(&mut s, &shared); // the first cycle: no reference before it
        let mut s2 = s;
        s2.t_ns = 50_000;
        t.update(&mut s2, &shared);
        assert_eq!(s2.flags, FLAG_ON_TARGET_X | protocol::messages::FLAG_ON_TARGET_Z);
        t.clear(&shared);
        assert_eq!(shared.bits.load(Ordering::Relaxed), 0);
        let mut s3 = TelemetrySample { flags: 0, ..s2 };
        t.update(&mut s3, &shared);
        assert_eq!(s3.flags & FLAG_ON_TARGET_X, 0, "the reference's history starts over");
    }
}
