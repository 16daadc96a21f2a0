//! A raster as tables and scan clocks. The fast axis's table is one line
//! (trace, then retrace); the slow axis's is two images (up, then down),
//! stepping a line during each retrace. The clocks are numbers, not a
//! table: [`ScanClocks::at`] says from the loop cycle since the wave began
//! which of the pixel, line and frame outputs are high, in constant time,
//! so the RT loop needs no memory for them.

use crate::WaveError;
use crate::file::Raster;
use crate::table::{AxisTable, Budget, whole_points};

/// The pixel clock's bit in [`ScanClocks::at`].
pub const PIXEL: u8 = 1;
/// The line clock's: at the start of each trace.
pub const LINE: u8 = 2;
/// The frame clock's: at the start of each image's first trace.
pub const FRAME: u8 = 4;

/// A raster's clocks in loop cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ScanClocks {
    pub pixels: u32,
    pub lines: u32,
    /// Loop cycles per pixel on the trace.
    pub pixel_samples: u32,
    /// How long a pulse stays high, in loop cycles (1 to `pixel_samples`).
    pub width_samples: u32,
}

impl ScanClocks {
    /// Loop cycles of one trace (all its pixels).
    pub fn trace_samples(&self) -> u64 {
        u64::from(self.pixels) * u64::from(self.pixel_samples)
    }

    /// Loop cycles of one line: trace and retrace.
    pub fn line_samples(&self) -> u64 {
        2 * self.trace_samples()
    }

    /// The clocks' outputs (`PIXEL | LINE | FRAME` bits) at loop cycle `s`
    /// since the wave began: a pixel pulse at the start of each pixel of a
    /// trace, a line pulse with the first, a frame pulse with a frame's first.
    pub fn at(&self, s: u64) -> u8 {
        let line = self.line_samples();
        let (line_index, q) = (s / line, s % line);
        let mut bits = 0;
        if q < self.trace_samples() && q % u64::from(self.pixel_samples) < u64::from(self.width_samples) {
            bits |= PIXEL;
        }
        if q < u64::from(self.width_samples) {
            bits |= LINE;
            if line_index.is_multiple_of(u64::from(self.lines)) {
                bits |= FRAME;
            }
        }
        bits
    }

    /// Whether cycle `s` starts a pixel (its rising edge).
    pub fn pixel_starts(&self, s: u64) -> bool {
        let q = s % self.line_samples();
        q < self.trace_samples() && q.is_multiple_of(u64::from(self.pixel_samples))
    }
}

/// The fast axis's table (one line), the slow axis's (two images) when
/// `with_slow`, and the clocks.
pub(crate) fn raster_tables(
    r: &Raster,
    table_hz: f64,
    budget: &Budget,
    with_slow: bool,
) -> Result<(AxisTable, Option<AxisTable>, ScanClocks), WaveError> {
    let place = "raster";
    if r.fast == r.slow {
        return Err(WaveError::invalid(place, format!("fast and slow are both {}", r.fast.name())));
    }
    if !(1..=65_536).contains(&r.pixels) || !(1..=65_536).contains(&r.lines) {
        return Err(WaveError::invalid(place, "pixels and lines must be 1 to 65536"));
    }
    for (field, v) in [("width_nm", r.width_nm), ("height_nm", r.height_nm)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(WaveError::invalid(place, format!("{field} = {v} must be ≥ 0")));
        }
    }
    if r.centre_nm.iter().any(|c| !c.is_finite()) {
        return Err(WaveError::invalid(place, "centre_nm must be numbers"));
    }
    let pixel_points = whole_points(place, "pixel_dwell_s", r.pixel_dwell_s, table_hz)?;
    let divider = budget.divider();
    let loop_hz = table_hz * f64::from(divider);
    let width = whole_points(place, "pulse_width_s", r.pulse_width_s, loop_hz)?;
    let pixel_samples = pixel_points * divider as usize;
    if width > pixel_samples {
        return Err(WaveError::invalid(
            place,
            format!("pulse_width_s = {} s is longer than a pixel's dwell", r.pulse_width_s),
        ));
    }
    let trace = r.pixels as usize * pixel_points;
    let images = if with_slow { 2 * r.lines as usize * 2 * trace } else { 2 * trace };
    budget.holds(place, images)?;
    let clocks = ScanClocks {
        pixels: r.pixels,
        lines: r.lines,
        pixel_samples: u32::try_from(pixel_samples)
            .map_err(|_| WaveError::invalid(place, "pixel_dwell_s is too long"))?,
        width_samples: width as u32,
    };
    let (w, start) = (r.width_nm, r.centre_nm[0] - r.width_nm / 2.0);
    let fast: Vec<f64> = (0..2 * trace)
        .map(|k| {
            let k = if k < trace { k } else { 2 * trace - k };
            start + w * k as f64 / trace as f64
        })
        .collect();
    let lines = r.lines as usize;
    let pitch = r.height_nm / lines as f64;
    let bottom = r.centre_nm[1] - r.height_nm / 2.0;
    // Line j of two images: up through the rows, then down.
    let row = |j: usize| {
        let j = j % (2 * lines);
        if j < lines { j } else { 2 * lines - 1 - j }
    };
    let slow_points = if with_slow { 2 * lines * 2 * trace } else { 0 };
    let slow: Vec<f64> = (0..slow_points)
        .map(|k| {
            let (j, q) = (k / (2 * trace), k % (2 * trace));
            let (from, to) = (row(j) as f64, row(j + 1) as f64);
            // The step is a raised cosine over the retrace.
            let s = q.saturating_sub(trace) as f64 / trace as f64;
            bottom + pitch * (from + (to - from) * (1.0 - (std::f64::consts::PI * s).cos()) / 2.0)
        })
        .collect();
    let name = |axis: &str, role: &str| vec![(usize::MAX, format!("raster {role} axis {axis}"))];
    let fast = AxisTable { points_nm: fast, ends: name(r.fast.name(), "fast") };
    let slow = with_slow.then(|| AxisTable { points_nm: slow, ends: name(r.slow.name(), "slow") });
    Ok((fast, slow, clocks))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compile::compile;
    use crate::file::{AxisName, WaveFile};
    use crate::limits::{AxisLimits, Limits};

    fn limits(max_period_samples: usize, y: bool) -> Limits {
        let free = AxisLimits { min_nm: -1e9, max_nm: 1e9, max_speed_nm_s: 1e12, max_acceleration_nm_s2: 1e18 };
        Limits { axes: [Some(free), y.then_some(free), Some(free)], max_period_samples, budget: "the test's" }
    }

    fn raster(pixels: u32, lines: u32) -> WaveFile {
        let r = Raster {
            fast: AxisName::X,
            slow: AxisName::Y,
            pixels,
            lines,
            width_nm: 6400.0,
            height_nm: 3200.0,
            centre_nm: [100.0, -50.0],
            pixel_dwell_s: 3.0 / 20_000.0,
            pulse_width_s: 1.0 / 20_000.0,
        };
        WaveFile { divider: 1, cycles: 0, x: None, y: None, z: None, raster: Some(r) }
    }

    #[test]
    fn every_pixel_pulse_lands_on_its_pixels_start_and_every_line_on_its_row() {
        let c = compile(&raster(8, 4), 20_000.0, &limits(1 << 20, true)).unwrap();
        let clocks = c.clocks.unwrap();
        let (x, y) = (c.samples(0).unwrap(), c.samples(1).unwrap());
        assert_eq!(x.len(), 2 * 4 * 2 * 8 * 3, "two images of 4 lines, trace and retrace of 8 pixels of 3 cycles");
        let (mut pixels, mut lines, mut frames) = (0, 0, 0);
        for (s, (&x, &y)) in x.iter().zip(&y).enumerate() {
            let bits = clocks.at(s as u64);
            if bits & LINE != 0 && (s == 0 || clocks.at(s as u64 - 1) & LINE == 0) {
                lines += 1;
            }
            if bits & FRAME != 0 && (s == 0 || clocks.at(s as u64 - 1) & FRAME == 0) {
                frames += 1;
            }
            if clocks.pixel_starts(s as u64) {
                assert_ne!(bits & PIXEL, 0);
                let i = pixels % 8;
                assert!((x - (100.0 - 3200.0 + i as f64 * 800.0)).abs() < 1e-9, "pixel {i} at {x}");
                let l = lines - 1;
                let row = if l % 8 < 4 { l % 8 } else { 7 - l % 8 };
                assert!((y - (-50.0 - 1600.0 + row as f64 * 800.0)).abs() < 1e-9, "line {l} at {y}");
                pixels += 1;
            }
            // The pixel pulse is one cycle wide.
            assert_eq!(bits & PIXEL != 0, clocks.pixel_starts(s as u64));
        }
        assert_eq!((pixels, lines, frames), (2 * 4 * 8, 2 * 4, 2));
    }

    #[test]
    fn a_pulse_longer_than_a_dwell_or_a_dwell_of_part_cycles_is_refused() {
        let mut w = raster(8, 4);
        w.raster.as_mut().unwrap().pulse_width_s = 4.0 / 20_000.0;
        assert!(
            compile(&w, 20_000.0, &limits(1 << 20, true))
                .unwrap_err()
                .to_string()
                .contains("longer than a pixel's dwell")
        );
        w.raster.as_mut().unwrap().pixel_dwell_s = 2.5 / 20_000.0;
        assert!(compile(&w, 20_000.0, &limits(1 << 20, true)).unwrap_err().to_string().contains("pixel_dwell_s"));
        let e = compile(&raster(256, 256), 20_000.0, &limits(100_000, true)).unwrap_err().to_string();
        assert!(e.contains("beyond the stage's longest trial of 100000 (the test's)"), "{e}");
        // Without y, a period is one line.
        let c = compile(&raster(256, 256), 20_000.0, &limits(100_000, false)).unwrap();
        assert_eq!((c.period_samples(), c.axes[1].is_none()), (2 * 256 * 3, true));
        assert!(c.notes[0].contains("the stage has no y"), "{:?}", c.notes);
    }
}
