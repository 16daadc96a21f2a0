//! A compiled wave's building blocks, shared by the segments and the
//! raster: an axis's table with its segments' names, the memory budget a
//! table must fit, and a time as whole table points.

use crate::WaveError;
use crate::limits::Limits;

/// One axis's table: one period of points, `divider` loop cycles apart.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisTable {
    pub points_nm: Vec<f64>,
    /// Each segment's end (a point index, exclusive) and its name, in order.
    pub ends: Vec<(usize, String)>,
}

impl AxisTable {
    /// The segment point `p` of the table belongs to.
    pub fn segment_at(&self, p: usize) -> &str {
        self.ends.iter().find(|(end, _)| p < *end).or(self.ends.last()).map_or("", |(_, name)| name.as_str())
    }
}

/// The most points a table may have: a period within the stage's longest trial.
pub(crate) struct Budget<'a> {
    points: usize,
    divider: u32,
    limits: &'a Limits,
}

impl<'a> Budget<'a> {
    /// Tables of a wave clocked at `divider` loop cycles a point, within `limits`.
    pub(crate) fn new(divider: u32, limits: &'a Limits) -> Self {
        Self { points: limits.max_period_samples / divider as usize, divider, limits }
    }

    pub(crate) fn divider(&self) -> u32 {
        self.divider
    }

    pub(crate) fn holds(&self, place: &str, points: usize) -> Result<(), WaveError> {
        if points <= self.points {
            return Ok(());
        }
        let cycles = points.saturating_mul(self.divider as usize);
        Err(WaveError::limit(
            place,
            format!(
                "one period would be {cycles} cycles or more, beyond the stage's longest trial of {} ({})",
                self.limits.max_period_samples, self.limits.budget
            ),
        ))
    }
}

/// `seconds` as a whole, positive number of table points.
pub(crate) fn whole_points(place: &str, field: &str, seconds: f64, table_hz: f64) -> Result<usize, WaveError> {
    let points = seconds * table_hz;
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(WaveError::invalid(place, format!("{field} = {seconds} s must be > 0")));
    }
    if (points - points.round()).abs() > 1e-6 * points.max(1.0) || points.round() < 1.0 {
        return Err(WaveError::invalid(
            place,
            format!("{field} = {seconds} s is {points:.4} points of 1/{table_hz} s: it must be a whole number of them"),
        ));
    }
    if points > usize::MAX as f64 / 2.0 {
        return Err(WaveError::invalid(place, format!("{field} = {seconds} s is too long")));
    }
    Ok(points.round() as usize)
}
