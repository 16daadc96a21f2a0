//! piezod beyond its host: the Zenoh key expressions `piezod-bridge`
//! serves and every remote tool uses, and the payloads as bytes. The bytes
//! are the iceoryx2 payloads unchanged (`#[repr(C)]`, so the C header and
//! the ctypes mirrors decode them too), and the Zenoh encoding's schema
//! names the payload type with its version, as the iceoryx2 type name does.
//!
//! Keys, for a daemon instance `I` on host `H`:
//! - `piezod/H/I/telemetry`: every `TelemetryBatch`;
//! - `piezod/H/I/status`: every `Status`;
//! - `piezod/H/I/record`: the data recorder's `RecordBatch`es, while a
//!   recording started through this bridge has a subscriber here;
//! - `piezod/H/I/run`: a queryable answering the run's description (JSON:
//!   build, profile, design, host; `runtime::current_run`);
//! - `piezod/H/I/command` and `piezod/H/I/command/<user>`: a queryable; a
//!   query's payload is a `Command`, its reply a `CommandReply` (the user:
//!   [`command_key`]);
//! - `piezod/H/I/sync`: a queryable the bridge answers itself, at once and
//!   empty: a subscriber that asks after declaring itself receives every
//!   telemetry batch after the answer (see [`SYNC`]);
//! - `piezod/H/I`: a liveliness token while the bridge serves the instance;
//! - `piezod-bridge/H/status`: the bridge's own counters (JSON).

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::{Command, CommandReply, RecordBatch, Status, TelemetryBatch};

/// The first segment of every instance's keys.
pub const ROOT: &str = "piezod";

/// `piezod/<host>/<instance>/<what>` (`what` as in `iox`: telemetry, status, command).
pub fn key(host: &str, instance: &str, what: &str) -> String {
    format!("{ROOT}/{host}/{instance}/{what}")
}

/// The `what` of the sync queryable. A new Zenoh subscriber is not in the
/// bridge's routes at once: for the first milliseconds some batches reach
/// it and some do not (a subscriber declared while batches are in flight
/// saw one batch, then a gap of six, on loopback). The bridge answers a
/// sync query after it has taken every declaration sent before it (one
/// link, in order), and sends every later batch on the same link: batches
/// received after the answer have no gap the bridge did not see.
pub const SYNC: &str = "sync";

/// The `what` of the run-description queryable.
pub const RUN: &str = "run";

/// The command key of an instance: `piezod/<host>/<instance>/command`, or
/// with the sender's Zenoh user after it (`…/command/<user>`), which is
/// how an authenticating bridge learns who sends (its access rules let a
/// user query only the key with its own name: deploy/zenoh/).
pub fn command_key(host: &str, instance: &str, user: Option<&str>) -> String {
    let base = key(host, instance, crate::iox::COMMAND);
    match user {
        Some(u) => format!("{base}/{u}"),
        None => base,
    }
}

/// The liveliness token of an instance a bridge serves.
pub fn liveliness_key(host: &str, instance: &str) -> String {
    format!("{ROOT}/{host}/{instance}")
}

/// Every instance's liveliness token, on every host.
pub const ALL_INSTANCES: &str = "piezod/*/*";

/// The bridge's own status on `host`.
pub fn bridge_status_key(host: &str) -> String {
    format!("piezod-bridge/{host}/status")
}

/// `(host, instance)` of a liveliness key `piezod/<host>/<instance>`.
pub fn parse_liveliness_key(key: &str) -> Option<(&str, &str)> {
    let mut parts = key.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(ROOT), Some(host), Some(instance), None) => Some((host, instance)),
        _ => None,
    }
}

/// Whether `s` can stand as one segment of a key: not empty, and none of
/// the characters Zenoh gives a meaning (`/ * $ ? # @`).
pub fn is_key_segment(s: &str) -> bool {
    !s.is_empty() && !s.chars().any(|c| matches!(c, '/' | '*' | '$' | '?' | '#' | '@') || c.is_whitespace())
}

/// A payload sent as its bytes. Sealed: only the five messages, whose
/// fields are integers, floats and byte arrays, so that every bit pattern
/// of their size is a valid value and [`from_bytes`](Wire::from_bytes) is sound.
pub trait Wire: ZeroCopySend + Copy + sealed::Sealed {
    /// The payload's iceoryx2 type name: the schema of its Zenoh encoding.
    fn wire_name() -> &'static str {
        // SAFETY: only reads the name the derive wrote.
        unsafe { <Self as ZeroCopySend>::type_name() }
    }

    /// The value's bytes, as in shared memory.
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: `Self` is `#[repr(C)]` plain data (see the trait), so its
        // `size_of` bytes are initialised (padding is spelled out as fields).
        unsafe { core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>()) }
    }

    /// The value these bytes hold; `None` unless there are exactly `size_of::<Self>()`.
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != size_of::<Self>() {
            return None;
        }
        // SAFETY: the length is right, any bit pattern is a valid `Self`
        // (see the trait), and the read copes with any alignment.
        Some(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<Self>()) })
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for super::TelemetryBatch {}
    impl Sealed for super::Status {}
    impl Sealed for super::Command {}
    impl Sealed for super::CommandReply {}
    impl Sealed for super::RecordBatch {}
}

impl Wire for TelemetryBatch {}
impl Wire for Status {}
impl Wire for Command {}
impl Wire for CommandReply {}
impl Wire for RecordBatch {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::VERSION;

    #[test]
    fn payloads_round_trip_as_bytes_and_a_wrong_length_is_refused() {
        let mut c = Command::new(4, [12.5, 0.0, 0.0, 0.0]);
        c.axis = 2;
        let back = Command::from_bytes(c.as_bytes()).unwrap();
        assert_eq!(back, c);
        assert!(Command::from_bytes(&c.as_bytes()[1..]).is_none());
        let mut odd = vec![0u8; size_of::<Command>() + 1];
        odd[1..].copy_from_slice(c.as_bytes());
        assert_eq!(Command::from_bytes(&odd[1..]).unwrap().version, VERSION, "unaligned bytes read");
        assert_eq!(TelemetryBatch::wire_name(), "piezod::TelemetryBatch::v4");
    }

    #[test]
    fn keys_name_host_and_instance() {
        assert_eq!(key("lab-3", "stage-a", "telemetry"), "piezod/lab-3/stage-a/telemetry");
        assert_eq!(parse_liveliness_key(&liveliness_key("lab-3", "stage-a")), Some(("lab-3", "stage-a")));
        assert_eq!(parse_liveliness_key("piezod/lab-3/stage-a/status"), None);
        assert!(
            is_key_segment("walking-piezo") && !is_key_segment("a/b") && !is_key_segment("*") && !is_key_segment("")
        );
    }
}
