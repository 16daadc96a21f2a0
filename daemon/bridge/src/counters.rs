//! What the bridge did and could not do, per instance: published on
//! `piezod-bridge/<host>/status` once a second as JSON, and logged at exit.

use serde::Serialize;

/// The counters of one served instance.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counters {
    /// Telemetry batches and status messages published on Zenoh.
    pub batches_forwarded: u64,
    pub statuses_forwarded: u64,
    /// The data recorder's batches published on Zenoh (recordings started
    /// through this bridge).
    pub record_batches_forwarded: u64,
    /// Batches the bridge's own iceoryx2 subscriber missed (sequence gaps):
    /// it did not keep up, so they never reached Zenoh.
    pub batches_missed: u64,
    /// Publications Zenoh refused.
    pub publish_errors: u64,
    /// Commands forwarded and answered, refused here (malformed: never
    /// forwarded), and unanswered by the daemon.
    pub commands_forwarded: u64,
    pub commands_refused: u64,
    pub commands_unanswered: u64,
    /// Times the instance's services were (re)opened: a daemon restart.
    pub attachments: u64,
}
