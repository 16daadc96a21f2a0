//! The data recorder through the bridge: an instance's `record` stream is
//! relayed to Zenoh only from a `record-start` the bridge forwards until
//! no Zenoh subscriber has listened for [`LINGER`]. The daemon ends a
//! recording nobody subscribes to (its lease, 2 s); a bridge subscribed
//! for good would hold that lease for every tool, so a remote tool that
//! dies or is cut off would leave the RT thread copying for nobody. With
//! the stream held only while someone listens, the lease reaches across.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::iox::{self, service_name};
use protocol::messages::RecordBatch;
use protocol::remote::{self, Wire as _};
use zenoh::Wait;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;

use crate::counters::Counters;
use crate::payload::encoding;

/// No Zenoh subscriber for this long: the bridge lets go of the stream.
/// Longer than a subscription takes to be routed after the tool's
/// `record-start` (the tool subscribes and syncs before it sends one).
const LINGER: Duration = Duration::from_secs(1);
/// How often Zenoh is asked whether anyone subscribes.
const CHECK_EVERY: Duration = Duration::from_millis(200);

/// One instance's `record` stream towards Zenoh.
pub struct RecordRelay {
    instance: String,
    out: Publisher<'static>,
    sub: Option<Subscriber<ipc::Service, RecordBatch, ()>>,
    checked: Instant,
    unheard_since: Option<Instant>,
}

impl std::fmt::Debug for RecordRelay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordRelay").field("instance", &self.instance).field("held", &self.sub.is_some()).finish()
    }
}

impl RecordRelay {
    /// The Zenoh publisher of `instance`'s record key on `host`; nothing held yet.
    pub fn declare(session: &zenoh::Session, host: &str, instance: &str) -> Result<Self, String> {
        // Drop, not block, as telemetry's (relay.rs): a lost batch is a gap
        // in its sequence the tool locates in its file.
        let out = session
            .declare_publisher(remote::key(host, instance, iox::RECORD))
            .encoding(encoding::<RecordBatch>())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|x| format!("{instance}: zenoh record publisher: {x}"))?;
        Ok(Self { instance: instance.to_owned(), out, sub: None, checked: Instant::now(), unheard_since: None })
    }

    /// Subscribes to the daemon's stream (if not yet): called before a
    /// `record-start` is forwarded, so the session's first rows reach Zenoh.
    pub fn hold(&mut self, node: &Node<ipc::Service>) -> Result<(), String> {
        self.unheard_since = None;
        if self.sub.is_some() {
            return Ok(());
        }
        let name = service_name(&self.instance, iox::RECORD).map_err(|e| e.to_string())?;
        let sub = node
            .service_builder(&name)
            .publish_subscribe::<RecordBatch>()
            .open()
            .map_err(|x| format!("{}: record service: {x:?}", self.instance))?
            .subscriber_builder()
            .create()
            .map_err(|x| format!("{}: record subscriber: {x:?}", self.instance))?;
        tracing::info!(instance = self.instance, "record stream held for a recording through the bridge");
        self.sub = Some(sub);
        Ok(())
    }

    /// Forwards what arrived; lets go of the stream once nobody listens.
    pub fn pump(&mut self, counters: &mut Counters) {
        let Some(sub) = &self.sub else { return };
        while let Ok(Some(batch)) = sub.receive() {
            match self.out.put(batch.as_bytes()).wait() {
                Ok(()) => counters.record_batches_forwarded += 1,
                Err(_) => counters.publish_errors += 1,
            }
        }
        if self.checked.elapsed() < CHECK_EVERY {
            return;
        }
        self.checked = Instant::now();
        let heard = self.out.matching_status().wait().is_ok_and(|m| m.matching());
        if heard {
            self.unheard_since = None;
        } else if self.unheard_since.get_or_insert(self.checked).elapsed() >= LINGER {
            tracing::info!(instance = self.instance, "record stream let go: no Zenoh subscriber for {LINGER:?}");
            self.sub = None;
        }
    }
}
