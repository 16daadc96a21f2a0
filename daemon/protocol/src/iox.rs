//! How a daemon's iceoryx2 services are reached: the node every process
//! opens, and the service names `piezod/<instance>/{telemetry,status,command}`.

use core::fmt;

use iceoryx2::config::Config as IoxConfig;
use iceoryx2::prelude::*;

use crate::messages;

/// The telemetry batches (publish-subscribe of `TelemetryBatch`).
pub const TELEMETRY: &str = "telemetry";
/// The once-a-second status (publish-subscribe of `Status`, history 1).
pub const STATUS: &str = "status";
/// Requests (request-response of `Command` → `CommandReply`).
pub const COMMAND: &str = "command";

/// An iceoryx2 call that failed, with what was being done.
#[derive(Debug, Clone)]
pub struct TransportError {
    pub what: String,
    pub detail: String,
}

impl TransportError {
    /// `what` failed with the iceoryx2 error `e`.
    pub fn new(what: impl Into<String>, e: impl fmt::Debug) -> Self {
        Self { what: what.into(), detail: format!("{e:?}") }
    }
}

impl fmt::Display for TransportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.what, self.detail)
    }
}

impl std::error::Error for TransportError {}

/// An iceoryx2 node with an explicit default config (no "no config file"
/// warning) and no signal handler of its own (piezod handles signals), after
/// removing what dead processes left, so a daemon restarted after a crash can
/// create its services again and a tool finds no stale ports.
pub fn node() -> Result<Node<ipc::Service>, TransportError> {
    let config = IoxConfig::default();
    remove_dead_nodes(&config);
    NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| TransportError::new("iceoryx2 node", e))
}

/// Releases the ports of processes that died without cleaning up (a
/// SIGKILLed tool): until then the daemon counts every batch it cannot
/// deliver to their full buffers as lost.
pub fn remove_dead_nodes(config: &IoxConfig) {
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// `piezod/<instance>/<what>` as an iceoryx2 service name.
pub fn service_name(instance: &str, what: &str) -> Result<ServiceName, TransportError> {
    messages::service_name(instance, what).as_str().try_into().map_err(|e| TransportError::new("service name", e))
}
