//! Device traits of piezod, in the style of embedded-hal 1.0: each device has
//! an associated error type whose [`Error::kind`] maps onto the small
//! [`ErrorKind`] set the daemon's fault handling understands.
//!
//! Traits only; backends (the simulator, EtherCAT, PCIe cards) live in their
//! own crates. A backend works on a cycle-level process image ([`CycleIo`]):
//! inputs are latched at the start of a cycle and read from there, outputs are
//! written during the cycle and committed at its end. That fits a fieldbus
//! frame as well as a simulator that advances its physics by one period.
#![no_std]
#![warn(missing_docs)]

use core::fmt::Debug;

/// What went wrong, as far as fault handling needs to know.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device did not answer in time.
    Timeout,
    /// A value outside what the device can represent or accept.
    OutOfRange,
    /// The device or its link is gone.
    Disconnected,
    /// Data were lost because a cycle came too late.
    Overrun,
    /// Anything else; the backend's error says more.
    Other,
}

impl ErrorKind {
    /// The kind in words, for fault messages.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorKind::Timeout => "timeout",
            ErrorKind::OutOfRange => "out of range",
            ErrorKind::Disconnected => "disconnected",
            ErrorKind::Overrun => "overrun",
            ErrorKind::Other => "other",
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl core::error::Error for ErrorKind {}

/// Where a device error arose and what was seen: fixed-size and
/// `'static`, so the RT thread can carry it into a fault record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorSite {
    /// The device, e.g. `"subdevice 2 (encoder, EL5101)"`.
    pub device: &'static str,
    /// What happened, e.g. `"working counter"`.
    pub what: &'static str,
    /// What was seen and what was expected, when numbers say it.
    pub observed: Option<(i64, i64)>,
}

impl core::fmt::Display for ErrorSite {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.device, self.what)?;
        if let Some((seen, expected)) = self.observed {
            write!(f, " (got {seen}, expected {expected})")?;
        }
        Ok(())
    }
}

/// A backend's error.
pub trait Error: Debug {
    /// What went wrong, in the terms fault handling understands.
    fn kind(&self) -> ErrorKind;
    /// Which device and what was seen, if the backend knows (a fieldbus
    /// names the subdevice).
    fn site(&self) -> Option<ErrorSite> {
        None
    }
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// Declares the error type of a device.
pub trait ErrorType {
    /// The backend's error.
    type Error: Error;
}

/// A device borrowed mutably is the device (as embedded-hal does): a
/// station can drive a stage it does not own.
impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}

/// The cycle of a process image.
pub trait CycleIo: ErrorType {
    /// Called once, on the thread that then runs the cycles, just before
    /// the first: a fieldbus finishes its bring-up here (EtherCAT: SAFE-OP
    /// → OP, which DC terminals grant only to frames in step with SYNC0 and
    /// hold only while they keep coming), so the first cycle follows its
    /// last frame without a gap. Every wrapper forwards it.
    fn start(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
    /// Latches this cycle's inputs (fieldbus: receive the frame; simulator:
    /// sample the sensors at the current instant).
    fn begin_cycle(&mut self) -> Result<(), Self::Error>;
    /// Commits the outputs written during the cycle (fieldbus: send the
    /// frame; simulator: apply them and advance by one period).
    fn end_cycle(&mut self) -> Result<(), Self::Error>;
    /// After a fault, on clear-fault, once per cycle (each after a cycle
    /// that held the outputs safe): brings the device back to where cycles
    /// can run — a fieldbus acknowledges a device's error and asks it back
    /// into operation. `true` once it is there, `false` while on the way
    /// (the loop stays in Fault, outputs safe, and asks again).
    fn recover(&mut self) -> Result<bool, Self::Error> {
        Ok(true)
    }
    /// Whether the inputs the last `begin_cycle` latched are new: `false`
    /// when a fieldbus rode through a lost frame and its inputs are still
    /// those of the frame before (the station holds its estimate and flags
    /// the cycle). A simulator's are always new.
    fn inputs_fresh(&self) -> bool {
        true
    }
    /// How much later (ns; negative: earlier) than one period after this
    /// cycle the next should start, to stay in phase with the device's own
    /// clock (a fieldbus's distributed clock). 0: the host clock leads.
    fn phase_correction_ns(&self) -> i64 {
        0
    }
}

/// Incremental position encoder.
pub trait Encoder: ErrorType {
    /// Latched position in counts.
    fn counts(&mut self) -> Result<i64, Self::Error>;
    /// Length of one count in nm.
    fn nm_per_count(&self) -> f64;
    /// Count at which the index mark was last seen, if the encoder has one.
    fn index_counts(&mut self) -> Result<Option<i64>, Self::Error> {
        Ok(None)
    }
}

/// Capacitive displacement sensor.
pub trait CapacitiveSensor: ErrorType {
    /// Latched displacement in nm.
    fn displacement_nm(&mut self) -> Result<f64, Self::Error>;
    /// Resolution in nm.
    fn resolution_nm(&self) -> f64;
}

/// Most capacitive sensors one [`CapacitiveSensors`] device reads: one per
/// axis of an x-y-z stage.
pub const MAX_SENSOR_CHANNELS: usize = 3;

/// Several capacitive sensors latched in the same cycle, one per axis of a
/// multi-axis stage (channel 0 is x). A stage with one sensor has one channel.
pub trait CapacitiveSensors: ErrorType {
    /// Channels this device reads (1 to [`MAX_SENSOR_CHANNELS`]).
    fn channels(&self) -> usize;
    /// Latched displacement of `channel` in nm; a channel the device does
    /// not have is an `OutOfRange` error.
    fn displacement_nm_at(&mut self, channel: usize) -> Result<f64, Self::Error>;
    /// Resolution of `channel` in nm.
    fn resolution_nm_at(&self, channel: usize) -> f64;
}

/// Number of channels of the piezo waveform DAC.
pub const DAC_CHANNELS: usize = 4;

/// Four-channel piezo waveform DAC.
pub trait PiezoDac: ErrorType {
    /// Sets the four output voltages for this cycle. Values outside
    /// [`limits_v`](Self::limits_v) are an `OutOfRange` error, never clipped
    /// silently: clamping is the controller's job, where it is visible.
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), Self::Error>;
    /// `(min, max)` output voltage.
    fn limits_v(&self) -> (f64, f64);
}

/// Most digital lines one [`DigitalOutputs`] device drives.
pub const MAX_OUTPUT_LINES: u32 = 32;

/// Digital output lines (trigger outputs, scan clocks), written as one bit
/// mask a cycle — bit i is line i — and committed with the cycle's other
/// outputs at [`CycleIo::end_cycle`], so a line changes on the cycle's
/// grid: its timing resolution is one cycle. The shape of embedded-hal's
/// `OutputPin`, for a process image rather than a pin.
pub trait DigitalOutputs: ErrorType {
    /// Lines this device drives (0 to [`MAX_OUTPUT_LINES`]); bits above are ignored.
    fn output_lines(&self) -> u32;
    /// Sets every line for this cycle.
    fn write_lines(&mut self, bits: u32) -> Result<(), Self::Error>;
}

impl<T: CycleIo + ?Sized> CycleIo for &mut T {
    fn start(&mut self) -> Result<(), Self::Error> {
        T::start(self)
    }

    fn begin_cycle(&mut self) -> Result<(), Self::Error> {
        T::begin_cycle(self)
    }

    fn end_cycle(&mut self) -> Result<(), Self::Error> {
        T::end_cycle(self)
    }

    fn recover(&mut self) -> Result<bool, Self::Error> {
        T::recover(self)
    }

    fn inputs_fresh(&self) -> bool {
        T::inputs_fresh(self)
    }

    fn phase_correction_ns(&self) -> i64 {
        T::phase_correction_ns(self)
    }
}

impl<T: Encoder + ?Sized> Encoder for &mut T {
    fn counts(&mut self) -> Result<i64, Self::Error> {
        T::counts(self)
    }

    fn nm_per_count(&self) -> f64 {
        T::nm_per_count(self)
    }

    fn index_counts(&mut self) -> Result<Option<i64>, Self::Error> {
        T::index_counts(self)
    }
}

impl<T: CapacitiveSensor + ?Sized> CapacitiveSensor for &mut T {
    fn displacement_nm(&mut self) -> Result<f64, Self::Error> {
        T::displacement_nm(self)
    }

    fn resolution_nm(&self) -> f64 {
        T::resolution_nm(self)
    }
}

impl<T: CapacitiveSensors + ?Sized> CapacitiveSensors for &mut T {
    fn channels(&self) -> usize {
        T::channels(self)
    }

    fn displacement_nm_at(&mut self, channel: usize) -> Result<f64, Self::Error> {
        T::displacement_nm_at(self, channel)
    }

    fn resolution_nm_at(&self, channel: usize) -> f64 {
        T::resolution_nm_at(self, channel)
    }
}

impl<T: DigitalOutputs + ?Sized> DigitalOutputs for &mut T {
    fn output_lines(&self) -> u32 {
        T::output_lines(self)
    }

    fn write_lines(&mut self, bits: u32) -> Result<(), Self::Error> {
        T::write_lines(self, bits)
    }
}

impl<T: PiezoDac + ?Sized> PiezoDac for &mut T {
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), Self::Error> {
        T::write_volts(self, volts)
    }

    fn limits_v(&self) -> (f64, f64) {
        T::limits_v(self)
    }
}
