//! Deterministic replay: the recorded profile's station, built by the same
//! `assemble` as piezod, run in virtual time on a device that answers
//! every call with what the recording says the real one answered, and
//! every change applied before the cycle that took it. The lifecycle is
//! the RT loop's own ([`Lifecycle`]); the clock's and the signals'
//! decisions (a stall, a stop, an overrun fault) come from the recording.
//! Each cycle's device calls and outputs are compared bit for bit.

use std::sync::{Arc, Mutex, PoisonError};

use hal::{CapacitiveSensor, CapacitiveSensors, CycleIo, DAC_CHANNELS, Encoder, ErrorKind, ErrorType, PiezoDac};
use protocol::State;

use super::dump::Dump;
use crate::assemble::{self, Backend, OpensNanopositioner, OpensWalking};
use crate::config::{Config, NanopositionerProfile, Profile, WalkingProfile};
use crate::error::Error;
use crate::rt::{
    CLEAR_FAULT, Call, ChangeRecord, CycleRecord, FLAG_LATE_FAULT, FLAG_OVERRUN_FAULT, FLAG_STOP_SEEN, FaultReason,
    IoRecord, Lifecycle, LifecycleLimits, LifecycleState, LoopCommand, NOT_READ, Recorded, RtShared, RtStation,
    status_kind,
};
use crate::stations::{DeviceInfo, SetStage};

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
#[derive(Debug, Clone, Default)]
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
    const NAME: &'static str = "replay";
}

/// Where a replayed device's output range comes from, for messages.
const REPLAYED_LIMITS: &str = "the recording's device.limits_v";

/// The recording's device, whichever stage recorded it.
impl OpensWalking for Replayed {
    type Walking = ReplayStage;

    fn walking(&self, _: &WalkingProfile) -> Result<ReplayStage, Error> {
        Ok(self.0.clone())
    }

    fn walking_limits(&self) -> &'static str {
        REPLAYED_LIMITS
    }
}

impl OpensNanopositioner for Replayed {
    type Nanopositioner = ReplayStage;

    fn nanopositioner(&self, _: &NanopositionerProfile) -> Result<ReplayStage, Error> {
        Ok(self.0.clone())
    }

    fn nanopositioner_limits(&self) -> &'static str {
        REPLAYED_LIMITS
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

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cycle {} on {}: expected {}, got {}", self.k, self.channel, self.expected, self.got)
    }
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq, Default)]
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
    /// The replay started from the dump's checkpoint at this cycle.
    pub from_checkpoint: Option<u64>,
}

/// How to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The recorded profile: stop at the first difference.
    ClosedLoop,
    /// Another profile on the recorded inputs: count the differences.
    OpenLoop,
}

/// A station on the recorded device with the loop's lifecycle, one
/// recorded cycle at a time: what `replay` runs and the recorder's
/// shadow, whose state is a dump's checkpoint.
struct Stepper<T: RtStation> {
    station: T,
    shared: Arc<RtShared<T::Change>>,
    life: Lifecycle,
    limits: LifecycleLimits,
    stage: ReplayStage,
    mode: Mode,
}

impl<T: RtStation> std::fmt::Debug for Stepper<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stepper").field("k", &self.life.k).field("mode", &self.mode).finish_non_exhaustive()
    }
}

/// What a checkpoint holds: the station without its device, the lifecycle.
#[derive(serde::Serialize, serde::Deserialize)]
struct Checkpoint<T> {
    station: T,
    life: LifecycleState,
}

/// The recorded profile's station of either stage, one recorded cycle at a time.
pub trait Replay: std::fmt::Debug + Send {
    /// One recorded cycle: its changes applied first, the lifecycle's step
    /// with the recorded decisions, the device calls compared (closed loop)
    /// or the outputs' differences counted (open loop); true when the loop ended.
    fn step(&mut self, rec: &CycleRecord, changes: &[&ChangeRecord], out: &mut Outcome) -> bool;
    /// The state before the next cycle, as bytes (postcard: floats bit for bit).
    fn checkpoint(&self) -> Result<Vec<u8>, String>;
    /// Continues from a checkpoint (the device stays the recorded one);
    /// returns the cycle it was taken before.
    fn resume(&mut self, bytes: &[u8], now_ns: i64) -> Result<u64, String>;
}

impl<T> Replay for Stepper<T>
where
    T: RtStation + SetStage<ReplayStage> + serde::Serialize + serde::de::DeserializeOwned + Send,
{
    fn step(&mut self, rec: &CycleRecord, changes: &[&ChangeRecord], out: &mut Outcome) -> bool {
        for c in changes {
            let command = if c.kind == CLEAR_FAULT {
                Ok(LoopCommand::ClearFault)
            } else {
                T::Change::from_record(c).map(LoopCommand::Station)
            };
            match command {
                Ok(command) => {
                    let _ = self.shared.changes.push(command);
                }
                Err(_) => out.changes_refused += 1,
            }
        }
        {
            let mut f = self.stage.feed();
            (f.io, f.next_call, f.mismatch) = (rec.io, 0, None);
        }
        let (station, shared, life) = (&mut self.station, &*self.shared, &mut self.life);
        life.now_ns = rec.wake_ns;
        if rec.flags & FLAG_LATE_FAULT != 0 {
            life.fault(FaultReason::Late { periods: u64::from(rec.late_periods) }, station, shared);
        }
        let step = life.step(station, rec.flags & FLAG_STOP_SEEN != 0, shared);
        if rec.flags & FLAG_OVERRUN_FAULT != 0 {
            life.fault(FaultReason::Overruns { consecutive: 0 }, station, shared);
        }
        life.k = rec.k + 1;
        while shared.telemetry.pop().is_some() {}
        while shared.events.pop().is_some() {}
        let got = station.take_io();
        let mismatch = self.stage.feed().mismatch;
        out.cycles += 1;
        match self.mode {
            Mode::ClosedLoop => out.divergence = compare(rec, &got, life.state(), life.fault_code(), mismatch),
            Mode::OpenLoop => {
                let mut differs = false;
                for (m, (a, b)) in out.max_abs_diff_v.iter_mut().zip(rec.io.volts.iter().zip(got.volts)) {
                    *m = m.max((a - b).abs());
                    differs |= a.to_bits() != b.to_bits();
                }
                out.differing_cycles += u64::from(differs);
            }
        }
        step.end
    }

    fn checkpoint(&self) -> Result<Vec<u8>, String> {
        let c = Checkpoint { station: &self.station, life: self.life.checkpoint() };
        postcard::to_allocvec(&c).map_err(|e| e.to_string())
    }

    fn resume(&mut self, bytes: &[u8], now_ns: i64) -> Result<u64, String> {
        let c: Checkpoint<T> = postcard::from_bytes(bytes).map_err(|e| format!("the checkpoint: {e}"))?;
        self.station = c.station;
        self.station.set_stage(self.stage.clone());
        self.life = Lifecycle::resume(&c.life, self.limits, now_ns);
        Ok(c.life.k)
    }
}

/// A [`Replay`] of either stage.
pub type Replayer = Box<dyn Replay>;

/// `cfg`'s station on a device with the constants `info`, at cycle 0.
pub fn replayer(cfg: &Config, info: &DeviceInfo, mode: Mode) -> Result<Replayer, String> {
    let feed = Arc::new(Mutex::new(Feed { strict: mode == Mode::ClosedLoop, ..Feed::default() }));
    let stage = ReplayStage { feed, info: info.clone() };
    // No RT thread runs here: the recording host's CPU pinning is not this
    // host's business.
    let cfg = &Config { daemon: crate::config::DaemonConfig { rt_cpu: None, ..cfg.daemon.clone() }, ..cfg.clone() };
    let (profile, backend) = (cfg.check().map_err(|e| e.to_string())?, Replayed(stage.clone()));
    fn stepper<T: RtStation>(
        station: T,
        shared: Arc<RtShared<T::Change>>,
        (limits, stage, mode): (LifecycleLimits, ReplayStage, Mode),
    ) -> Stepper<T> {
        let life = Lifecycle::start(&station, limits, 0, &shared);
        Stepper { station, shared, life, limits, stage, mode }
    }
    let e = |e: Error| e.to_string();
    Ok(match profile {
        Profile::WalkingPiezo(p) => {
            let p = assemble::prepare_walking(&p, &backend, false).map_err(e)?;
            Box::new(stepper(*p.parts.station, p.parts.shared, (p.rt.lifecycle, stage, mode)))
        }
        Profile::Nanopositioner(p) => {
            let p = assemble::prepare_nanopositioner(&p, &backend, false).map_err(e)?;
            Box::new(stepper(*p.parts.station, p.parts.shared, (p.rt.lifecycle, stage, mode)))
        }
    })
}

/// Replays `dump` with `cfg` (the recorded profile, or another in
/// [`Mode::OpenLoop`], which starts at rest), from its checkpoint when its
/// window starts after cycle 0.
pub fn replay(dump: &Dump, cfg: &Config, mode: Mode) -> Result<Outcome, String> {
    let h = &dump.header;
    let mut replayer = replayer(cfg, &h.device.info, mode)?;
    let mut out = Outcome::default();
    // Another profile starts at rest: its state cannot come from the recorded one's.
    if h.first_k != 0 && mode == Mode::ClosedLoop {
        let bytes = dump.checkpoint.as_deref().ok_or_else(|| {
            format!(
                "the recording starts at cycle {} and carries no checkpoint of the controller's state there (its \
                 recorder's shadow had stopped: see the header's checkpoint_note)",
                h.first_k
            )
        })?;
        let from = replayer.resume(bytes, dump.cycles.first().map_or(0, |r| r.wake_ns))?;
        if from != h.first_k {
            return Err(format!("the checkpoint is of cycle {from}, the recording starts at {}", h.first_k));
        }
        out.from_checkpoint = Some(from);
    }
    let mut changes = dump.changes.iter().peekable();
    for (i, rec) in dump.cycles.iter().enumerate() {
        let expected = h.first_k + i as u64;
        if rec.k != expected || h.incomplete_from.is_some_and(|k| rec.k >= k) {
            out.stopped = Some(format!("the recording is incomplete from cycle {}", rec.k.min(expected)));
            break;
        }
        let now: Vec<&ChangeRecord> =
            std::iter::from_fn(|| changes.next_if(|(k, _)| *k == rec.k).map(|(_, c)| c)).collect();
        let end = replayer.step(rec, &now, &mut out);
        if out.divergence.is_some() || end {
            break;
        }
    }
    Ok(out)
}

/// The first of a cycle's channels that differs from the recording.
fn compare(
    rec: &CycleRecord,
    got: &IoRecord,
    state: State,
    fault: u8,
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
    if rec.fault != fault {
        return d("fault", rec.fault.to_string(), fault.to_string());
    }
    None
}
