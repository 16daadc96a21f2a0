//! One served instance: its iceoryx2 ports on one side, its Zenoh
//! publishers, queryable and liveliness token on the other. Built when the
//! instance runs (its prefix file names this run's iceoryx2 prefix) and
//! dropped when that run ends, which undeclares the token.

use std::time::{Duration, Instant};

use iceoryx2::port::client::Client;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::iox::{self, Place, TransportError, service_name};
use protocol::messages::{Command, CommandReply, Status, TelemetryBatch};
use protocol::remote::{self, Wire};
use protocol::{Addressed, Rejection};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};

use crate::counters::Counters;
use crate::payload::encoding;
use crate::recording::RecordRelay;
use crate::steering::{Sender, Steering};

/// How long a command may wait for the daemon's answer.
const COMMAND_TIMEOUT: Duration = Duration::from_secs(2);
/// Commands answered in one pass: a flood of queries waits its turn and
/// never keeps the status (and with it the relay's liveness) from flowing.
const QUERIES_PER_PASS: usize = 4;
/// At most one flight-recorder dump asked for through the bridge this often
/// per instance (each writes tens of MB on the daemon's host).
const BLACKBOX_SAVE_EVERY: Duration = Duration::from_secs(10);

/// A running daemon publishes its status every second: this much silence
/// means the run ended (or hangs), and the relay is dropped.
const STATUS_SILENCE: Duration = Duration::from_secs(3);

pub struct Relay {
    pub instance: String,
    /// The run this relay is attached to.
    pub prefix: String,
    node: Node<ipc::Service>,
    telemetry: Subscriber<ipc::Service, TelemetryBatch, ()>,
    status: Subscriber<ipc::Service, Status, ()>,
    commands: Client<ipc::Service, Command, (), CommandReply, ()>,
    telemetry_out: Publisher<'static>,
    status_out: Publisher<'static>,
    queries: Queryable<FifoChannelHandler<Query>>,
    syncs: Queryable<FifoChannelHandler<Query>>,
    runs: Queryable<FifoChannelHandler<Query>>,
    record: RecordRelay,
    _alive: LivelinessToken,
    next_sequence: Option<u64>,
    last_status: Instant,
    steering: Steering,
    last_blackbox_save: Option<Instant>,
    pub counters: Counters,
}

impl std::fmt::Debug for Relay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Relay").field("instance", &self.instance).field("prefix", &self.prefix).finish()
    }
}

impl Relay {
    /// Attaches to the run of `instance` at `place`, and declares its Zenoh side on `host`.
    pub fn open(
        session: &zenoh::Session,
        host: &str,
        instance: &str,
        place: Place,
        steering: Steering,
    ) -> Result<Self, String> {
        // One bridge per instance and host: a second would apply every
        // command twice and publish every sample twice. It stands by (the
        // next scan asks again) while another holds the instance's token.
        let token = remote::liveliness_key(host, instance);
        let others = session
            .liveliness()
            .get(&token)
            .timeout(Duration::from_millis(300))
            .wait()
            .map_err(|x| format!("{instance}: liveliness query: {x}"))?;
        if others.recv().is_ok_and(|r| r.result().is_ok()) {
            return Err(format!("{instance}: another bridge serves it ({token}): standing by"));
        }
        let e = |e: TransportError| e.to_string();
        let node = place.node().map_err(e)?;
        let open_pubsub = |what: &str| service_name(instance, what).map_err(e);
        let telemetry = node
            .service_builder(&open_pubsub(iox::TELEMETRY)?)
            .publish_subscribe::<TelemetryBatch>()
            .open()
            .map_err(|x| format!("{instance}: telemetry service: {x:?}"))?
            .subscriber_builder()
            .create()
            .map_err(|x| format!("{instance}: telemetry subscriber: {x:?}"))?;
        let status = node
            .service_builder(&open_pubsub(iox::STATUS)?)
            .publish_subscribe::<Status>()
            .open()
            .map_err(|x| format!("{instance}: status service: {x:?}"))?
            .subscriber_builder()
            .create()
            .map_err(|x| format!("{instance}: status subscriber: {x:?}"))?;
        let commands = node
            .service_builder(&open_pubsub(iox::COMMAND)?)
            .request_response::<Command, CommandReply>()
            .open()
            .map_err(|x| format!("{instance}: command service: {x:?}"))?
            .client_builder()
            .create()
            .map_err(|x| format!("{instance}: command client: {x:?}"))?;
        let z = |what: &str, x: zenoh::Error| format!("{instance}: zenoh {what}: {x}");
        // Drop, not block: a subscriber that stops reading (a stopped
        // process, a slow link) loses its own batches and costs the others
        // nothing; with block it stalled this thread, and with it every
        // other subscriber's telemetry and every command. The queues are
        // sized so that a stall of the bridge's own Zenoh threads drops
        // nothing (`DROP_QUEUES` in sessions.rs); a subscriber counts
        // what it lost by the batches' sequence numbers.
        let telemetry_out = session
            .declare_publisher(remote::key(host, instance, iox::TELEMETRY))
            .encoding(encoding::<TelemetryBatch>())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|x| z("telemetry publisher", x))?;
        let status_out = session
            .declare_publisher(remote::key(host, instance, iox::STATUS))
            .encoding(encoding::<Status>())
            .wait()
            .map_err(|x| z("status publisher", x))?;
        let queries = session
            .declare_queryable(remote::command_key(host, instance, Some("**")))
            .wait()
            .map_err(|x| z("command queryable", x))?;
        let syncs = session
            .declare_queryable(remote::key(host, instance, remote::SYNC))
            .wait()
            .map_err(|x| z("sync queryable", x))?;
        let runs = session
            .declare_queryable(remote::key(host, instance, remote::RUN))
            .wait()
            .map_err(|x| z("run queryable", x))?;
        let record = RecordRelay::declare(session, host, instance)?;
        let alive = session
            .liveliness()
            .declare_token(remote::liveliness_key(host, instance))
            .wait()
            .map_err(|x| z("liveliness token", x))?;
        tracing::info!(instance, prefix = place.prefix, "serving");
        Ok(Self {
            instance: instance.to_owned(),
            prefix: place.prefix,
            node,
            telemetry,
            status,
            commands,
            telemetry_out,
            status_out,
            queries,
            syncs,
            runs,
            record,
            _alive: alive,
            next_sequence: None,
            last_status: Instant::now(),
            steering,
            last_blackbox_save: None,
            counters: Counters::default(),
        })
    }

    /// Whether the run still answers: a status within the last seconds.
    pub fn alive(&self) -> bool {
        self.last_status.elapsed() < STATUS_SILENCE
    }

    /// Forwards what arrived since the last call; answers waiting commands.
    pub fn pump(&mut self) {
        while let Ok(Some(batch)) = self.telemetry.receive() {
            let b: &TelemetryBatch = &batch;
            if let Some(expected) = self.next_sequence {
                self.counters.batches_missed += b.sequence.saturating_sub(expected);
            }
            self.next_sequence = Some(b.sequence + 1);
            match self.telemetry_out.put(b.as_bytes()).wait() {
                Ok(()) => self.counters.batches_forwarded += 1,
                Err(_) => self.counters.publish_errors += 1,
            }
        }
        while let Ok(Some(status)) = self.status.receive() {
            self.last_status = Instant::now();
            match self.status_out.put(status.as_bytes()).wait() {
                Ok(()) => self.counters.statuses_forwarded += 1,
                Err(_) => self.counters.publish_errors += 1,
            }
        }
        self.record.pump(&mut self.counters);
        for _ in 0..QUERIES_PER_PASS {
            match self.queries.try_recv() {
                Ok(Some(query)) => self.answer(&query),
                _ => break,
            }
        }
        // After this pass's batches: what the subscriber gets from now on
        // has no gap (protocol::remote::SYNC). Empty, and costs nothing.
        for _ in 0..QUERIES_PER_PASS {
            match self.syncs.try_recv() {
                Ok(Some(query)) => {
                    let _ = query.reply(query.key_expr().clone(), Vec::<u8>::new()).wait();
                }
                _ => break,
            }
        }
        if let Ok(Some(query)) = self.runs.try_recv() {
            self.describe(&query);
        }
    }

    /// Answers a run-description query with the daemon's `<instance>.run.json`
    /// (`runtime::current_run`), or an error when this run wrote none.
    fn describe(&self, query: &Query) {
        let run = protocol::runtime::current_run(&protocol::runtime::runtime_dir(), &self.instance);
        let sent = match run {
            Some(run) => {
                query.reply(query.key_expr().clone(), run.to_string()).encoding(Encoding::APPLICATION_JSON).wait()
            }
            None => query.reply_err(format!("'{}' wrote no run description", self.instance)).wait(),
        };
        if let Err(e) = sent {
            tracing::warn!(instance = self.instance, "run description not sent: {e}");
        }
    }

    /// A query's payload, checked as piezod checks it (version, length,
    /// every number finite, kind, axis) before it is forwarded; a refusal
    /// is answered here and never reaches the daemon.
    fn answer(&mut self, query: &Query) {
        let reply = match self.check(query) {
            Err(r) => {
                self.counters.commands_refused += 1;
                CommandReply::from(r)
            }
            Ok((c, sender)) => {
                tracing::info!(instance = self.instance, kind = c.kind, key = %query.key_expr(), "steering: forwarded from {sender}");
                self.forward(c)
            }
        };
        let key = query.key_expr().clone();
        if let Err(e) = query.reply(key, reply.as_bytes().to_vec()).encoding(encoding::<CommandReply>()).wait() {
            tracing::warn!(instance = self.instance, "reply not sent: {e}");
        }
    }

    /// The command a query carries and who sent it, if this bridge may
    /// forward it: the sender may steer (the key's segment after `command`
    /// names the user: [`Steering::judge`]), the length checked before a
    /// byte is copied, then checked as piezod checks it, and at most one
    /// blackbox save per [`BLACKBOX_SAVE_EVERY`]. A `record-start` has the
    /// record stream held first ([`RecordRelay::hold`]).
    fn check(&mut self, query: &Query) -> Result<(Command, Sender), Rejection> {
        let user = query.key_expr().as_str().rsplit_once("/command/").map(|(_, u)| u);
        let sender = self.steering.judge(user)?;
        let len = query.payload().map_or(0, zenoh::bytes::ZBytes::len);
        if len != size_of::<Command>() {
            return Err(Rejection::new(
                protocol::Reject::Length,
                format!("a command is {} bytes, the query carried {len}", size_of::<Command>()),
            ));
        }
        let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        let c = Command::from_bytes(&bytes).ok_or_else(|| Rejection::new(protocol::Reject::Length, "unreadable"))?;
        let addressed = Addressed::try_from(&c)?;
        if matches!(addressed.request, protocol::Request::BlackboxSave) {
            if self.last_blackbox_save.is_some_and(|t| t.elapsed() < BLACKBOX_SAVE_EVERY) {
                return Err(Rejection::new(
                    protocol::Reject::Busy,
                    format!("one blackbox save per {BLACKBOX_SAVE_EVERY:?} through the bridge"),
                ));
            }
            self.last_blackbox_save = Some(Instant::now());
        }
        // The stream is held before the start reaches the daemon: the
        // session's first rows find the bridge subscribed.
        if matches!(addressed.request, protocol::Request::RecordStart { .. }) {
            self.record.hold(&self.node).map_err(|why| Rejection::new(protocol::Reject::Busy, why))?;
        }
        Ok((c, sender))
    }

    fn forward(&mut self, c: Command) -> CommandReply {
        let unanswered = |why: String| CommandReply::rejected(protocol::Reject::Busy as u32, &why);
        let pending = match self.commands.send_copy(c) {
            Ok(p) => p,
            Err(e) => {
                self.counters.commands_unanswered += 1;
                return unanswered(format!("the bridge could not send it to '{}': {e:?}", self.instance));
            }
        };
        let start = Instant::now();
        while start.elapsed() < COMMAND_TIMEOUT {
            if let Ok(Some(r)) = pending.receive() {
                self.counters.commands_forwarded += 1;
                return *r;
            }
            let _ = self.node.wait(Duration::from_millis(1));
        }
        self.counters.commands_unanswered += 1;
        unanswered(format!("'{}' did not answer within {COMMAND_TIMEOUT:?}", self.instance))
    }
}
