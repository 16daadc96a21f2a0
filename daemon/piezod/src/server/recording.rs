//! The data recorder's IPC half: its requests ([`RecordControl`]: start,
//! stop, trigger, each acknowledged by the RT thread before the answer) and
//! the `record` service ([`RecordPump`]). Each poll the RT
//! thread's rows go out in [`RecordBatch`]es of one session each (a
//! session's last batch says it ended); a recording no tool listens to any
//! more ends itself after [`LEASE`], so a killed tool cannot leave the RT
//! thread copying for nobody.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use protocol::iox::{self, TransportError};
use protocol::messages::{RECORD_ROWS, RECORD_SIGNALS, RecordBatch, VERSION};
use protocol::signals::{Signal, StageShape, Trigger};
use protocol::{Recording, Reject, Rejection};

use crate::rt::monotonic_ns;
use crate::rt::recording::{Order, RecordRow, RecordSpec, RecorderShared};

/// Subscriber buffer, in batches: at least half a second at 20 kHz (a
/// poll a millisecond hands over ~20 rows), like telemetry's a stall a
/// tool may take without loss. Batches beyond it are not delivered to that
/// tool, which sees the gap in `sequence`.
const SUBSCRIBER_BUFFER: usize = 512;
/// Tools recording at once (one recording, but a viewer beside it).
const MAX_SUBSCRIBERS: usize = 4;
/// The publisher's segment (as telemetry's, see there), checked free first.
pub const RECORD_SEGMENT_BYTES: u64 = (MAX_SUBSCRIBERS * (SUBSCRIBER_BUFFER + 8) * size_of::<RecordBatch>()) as u64;
/// How long a recording runs with no subscriber before it ends itself.
const LEASE: Duration = Duration::from_secs(2);

/// The `record` service and the batch being filled.
pub struct RecordPump {
    service: PortFactory<ipc::Service, RecordBatch, ()>,
    publisher: Publisher<ipc::Service, RecordBatch, ()>,
    batch: Box<RecordBatch>,
    /// Since when the armed recording has had no subscriber.
    alone_since: Option<Instant>,
}

impl std::fmt::Debug for RecordPump {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordPump").field("session", &self.batch.session).finish()
    }
}

impl RecordPump {
    pub fn create(node: &Node<ipc::Service>, instance: &str) -> Result<Self, TransportError> {
        protocol::shm::room(RECORD_SEGMENT_BYTES)?;
        let name = iox::service_name(instance, iox::RECORD)?;
        let (service, publisher) =
            super::streams::discarding_service(node, &name, SUBSCRIBER_BUFFER, MAX_SUBSCRIBERS, "record service")?;
        Ok(Self { service, publisher, batch: Box::default(), alone_since: None })
    }

    /// Hands over every row the RT thread queued, and ends a recording
    /// nobody listens to.
    pub fn pump(&mut self, rt: &RecorderShared) {
        self.batch.period_ns = rt.period_ns.load(std::sync::atomic::Ordering::Acquire);
        while let Some(row) = rt.rows.pop() {
            self.take(&row);
        }
        if self.batch.count > 0 {
            self.publish();
        }
        self.keep_lease(rt);
    }

    fn take(&mut self, row: &RecordRow) {
        if row.session != self.batch.session {
            if self.batch.count > 0 {
                self.publish();
            }
            let period_ns = self.batch.period_ns;
            *self.batch = RecordBatch { session: row.session, period_ns, ..RecordBatch::default() };
        }
        let b = &mut *self.batch;
        b.dropped_before = row.dropped_before;
        if row.ended {
            b.ended = 1;
            self.publish();
            return;
        }
        let i = b.count as usize;
        (b.k[i], b.t_ns[i], b.values[i]) = (row.k, row.t_ns, row.values);
        b.trigger_k = row.trigger_k;
        b.signals = row.signals;
        b.count += 1;
        if b.count as usize == RECORD_ROWS {
            self.publish();
        }
    }

    /// Sends the batch (lost to every subscriber if the loan or send fails:
    /// they see the gap in `sequence`) and starts the next of the session.
    fn publish(&mut self) {
        let b = &mut *self.batch;
        b.version = VERSION;
        b.realtime_ns = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
        b.monotonic_ns = monotonic_ns();
        if let Err(e) = self.publisher.loan_uninit().map(|s| s.write_payload(*b).send()) {
            tracing::warn!(session = b.session, sequence = b.sequence, "record batch not sent: {e:?}");
        }
        b.sequence += 1;
        b.count = 0;
    }

    fn keep_lease(&mut self, rt: &RecorderShared) {
        let armed = rt.armed();
        if armed == 0 || self.service.dynamic_config().number_of_subscribers() > 0 {
            self.alone_since = None;
            return;
        }
        let since = *self.alone_since.get_or_insert_with(Instant::now);
        if since.elapsed() >= LEASE && rt.orders.push(Order::Disarm { session: armed }).is_ok() {
            tracing::warn!(session = armed, "recording {armed} ended: no tool has listened for {LEASE:?}");
            self.alone_since = None;
        }
    }
}

/// How long a request waits for the RT thread to take its order.
const ACK_TIMEOUT: Duration = Duration::from_millis(200);

/// The recorder's requests, as the IPC thread answers them.
#[derive(Debug)]
pub struct RecordControl {
    shape: StageShape,
    last_session: u32,
    /// The armed session's trigger, for `record-trigger`.
    trigger: Option<(u32, Trigger)>,
}

impl RecordControl {
    pub fn new(shape: StageShape) -> Self {
        Self { shape, last_session: 0, trigger: None }
    }

    /// Carries out `r`: the reply's text and the session it concerns.
    pub fn handle(&mut self, r: Recording, rt: &RecorderShared) -> Result<(String, u32), Rejection> {
        let armed = rt.armed();
        match r {
            Recording::Start { .. } if armed != 0 => {
                Err(Rejection::new(Reject::Busy, format!("recording {armed} is running: end it first (record-stop)")))
            }
            Recording::Start { signals, divider, trigger } => self.start(&signals, divider, trigger, rt),
            Recording::Stop | Recording::Trigger if armed == 0 => {
                Err(Rejection::new(Reject::NotApplicable, "no recording is running"))
            }
            Recording::Stop => {
                let _ = rt.orders.push(Order::Disarm { session: armed });
                if !acknowledged(|| rt.armed() != armed) {
                    return Err(Rejection::new(Reject::Busy, "the RT loop did not take the stop; retry"));
                }
                Ok((format!("recording {armed} stopped"), armed))
            }
            Recording::Trigger => match self.trigger {
                Some((session, Trigger::Command)) if session == armed => {
                    rt.orders
                        .push(Order::Fire { session })
                        .map_err(|_| Rejection::new(Reject::Busy, "the recorder's orders are full; retry"))?;
                    Ok((format!("recording {session} triggered"), session))
                }
                Some((session, t)) if session == armed => Err(Rejection::new(
                    Reject::NotApplicable,
                    format!("recording {session} waits for its trigger '{t}', not a command"),
                )),
                _ => Err(Rejection::new(Reject::NotApplicable, format!("recording {armed} is not this daemon's own"))),
            },
        }
    }

    fn start(
        &mut self,
        signals: &[Signal],
        divider: u32,
        trigger: Trigger,
        rt: &RecorderShared,
    ) -> Result<(String, u32), Rejection> {
        let refuse = |e: protocol::signals::SignalError| Rejection::new(Reject::NotApplicable, e.0);
        for s in signals {
            s.check(self.shape).map_err(refuse)?;
        }
        if let Trigger::Threshold { signal, .. } = trigger {
            signal.check(self.shape).map_err(refuse)?;
        }
        if matches!(trigger, Trigger::Trial) && self.shape.walking {
            return Err(Rejection::new(Reject::NotApplicable, "the trial trigger is a nanopositioner's"));
        }
        let Some(&first) = signals.first() else {
            return Err(Rejection::new(Reject::Length, "a recording names at least one signal"));
        };
        if signals.len() > RECORD_SIGNALS {
            return Err(Rejection::new(Reject::Length, format!("a recording takes at most {RECORD_SIGNALS} signals")));
        }
        self.last_session = self.last_session.wrapping_add(1).max(1);
        let session = self.last_session;
        let mut spec = RecordSpec { session, signals: [first; RECORD_SIGNALS], n: signals.len(), divider, trigger };
        spec.signals[..signals.len()].copy_from_slice(signals);
        rt.orders
            .push(Order::Arm(spec))
            .map_err(|_| Rejection::new(Reject::Busy, "the recorder's orders are full; retry"))?;
        if !acknowledged(|| rt.armed() == session) {
            // Taken back, should the loop run again after all.
            let _ = rt.orders.push(Order::Disarm { session });
            return Err(Rejection::new(Reject::Busy, "the RT loop did not take the recording: is it running?"));
        }
        self.trigger = Some((session, trigger));
        let every = if divider == 1 { "every cycle".to_owned() } else { format!("every {divider} cycles") };
        Ok((format!("recording {session}: {} signal(s) {every}, trigger {trigger}", signals.len()), session))
    }
}

/// Whether `done` comes true within [`ACK_TIMEOUT`] (the RT thread takes
/// orders at its next cycle).
fn acknowledged(done: impl Fn() -> bool) -> bool {
    let start = Instant::now();
    while !done() {
        if start.elapsed() > ACK_TIMEOUT {
            return false;
        }
        std::thread::sleep(Duration::from_micros(100));
    }
    true
}
