//! The tools' side of a running daemon's services: read its status (and
//! show it: `shown`), record telemetry with gap accounting, watch it
//! ([`scope`]), change it ([`set`]),
//! wait for an axis on target ([`on_target`]), save its flight recorder
//! ([`blackbox`]), run its data recorder ([`recording`]), on its host over iceoryx2 or
//! from anywhere through a bridge ([`remote`]).

pub mod blackbox;
pub mod deadline;
pub mod on_target;
pub mod recording;
pub mod remote;
pub mod scope;
pub mod set;
mod shown;
pub mod wave;

pub use shown::{StatusView, status_line};

use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use serde::Serialize;

use piezod::rt::{LatencyHistogram, monotonic_ns};
use protocol::iox::{self, TransportError, node, service_name};
use protocol::messages::{Command, CommandReply, Status, TelemetryBatch};
use protocol::{Addressed, Axis, Request};

use crate::error::Error;

/// Opens a running daemon's publish-subscribe service and subscribes to it.
fn subscribe<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    instance: &str,
    what: &str,
) -> Result<iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>, TransportError> {
    node.service_builder(&service_name(instance, what)?)
        .publish_subscribe::<T>()
        .open()
        .map_err(|e| TransportError::new(format!("no piezod instance '{instance}' is running ({what} service)"), e))?
        .subscriber_builder()
        .create()
        .map_err(|e| TransportError::new(format!("{what} subscriber"), e))
}

/// Where the verbs reach a daemon: on this host over iceoryx2, or through
/// a `piezod-bridge` over Zenoh.
#[derive(Debug)]
pub enum Link {
    Local,
    Remote(remote::Remote),
}

/// A daemon's stream (telemetry, or the data recorder's rows), batch by
/// batch, from either side of a [`Link`].
enum Feed<T: protocol::remote::Wire + std::fmt::Debug + 'static> {
    Local(Node<ipc::Service>, iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>),
    Remote(remote::Feed<T>),
}

impl<T: protocol::remote::Wire + std::fmt::Debug + 'static> Feed<T> {
    /// Subscribed to `what` (`iox::TELEMETRY`, `iox::RECORD`) from now on.
    fn open(link: &Link, instance: &str, what: &str) -> Result<Self, Error> {
        Ok(match link {
            Link::Local => {
                let node = node(instance)?;
                let sub = subscribe::<T>(&node, instance, what)?;
                Feed::Local(node, sub)
            }
            Link::Remote(r) => Feed::Remote(r.feed(instance, what)?),
        })
    }

    /// The next batch, or `None` after a short wait.
    fn next(&mut self) -> Result<Option<T>, Error> {
        const WAIT: Duration = Duration::from_micros(200);
        match self {
            Feed::Local(node, sub) => match sub.receive().map_err(|e| TransportError::new("subscriber", e))? {
                Some(b) => Ok(Some(*b)),
                None => {
                    let _ = node.wait(WAIT);
                    Ok(None)
                }
            },
            Feed::Remote(feed) => feed.next(WAIT),
        }
    }
}

/// The daemon's latest status.
pub fn status(link: &Link, instance: &str, timeout: Duration) -> Result<Status, Error> {
    match link {
        Link::Local => read_status(instance, timeout),
        Link::Remote(r) => r.status(instance, timeout),
    }
}

/// Every instance with a prefix file in this host's runtime directory,
/// with its status (none for one that does not answer).
pub fn local_fleet(timeout: Duration) -> Vec<remote::FleetRow> {
    let dir = protocol::runtime::runtime_dir();
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "this host".into());
    let Ok(entries) = std::fs::read_dir(&dir) else { return Vec::new() };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok()?.strip_suffix(".prefix").map(str::to_owned))
        .collect();
    names.sort();
    names.into_iter().map(|n| remote::FleetRow::of(&host, &n, read_status(&n, timeout).ok().as_ref())).collect()
}

/// The daemon's latest status on this host (it keeps one in history, so this answers at once).
pub fn read_status(instance: &str, timeout: Duration) -> Result<Status, Error> {
    let node = node(instance)?;
    let sub = subscribe::<Status>(&node, instance, iox::STATUS)?;
    poll(&node, timeout, || Ok(sub.receive().map_err(|e| TransportError::new("status", e))?.map(|s| *s)))?
        .ok_or_else(|| Error::Invalid(format!("instance '{instance}' published no status within {timeout:?}")))
}

/// Calls `f` until it yields something or `timeout` passes, waiting 1 ms between calls.
fn poll<T>(
    node: &Node<ipc::Service>,
    timeout: Duration,
    mut f: impl FnMut() -> Result<Option<T>, TransportError>,
) -> Result<Option<T>, TransportError> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(v) = f()? {
            return Ok(Some(v));
        }
        let _ = node.wait(Duration::from_millis(1));
    }
    Ok(None)
}

/// What a recording got, and what it missed (the JSON sidecar of the CSV).
#[derive(Debug, Clone, Serialize)]
pub struct RecordReport {
    pub instance: String,
    pub samples: u64,
    pub batches: u64,
    /// Batches missing by sequence number (lost to this subscriber's full buffer).
    pub sequence_gaps: u64,
    /// Samples missing by cycle index, in all.
    pub lost_samples: u64,
    /// Of those, samples the daemon's RT ring could not hand over.
    pub rt_dropped: u64,
    /// Sample taken (RT wake-up) → this tool has it, µs.
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    pub latency_max_us: f64,
    pub columns: Vec<&'static str>,
    /// Why the record ended before its duration (a write to the CSV failed:
    /// a full disk, say); `None`: it is complete.
    pub partial: Option<String>,
}

const COLUMNS: [&str; 25] = [
    "k",
    "t_ns",
    "r_nm",
    "y_nm",
    "e_nm",
    "w_nm",
    "u_hz",
    "alpha_rad",
    "capacitive_nm",
    "v1_v",
    "v2_v",
    "v3_v",
    "v4_v",
    "delay_samples",
    "flags",
    "feedforward_v",
    "trial",
    "y_r_nm",
    "y_y_nm",
    "y_e_nm",
    "y_feedforward_v",
    "z_r_nm",
    "z_y_nm",
    "z_e_nm",
    "z_feedforward_v",
];

/// Records `duration` of telemetry to CSV (`None`: only count). Floats are
/// written with Rust's shortest round-trip formatting: they read back
/// exactly. The latency is from a sample's wake-up (the daemon host's
/// monotonic clock) to this tool: meaningful on the daemon's host, and
/// over Zenoh on loopback.
pub fn record(link: &Link, instance: &str, duration: Duration, out: Option<&Path>) -> Result<RecordReport, Error> {
    let mut feed = Feed::<TelemetryBatch>::open(link, instance, iox::TELEMETRY)?;
    let mut csv = match out {
        Some(p) => {
            let mut w = BufWriter::new(std::fs::File::create(p).map_err(|e| Error::file(p, e))?);
            writeln!(w, "{}", COLUMNS.join(",")).map_err(|e| Error::file(p, e))?;
            Some(w)
        }
        None => None,
    };
    let csv_path = out.unwrap_or(Path::new("-"));
    let mut latency = LatencyHistogram::default();
    let (mut samples, mut batches, mut gaps, mut lost) = (0u64, 0u64, 0u64, 0u64);
    let (mut next_seq, mut next_k, mut first_dropped, mut last_dropped) = (None::<u64>, None::<u64>, None, 0);
    let start = Instant::now();
    let mut partial = None;
    'recording: while start.elapsed() < duration {
        while let Some(batch) = feed.next()? {
            let now = monotonic_ns();
            let b: &TelemetryBatch = &batch;
            if let Some(expected) = next_seq {
                gaps += b.sequence.saturating_sub(expected);
            }
            next_seq = Some(b.sequence + 1);
            first_dropped.get_or_insert(b.dropped_before);
            last_dropped = b.dropped_before;
            batches += 1;
            for s in &b.samples[..(b.count as usize).min(b.samples.len())] {
                if let Some(expected) = next_k {
                    lost += s.k.saturating_sub(expected);
                }
                next_k = Some(s.k + 1);
                samples += 1;
                if let Some(w) = csv.as_mut()
                    && let Err(e) = writeln!(
                        w,
                        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                        s.k,
                        s.t_ns,
                        s.r_nm,
                        s.y_nm,
                        s.e_nm,
                        s.w_nm,
                        s.u_hz,
                        s.alpha_rad,
                        s.capacitive_nm,
                        s.volts[0],
                        s.volts[1],
                        s.volts[2],
                        s.volts[3],
                        s.delay_samples,
                        s.flags,
                        s.feedforward_v,
                        s.trial,
                        s.more_axes[0].r_nm,
                        s.more_axes[0].y_nm,
                        s.more_axes[0].e_nm,
                        s.more_axes[0].feedforward_v,
                        s.more_axes[1].r_nm,
                        s.more_axes[1].y_nm,
                        s.more_axes[1].e_nm,
                        s.more_axes[1].feedforward_v
                    )
                {
                    partial = Some(format!("cut short after {samples} samples: writing {}: {e}", csv_path.display()));
                    break 'recording;
                }
            }
            if let Some(last) = b.samples[..b.count as usize].last() {
                latency.record(now - last.t_ns);
            }
        }
    }
    if let Some(mut w) = csv
        && let Err(e) = w.flush()
    {
        partial.get_or_insert(format!("cut short: writing {}: {e}", csv_path.display()));
    }
    let report = RecordReport {
        instance: instance.to_owned(),
        samples,
        batches,
        sequence_gaps: gaps,
        lost_samples: lost,
        rt_dropped: last_dropped - first_dropped.unwrap_or(last_dropped),
        latency_p50_us: latency.quantile_us(0.5),
        latency_p99_us: latency.quantile_us(0.99),
        latency_max_us: latency.max_us(),
        columns: COLUMNS.to_vec(),
        partial,
    };
    if let Some(p) = out {
        let sidecar = p.with_extension("csv.json");
        let json = serde_json::to_string_pretty(&report).map_err(|e| Error::file(&sidecar, e))?;
        std::fs::write(&sidecar, json).map_err(|e| Error::file(&sidecar, e))?;
    }
    Ok(report)
}

/// Sends one request of the loop or the stage (addressed to x) and waits
/// for the daemon's acceptance; a refusal is [`Error::Request`].
pub fn ask(link: &Link, instance: &str, request: Request) -> Result<CommandReply, Error> {
    let command = Command::try_from(&Addressed { axis: Axis::X, request })?;
    let reply = send_command(link, instance, command, Duration::from_secs(5))?;
    if reply.accepted != 1 {
        return Err(Error::Request(protocol::Rejection::new(
            protocol::Reject::try_from(reply.code).unwrap_or(protocol::Reject::Unknown),
            reply.text(),
        )));
    }
    Ok(reply)
}

/// Sends one command and waits for the daemon's answer.
pub fn send_command(link: &Link, instance: &str, command: Command, timeout: Duration) -> Result<CommandReply, Error> {
    if let Link::Remote(r) = link {
        return r.command(instance, &command, timeout);
    }
    let node = node(instance)?;
    let service = node
        .service_builder(&service_name(instance, iox::COMMAND)?)
        .request_response::<Command, CommandReply>()
        .open()
        .map_err(|e| TransportError::new(format!("no piezod instance '{instance}' is running (command service)"), e))?;
    let client = service.client_builder().create().map_err(|e| TransportError::new("command client", e))?;
    let pending = client.send_copy(command).map_err(|e| TransportError::new("sending the command", e))?;
    poll(&node, timeout, || Ok(pending.receive().map_err(|e| TransportError::new("reply", e))?.map(|r| *r)))?
        .ok_or_else(|| Error::Invalid(format!("instance '{instance}' did not answer within {timeout:?}")))
}
