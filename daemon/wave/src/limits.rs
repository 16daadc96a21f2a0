//! What a stage allows a wave: per axis its travel, speed and
//! acceleration, and the longest period its buffers hold.

/// One axis's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    pub min_nm: f64,
    pub max_nm: f64,
    pub max_speed_nm_s: f64,
    pub max_acceleration_nm_s2: f64,
}

/// A stage's limits: per axis index its own (`None`: the stage lacks it),
/// and the longest period it can play, in loop cycles, with the setting
/// that says so (for the message).
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    pub axes: [Option<AxisLimits>; 3],
    pub max_period_samples: usize,
    pub budget: &'static str,
}
