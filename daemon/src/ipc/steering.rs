//! Where the IPC thread takes a command: the walking piezo's validator
//! (changes then go to the RT thread), or the nanopositioner's learner,
//! which owns everything IIC. Clearing a fault always goes to the RT thread.

use std::sync::mpsc::SyncSender;
use std::time::Duration;

use crossbeam_queue::ArrayQueue;

use super::commands::Validator;
use super::messages::*;
use crate::iic_learner::IicRequest;
use crate::runtime::StationChange;

/// The command's destination for this daemon's stage.
#[derive(Debug)]
pub enum Steering {
    Walking(Box<Validator>),
    Nanopositioner(SyncSender<IicRequest>),
}

/// How long the IPC thread waits for the learner's answer.
const LEARNER_TIMEOUT: Duration = Duration::from_secs(1);

impl Steering {
    pub fn handle(&mut self, c: &Command, changes: &ArrayQueue<StationChange>) -> CommandReply {
        let queue = |change| match changes.push(change) {
            Ok(()) => CommandReply::new(true, 0, "accepted: applied before the next cycle"),
            Err(_) => CommandReply::new(false, REJECT_BUSY, "too many changes pending; retry"),
        };
        match self {
            Steering::Nanopositioner(_) if c.version == VERSION && c.kind == CMD_CLEAR_FAULT => {
                queue(StationChange::ClearFault)
            }
            Steering::Nanopositioner(learner) => {
                let (reply, answer) = std::sync::mpsc::sync_channel(1);
                if learner.send(IicRequest { command: Box::new(*c), reply }).is_err() {
                    return CommandReply::new(false, REJECT_BUSY, "the IIC learner has stopped");
                }
                answer
                    .recv_timeout(LEARNER_TIMEOUT)
                    .unwrap_or_else(|_| CommandReply::new(false, REJECT_BUSY, "the IIC learner did not answer; retry"))
            }
            Steering::Walking(v) => match v.validate(c) {
                Ok(change) => queue(change),
                Err((code, why)) => CommandReply::new(false, code, &why),
            },
        }
    }
}
