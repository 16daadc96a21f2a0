//! Deterministic replay: the recorded profile's station, built by the same
//! `assemble` as piezod, run in virtual time on a device that answers
//! every call with what the recording says the real one answered, and
//! every change applied before the cycle that took it. The lifecycle is
//! the RT loop's own ([`Lifecycle`]); the clock's and the signals'
//! decisions (a stall, a stop, an overrun fault) come from the recording.
//! Each cycle's device calls and outputs are compared bit for bit.
//!
//! The device is `stations::ReplayStage`; `stepper` steps the station on it,
//! `outcome` says what differed.

mod outcome;
mod stepper;

use std::sync::Arc;

use super::dump::Dump;
use crate::assemble::{self, Backend, OpensNanopositioner, OpensWalking};
use crate::config::{Config, NanopositionerProfile, Profile, WalkingProfile};
use crate::error::Error;
use crate::rt::{ChangeRecord, Lifecycle, LifecycleLimits, RtShared, RtStation};
use crate::stations::{DeviceInfo, ReplayStage};
pub use outcome::{Divergence, Mode, Outcome};
pub use stepper::Replay;
use stepper::Stepper;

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

/// A [`Replay`] of either stage.
pub type Replayer = Box<dyn Replay>;

/// `cfg`'s station on a device with the constants `info`, at cycle 0.
pub fn replayer(cfg: &Config, info: &DeviceInfo, mode: Mode) -> Result<Replayer, String> {
    let stage = ReplayStage::new(mode == Mode::ClosedLoop, info.clone());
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
