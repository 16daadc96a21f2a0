//! A wave as numbers, for a command's data array (split over as many
//! commands as it needs by the tool, joined by the daemon). The daemon
//! decodes it itself and then compiles and checks it, so a peer that sends
//! nonsense gets an error naming where the numbers stopped making sense.
//!
//! Layout: `MAGIC, VERSION, divider, cycles, axes`, then per axis
//! `index, offset_nm, scale, segments` and per segment its kind code and
//! fields in the order [`crate::Segment`] declares them (`points`: `dt_s,
//! count, values…`), then `1` and the raster's fields, or `0`.

use crate::WaveError;
use crate::file::{AXES, AxisName, AxisWave, Periodic, Raster, Segment, WaveFile};

/// "WAV" in ASCII: a data array that is not a wave is refused at once.
pub const MAGIC: f64 = 5_718_358.0;
pub const VERSION: f64 = 1.0;

/// The numbers of `w`; a `points` segment must carry its values (not a file name).
pub fn encode(w: &WaveFile) -> Result<Vec<f64>, WaveError> {
    let mut out = vec![MAGIC, VERSION, f64::from(w.divider), w.cycles as f64];
    let axes: Vec<(usize, &AxisWave)> =
        w.axis_waves().into_iter().enumerate().filter_map(|(i, a)| Some((i, a?))).collect();
    out.push(axes.len() as f64);
    for (i, a) in axes {
        out.extend([i as f64, a.offset_nm, a.scale, a.segments.len() as f64]);
        for s in &a.segments {
            match s {
                Segment::Line { from_nm, to_nm, duration_s } => out.extend([1.0, *from_nm, *to_nm, *duration_s]),
                Segment::Ramp { from_nm, to_nm, duration_s, smooth_s } => {
                    out.extend([2.0, *from_nm, *to_nm, *duration_s, *smooth_s])
                }
                Segment::Sine(p) => out.extend(periodic(3.0, p)),
                Segment::Triangle(p) => out.extend(periodic(4.0, p)),
                Segment::Points { values_nm, file, dt_s } => {
                    if let Some(f) = file {
                        return Err(WaveError::Wire(format!(
                            "a points segment names '{f}': read it into values_nm first"
                        )));
                    }
                    out.extend([5.0, *dt_s, values_nm.len() as f64]);
                    out.extend(values_nm);
                }
            }
        }
    }
    match &w.raster {
        None => out.push(0.0),
        Some(r) => out.extend([
            1.0,
            r.fast.index() as f64,
            r.slow.index() as f64,
            f64::from(r.pixels),
            f64::from(r.lines),
            r.width_nm,
            r.height_nm,
            r.centre_nm[0],
            r.centre_nm[1],
            r.pixel_dwell_s,
            r.pulse_width_s,
        ]),
    }
    Ok(out)
}

/// A periodic segment's code and numbers, in its fields' order.
fn periodic(code: f64, p: &Periodic) -> [f64; 6] {
    [code, p.amplitude_nm, p.frequency_hz, p.phase_deg, p.centre_nm, p.duration_s]
}

/// The wave in `data`, every count and code checked; nothing may follow it.
pub fn decode(data: &[f64]) -> Result<WaveFile, WaveError> {
    let mut r = Reader { data, at: 0 };
    if r.next("magic")? != MAGIC {
        return Err(WaveError::Wire("not a wave (its first number is not the wave's mark)".into()));
    }
    let version = r.next("version")?;
    if version != VERSION {
        return Err(WaveError::Wire(format!("version {version}, this piezod reads {VERSION}")));
    }
    let divider = r.whole("divider", u64::from(u32::MAX))? as u32;
    let cycles = r.whole("cycles", 1 << 53)?;
    let mut w = WaveFile { divider, cycles, x: None, y: None, z: None, raster: None };
    for _ in 0..r.whole("the axis count", 3)? {
        let axis = AXES[r.whole("an axis", 2)? as usize];
        let (offset_nm, scale) = (r.next("offset_nm")?, r.next("scale")?);
        let count = r.whole("the segment count", data.len() as u64)?;
        let segments = (0..count).map(|_| r.segment()).collect::<Result<_, _>>()?;
        let slot = match axis {
            AxisName::X => &mut w.x,
            AxisName::Y => &mut w.y,
            AxisName::Z => &mut w.z,
        };
        if slot.replace(AxisWave { offset_nm, scale, segments }).is_some() {
            return Err(WaveError::Wire(format!("axis {} twice", axis.name())));
        }
    }
    if r.whole("the raster flag", 1)? == 1 {
        let fast = AXES[r.whole("the fast axis", 2)? as usize];
        let slow = AXES[r.whole("the slow axis", 2)? as usize];
        let pixels = r.whole("pixels", u64::from(u32::MAX))? as u32;
        let lines = r.whole("lines", u64::from(u32::MAX))? as u32;
        let (width_nm, height_nm) = (r.next("width_nm")?, r.next("height_nm")?);
        let centre_nm = [r.next("centre_nm")?, r.next("centre_nm")?];
        let (pixel_dwell_s, pulse_width_s) = (r.next("pixel_dwell_s")?, r.next("pulse_width_s")?);
        w.raster =
            Some(Raster { fast, slow, pixels, lines, width_nm, height_nm, centre_nm, pixel_dwell_s, pulse_width_s });
    }
    if r.at != data.len() {
        return Err(WaveError::Wire(format!("{} numbers after the wave's end", data.len() - r.at)));
    }
    Ok(w)
}

struct Reader<'a> {
    data: &'a [f64],
    at: usize,
}

impl Reader<'_> {
    fn next(&mut self, what: &str) -> Result<f64, WaveError> {
        let v = *self.data.get(self.at).ok_or_else(|| WaveError::Wire(format!("cut short before {what}")))?;
        self.at += 1;
        Ok(v)
    }

    fn whole(&mut self, what: &str, max: u64) -> Result<u64, WaveError> {
        let v = self.next(what)?;
        if v.fract() != 0.0 || !(0.0..=max as f64).contains(&v) {
            return Err(WaveError::Wire(format!(
                "{what} = {v} (number {}) must be a whole number 0 to {max}",
                self.at
            )));
        }
        Ok(v as u64)
    }

    fn segment(&mut self) -> Result<Segment, WaveError> {
        let kind = self.whole("a segment's kind", 5)?;
        let mut n = |what| self.next(what);
        Ok(match kind {
            1 => Segment::Line { from_nm: n("from_nm")?, to_nm: n("to_nm")?, duration_s: n("duration_s")? },
            2 => Segment::Ramp {
                from_nm: n("from_nm")?,
                to_nm: n("to_nm")?,
                duration_s: n("duration_s")?,
                smooth_s: n("smooth_s")?,
            },
            k @ (3 | 4) => {
                let (amplitude_nm, frequency_hz) = (n("amplitude_nm")?, n("frequency_hz")?);
                let (phase_deg, centre_nm, duration_s) = (n("phase_deg")?, n("centre_nm")?, n("duration_s")?);
                let p = Periodic { amplitude_nm, frequency_hz, phase_deg, centre_nm, duration_s };
                if k == 3 { Segment::Sine(p) } else { Segment::Triangle(p) }
            }
            5 => {
                let dt_s = n("dt_s")?;
                let count = self.whole("the point count", self.data.len() as u64)? as usize;
                if self.at + count > self.data.len() {
                    return Err(WaveError::Wire(format!("cut short in a points segment of {count} values")));
                }
                let values_nm = self.data[self.at..self.at + count].to_vec();
                self.at += count;
                Segment::Points { values_nm, file: None, dt_s }
            }
            k => return Err(WaveError::Wire(format!("segment kind {k} is none of 1 to 5"))),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn every_kind() -> WaveFile {
        let segments = vec![
            Segment::Line { from_nm: 0.0, to_nm: 1.0, duration_s: 0.1 },
            Segment::Ramp { from_nm: 1.0, to_nm: 2.0, duration_s: 0.1, smooth_s: 0.01 },
            Segment::Sine(Periodic {
                amplitude_nm: 3.0,
                frequency_hz: 4.0,
                phase_deg: 5.0,
                centre_nm: 6.0,
                duration_s: 0.2,
            }),
            Segment::Triangle(Periodic {
                amplitude_nm: 7.0,
                frequency_hz: 8.0,
                phase_deg: 9.0,
                centre_nm: 10.0,
                duration_s: 0.3,
            }),
            Segment::Points { values_nm: vec![1.5, 2.5, 3.5], file: None, dt_s: 0.01 },
        ];
        let raster = Raster {
            fast: AxisName::X,
            slow: AxisName::Y,
            pixels: 64,
            lines: 32,
            width_nm: 1.0,
            height_nm: 2.0,
            centre_nm: [3.0, 4.0],
            pixel_dwell_s: 1e-4,
            pulse_width_s: 5e-5,
        };
        let z = AxisWave { offset_nm: -3.0, scale: 0.5, segments };
        WaveFile { divider: 2, cycles: 7, x: None, y: None, z: Some(z), raster: Some(raster) }
    }

    #[test]
    fn every_segment_kind_and_a_raster_come_back_as_they_went() {
        let w = every_kind();
        assert_eq!(decode(&encode(&w).unwrap()).unwrap(), w);
    }

    #[test]
    fn a_cut_short_padded_or_foreign_array_is_refused_with_where() {
        let data = encode(&every_kind()).unwrap();
        for cut in 0..data.len() {
            assert!(decode(&data[..cut]).is_err(), "cut at {cut}");
        }
        let mut long = data.clone();
        long.push(0.0);
        assert_eq!(decode(&long).unwrap_err().to_string(), "wave on the wire: 1 numbers after the wave's end");
        let mut bad = data.clone();
        bad[5] = 1.5;
        assert!(decode(&bad).unwrap_err().to_string().contains("an axis = 1.5 (number 6)"));
        assert!(decode(&[1.0, 2.0]).unwrap_err().to_string().contains("not a wave"));
    }
}
