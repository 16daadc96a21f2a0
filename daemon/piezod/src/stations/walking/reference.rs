//! The walking piezo's reference: a ramp at a velocity, or a move to a
//! target at a speed that then holds there. It starts where the stage
//! stands (as a move from rest does) and every change continues from where
//! the reference stands, so it never jumps.

use crate::config::Rate;

/// What the reference does from `k_start` on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
enum Segment {
    Ramp { velocity_nm_s: f64 },
    Move { target_nm: f64, speed_nm_s: f64 },
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct MotionReference {
    ts_s: f64,
    /// Soft travel limits: r never leaves them.
    travel_nm: (f64, f64),
    /// r at `k_start`; `None` until the first measurement (or a restart).
    from_nm: Option<f64>,
    k_start: u64,
    segment: Segment,
}

impl MotionReference {
    /// A ramp at `velocity_nm_s` that stops at the travel limits `travel_nm`.
    pub fn ramp(velocity_nm_s: f64, rate: Rate, travel_nm: (f64, f64)) -> Self {
        Self { ts_s: rate.period_s(), travel_nm, from_nm: None, k_start: 0, segment: Segment::Ramp { velocity_nm_s } }
    }

    /// The unlimited r at `k` from the anchor `from`.
    fn unlimited(&self, k: u64, from: f64) -> f64 {
        let t = k.saturating_sub(self.k_start) as f64 * self.ts_s;
        match self.segment {
            Segment::Ramp { velocity_nm_s } => from + velocity_nm_s * t,
            Segment::Move { target_nm, speed_nm_s } => {
                let span = target_nm - from;
                from + span.signum() * (speed_nm_s * t).min(span.abs())
            }
        }
    }

    /// r at sample `k`, held at the travel limits; the first call (after a
    /// restart) anchors it at `y_nm`.
    #[inline]
    pub fn at(&mut self, k: u64, y_nm: f64) -> f64 {
        let from = *self.from_nm.get_or_insert(y_nm);
        self.unlimited(k, from).clamp(self.travel_nm.0, self.travel_nm.1)
    }

    /// Whether r is held at a travel limit at `k` (it wants to go beyond).
    #[inline]
    pub fn at_limit(&self, k: u64) -> bool {
        self.from_nm.is_some_and(|from| {
            let r = self.unlimited(k, from);
            r <= self.travel_nm.0 || r >= self.travel_nm.1
        }) && self.velocity_unlimited(k) != 0.0
    }

    /// dr/dt at sample `k`: 0 once a move has arrived or a limit holds it.
    #[inline]
    pub fn velocity_nm_s(&self, k: u64) -> f64 {
        if self.at_limit(k) { 0.0 } else { self.velocity_unlimited(k) }
    }

    fn velocity_unlimited(&self, k: u64) -> f64 {
        match self.segment {
            Segment::Ramp { velocity_nm_s } => velocity_nm_s,
            Segment::Move { target_nm, speed_nm_s } => {
                let from = self.from_nm.unwrap_or(target_nm);
                let t = k.saturating_sub(self.k_start) as f64 * self.ts_s;
                if speed_nm_s * t < (target_nm - from).abs() { (target_nm - from).signum() * speed_nm_s } else { 0.0 }
            }
        }
    }

    /// Whether r is anchored (a measurement since the start or a restart).
    pub fn anchored(&self) -> bool {
        self.from_nm.is_some()
    }

    fn continue_from(&mut self, k: u64, segment: Segment) {
        if let Some(from) = self.from_nm {
            // `at` with a known anchor ignores the measurement; a ramp held
            // at a limit continues from the limit.
            self.from_nm = Some(self.at(k, from));
        }
        self.k_start = k;
        self.segment = segment;
    }

    pub fn set_velocity(&mut self, k: u64, velocity_nm_s: f64) {
        self.continue_from(k, Segment::Ramp { velocity_nm_s });
    }

    pub fn move_to(&mut self, k: u64, target_nm: f64, speed_nm_s: f64) {
        self.continue_from(k, Segment::Move { target_nm, speed_nm_s: speed_nm_s.abs() });
    }

    /// Re-anchor at the next measurement (after a fault), same segment.
    pub fn restart(&mut self, k: u64) {
        self.from_nm = None;
        self.k_start = k;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramps_from_the_stage_and_continues_without_a_jump() {
        let mut r = MotionReference::ramp(1000.0, Rate::from_hz(1000.0), (-1e9, 1e9));
        assert_eq!(r.at(0, 50.0), 50.0);
        assert_eq!(r.at(10, 999.0), 60.0, "anchored once");
        r.set_velocity(10, -2000.0);
        assert_eq!(r.at(10, 0.0), 60.0);
        assert_eq!(r.at(15, 0.0), 50.0);
    }

    #[test]
    fn a_move_arrives_and_holds() {
        let mut r = MotionReference::ramp(1000.0, Rate::from_hz(1000.0), (-1e9, 1e9));
        r.at(0, 0.0);
        r.move_to(0, -5.0, 1000.0);
        assert_eq!(r.velocity_nm_s(2), -1000.0);
        assert_eq!(r.at(2, 0.0), -2.0);
        assert_eq!(r.at(5, 0.0), -5.0);
        assert_eq!(r.at(500, 0.0), -5.0);
        assert_eq!(r.velocity_nm_s(500), 0.0);
    }

    #[test]
    fn a_ramp_stops_at_the_travel_limit_and_holds() {
        let mut r = MotionReference::ramp(1000.0, Rate::from_hz(1000.0), (-100.0, 20.0));
        assert_eq!(r.at(0, 0.0), 0.0);
        assert!(!r.at_limit(10) && r.velocity_nm_s(10) == 1000.0);
        assert_eq!(r.at(20, 0.0), 20.0);
        assert_eq!(r.at(500, 0.0), 20.0, "held at the limit");
        assert!(r.at_limit(500));
        assert_eq!(r.velocity_nm_s(500), 0.0);
        r.set_velocity(500, -1000.0);
        assert!(!r.at_limit(501), "moving back inside is free");
        assert_eq!(r.at(510, 0.0), 10.0, "continues from the limit, not from where the ramp would be");
    }
}
