//! How a daemon's iceoryx2 services are reached: the node every process
//! opens — with an iceoryx2 configuration of piezod's own ([`Place`]:
//! the runtime directory and the running daemon's prefix) — and the service
//! names `piezod/<instance>/{telemetry,status,command,record}`.

use core::fmt;
use std::path::PathBuf;

use iceoryx2::config::Config as IoxConfig;
use iceoryx2::prelude::*;

use crate::{messages, runtime, shm};

/// The telemetry batches (publish-subscribe of `TelemetryBatch`).
pub const TELEMETRY: &str = "telemetry";
/// The once-a-second status (publish-subscribe of `Status`, history 1).
pub const STATUS: &str = "status";
/// Requests (request-response of `Command` → `CommandReply`).
pub const COMMAND: &str = "command";
/// The data recorder's rows (publish-subscribe of `RecordBatch`).
pub const RECORD: &str = "record";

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

/// Where one run of an instance keeps its iceoryx2 files: the root under
/// the runtime directory and the prefix of every file, in the root and in
/// `/dev/shm`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place {
    pub dir: PathBuf,
    pub prefix: String,
}

impl Place {
    /// The place of the running `instance`, as a tool finds it.
    pub fn of_running(instance: &str) -> Result<Self, TransportError> {
        let dir = runtime::runtime_dir();
        let prefix = runtime::running_prefix(&dir, instance).map_err(|e| TransportError {
            what: match e {
                runtime::Unreachable::NotRunning { .. } | runtime::Unreachable::Ended { .. } => {
                    format!("no piezod instance '{instance}' is running")
                }
                _ => format!("piezod instance '{instance}'"),
            },
            detail: e.to_string(),
        })?;
        Ok(Self { dir, prefix })
    }

    /// The iceoryx2 configuration of this place.
    pub fn config(&self) -> Result<IoxConfig, TransportError> {
        let mut config = IoxConfig::default();
        let root = runtime::iceoryx2_root(&self.dir);
        let mut root = root.to_string_lossy().into_owned();
        root.push('/');
        config.global.set_root_path(
            &Path::new(root.as_bytes()).map_err(|e| TransportError::new(format!("iceoryx2 root {root}"), e))?,
        );
        config.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(|e| TransportError::new(format!("iceoryx2 prefix {}", self.prefix), e))?;
        Ok(config)
    }

    /// A node here with no signal handler of its own (piezod handles
    /// signals), after removing what dead processes left, so a daemon
    /// restarted after a crash can create its services again and a tool
    /// finds no stale ports.
    pub fn node(&self) -> Result<Node<ipc::Service>, TransportError> {
        shm::room(0)?;
        let config = self.config()?;
        remove_dead_nodes(&config);
        NodeBuilder::new()
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::new(format!("iceoryx2 node in {}", self.dir.display()), e))
    }
}

/// A tool's node for talking to the running `instance`.
pub fn node(instance: &str) -> Result<Node<ipc::Service>, TransportError> {
    Place::of_running(instance)?.node()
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
