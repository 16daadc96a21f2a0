//! Where the IPC thread takes a request: the walking piezo's validator
//! (changes then go to the RT thread), or the nanopositioner's learner,
//! which owns everything IIC. Clearing a fault always goes to the RT thread.

use std::sync::Arc;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::time::Duration;

use protocol::messages::{Command, CommandReply};
use protocol::{Reject, Rejection, Request};

use crate::rt::{LoopCommand, RtShared};
use crate::stations::nanopositioner::{IicRequest, ToRt};
use crate::stations::walking::{Validator, WalkingChange};

/// What the IPC thread hands each request it receives to.
pub trait Steer: Send {
    /// Decodes, validates and carries out (or queues) one command.
    fn handle(&mut self, c: &Command) -> CommandReply {
        let outcome = Request::try_from(c).and_then(|r| {
            let what = r.kind().name();
            let reply = self.steer(r);
            match &reply {
                Ok(text) => tracing::info!(request = what, "{text}"),
                Err(e) => tracing::info!(request = what, code = e.code.name(), reason = %e.reason, "request rejected"),
            }
            reply
        });
        match outcome {
            Ok(text) => CommandReply::accepted(&text),
            Err(e) => e.into(),
        }
    }

    /// One decoded request; the text of an acceptance.
    fn steer(&mut self, r: Request) -> Result<String, Rejection>;
}

/// Queues `command` for the RT thread's next safe point.
fn queue<C>(changes: &RtShared<C>, command: LoopCommand<C>) -> Result<String, Rejection> {
    changes
        .changes
        .push(command)
        .map(|()| "accepted: applied before the next cycle".to_string())
        .map_err(|_| Rejection::new(Reject::Busy, "too many changes pending; retry"))
}

/// The walking piezo: validated here, applied by the RT thread.
#[derive(Debug)]
pub struct WalkingSteering {
    pub validator: Box<Validator>,
    pub shared: Arc<RtShared<WalkingChange>>,
}

impl Steer for WalkingSteering {
    fn steer(&mut self, r: Request) -> Result<String, Rejection> {
        if r == Request::ClearFault {
            return queue(&self.shared, LoopCommand::ClearFault);
        }
        let change = self.validator.validate(&r)?;
        queue(&self.shared, LoopCommand::Station(change))
    }
}

/// How long the IPC thread waits for the learner's answer.
const LEARNER_TIMEOUT: Duration = Duration::from_secs(1);

/// The nanopositioner: the learner validates and carries out.
#[derive(Debug)]
pub struct NanopositionerSteering {
    pub learner: SyncSender<IicRequest>,
    pub shared: Arc<RtShared<ToRt>>,
}

impl Steer for NanopositionerSteering {
    fn steer(&mut self, r: Request) -> Result<String, Rejection> {
        if r == Request::ClearFault {
            return queue(&self.shared, LoopCommand::ClearFault);
        }
        let (reply, answer) = sync_channel(1);
        if self.learner.send(IicRequest { request: r, reply }).is_err() {
            return Err(Rejection::new(Reject::Busy, "the IIC learner has stopped"));
        }
        let reply = answer
            .recv_timeout(LEARNER_TIMEOUT)
            .map_err(|_| Rejection::new(Reject::Busy, "the IIC learner did not answer; retry"))?;
        match protocol::request::rejection(&reply) {
            None => Ok(reply.text()),
            Some(e) => Err(e),
        }
    }
}
