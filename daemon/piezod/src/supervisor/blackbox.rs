//! The supervisor's side of the flight recorder: starts its writer with
//! what a dump's header says of the run, orders a dump on every fault (the
//! path goes into the fault's message), on `piezoctl blackbox save`, and on
//! a clean stop when the profile asks.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{Sender, channel};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::blackbox::header::{Device, seed};
use crate::blackbox::replay::{Mode, replayer};
use crate::blackbox::{self, Context, Order, Recorder};
use crate::config::Common;
use crate::error::Error;
use crate::rt::RtShared;
use crate::server::SaveDump;
use crate::stations::DeviceInfo;

/// The running writer.
#[derive(Debug)]
pub struct Writer {
    orders: Sender<Order>,
    handle: JoinHandle<Vec<PathBuf>>,
    context: Context,
    dump_on_stop: bool,
}

impl Writer {
    /// The writer of the flight recorder of `common` (the stage's `design`,
    /// what runs on which backend), `None` when it has none.
    pub fn start<C: Send + 'static>(
        common: &Common,
        design: serde_json::Value,
        (controller, backend): (&str, &str),
        info: DeviceInfo,
        shared: &Arc<RtShared<C>>,
    ) -> Result<Option<Self>, Error> {
        if !shared.blackbox.enabled() {
            return Ok(None);
        }
        let shadow = replayer(&common.file, &info, Mode::ClosedLoop);
        let device = Device { backend: backend.into(), seed: seed(common, backend), info };
        let context = Context::new(common, controller, device, design);
        let recorder = Recorder::new(context.clone(), common.blackbox().cycles(common.rate)).with_shadow(shadow);
        let (orders, inbox) = channel();
        let handle = blackbox::spawn(recorder, Arc::clone(shared), inbox, Duration::ZERO)
            .map_err(|e| Error::Setup(format!("cannot start the flight recorder: {e}")))?;
        Ok(Some(Self { orders, handle, context, dump_on_stop: common.blackbox().dump_on_stop }))
    }

    /// Orders a dump tagged `tag` and names its path (`None`: the writer is gone).
    fn order(orders: &Sender<Order>, context: &Context, tag: &str, reason: &str) -> Option<PathBuf> {
        let path = context.path(tag);
        let order = if tag == "fault" {
            Order::fault(path.clone(), reason)
        } else {
            Order::Dump { path: path.clone(), reason: reason.into(), after: Duration::ZERO }
        };
        orders.send(order).ok().map(|()| path)
    }

    /// What orders a fault's dump: for the event log.
    pub fn fault_dumps(&self) -> impl FnMut(&str) -> Option<PathBuf> + 'static {
        let (orders, context) = (self.orders.clone(), self.context.clone());
        move |reason| Self::order(&orders, &context, "fault", reason)
    }

    /// What orders a dump on request: for the IPC thread.
    pub fn save_requests(&self) -> SaveDump {
        let (orders, context) = (self.orders.clone(), self.context.clone());
        Box::new(move || Self::order(&orders, &context, "request", "piezoctl blackbox save"))
    }

    /// After the loop ended: the last dumps written (the stop's, when the
    /// profile asks and the run ended without a fault); every dump's path.
    pub fn finish(self, faulted: bool) -> Vec<PathBuf> {
        let stop = (self.dump_on_stop && !faulted).then(|| (self.context.path("stop"), "stop".to_string()));
        let _ = self.orders.send(Order::Finish { dump: stop });
        self.handle.join().unwrap_or_default()
    }
}
