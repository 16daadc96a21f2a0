//! [`Tap`]: a device as the station sees it, every call's result noted in
//! an [`IoRecord`] for the flight recorder — the raw values exactly as the
//! backend returned them, before any check. A few stores per call, no
//! allocation; the station takes the record once per cycle.

use hal::{
    CapacitiveSensor, CapacitiveSensors, CycleIo, DAC_CHANNELS, DigitalOutputs, Encoder, ErrorType,
    MAX_SENSOR_CHANNELS, PiezoDac,
};

use crate::rt::{Call, IoRecord, RECOVERING, STALE_INPUTS, status_code};

/// A stage with its calls recorded.
#[derive(Debug, Default)]
pub struct Tap<S> {
    inner: S,
    io: IoRecord,
}

impl<S> Tap<S> {
    pub fn new(inner: S) -> Self {
        Self { inner, io: IoRecord::default() }
    }

    /// The device itself (tests read the simulator's lines through it).
    #[cfg(test)]
    pub fn inner(&self) -> &S {
        &self.inner
    }

    /// What the calls since the last take returned and were given, with
    /// `held`: the outputs the station knows the device took and sent (its
    /// last delivered write, carried over cycles without one).
    #[inline]
    pub fn take(&mut self, held: [f64; DAC_CHANNELS]) -> IoRecord {
        let mut io = core::mem::take(&mut self.io);
        io.volts = held;
        io
    }
}

impl<S: ErrorType> ErrorType for Tap<S> {
    type Error = S::Error;
}

impl<S: CycleIo> CycleIo for Tap<S> {
    /// Before the first cycle, outside any record: a replay starts from
    /// the first cycle's I/O.
    fn start(&mut self) -> Result<(), Self::Error> {
        self.inner.start()
    }

    fn begin_cycle(&mut self) -> Result<(), Self::Error> {
        let r = self.inner.begin_cycle();
        let stale = r.is_ok() && !self.inner.inputs_fresh();
        self.io.call(Call::Begin, if stale { STALE_INPUTS } else { status_code(&r) });
        r
    }

    fn end_cycle(&mut self) -> Result<(), Self::Error> {
        let r = self.inner.end_cycle();
        self.io.call(Call::End, status_code(&r));
        r
    }

    fn recover(&mut self) -> Result<bool, Self::Error> {
        let r = self.inner.recover();
        self.io.call(Call::Recover, if matches!(r, Ok(false)) { RECOVERING } else { status_code(&r) });
        r
    }

    fn inputs_fresh(&self) -> bool {
        self.inner.inputs_fresh()
    }

    fn phase_correction_ns(&self) -> i64 {
        self.inner.phase_correction_ns()
    }
}

impl<S: Encoder> Encoder for Tap<S> {
    fn counts(&mut self) -> Result<i64, Self::Error> {
        let r = self.inner.counts();
        self.io.counts_status = 1 + status_code(&r);
        self.io.counts = *r.as_ref().unwrap_or(&0);
        r
    }

    fn nm_per_count(&self) -> f64 {
        self.inner.nm_per_count()
    }
}

impl<S: CapacitiveSensor> CapacitiveSensor for Tap<S> {
    fn displacement_nm(&mut self) -> Result<f64, Self::Error> {
        let r = self.inner.displacement_nm();
        self.io.sensor_status[0] = 1 + status_code(&r);
        self.io.sensor_nm[0] = *r.as_ref().unwrap_or(&0.0);
        r
    }

    fn resolution_nm(&self) -> f64 {
        self.inner.resolution_nm()
    }
}

impl<S: CapacitiveSensors> CapacitiveSensors for Tap<S> {
    fn channels(&self) -> usize {
        self.inner.channels()
    }

    fn displacement_nm_at(&mut self, channel: usize) -> Result<f64, Self::Error> {
        let r = self.inner.displacement_nm_at(channel);
        if channel < MAX_SENSOR_CHANNELS {
            self.io.sensor_status[channel] = 1 + status_code(&r);
            self.io.sensor_nm[channel] = *r.as_ref().unwrap_or(&0.0);
        }
        r
    }

    fn resolution_nm_at(&self, channel: usize) -> f64 {
        self.inner.resolution_nm_at(channel)
    }
}

impl<S: PiezoDac> PiezoDac for Tap<S> {
    fn write_volts(&mut self, volts: &[f64; DAC_CHANNELS]) -> Result<(), Self::Error> {
        let r = self.inner.write_volts(volts);
        self.io.wrote(volts);
        self.io.call(Call::Write, status_code(&r));
        r
    }

    fn limits_v(&self) -> (f64, f64) {
        self.inner.limits_v()
    }
}

impl<S: DigitalOutputs> DigitalOutputs for Tap<S> {
    fn output_lines(&self) -> u32 {
        self.inner.output_lines()
    }

    fn write_lines(&mut self, bits: u32) -> Result<(), Self::Error> {
        let r = self.inner.write_lines(bits);
        self.io.wrote_lines(bits);
        self.io.call(Call::WriteLines, status_code(&r));
        r
    }
}

/// A station whose device can be given back: a checkpoint restored has
/// none of its own (it is serialised without it).
pub trait SetStage<S> {
    fn set_stage(&mut self, stage: S);
}

/// What a device is, as far as replaying its recorded calls needs: the
/// constants the station reads of it besides the per-cycle values.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DeviceInfo {
    /// The encoder's count length (walking piezo), none without one.
    pub nm_per_count: Option<f64>,
    /// Each capacitive channel's resolution.
    pub resolution_nm: Vec<f64>,
    /// The DAC's output range.
    pub limits_v: (f64, f64),
    /// Digital output lines (0: none; a dump from before they existed).
    #[serde(default)]
    pub output_lines: u32,
}

impl<S: PiezoDac> Tap<S> {
    /// A walking stage's constants.
    pub fn walking_info(&self) -> DeviceInfo
    where
        S: Encoder + CapacitiveSensor,
    {
        let (nm_per_count, resolution) = (self.inner.nm_per_count(), self.inner.resolution_nm());
        DeviceInfo {
            nm_per_count: Some(nm_per_count),
            resolution_nm: vec![resolution],
            limits_v: self.inner.limits_v(),
            output_lines: 0,
        }
    }

    /// A multi-axis stage's constants.
    pub fn axes_info(&self) -> DeviceInfo
    where
        S: CapacitiveSensors + DigitalOutputs,
    {
        let resolution_nm = (0..self.inner.channels()).map(|i| self.inner.resolution_nm_at(i)).collect();
        let output_lines = self.inner.output_lines();
        DeviceInfo { nm_per_count: None, resolution_nm, limits_v: self.inner.limits_v(), output_lines }
    }
}
