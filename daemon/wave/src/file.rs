//! The wave file as a user writes it (TOML, read by the tools; the same
//! types travel as numbers, in the wire form). Units are in the names; times are
//! seconds and must be whole cycles of the table (the loop's period times
//! the divider), which the compilation checks.

use serde::{Deserialize, Serialize};

/// The axes a wave may name, in the order of their index.
pub const AXES: [AxisName; 3] = [AxisName::X, AxisName::Y, AxisName::Z];

/// An axis of a stage, as a wave names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AxisName {
    X,
    Y,
    Z,
}

impl AxisName {
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        ["x", "y", "z"][self.index()]
    }
}

/// A wave: per axis its segments, or a raster on two axes, or both (a
/// raster on x and y while z plays segments).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaveFile {
    /// Each point of the table lasts this many loop cycles, linearly
    /// interpolated between points (PI's wave table rate): a slow wave in a
    /// smaller table.
    #[serde(default = "one")]
    pub divider: u32,
    /// Periods played before the wave stops and the stage holds its last
    /// point; 0 plays until stopped.
    #[serde(default)]
    pub cycles: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<AxisWave>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<AxisWave>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z: Option<AxisWave>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raster: Option<Raster>,
}

fn one() -> u32 {
    1
}

fn unit() -> f64 {
    1.0
}

impl WaveFile {
    /// The segment list of each axis that has one, by index.
    pub fn axis_waves(&self) -> [Option<&AxisWave>; 3] {
        [self.x.as_ref(), self.y.as_ref(), self.z.as_ref()]
    }
}

/// One axis's wave: its segments played one after the other, every point
/// multiplied by `scale`, then `offset_nm` added.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisWave {
    #[serde(default)]
    pub offset_nm: f64,
    #[serde(default = "unit")]
    pub scale: f64,
    pub segments: Vec<Segment>,
}

/// One piece of a wave. Each starts where the previous one ended only if
/// the user wrote it so: a jump is a speed the check refuses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Segment {
    /// From one position to another at constant speed (equal: a dwell).
    Line { from_nm: f64, to_nm: f64, duration_s: f64 },
    /// From one position to another with a constant acceleration over
    /// `smooth_s` at each end (a trapezoidal speed profile; 0: a line).
    Ramp { from_nm: f64, to_nm: f64, duration_s: f64, smooth_s: f64 },
    /// `centre + amplitude · sin(2π f t + phase)`.
    Sine(Periodic),
    /// A symmetric triangle of the same form: from the centre rising at
    /// phase 0, the peaks at ± amplitude.
    Triangle(Periodic),
    /// User points `dt_s` apart, linearly interpolated; the segment lasts
    /// `len · dt_s`. In a file, `file` names a text file of one number per
    /// line (or comma-separated) that the tool reads into `values_nm`.
    Points {
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        values_nm: Vec<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        file: Option<String>,
        dt_s: f64,
    },
}

/// A periodic segment's numbers (a sine's or a triangle's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Periodic {
    pub amplitude_nm: f64,
    pub frequency_hz: f64,
    #[serde(default)]
    pub phase_deg: f64,
    #[serde(default)]
    pub centre_nm: f64,
    pub duration_s: f64,
}

impl Segment {
    pub fn kind(&self) -> &'static str {
        match self {
            Segment::Line { .. } => "line",
            Segment::Ramp { .. } => "ramp",
            Segment::Sine(_) => "sine",
            Segment::Triangle(_) => "triangle",
            Segment::Points { .. } => "points",
        }
    }
}

/// A bidirectional raster: the fast axis traces each line from its start
/// at constant speed, a pixel every `pixel_dwell_s`, and retraces in the
/// same time; the slow axis steps one line during each retrace (a raised
/// cosine), up through the image and then back down through it, so two
/// images are one period and nothing flies back. Pixel `i` of a line
/// starts at `centre − width/2 + i · width/pixels`, line `l` at
/// `centre − height/2 + l · height/lines`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Raster {
    #[serde(default = "fast")]
    pub fast: AxisName,
    #[serde(default = "slow")]
    pub slow: AxisName,
    pub pixels: u32,
    pub lines: u32,
    pub width_nm: f64,
    pub height_nm: f64,
    /// The image's centre, fast axis then slow.
    #[serde(default)]
    pub centre_nm: [f64; 2],
    /// Each pixel's time on the trace: whole cycles of the table.
    pub pixel_dwell_s: f64,
    /// How long each clock's pulse stays high: whole cycles, at most a dwell.
    pub pulse_width_s: f64,
}

fn fast() -> AxisName {
    AxisName::X
}

fn slow() -> AxisName {
    AxisName::Y
}
