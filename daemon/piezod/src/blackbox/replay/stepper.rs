//! [`Stepper`]: a station on the recorded device with the RT loop's own
//! lifecycle, one recorded cycle at a time, and its state as a checkpoint.

use std::sync::Arc;

use super::outcome::{Mode, Outcome, compare};
use crate::rt::{
    CLEAR_FAULT, ChangeRecord, CycleRecord, FLAG_LATE_FAULT, FLAG_OVERRUN_FAULT, FLAG_STOP_SEEN, FaultReason,
    Lifecycle, LifecycleLimits, LifecycleState, LoopCommand, Recorded, RtShared, RtStation,
};
use crate::stations::{ReplayStage, SetStage};

/// A station on the recorded device with the loop's lifecycle, one
/// recorded cycle at a time: what `replay` runs and the recorder's
/// shadow, whose state is a dump's checkpoint.
pub(super) struct Stepper<T: RtStation> {
    pub(super) station: T,
    pub(super) shared: Arc<RtShared<T::Change>>,
    pub(super) life: Lifecycle,
    pub(super) limits: LifecycleLimits,
    pub(super) stage: ReplayStage,
    pub(super) mode: Mode,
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
        self.stage.feed_cycle(rec.io);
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
        let mismatch = self.stage.mismatch();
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
