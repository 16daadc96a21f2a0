//! iceoryx2 services of piezod: telemetry batches and status out, commands in.
//! Message layouts in [`messages`], shared with the tools.

pub mod commands;
pub mod messages;
pub mod publisher;
pub mod requests;
pub mod scope;
pub mod steering;
pub mod subscriber;

use iceoryx2::config::Config as IoxConfig;
use iceoryx2::prelude::*;

/// An iceoryx2 node with an explicit default config (no "no config file"
/// warning) and no signal handler of its own (piezod handles signals), after
/// removing what dead processes left, so a daemon restarted after a crash can
/// create its services again and a tool finds no stale ports.
fn node() -> Result<Node<ipc::Service>, String> {
    let config = IoxConfig::default();
    remove_dead_nodes(&config);
    NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("iceoryx2 node: {e:?}"))
}

/// Releases the ports of processes that died without cleaning up (a
/// SIGKILLed tool): until then the daemon counts every batch it cannot
/// deliver to their full buffers as lost.
fn remove_dead_nodes(config: &IoxConfig) {
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// `piezod/<instance>/<what>` as an iceoryx2 service name.
fn service_name(instance: &str, what: &str) -> Result<ServiceName, String> {
    messages::service_name(instance, what).as_str().try_into().map_err(|e| format!("service name: {e:?}"))
}
