//! The IPC thread of piezod: drains the RT thread's telemetry ring into
//! iceoryx2 batches (and the data recorder's rows: [`recording`]),
//! publishes the status once a second, and hands each request to its
//! [`Steering`]. It owns every iceoryx2 port (they are not
//! `Send`, and their first sends allocate: the RT thread must never own one).

mod recording;
mod steering;
mod streams;
mod triggers;
mod waves;

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::port::update_connections::UpdateConnections as _;
use iceoryx2::prelude::*;
use protocol::iox::{self, Place, TransportError};
use protocol::messages::{BATCH_SAMPLES, Command, CommandReply, Status, TelemetryBatch, VERSION};
use protocol::signals::StageShape;

use crate::rt::RtShared;
pub use steering::{LearnerInbox, SaveDump, StageRequests, Steering};
pub use triggers::TriggerDesk;
pub use waves::WaveDesk;

/// What the IPC thread needs from the others.
#[derive(Debug)]
pub struct IpcShared {
    /// The latest status, written by the supervisor each second.
    pub status: Mutex<Status>,
    pub batches: AtomicU64,
    /// Telemetry subscribers at the last publish.
    pub subscribers: AtomicU64,
    /// Batches subscribers did not get (a full buffer, or a failed
    /// publish: lost to each of them), summed over subscribers.
    pub subscriber_lost: AtomicU64,
    /// The loop's state in the last status published (unconfigured before
    /// the first): what a client asking now is told, so "ready" can mean
    /// what it sees.
    pub published_state: AtomicU32,
    pub stop: AtomicBool,
}

impl IpcShared {
    /// Says in the status, from the first one on, which stage runs (what a
    /// tool looks the recorder's signal names up against).
    pub fn announce(&self, shape: StageShape) {
        if let Ok(mut s) = self.status.lock() {
            s.stage = u32::from(!shape.walking);
            s.axes = shape.axes as u32;
        }
    }

    pub fn new() -> Arc<Self> {
        Arc::new(Self {
            status: Mutex::new(Status::default()),
            batches: AtomicU64::new(0),
            subscribers: AtomicU64::new(0),
            subscriber_lost: AtomicU64::new(0),
            published_state: AtomicU32::new(protocol::State::Unconfigured as u32),
            stop: AtomicBool::new(false),
        })
    }
}

/// Subscriber buffer of the telemetry service, in batches: one second at
/// 20 kHz with batches of ≥ 20 samples, so a tool that stalls briefly
/// loses nothing. Beyond that the batches it has no room for are not
/// delivered to it (and counted here): safe overflow would drop its oldest
/// ones just as harmlessly, but silently — the daemon could not say in its
/// status what a slow subscriber lost. Discarding never blocks `send`.
const SUBSCRIBER_BUFFER: usize = 1024;
const MAX_SUBSCRIBERS: usize = 16;
/// The telemetry publisher's data segment as iceoryx2 0.10 sizes it: a
/// batch for every place in every subscriber's buffer and a few in flight
/// (203,123,646 bytes measured in `/dev/shm` for these numbers; this says
/// 203,427,840). Checked free before the service is made.
const TELEMETRY_SEGMENT_BYTES: u64 = (MAX_SUBSCRIBERS * (SUBSCRIBER_BUFFER + 8) * size_of::<TelemetryBatch>()) as u64;
/// Poll period of the IPC thread: bounds the telemetry latency.
const POLL: Duration = Duration::from_millis(1);
/// How often ports of dead processes are released.
const CLEANUP_EVERY: Duration = Duration::from_secs(1);

/// Runs until `ipc.stop`; `ready` reports whether the services exist.
pub fn run<S: StageRequests>(
    instance: &str,
    place: &Place,
    rt: &RtShared<S::Change>,
    ipc: &IpcShared,
    mut steering: Steering<S>,
    ready: std::sync::mpsc::SyncSender<Result<(), TransportError>>,
) -> Result<(), TransportError> {
    let setup = || -> Result<_, TransportError> {
        protocol::shm::room(TELEMETRY_SEGMENT_BYTES)?;
        let node = place.node()?;
        let name = |what| iox::service_name(instance, what);
        let what = format!("telemetry service (is instance '{instance}' already running?)");
        let (telemetry, tp) = streams::discarding_service::<TelemetryBatch>(
            &node,
            &name(iox::TELEMETRY)?,
            SUBSCRIBER_BUFFER,
            MAX_SUBSCRIBERS,
            &what,
        )?;
        let status = node
            .service_builder(&name(iox::STATUS)?)
            .publish_subscribe::<Status>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(4)
            .history_size(1)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(1)
            .create()
            .map_err(|e| TransportError::new("status service", e))?;
        let command = node
            .service_builder(&name(iox::COMMAND)?)
            .request_response::<Command, CommandReply>()
            .max_servers(1)
            .max_clients(MAX_SUBSCRIBERS)
            .enable_safe_overflow_for_responses(true)
            .create()
            .map_err(|e| TransportError::new("command service", e))?;
        let sp = status.publisher_builder().create().map_err(|e| TransportError::new("status publisher", e))?;
        let server = command.server_builder().create().map_err(|e| TransportError::new("command server", e))?;
        let record = recording::RecordPump::create(&node, instance)?;
        Ok((node, telemetry, tp, sp, server, record))
    };
    let (node, telemetry_service, telemetry, status, server, mut record) = match setup() {
        Ok(ports) => {
            let _ = ready.send(Ok(()));
            ports
        }
        Err(e) => {
            let _ = ready.send(Err(e.clone()));
            return Err(e);
        }
    };

    let mut batch = TelemetryBatch::default();
    let mut sequence = 0u64;
    let mut last_status_sequence = u64::MAX;
    let mut last_cleanup = Instant::now();
    let subscribers = || telemetry_service.dynamic_config().number_of_subscribers();
    loop {
        // Read the flag before draining, so the samples of the loop's last
        // cycles still go out after it stopped.
        let stopping = ipc.stop.load(Ordering::Acquire);
        let _ = node.wait(POLL);
        // Drain everything the RT thread queued, in batches.
        loop {
            let mut n = 0;
            while n < BATCH_SAMPLES {
                match rt.telemetry.pop() {
                    Some(s) => {
                        batch.samples[n] = s;
                        n += 1;
                    }
                    None => break,
                }
            }
            if n == 0 {
                break;
            }
            batch.version = VERSION;
            batch.count = n as u32;
            batch.sequence = sequence;
            batch.dropped_before = rt.telemetry_dropped.load(Ordering::Relaxed);
            batch.realtime_ns = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
            sequence += 1;
            // A subscriber attaching or leaving during `send` would be
            // counted as a loss: count against the smaller of the two counts.
            let before = subscribers();
            // A batch whose loan or send fails is lost to every subscriber:
            // counted as such (and logged), never silently.
            let recipients = match telemetry.loan_uninit().map(|s| s.write_payload(batch).send()) {
                Ok(Ok(n)) => n,
                Ok(Err(e)) => {
                    tracing::warn!(sequence = batch.sequence, "telemetry batch not sent: {e:?}");
                    0
                }
                Err(e) => {
                    tracing::warn!(sequence = batch.sequence, "telemetry batch not loaned: {e:?}");
                    0
                }
            };
            let connected = before.min(subscribers());
            ipc.subscribers.store(connected as u64, Ordering::Relaxed);
            ipc.subscriber_lost.fetch_add(connected.saturating_sub(recipients) as u64, Ordering::Relaxed);
            ipc.batches.store(sequence, Ordering::Relaxed);
            if n < BATCH_SAMPLES {
                break;
            }
        }
        record.pump(&rt.recorder);
        let snapshot = ipc.status.lock().map(|s| *s).ok();
        if let Some(s) = snapshot.filter(|s| s.sequence != last_status_sequence) {
            last_status_sequence = s.sequence;
            if let Ok(sample) = status.loan_uninit()
                && sample.write_payload(s).send().is_ok()
            {
                ipc.published_state.store(s.state, Ordering::Release);
            }
        }
        // A new status subscriber gets the latest status (history 1) now,
        // not with the next publish, up to a second later.
        let _ = status.update_connections();
        // Commands: validated off the RT thread, applied at its next safe point.
        while let Ok(Some(request)) = server.receive() {
            let reply = steering.handle(request.payload());
            let _ = request.send_copy(reply);
        }
        if last_cleanup.elapsed() >= CLEANUP_EVERY {
            last_cleanup = Instant::now();
            iox::remove_dead_nodes(node.config());
        }
        if stopping {
            return Ok(());
        }
    }
}
