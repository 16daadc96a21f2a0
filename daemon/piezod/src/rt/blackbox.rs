//! The flight recorder's RT half: one fixed-size [`CycleRecord`] per cycle,
//! in every state, pushed into a preallocated ring of its own (separate
//! from telemetry, which is lossy by design). A writer thread above drains
//! it; when the ring is full the record is not waited for: the recording
//! marks itself incomplete from that cycle on, so a dump never claims a
//! history it lacks.

use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_queue::ArrayQueue;
use hal::{DAC_CHANNELS, ErrorKind, MAX_SENSOR_CHANNELS};

/// Most process-image calls (`begin_cycle`, `end_cycle`, `write_volts`,
/// `write_lines`) one cycle makes: a control cycle (4), a fault's safe hold
/// in the same cycle (4) and a late wake-up's (4).
pub const IO_CALLS: usize = 12;

/// Which process-image call an [`IoRecord::calls`] entry is (high nibble).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Call {
    Begin = 1,
    End = 2,
    Write = 3,
    /// `CycleIo::recover` after a cleared fault.
    Recover = 4,
    /// `DigitalOutputs::write_lines`.
    WriteLines = 5,
}

impl Call {
    fn from_code(code: u8) -> Option<Self> {
        match code >> 4 {
            1 => Some(Call::Begin),
            2 => Some(Call::End),
            3 => Some(Call::Write),
            4 => Some(Call::Recover),
            5 => Some(Call::WriteLines),
            _ => None,
        }
    }
}

/// A HAL result as one byte: 0 ok, else the error's kind (1 timeout, 2 out
/// of range, 3 disconnected, 4 overrun, 5 other). A replayed device returns
/// the same kind; the backend's own error text is not kept.
pub fn status_code<T, E: hal::Error>(r: &Result<T, E>) -> u8 {
    match r {
        Ok(_) => 0,
        Err(e) => match e.kind() {
            ErrorKind::Timeout => 1,
            ErrorKind::OutOfRange => 2,
            ErrorKind::Disconnected => 3,
            ErrorKind::Overrun => 4,
            _ => 5,
        },
    }
}

/// A `begin_cycle` that succeeded with the inputs of the frame before (a
/// fieldbus rode through a lost one: `CycleIo::inputs_fresh` false).
pub const STALE_INPUTS: u8 = 6;

/// A `recover` that succeeded but is not there yet (`Ok(false)`).
pub const RECOVERING: u8 = 7;

/// The kind a [`status_code`] stands for (`None`: ok, [`STALE_INPUTS`] and
/// [`RECOVERING`] included).
pub fn status_kind(code: u8) -> Option<ErrorKind> {
    match code {
        0 | STALE_INPUTS | RECOVERING => None,
        1 => Some(ErrorKind::Timeout),
        2 => Some(ErrorKind::OutOfRange),
        3 => Some(ErrorKind::Disconnected),
        4 => Some(ErrorKind::Overrun),
        _ => Some(ErrorKind::Other),
    }
}

/// A read's status in [`IoRecord`]: not read this cycle, or 1 + its
/// [`status_code`].
pub const NOT_READ: u8 = 0;

/// What one cycle's device calls returned and were given, exactly: the
/// encoder's counts as an integer, the capacitive readings as the very f64
/// returned (NaN included), every call's result kind, and what was written.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IoRecord {
    pub counts: i64,
    pub sensor_nm: [f64; MAX_SENSOR_CHANNELS],
    /// [`NOT_READ`] or 1 + the read's [`status_code`].
    pub counts_status: u8,
    pub sensor_status: [u8; MAX_SENSOR_CHANNELS],
    /// `begin_cycle` / `end_cycle` / `write_volts` in call order: [`Call`]
    /// in the high nibble, the [`status_code`] in the low one.
    pub calls: [u8; IO_CALLS],
    pub n_calls: u8,
    /// The outputs the device holds after the cycle: the last write it took
    /// and sent (`write_volts` and `end_cycle` both Ok), carried over from
    /// earlier cycles when this one delivered none — never merely intended.
    pub volts: [f64; DAC_CHANNELS],
    /// FNV-1a over the bits of every write of the cycle, in order: two
    /// cycles that wrote different sequences differ here.
    pub writes_hash: u64,
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

impl IoRecord {
    /// Notes a call and its result; calls beyond [`IO_CALLS`] are not kept.
    #[inline]
    pub fn call(&mut self, call: Call, status: u8) {
        if let Some(slot) = self.calls.get_mut(self.n_calls as usize) {
            *slot = (call as u8) << 4 | (status & 0x0f);
            self.n_calls += 1;
        }
    }

    #[inline]
    pub fn wrote(&mut self, volts: &[f64; DAC_CHANNELS]) {
        for v in volts {
            self.hash(&v.to_bits().to_le_bytes());
        }
    }

    /// Digital lines written, into the same hash as the volts.
    #[inline]
    pub fn wrote_lines(&mut self, bits: u32) {
        self.hash(&bits.to_le_bytes());
    }

    #[inline]
    fn hash(&mut self, bytes: &[u8]) {
        if self.writes_hash == 0 {
            self.writes_hash = FNV_OFFSET;
        }
        for &b in bytes {
            self.writes_hash = (self.writes_hash ^ u64::from(b)).wrapping_mul(FNV_PRIME);
        }
    }

    /// The `i`-th call of the cycle and its status code.
    pub fn call_at(&self, i: usize) -> Option<(Call, u8)> {
        let code = *self.calls.get(i).filter(|_| i < self.n_calls as usize)?;
        Some((Call::from_code(code)?, code & 0x0f))
    }
}

/// [`CycleRecord::flags`]: the loop saw the stop request this cycle.
pub const FLAG_STOP_SEEN: u8 = 1;
/// The wake-up was so late that the loop went to Fault before the cycle.
pub const FLAG_LATE_FAULT: u8 = 2;
/// Too many consecutive overruns: the loop went to Fault after the cycle.
pub const FLAG_OVERRUN_FAULT: u8 = 4;

/// One cycle of the loop, in any state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CycleRecord {
    pub k: u64,
    /// CLOCK_MONOTONIC at wake-up, and the deadline it woke for.
    pub wake_ns: i64,
    pub deadline_ns: i64,
    /// Wake-up to the end of the cycle's work.
    pub exec_ns: i64,
    /// Periods the wake-up was late by (a stall when ≥ the profile's limit).
    pub late_periods: u32,
    /// `protocol::State` after the cycle.
    pub state: u8,
    /// The fault the loop holds after the cycle (`FaultReason::code`, 0: none).
    pub fault: u8,
    /// `FLAG_*`: the loop's decisions that came from the clock or a signal.
    pub flags: u8,
    /// Commands taken from the change queue before the cycle.
    pub changes: u8,
    pub io: IoRecord,
}

/// The ring between the RT thread and the recorder's writer.
#[derive(Debug)]
pub struct BlackboxRing {
    queue: Option<ArrayQueue<CycleRecord>>,
    /// The first cycle whose record did not fit (`u64::MAX`: none).
    incomplete_from: AtomicU64,
}

impl BlackboxRing {
    /// `capacity` records; 0: the recorder is off and nothing is pushed.
    pub fn new(capacity: usize) -> Self {
        Self { queue: (capacity > 0).then(|| ArrayQueue::new(capacity)), incomplete_from: AtomicU64::new(u64::MAX) }
    }

    pub fn enabled(&self) -> bool {
        self.queue.is_some()
    }

    /// Wait-free; a full ring marks the recording incomplete from `r.k`.
    #[inline]
    pub fn push(&self, r: CycleRecord) {
        if let Some(q) = &self.queue
            && q.push(r).is_err()
        {
            self.incomplete_from.fetch_min(r.k, Ordering::AcqRel);
        }
    }

    pub fn pop(&self) -> Option<CycleRecord> {
        self.queue.as_ref()?.pop()
    }

    /// The first cycle lost, if any was.
    pub fn incomplete_from(&self) -> Option<u64> {
        Some(self.incomplete_from.load(Ordering::Acquire)).filter(|&k| k != u64::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_marks_the_first_lost_cycle_and_keeps_what_it_had() {
        let ring = BlackboxRing::new(2);
        (0..5).for_each(|k| ring.push(CycleRecord { k, ..CycleRecord::default() }));
        assert_eq!(ring.incomplete_from(), Some(2));
        assert_eq!(ring.pop().map(|r| r.k), Some(0));
        assert_eq!(ring.pop().map(|r| r.k), Some(1));
        assert_eq!(ring.pop(), None);
    }

    #[test]
    fn calls_keep_their_order_and_status_and_writes_their_sequence() {
        let mut io = IoRecord::default();
        io.call(Call::Begin, 0);
        io.call(Call::Write, 2);
        io.call(Call::End, 0);
        assert_eq!(io.call_at(1), Some((Call::Write, 2)));
        assert_eq!(io.call_at(3), None);
        let (mut a, mut b) = (IoRecord::default(), IoRecord::default());
        a.wrote(&[1.0, 2.0, 3.0, 4.0]);
        a.wrote(&[0.0; 4]);
        b.wrote(&[0.0; 4]);
        assert_ne!(a.writes_hash, b.writes_hash, "the same last write after different ones");
    }
}
