//! A compiled wave against what a stage allows: every axis it plays must
//! exist, stay inside its travel, and keep below its speed and
//! acceleration limits, measured on the samples the loop will play
//! (across the wrap from the last point to the first, since a wave
//! repeats). (The longest trial bounds the tables as they are compiled.)

use crate::WaveError;
use crate::compile::Compiled;
use crate::file::AXES;
use crate::limits::{AxisLimits, Limits};

/// Checks `c` against `limits`.
pub fn check(c: Compiled, limits: &Limits) -> Result<Compiled, WaveError> {
    for (i, t) in c.axes.iter().enumerate() {
        if t.is_some() && limits.axes[i].is_none() {
            return Err(WaveError::limit(AXES[i].name(), "the stage has no such axis"));
        }
    }
    for (i, lim) in limits.axes.iter().enumerate() {
        let (Some(lim), Some(x)) = (lim, c.samples(i)) else { continue };
        axis_within(&c, i, &x, lim)?;
    }
    Ok(c)
}

fn axis_within(c: &Compiled, axis: usize, x: &[f64], lim: &AxisLimits) -> Result<(), WaveError> {
    let fs = c.rate_hz;
    let place = |s: usize| c.point_of(axis, s).map_or(String::new(), |(p, t)| t.segment_at(p).to_string());
    let at = |s: usize| format!("at {:.6} s", s as f64 / fs);
    if let Some((s, v)) = x.iter().enumerate().find(|(_, v)| !(lim.min_nm..=lim.max_nm).contains(*v)) {
        return Err(WaveError::limit(
            place(s),
            format!("reaches {v:.1} nm {}, outside the travel {} to {} nm", at(s), lim.min_nm, lim.max_nm),
        ));
    }
    let m = x.len();
    let speed = |s: usize| (x[(s + 1) % m] - x[s]) * fs;
    if let Some(s) = (0..m).find(|&s| speed(s).abs() > lim.max_speed_nm_s) {
        return Err(WaveError::limit(
            place(s),
            format!(
                "moves at {:.4e} nm/s {}, beyond the speed limit {:.4e} nm/s",
                speed(s).abs(),
                at(s),
                lim.max_speed_nm_s
            ),
        ));
    }
    let acceleration = |s: usize| (speed((s + 1) % m) - speed(s)) * fs;
    if let Some(s) = (0..m).find(|&s| acceleration(s).abs() > lim.max_acceleration_nm_s2) {
        return Err(WaveError::limit(
            place((s + 1) % m),
            format!(
                "accelerates at {:.4e} nm/s² {}, beyond the limit {:.4e} nm/s²",
                acceleration(s).abs(),
                at((s + 1) % m),
                lim.max_acceleration_nm_s2
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compile::compile;
    use crate::file::{AxisWave, Periodic, Segment, WaveFile};

    const LIMITS: AxisLimits =
        AxisLimits { min_nm: -1000.0, max_nm: 1000.0, max_speed_nm_s: 1e6, max_acceleration_nm_s2: 1e10 };

    fn wave(segments: Vec<Segment>) -> Compiled {
        let x = AxisWave { offset_nm: 0.0, scale: 1.0, segments };
        let free = Limits { max_period_samples: 100_000, ..limits() };
        compile(&WaveFile { divider: 1, cycles: 0, x: Some(x), y: None, z: None, raster: None }, 10_000.0, &free)
            .unwrap()
    }

    fn limits() -> Limits {
        Limits { axes: [Some(LIMITS), None, None], max_period_samples: 10_000, budget: "the test's" }
    }

    #[test]
    fn a_wave_beyond_the_travel_or_the_speed_is_refused_naming_its_segment() {
        let dwell = Segment::Line { from_nm: 0.0, to_nm: 0.0, duration_s: 0.01 };
        let out = Segment::Sine(Periodic {
            amplitude_nm: 1200.0,
            frequency_hz: 10.0,
            phase_deg: 0.0,
            centre_nm: 0.0,
            duration_s: 0.1,
        });
        let e = check(wave(vec![dwell.clone(), out]), &limits()).unwrap_err().to_string();
        assert!(
            e.starts_with("x segment 2 (sine): reaches ") && e.contains("outside the travel -1000 to 1000 nm"),
            "{e}"
        );
        // 1000 nm in 0.5 ms: 2e6 nm/s.
        let fast = Segment::Line { from_nm: 0.0, to_nm: 1000.0, duration_s: 0.0005 };
        let back = Segment::Line { from_nm: 1000.0, to_nm: 0.0, duration_s: 0.01 };
        let e = check(wave(vec![dwell.clone(), fast, back]), &limits()).unwrap_err().to_string();
        assert!(e.starts_with("x segment 2 (line): moves at 2.0000e6 nm/s at 0.010000 s"), "{e}");
        // Its wrap back to the start is a jump of 1000 nm in one cycle.
        let up = Segment::Line { from_nm: 0.0, to_nm: 500.0, duration_s: 0.01 };
        let e = check(wave(vec![up]), &limits()).unwrap_err().to_string();
        assert!(e.starts_with("x segment 1 (line): moves at 4.9500e6 nm/s at 0.009900 s"), "{e}");
        let c = wave(vec![dwell]);
        let e = check(c, &Limits { axes: [None; 3], ..limits() }).unwrap_err().to_string();
        assert_eq!(e, "x: the stage has no such axis");
    }

    #[test]
    fn a_smooth_ramp_passes_where_a_sharp_turn_exceeds_the_acceleration() {
        let there = Segment::Ramp { from_nm: 0.0, to_nm: 800.0, duration_s: 0.01, smooth_s: 0.002 };
        let back = Segment::Ramp { from_nm: 800.0, to_nm: 0.0, duration_s: 0.01, smooth_s: 0.002 };
        assert!(check(wave(vec![there, back]), &limits()).is_ok());
        let tri = Segment::Triangle(Periodic {
            amplitude_nm: 800.0,
            frequency_hz: 250.0,
            phase_deg: 0.0,
            centre_nm: 0.0,
            duration_s: 0.004,
        });
        let e = check(wave(vec![tri]), &limits()).unwrap_err().to_string();
        assert!(e.starts_with("x segment 1 (triangle): accelerates at 1.6000e10 nm/s² at 0.001000 s"), "{e}");
    }
}
