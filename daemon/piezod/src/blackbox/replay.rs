//! Deterministic replay: the recorded profile's station, built by the same
//! `assemble` as piezod, run in virtual time on a device that answers
//! every call with what the recording says the real one answered, and
//! every change applied before the cycle that took it. The lifecycle is
//! the RT loop's own ([`Lifecycle`]); the clock's and the signals'
//! decisions (a stall, a stop, an overrun fault) come from the recording.
//! Each cycle's device calls and outputs are compared bit for bit.

use std::sync::{Arc, Mutex, PoisonError};

use hal::{CapacitiveSensor, CapacitiveSensors, CycleIo, DAC_CHANNELS, Encoder, ErrorKind, ErrorType, PiezoDac};
use protocol::messages::Command;
use protocol::remote::Wire as _;
use protocol::{Addressed, State};

use super::dump::Dump;
use crate::assemble::{self, Backend, PreparedStage};
use crate::config::{Config, StageKind};
use crate::error::Error;
use crate::rt::{
    Call, ChangeRecord, CycleRecord, FLAG_LATE_FAULT, FLAG_OVERRUN_FAULT, FLAG_STOP_SEEN, FaultReason, IoRecord,
    Lifecycle, LoopCommand, NOT_READ, RtShared, RtStation, status_kind,
};
use crate::stations::DeviceInfo;
use crate::stations::nanopositioner::ToAxis;

/// One recorded cycle's answers, and what the replay asked that they lack.
#[derive(Debug, Default)]
struct Feed {
    io: IoRecord,
    next_call: usize,
    /// Closed loop: the calls must come in the recorded order.
    strict: bool,
    mismatch: Option<&'static str>,
}

impl Feed {
    fn call(&mut self, call: Call) -> Result<(), ErrorKind> {
        let found = if self.strict {
            self.io.call_at(self.next_call).filter(|(c, _)| *c == call).map(|(_, s)| (self.next_call, s))
        } else {
            (self.next_call..self.io.n_calls as usize)
                .find_map(|i| self.io.call_at(i).filter(|(c, _)| *c == call).map(|(_, s)| (i, s)))
        };
        match found {
            Some((i, status)) => {
                self.next_call = i + 1;
                status_kind(status).map_or(Ok(()), Err)
            }
            None => {
                self.mismatch.get_or_insert("a device call the recording does not have");
                Ok(())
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
#[derive(Debug, Clone)]
pub struct ReplayStage {
    feed: Arc<Mutex<Feed>>,
    info: DeviceInfo,
}

impl ReplayStage {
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

/// The backend `assemble` opens for a replay.
#[derive(Debug, Clone)]
struct Replayed(ReplayStage);

impl Backend for Replayed {
    type Walking = ReplayStage;
    type Nanopositioner = ReplayStage;
    const NAME: &'static str = "replay";

    fn walking(&self, _cfg: &Config) -> Result<ReplayStage, Error> {
        Ok(self.0.clone())
    }

    fn nanopositioner(&self, _cfg: &Config) -> Result<ReplayStage, Error> {
        Ok(self.0.clone())
    }

    fn limits_source(&self, _stage: StageKind) -> &'static str {
        "the recording's device.limits_v"
    }
}

/// Where a replayed cycle first differed from the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub k: u64,
    pub channel: String,
    pub expected: String,
    pub got: String,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Cycles replayed.
    pub cycles: u64,
    pub divergence: Option<Divergence>,
    /// Open loop: per DAC channel, the largest |replayed − recorded| volts.
    pub max_abs_diff_v: [f64; DAC_CHANNELS],
    /// Open loop: cycles whose outputs differ.
    pub differing_cycles: u64,
    /// Changes the profile replayed refused (open loop).
    pub changes_refused: u64,
    /// Why the replay stopped before the recording's end.
    pub stopped: Option<String>,
}

/// How to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The recorded profile: stop at the first difference.
    ClosedLoop,
    /// Another profile on the recorded inputs: count the differences.
    OpenLoop,
}

/// Replays `dump` with `cfg` (the recorded profile, or another in [`Mode::OpenLoop`]).
pub fn replay(dump: &Dump, cfg: &Config, mode: Mode) -> Result<Outcome, String> {
    let h = &dump.header;
    if h.first_k != 0 {
        return Err(format!(
            "the recording starts at cycle {} (the run was longer than blackbox.seconds): replaying it needs the \
             controller's state at that cycle, which dumps do not carry yet",
            h.first_k
        ));
    }
    let feed = Arc::new(Mutex::new(Feed { strict: mode == Mode::ClosedLoop, ..Feed::default() }));
    let backend = Replayed(ReplayStage { feed: Arc::clone(&feed), info: h.device.info.clone() });
    let prepared = assemble::prepare(cfg, &backend, false).map_err(|e| e.to_string())?;
    let ramp = prepared.rt.stop_ramp_cycles;
    match prepared.stage {
        PreparedStage::Walking(parts) => {
            let mut validator =
                assemble::walking_validator(cfg, *parts.design, &parts.plan).map_err(|e| e.to_string())?;
            let change = move |r: &ChangeRecord| {
                let hex = r.fields["command"].as_str().unwrap_or_default();
                let command = unhex(hex).and_then(|b| Command::from_bytes(&b)).ok_or("an unreadable request")?;
                let a = Addressed::try_from(&command).map_err(|e| e.reason)?;
                validator.validate(&a.request).map_err(|e| e.reason)
            };
            Ok(run(*parts.station, &parts.shared, ramp, dump, &feed, mode, change))
        }
        PreparedStage::Nanopositioner(parts) => {
            let change = |r: &ChangeRecord| ToAxis::from_record(r);
            Ok(run(*parts.station, &parts.shared, ramp, dump, &feed, mode, change))
        }
    }
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok()).collect()
}

/// The cycles of `dump` through `station`, the RT loop's lifecycle deciding as recorded.
fn run<T: RtStation>(
    mut station: T,
    shared: &RtShared<T::Change>,
    stop_ramp_cycles: u64,
    dump: &Dump,
    feed: &Mutex<Feed>,
    mode: Mode,
    mut change: impl FnMut(&ChangeRecord) -> Result<T::Change, String>,
) -> Outcome {
    let mut out = Outcome {
        cycles: 0,
        divergence: None,
        max_abs_diff_v: [0.0; DAC_CHANNELS],
        differing_cycles: 0,
        changes_refused: 0,
        stopped: None,
    };
    let first_wake = dump.cycles.first().map_or(0, |r| r.wake_ns);
    let mut life = Lifecycle::start(&station, stop_ramp_cycles, first_wake, shared);
    let mut changes = dump.changes.iter().peekable();
    for (i, rec) in dump.cycles.iter().enumerate() {
        if rec.k != i as u64 || dump.header.incomplete_from.is_some_and(|k| rec.k >= k) {
            out.stopped = Some(format!("the recording is incomplete from cycle {}", rec.k.min(i as u64)));
            break;
        }
        while let Some((_, c)) = changes.next_if(|(k, _)| *k == rec.k) {
            let command = if c.kind == crate::rt::CLEAR_FAULT {
                Ok(LoopCommand::ClearFault)
            } else {
                change(c).map(LoopCommand::Station)
            };
            match command {
                Ok(command) => {
                    let _ = shared.changes.push(command);
                }
                Err(_) => out.changes_refused += 1,
            }
        }
        {
            let mut f = feed.lock().unwrap_or_else(PoisonError::into_inner);
            (f.io, f.next_call, f.mismatch) = (rec.io, 0, None);
        }
        life.now_ns = rec.wake_ns;
        if rec.flags & FLAG_LATE_FAULT != 0 {
            life.fault(FaultReason::Late { periods: u64::from(rec.late_periods) }, &mut station, shared);
        }
        let step = life.step(&mut station, rec.flags & FLAG_STOP_SEEN != 0, shared);
        if rec.flags & FLAG_OVERRUN_FAULT != 0 {
            life.fault(FaultReason::Overruns { consecutive: 0 }, &mut station, shared);
        }
        life.k = rec.k + 1;
        while shared.telemetry.pop().is_some() {}
        while shared.events.pop().is_some() {}
        let got = station.take_io();
        let mismatch = feed.lock().unwrap_or_else(PoisonError::into_inner).mismatch;
        out.cycles += 1;
        match mode {
            Mode::ClosedLoop => {
                out.divergence = compare(rec, &got, life.state(), life.fault, mismatch);
                if out.divergence.is_some() {
                    break;
                }
            }
            Mode::OpenLoop => {
                let mut differs = false;
                for (m, (a, b)) in out.max_abs_diff_v.iter_mut().zip(rec.io.volts.iter().zip(got.volts)) {
                    *m = m.max((a - b).abs());
                    differs |= a.to_bits() != b.to_bits();
                }
                out.differing_cycles += u64::from(differs);
            }
        }
        if step.end {
            break;
        }
    }
    out
}

/// The first of a cycle's channels that differs from the recording.
fn compare(
    rec: &CycleRecord,
    got: &IoRecord,
    state: State,
    fault: Option<FaultReason>,
    mismatch: Option<&'static str>,
) -> Option<Divergence> {
    let d = |channel: &str, expected: String, got: String| {
        Some(Divergence { k: rec.k, channel: channel.into(), expected, got })
    };
    if let Some(what) = mismatch {
        return d("device calls", "the recorded calls".into(), what.into());
    }
    let e = &rec.io;
    if e.calls[..e.n_calls as usize] != got.calls[..got.n_calls as usize] {
        return d(
            "device calls",
            format!("{:02x?}", &e.calls[..e.n_calls as usize]),
            format!("{:02x?}", &got.calls[..got.n_calls as usize]),
        );
    }
    for (i, (a, b)) in e.volts.iter().zip(got.volts).enumerate() {
        if a.to_bits() != b.to_bits() {
            return d(
                &format!("volts[{i}]"),
                format!("{a:e} ({:#018x})", a.to_bits()),
                format!("{b:e} ({:#018x})", b.to_bits()),
            );
        }
    }
    if e.writes_hash != got.writes_hash {
        return d("writes", format!("{:#018x}", e.writes_hash), format!("{:#018x}", got.writes_hash));
    }
    if rec.state != state as u8 {
        let name = |s: u8| State::try_from(u32::from(s)).map_or("?", State::name);
        return d("state", name(rec.state).into(), state.name().into());
    }
    let code = fault.map_or(0, |f| f.code());
    if rec.fault != code {
        return d("fault", rec.fault.to_string(), code.to_string());
    }
    None
}
