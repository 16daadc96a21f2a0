//! A wave file made into tables: per axis one period of points at the
//! table's rate (the loop's over the divider), scale and offset applied,
//! with where each segment ends so a limit can name it; and a raster's
//! scan clocks. Every number is checked before anything is allocated, and
//! no table may exceed `max_points`.

use crate::WaveError;
use crate::file::{AXES, Periodic, Segment, WaveFile};
use crate::limits::Limits;
use crate::raster::{ScanClocks, raster_tables};
use crate::table::{AxisTable, Budget, whole_points};

/// A wave ready to play: tables by axis index (x, y, z), the scan clocks
/// of a raster, and how it is clocked and repeated.
#[derive(Debug, Clone, PartialEq)]
pub struct Compiled {
    pub rate_hz: f64,
    pub divider: u32,
    pub cycles: u64,
    pub axes: [Option<AxisTable>; 3],
    pub clocks: Option<ScanClocks>,
    /// What the compilation or the check changed and the user should hear.
    pub notes: Vec<String>,
}

impl Compiled {
    /// Loop cycles of one period: the longest table's, every other table
    /// repeating a whole number of times in it.
    pub fn period_samples(&self) -> usize {
        self.axes.iter().flatten().map(|t| t.points_nm.len()).max().unwrap_or(0) * self.divider as usize
    }

    /// Axis `axis` over one period at the loop's rate: linear between
    /// points, the last towards the first (the wave repeats), a shorter
    /// table repeated.
    pub fn samples(&self, axis: usize) -> Option<Vec<f64>> {
        let t = self.axes.get(axis)?.as_ref()?;
        let (d, m) = (self.divider as usize, t.points_nm.len());
        let sample = |s: usize| {
            let p = (s / d) % m;
            let frac = (s % d) as f64 / d as f64;
            let (a, b) = (t.points_nm[p], t.points_nm[(p + 1) % m]);
            a + (b - a) * frac
        };
        Some((0..self.period_samples()).map(sample).collect())
    }

    /// The table point loop cycle `s` of the period plays on `axis` (for naming its segment).
    pub fn point_of(&self, axis: usize, s: usize) -> Option<(usize, &AxisTable)> {
        let t = self.axes.get(axis)?.as_ref()?;
        Some(((s / self.divider as usize) % t.points_nm.len(), t))
    }
}

/// The wave `file` at a loop of `rate_hz` for a stage with `limits`: no
/// period longer than its longest trial, and only the axes it has. A raster's
/// slow axis on a stage without it is left out (its lines are then the
/// fast axis's periods: a line scanner under another slow stage), said in
/// a note; segments for an axis the stage lacks are refused.
pub fn compile(file: &WaveFile, rate_hz: f64, limits: &Limits) -> Result<Compiled, WaveError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(WaveError::invalid("rate", format!("{rate_hz} Hz is not a loop rate")));
    }
    if !(1..=1_000_000).contains(&file.divider) {
        return Err(WaveError::invalid("divider", format!("{} must be 1 to 1000000", file.divider)));
    }
    let table_hz = rate_hz / file.divider as f64;
    let present = limits.axes.map(|a| a.is_some());
    let budget = Budget::new(file.divider, limits);
    let mut axes: [Option<AxisTable>; 3] = Default::default();
    let (mut clocks, mut notes) = (None, Vec::new());
    if let Some(raster) = &file.raster {
        let (fast, slow) = (raster.fast, raster.slow);
        if !present[fast.index()] {
            return Err(WaveError::limit("raster", format!("the stage has no {} for its fast axis", fast.name())));
        }
        let with_slow = present[slow.index()];
        if !with_slow {
            notes.push(format!(
                "the stage has no {}: the raster plays its fast axis only, one line a period",
                slow.name()
            ));
        }
        let (fast_table, slow_table, c) = raster_tables(raster, table_hz, &budget, with_slow)?;
        axes[fast.index()] = Some(fast_table);
        axes[slow.index()] = slow_table;
        clocks = Some(c);
    }
    for (i, wave) in file.axis_waves().into_iter().enumerate() {
        let Some(wave) = wave else { continue };
        let name = AXES[i].name();
        if !present[i] {
            return Err(WaveError::limit(name, "the stage has no such axis"));
        }
        if axes[i].is_some() || file.raster.as_ref().is_some_and(|r| r.slow.index() == i) {
            return Err(WaveError::invalid(
                name,
                "the raster plays this axis: give it segments or the raster, not both",
            ));
        }
        finite(name, "offset_nm", wave.offset_nm)?;
        finite(name, "scale", wave.scale)?;
        if wave.segments.is_empty() {
            return Err(WaveError::invalid(name, "no segments"));
        }
        let mut t = AxisTable { points_nm: Vec::new(), ends: Vec::new() };
        for (j, seg) in wave.segments.iter().enumerate() {
            let place = format!("{name} segment {} ({})", j + 1, seg.kind());
            let n = segment_points(seg, table_hz, &place)?;
            budget.holds(&place, t.points_nm.len().saturating_add(n))?;
            t.points_nm.extend((0..n).map(|k| wave.offset_nm + wave.scale * segment_value(seg, k, n, table_hz)));
            t.ends.push((t.points_nm.len(), place));
        }
        axes[i] = Some(t);
    }
    let compiled = Compiled { rate_hz, divider: file.divider, cycles: file.cycles, axes, clocks, notes };
    whole_repeats(&compiled)?;
    Ok(compiled)
}

/// Every table repeats a whole number of times in the longest.
fn whole_repeats(c: &Compiled) -> Result<(), WaveError> {
    let longest = c.period_samples() / c.divider as usize;
    if longest == 0 {
        return Err(WaveError::invalid("wave", "names no axis and no raster"));
    }
    for (i, t) in c.axes.iter().enumerate() {
        if let Some(t) = t
            && !longest.is_multiple_of(t.points_nm.len())
        {
            return Err(WaveError::invalid(
                AXES[i].name(),
                format!(
                    "lasts {} s but the wave's period is {} s: every axis must repeat a whole number of times in it",
                    seconds(t.points_nm.len(), c),
                    seconds(longest, c)
                ),
            ));
        }
    }
    Ok(())
}

fn seconds(points: usize, c: &Compiled) -> f64 {
    points as f64 * c.divider as f64 / c.rate_hz
}

fn finite(place: &str, field: &str, v: f64) -> Result<(), WaveError> {
    if v.is_finite() { Ok(()) } else { Err(WaveError::invalid(place, format!("{field} = {v} is not a number"))) }
}

/// How many table points the segment lasts; its numbers checked.
fn segment_points(seg: &Segment, table_hz: f64, place: &str) -> Result<usize, WaveError> {
    let duration = |d: f64| whole_points(place, "duration_s", d, table_hz);
    match *seg {
        Segment::Line { from_nm, to_nm, duration_s } => {
            finite(place, "from_nm", from_nm)?;
            finite(place, "to_nm", to_nm)?;
            duration(duration_s)
        }
        Segment::Ramp { from_nm, to_nm, duration_s, smooth_s } => {
            finite(place, "from_nm", from_nm)?;
            finite(place, "to_nm", to_nm)?;
            if !(smooth_s.is_finite() && smooth_s >= 0.0 && 2.0 * smooth_s <= duration_s) {
                return Err(WaveError::invalid(
                    place,
                    format!("smooth_s = {smooth_s} must be 0 to half of duration_s"),
                ));
            }
            duration(duration_s)
        }
        Segment::Sine(Periodic { amplitude_nm, frequency_hz, phase_deg, centre_nm, duration_s })
        | Segment::Triangle(Periodic { amplitude_nm, frequency_hz, phase_deg, centre_nm, duration_s }) => {
            if !(amplitude_nm.is_finite() && amplitude_nm >= 0.0) {
                return Err(WaveError::invalid(place, format!("amplitude_nm = {amplitude_nm} must be ≥ 0")));
            }
            if !(frequency_hz.is_finite() && frequency_hz > 0.0 && frequency_hz <= table_hz / 2.0) {
                return Err(WaveError::invalid(
                    place,
                    format!("frequency_hz = {frequency_hz} must be > 0 and at most half the table's {table_hz} Hz"),
                ));
            }
            finite(place, "phase_deg", phase_deg)?;
            finite(place, "centre_nm", centre_nm)?;
            duration(duration_s)
        }
        Segment::Points { ref values_nm, ref file, dt_s } => {
            if let Some(f) = file {
                return Err(WaveError::invalid(
                    place,
                    format!("names the file '{f}': the tool reads it into values_nm"),
                ));
            }
            if values_nm.is_empty() {
                return Err(WaveError::invalid(place, "no values_nm"));
            }
            if let Some((k, v)) = values_nm.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(WaveError::invalid(place, format!("value {} is {v}", k + 1)));
            }
            let step = whole_points(place, "dt_s", dt_s, table_hz)?;
            step.checked_mul(values_nm.len()).ok_or_else(|| WaveError::invalid(place, "too many points"))
        }
    }
}

/// Point `k` of `n` of the segment, before scale and offset.
fn segment_value(seg: &Segment, k: usize, n: usize, table_hz: f64) -> f64 {
    let t = k as f64 / table_hz;
    match *seg {
        Segment::Line { from_nm, to_nm, .. } => from_nm + (to_nm - from_nm) * k as f64 / n as f64,
        Segment::Ramp { from_nm, to_nm, duration_s, smooth_s } => ramp(from_nm, to_nm, duration_s, smooth_s, t),
        Segment::Sine(Periodic { amplitude_nm, frequency_hz, phase_deg, centre_nm, .. }) => {
            centre_nm + amplitude_nm * (std::f64::consts::TAU * frequency_hz * t + phase_deg.to_radians()).sin()
        }
        Segment::Triangle(Periodic { amplitude_nm, frequency_hz, phase_deg, centre_nm, .. }) => {
            centre_nm + amplitude_nm * triangle((frequency_hz * t + phase_deg / 360.0).rem_euclid(1.0))
        }
        Segment::Points { ref values_nm, .. } => {
            let step = n / values_nm.len();
            let (i, frac) = (k / step, (k % step) as f64 / step as f64);
            // The last value holds for its dt_s.
            let next = values_nm.get(i + 1).copied().unwrap_or(values_nm[i]);
            values_nm[i] + (next - values_nm[i]) * frac
        }
    }
}

/// A unit triangle over one period: 0 rising, 1 at a quarter, −1 at three quarters.
fn triangle(p: f64) -> f64 {
    if p < 0.25 {
        4.0 * p
    } else if p < 0.75 {
        2.0 - 4.0 * p
    } else {
        4.0 * p - 4.0
    }
}

/// A move with a constant acceleration over `ts` at each end and a constant
/// speed between; `ts = 0` is a line.
fn ramp(from: f64, to: f64, duration: f64, ts: f64, t: f64) -> f64 {
    let v = (to - from) / (duration - ts);
    if ts == 0.0 {
        return from + v * t;
    }
    let a = v / ts;
    if t < ts {
        from + a * t * t / 2.0
    } else if t <= duration - ts {
        from + v * ts / 2.0 + v * (t - ts)
    } else {
        to - a * (duration - t) * (duration - t) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::file::AxisWave;

    use crate::limits::AxisLimits;

    fn limits(max_period_samples: usize) -> Limits {
        let free = AxisLimits { min_nm: -1e9, max_nm: 1e9, max_speed_nm_s: 1e12, max_acceleration_nm_s2: 1e18 };
        Limits { axes: [Some(free); 3], max_period_samples, budget: "the test's" }
    }

    fn one_axis(segments: Vec<Segment>, divider: u32) -> WaveFile {
        let x = AxisWave { offset_nm: 100.0, scale: 2.0, segments };
        WaveFile { divider, cycles: 0, x: Some(x), y: None, z: None, raster: None }
    }

    #[test]
    fn segments_follow_each_other_with_scale_and_offset() {
        let w = one_axis(
            vec![
                Segment::Line { from_nm: 0.0, to_nm: 10.0, duration_s: 0.001 },
                Segment::Sine(Periodic {
                    amplitude_nm: 5.0,
                    frequency_hz: 250.0,
                    phase_deg: 90.0,
                    centre_nm: 10.0,
                    duration_s: 0.004,
                }),
            ],
            1,
        );
        let c = compile(&w, 10_000.0, &limits(1000)).unwrap();
        let x = &c.axes[0].as_ref().unwrap().points_nm;
        assert_eq!(x.len(), 50);
        assert_eq!(x[0], 100.0);
        assert!((x[5] - (100.0 + 2.0 * 5.0)).abs() < 1e-12, "half way up the line");
        assert!((x[10] - (100.0 + 2.0 * 15.0)).abs() < 1e-9, "the sine starts at its peak (phase 90°)");
        assert!((x[30] - (100.0 + 2.0 * 5.0)).abs() < 1e-9, "half a period later: its trough");
        assert_eq!(c.axes[0].as_ref().unwrap().segment_at(12), "x segment 2 (sine)");
        assert_eq!(c.period_samples(), 50);
    }

    #[test]
    fn a_ramp_accelerates_and_arrives_with_zero_speed() {
        let w = one_axis(vec![Segment::Ramp { from_nm: 0.0, to_nm: 900.0, duration_s: 0.01, smooth_s: 0.001 }], 1);
        let x: Vec<f64> = compile(&w, 100_000.0, &limits(10_000)).unwrap().axes[0]
            .take()
            .unwrap()
            .points_nm
            .iter()
            .map(|v| (v - 100.0) / 2.0)
            .collect();
        assert_eq!(x.len(), 1000);
        let speed = |k: usize| (x[k + 1] - x[k]) * 100_000.0;
        assert!(speed(0) < 0.01 * speed(500), "starts from rest");
        assert!((speed(500) - 900.0 / 0.009).abs() < 1.0, "cruises at D / (T − ts)");
        assert!((x[999] - 900.0).abs() < 0.01 && speed(998) < 0.02 * speed(500), "arrives at rest");
    }

    #[test]
    fn the_divider_interpolates_between_points_and_wraps_to_the_first() {
        let w = one_axis(vec![Segment::Points { values_nm: vec![0.0, 10.0], file: None, dt_s: 0.001 }], 4);
        let c = compile(&w, 4000.0, &limits(100)).unwrap();
        assert_eq!(c.axes[0].as_ref().unwrap().points_nm, vec![100.0, 120.0]);
        assert_eq!(c.samples(0).unwrap(), vec![100.0, 105.0, 110.0, 115.0, 120.0, 115.0, 110.0, 105.0]);
    }

    #[test]
    fn lengths_that_are_not_whole_points_or_too_long_are_refused_by_segment() {
        let w = one_axis(vec![Segment::Line { from_nm: 0.0, to_nm: 1.0, duration_s: 0.00015 }], 1);
        let e = compile(&w, 10_000.0, &limits(100)).unwrap_err().to_string();
        assert!(e.starts_with("x segment 1 (line): duration_s = 0.00015 s is 1.5000 points"), "{e}");
        let w = one_axis(vec![Segment::Line { from_nm: 0.0, to_nm: 1.0, duration_s: 1e9 }], 1);
        let e = compile(&w, 10_000.0, &limits(100)).unwrap_err().to_string();
        assert!(e.contains("beyond the stage's longest trial of 100 (the test's)"), "{e}");
        let mut w = one_axis(vec![Segment::Line { from_nm: 0.0, to_nm: 1.0, duration_s: 0.001 }], 1);
        w.y = Some(AxisWave {
            offset_nm: 0.0,
            scale: 1.0,
            segments: vec![Segment::Line { from_nm: 0.0, to_nm: 0.0, duration_s: 0.0003 }],
        });
        let e = compile(&w, 10_000.0, &limits(100)).unwrap_err().to_string();
        assert!(e.starts_with("y: lasts 0.0003 s but the wave's period is 0.001 s"), "{e}");
    }
}
