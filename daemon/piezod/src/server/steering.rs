//! Where the IPC thread takes a request: it is sorted once for the stage
//! ([`StageRequest::route`]); clearing a fault and a flight-recorder dump
//! are the loop's, for either stage; the rest goes to the stage's own
//! [`StageRequests`] — the walking piezo's validator (its changes then go to
//! the RT thread), or the nanopositioner's learner, which owns everything IIC.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::time::Duration;

use protocol::messages::{Command, CommandReply};
use protocol::signals::StageShape;
use protocol::{
    Addressed, Axis, LoopRequest, NanopositionerRequest, Reject, Rejection, Routed, StageRequest, State, WalkingRequest,
};

use super::recording::RecordControl;
use super::triggers::{TriggerChange, TriggerDesk};
use super::waves::WaveDesk;
use crate::rt::{LoopCommand, Recorded, RtShared};
use crate::stations::nanopositioner::{IicRequest, LearnerOrder, ToAxis};
use crate::stations::walking::{Validator, WalkingChange};

/// A stage's side of the requests: all but clearing a fault.
pub trait StageRequests: Send {
    /// The change type of the stage's station.
    type Change: Send + Recorded;
    /// The stage's own requests.
    type Request: StageRequest;
    /// One request for one of its axes; the text of an acceptance.
    /// `changes` is the RT loop's queue, for what the stage queues itself.
    fn steer(&mut self, axis: Axis, r: Self::Request, changes: &RtShared<Self::Change>) -> Result<String, Rejection>;

    /// `axis`'s on-target window and settling time are about to change:
    /// whatever of the stage follows them is queued (nothing, unless the
    /// stage's outputs depend on them); the text adds to the acceptance.
    fn on_target_moved(
        &mut self,
        _axis: Axis,
        _window_nm: f64,
        _settle_s: f64,
        _changes: &RtShared<Self::Change>,
    ) -> Result<String, Rejection> {
        Ok(String::new())
    }
}

/// Orders a flight-recorder dump and names its path (`None`: the recorder has stopped).
pub type SaveDump = Box<dyn Fn() -> Option<PathBuf> + Send>;

/// What the IPC thread hands each command it receives to.
pub struct Steering<S: StageRequests> {
    stage: S,
    shared: Arc<RtShared<S::Change>>,
    save_dump: Option<SaveDump>,
    recorder: RecordControl,
}

impl<S: StageRequests + std::fmt::Debug> std::fmt::Debug for Steering<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Steering").field("stage", &self.stage).field("recorder", &self.save_dump.is_some()).finish()
    }
}

impl<S: StageRequests> Steering<S> {
    /// `save_dump`: the flight recorder's, when the profile has one;
    /// `shape`: the stage the data recorder's signals are checked against.
    pub fn new(stage: S, shared: Arc<RtShared<S::Change>>, save_dump: Option<SaveDump>, shape: StageShape) -> Self {
        Self { stage, shared, save_dump, recorder: RecordControl::new(shape) }
    }

    /// The RT loop's queues the requests go to.
    pub fn shared(&self) -> Arc<RtShared<S::Change>> {
        Arc::clone(&self.shared)
    }

    /// Decodes, validates and carries out (or queues) one command.
    pub fn handle(&mut self, c: &Command) -> CommandReply {
        let outcome = Addressed::try_from(c).and_then(|a| {
            let (what, axis) = (a.request.kind().name(), a.axis);
            let reply =
                S::Request::route(a.request).and_then(|routed| {
                    match routed {
                Routed::Loop(LoopRequest::ClearFault) if axis != Axis::X => Err(Rejection::new(
                    Reject::NotApplicable,
                    "clearing a fault is the loop's, for every axis: address it to x",
                )),
                Routed::Loop(LoopRequest::ClearFault) if self.shared.state() != State::Fault => Err(Rejection::new(
                    Reject::NotApplicable,
                    format!("nothing to clear: the loop is {}", self.shared.state().name()),
                )),
                Routed::Loop(LoopRequest::BlackboxSave) if axis != Axis::X => Err(Rejection::new(
                    Reject::NotApplicable,
                    "the flight recorder is the loop's, for every axis: address it to x",
                )),
                Routed::Loop(LoopRequest::Record(_)) if axis != Axis::X => Err(Rejection::new(
                    Reject::NotApplicable,
                    "the data recorder is the loop's, for every axis: address it to x (signals name their axes)",
                )),
                Routed::Loop(LoopRequest::Record(r)) => return self.recorder.handle(r, &self.shared.recorder),
                Routed::Loop(LoopRequest::OnTarget { window_nm, settle_s }) => {
                    self.on_target(axis, window_nm, settle_s)
                }
                Routed::Loop(LoopRequest::BlackboxSave) => self.save_dump(),
                Routed::Loop(LoopRequest::ClearFault) => queue(&self.shared, LoopCommand::ClearFault),
                // Taken in Fault too, but nothing moves until the fault is
                // cleared: the answer says so rather than "applied".
                Routed::Stage(r) if self.shared.state() == State::Fault => self
                    .stage
                    .steer(axis, r, &self.shared)
                    .map(|_| "accepted; the loop is in Fault: it acts after clear-fault".to_string()),
                Routed::Stage(r) => self.stage.steer(axis, r, &self.shared),
            }
            .map(|text| (text, 0))
                });
            match &reply {
                Ok((text, _)) => tracing::info!(request = what, axis = %axis, "{text}"),
                Err(e) => tracing::info!(
                    request = what,
                    axis = %axis,
                    code = e.code.name(),
                    reason = %e.reason,
                    "request rejected"
                ),
            }
            reply
        });
        match outcome {
            Ok((text, value)) => CommandReply { value, ..CommandReply::accepted(&text) },
            Err(e) => e.into(),
        }
    }
}

impl<S: StageRequests> Steering<S> {
    /// Sets one axis's on-target window and settling time (read by the RT
    /// thread from its next cycle; the profile's ranges).
    fn on_target(&mut self, axis: Axis, window_nm: f64, settle_s: f64) -> Result<String, Rejection> {
        use crate::config::{ON_TARGET_SETTLE_S, ON_TARGET_WINDOW_NM};
        let ot = &self.shared.on_target;
        if axis as usize >= ot.axes() {
            return Err(Rejection::new(Reject::NotApplicable, format!("the stage has no {} axis", axis.name())));
        }
        let (w, s) = (ON_TARGET_WINDOW_NM, ON_TARGET_SETTLE_S);
        if !(w.0..=w.1).contains(&window_nm) || !(s.0..=s.1).contains(&settle_s) {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!(
                    "on-target window {window_nm} nm in [{}, {}], settling {settle_s} s in [{}, {}]",
                    w.0, w.1, s.0, s.1
                ),
            ));
        }
        let followed = self.stage.on_target_moved(axis, window_nm, settle_s, &self.shared)?;
        self.shared.on_target.set(axis as usize, window_nm, settle_s);
        Ok(format!("{}: on target within {window_nm} nm for {settle_s} s{followed}", axis.name()))
    }

    /// Orders a dump of the flight recorder's window; the reply is its path.
    fn save_dump(&self) -> Result<String, Rejection> {
        let Some(save) = &self.save_dump else {
            return Err(Rejection::new(
                Reject::NotApplicable,
                "no flight recorder: the profile has blackbox.seconds = 0",
            ));
        };
        save()
            .map(|path| path.display().to_string())
            .ok_or_else(|| Rejection::new(Reject::Busy, "the flight recorder has stopped"))
    }
}

/// The refusal when the RT loop's change queue has no room.
fn queue_full() -> Rejection {
    Rejection::new(Reject::Busy, "too many changes pending; retry")
}

/// Queues `command` for the RT thread's next safe point (and its record for the recorder).
fn queue<C: Recorded>(changes: &RtShared<C>, command: LoopCommand<C>) -> Result<String, Rejection> {
    changes.submit(command).map(|()| "accepted: applied before the next cycle".to_string()).map_err(|_| queue_full())
}

/// The walking piezo: validated here, applied by the RT thread.
impl StageRequests for Validator {
    type Change = WalkingChange;
    type Request = WalkingRequest;

    fn steer(&mut self, axis: Axis, r: WalkingRequest, changes: &RtShared<WalkingChange>) -> Result<String, Rejection> {
        if axis != Axis::X {
            return Err(Rejection::new(Reject::NotApplicable, format!("a walking piezo has one axis, x, not {axis}")));
        }
        // Checked before validating: an accepted request becomes the
        // validator's baseline, so it must then reach the loop. This thread
        // is the queue's only producer, so the room seen here stays.
        if changes.changes.is_full() {
            return Err(queue_full());
        }
        let change = self.validate(&r)?;
        queue(changes, LoopCommand::Station(change))
    }
}

/// How long the IPC thread waits for the learner's answer.
const LEARNER_TIMEOUT: Duration = Duration::from_secs(1);

/// The nanopositioner: the learners validate and carry out, each axis's
/// its own (their buffers reach the RT thread through the change queue by
/// their own hand); wave tables are loaded and checked here first.
#[derive(Debug)]
pub struct LearnerInbox {
    pub learners: SyncSender<IicRequest>,
    pub waves: WaveDesk,
    pub triggers: TriggerDesk,
}

impl LearnerInbox {
    /// Queues a checked trigger and notes it once the loop's queue took it.
    fn trigger(&mut self, c: TriggerChange, changes: &RtShared<ToAxis>) -> Result<String, Rejection> {
        let text = queue(changes, LoopCommand::Station(c.to_rt()))?;
        self.triggers.taken(c);
        Ok(text)
    }

    /// One order for the learners, and their answer.
    fn ask(&self, axis: Axis, order: LearnerOrder) -> Result<String, Rejection> {
        let (reply, answer) = sync_channel(1);
        if self.learners.send(IicRequest { axis, order, reply }).is_err() {
            return Err(Rejection::new(Reject::Busy, "the IIC learner has stopped"));
        }
        answer
            .recv_timeout(LEARNER_TIMEOUT)
            .map_err(|_| Rejection::new(Reject::Busy, "the IIC learner did not answer; retry"))?
    }
}

impl StageRequests for LearnerInbox {
    type Change = ToAxis;
    type Request = NanopositionerRequest;

    fn steer(&mut self, axis: Axis, r: NanopositionerRequest, changes: &RtShared<ToAxis>) -> Result<String, Rejection> {
        use NanopositionerRequest::{
            TriggerBand, TriggerDistance, TriggerOnTarget, WaveLoad, WaveShow, WaveStart, WaveStop,
        };
        if matches!(r, WaveLoad { .. } | WaveStart | WaveStop | WaveShow) && axis != Axis::X {
            return Err(Rejection::new(Reject::NotApplicable, "a wave names its own axes: address it to x"));
        }
        match r {
            WaveLoad { part, parts, token, data } => self.waves.part(part, parts, token, data),
            TriggerDistance { line, spec } => self.trigger(self.triggers.distance(axis, line, spec)?, changes),
            TriggerBand { line, spec } => self.trigger(self.triggers.band(axis, line, spec)?, changes),
            TriggerOnTarget { line } => {
                if axis as usize >= changes.on_target.axes() {
                    return Err(Rejection::new(Reject::NotApplicable, format!("the stage has no {axis} axis")));
                }
                let (window_nm, settle_s) = changes.on_target.settings(axis as usize);
                self.trigger(self.triggers.on_target(axis, line, window_nm, settle_s)?, changes)
            }
            WaveShow => self.waves.show(),
            WaveStart => {
                let text = self.ask(axis, LearnerOrder::PlayWave(self.waves.loaded()?))?;
                self.waves.set_playing(true);
                Ok(text)
            }
            WaveStop => {
                let text = self.ask(axis, LearnerOrder::StopWave)?;
                self.waves.set_playing(false);
                Ok(text)
            }
            r => self.ask(axis, LearnerOrder::Request(r)),
        }
    }

    /// An on-target trigger carries the window: each of the axis's follows it.
    fn on_target_moved(
        &mut self,
        axis: Axis,
        window_nm: f64,
        settle_s: f64,
        changes: &RtShared<ToAxis>,
    ) -> Result<String, Rejection> {
        let following = self.triggers.following(axis, window_nm, settle_s);
        // This thread is the queue's only producer: the room seen here stays.
        if changes.changes.capacity() - changes.changes.len() < following.len() {
            return Err(queue_full());
        }
        let lines: Vec<String> = following.iter().map(|c| c.line.to_string()).collect();
        for c in following {
            self.trigger(c, changes)?;
        }
        Ok(if lines.is_empty() { String::new() } else { format!(" (on-target line {} too)", lines.join(", ")) })
    }
}
