//! [`ReplayStage`]: the device of a replay, answering every call with what
//! the recording says the real one answered (the tap's
//! record of it), with the recorded constants; it notes what the replayed
//! station asked that the recording lacks.

use std::sync::{Arc, Mutex, PoisonError};

use hal::{
    CapacitiveSensor, CapacitiveSensors, CycleIo, DAC_CHANNELS, DigitalOutputs, Encoder, ErrorKind, ErrorType, PiezoDac,
};

use super::tap::DeviceInfo;
use crate::rt::{Call, IoRecord, NOT_READ, RECOVERING, STALE_INPUTS, status_kind};

/// One recorded cycle's answers, and what the replay asked that they lack.
#[derive(Debug, Default)]
struct Feed {
    io: IoRecord,
    next_call: usize,
    /// Closed loop: the calls must come in the recorded order.
    strict: bool,
    mismatch: Option<&'static str>,
    /// The last recorded `begin_cycle` brought the inputs of the frame
    /// before (ridden through).
    stale: bool,
}

impl Feed {
    fn call(&mut self, call: Call) -> Result<(), ErrorKind> {
        self.status(call).map(|_| ())
    }

    /// The recorded status of the next `call` (0 where the recording lacks
    /// it, which is noted), as a result.
    fn status(&mut self, call: Call) -> Result<u8, ErrorKind> {
        let found = if self.strict {
            self.io.call_at(self.next_call).filter(|(c, _)| *c == call).map(|(_, s)| (self.next_call, s))
        } else {
            (self.next_call..self.io.n_calls as usize)
                .find_map(|i| self.io.call_at(i).filter(|(c, _)| *c == call).map(|(_, s)| (i, s)))
        };
        match found {
            Some((i, status)) => {
                self.next_call = i + 1;
                if call == Call::Begin {
                    self.stale = status == STALE_INPUTS;
                }
                status_kind(status).map_or(Ok(status), Err)
            }
            None => {
                self.mismatch.get_or_insert("a device call the recording does not have");
                Ok(0)
            }
        }
    }

    fn read<T: Copy>(&mut self, status: u8, value: T) -> Result<T, ErrorKind> {
        if status == NOT_READ {
            self.mismatch.get_or_insert("a read the recording does not have");
            return Ok(value);
        }
        status_kind(status - 1).map_or(Ok(value), Err)
    }
}

/// The device of a replay: the recorded answers, the recorded constants.
#[derive(Debug, Clone, Default)]
pub struct ReplayStage {
    feed: Arc<Mutex<Feed>>,
    info: DeviceInfo,
}

impl ReplayStage {
    /// A device with the constants `info`; `strict`: the calls must come in
    /// the recorded order (closed loop), else each is found where it is.
    pub fn new(strict: bool, info: DeviceInfo) -> Self {
        Self { feed: Arc::new(Mutex::new(Feed { strict, ..Feed::default() })), info }
    }

    /// The next cycle's answers: the recorded `io`.
    pub fn feed_cycle(&self, io: IoRecord) {
        let mut f = self.feed();
        (f.io, f.next_call, f.mismatch) = (io, 0, None);
    }

    /// What the cycle asked that the recording lacks, if anything.
    pub fn mismatch(&self) -> Option<&'static str> {
        self.feed().mismatch
    }

    fn feed(&self) -> std::sync::MutexGuard<'_, Feed> {
        self.feed.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl ErrorType for ReplayStage {
    type Error = ErrorKind;
}

impl CycleIo for ReplayStage {
    fn begin_cycle(&mut self) -> Result<(), ErrorKind> {
        self.feed().call(Call::Begin)
    }

    fn end_cycle(&mut self) -> Result<(), ErrorKind> {
        self.feed().call(Call::End)
    }

    fn recover(&mut self) -> Result<bool, ErrorKind> {
        self.feed().status(Call::Recover).map(|s| s != RECOVERING)
    }

    fn inputs_fresh(&self) -> bool {
        !self.feed().stale
    }
}

impl Encoder for ReplayStage {
    fn counts(&mut self) -> Result<i64, ErrorKind> {
        let mut f = self.feed();
        let (status, counts) = (f.io.counts_status, f.io.counts);
        f.read(status, counts)
    }

    fn nm_per_count(&self) -> f64 {
        self.info.nm_per_count.unwrap_or(1.0)
    }
}

impl CapacitiveSensor for ReplayStage {
    fn displacement_nm(&mut self) -> Result<f64, ErrorKind> {
        self.displacement_nm_at(0)
    }

    fn resolution_nm(&self) -> f64 {
        self.resolution_nm_at(0)
    }
}

impl CapacitiveSensors for ReplayStage {
    fn channels(&self) -> usize {
        self.info.resolution_nm.len()
    }

    fn displacement_nm_at(&mut self, channel: usize) -> Result<f64, ErrorKind> {
        let mut f = self.feed();
        let (Some(&status), Some(&value)) = (f.io.sensor_status.get(channel), f.io.sensor_nm.get(channel)) else {
            return Err(ErrorKind::OutOfRange);
        };
        f.read(status, value)
    }

    fn resolution_nm_at(&self, channel: usize) -> f64 {
        self.info.resolution_nm.get(channel).copied().unwrap_or(0.0)
    }
}

impl PiezoDac for ReplayStage {
    fn write_volts(&mut self, _volts: &[f64; DAC_CHANNELS]) -> Result<(), ErrorKind> {
        self.feed().call(Call::Write)
    }

    fn limits_v(&self) -> (f64, f64) {
        self.info.limits_v
    }
}

impl DigitalOutputs for ReplayStage {
    fn output_lines(&self) -> u32 {
        self.info.output_lines
    }

    fn write_lines(&mut self, _bits: u32) -> Result<(), ErrorKind> {
        self.feed().call(Call::WriteLines)
    }
}
