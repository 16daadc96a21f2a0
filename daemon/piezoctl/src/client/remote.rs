//! The tools' verbs from another host: through a `piezod-bridge`, over
//! Zenoh (`piezoctl --zenoh ENDPOINT …`). The payloads are the iceoryx2
//! ones, as bytes (`protocol::remote`), so status, record (telemetry and the data
//! recorder), scope and set do exactly what they do on the daemon's host.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use protocol::iox;
use protocol::messages::{Command, CommandReply, Status};
use protocol::remote::{self, Wire};
use serde::Serialize;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use crate::error::Error;

/// Batches a remote subscriber buffers: 3 s of telemetry at 20 kHz, and
/// ≥ 1 s of the recorder's (one per daemon poll, every millisecond).
const STREAM_BUFFER: usize = 1024;

/// How long the bridges may take to answer the sync query (a bridge
/// forwarding a command answers after it, within 2 s).
const SYNC_TIMEOUT: Duration = Duration::from_secs(5);

/// A Zenoh session towards one or more bridges, and the host the verbs
/// address (`*`: any, which must then be unambiguous).
pub struct Remote {
    session: zenoh::Session,
    host: String,
    /// The configuration's Zenoh user: commands go to its command key.
    user: Option<String>,
}

impl std::fmt::Debug for Remote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Remote").field("host", &self.host).finish()
    }
}

fn zerr(what: &str) -> impl Fn(zenoh::Error) -> Error + '_ {
    move |e| Error::Invalid(format!("zenoh {what}: {e}"))
}

impl Remote {
    /// Connects to `endpoint` (e.g. `tcp/10.0.0.2:7447`) and/or with the
    /// Zenoh configuration `file` (endpoints, user and password), as a Zenoh
    /// client with no multicast scouting, so exactly that bridge (and what
    /// it routes) is reached.
    pub fn connect(endpoint: Option<&str>, file: Option<&Path>, host: Option<&str>) -> Result<Self, Error> {
        let mut config = match file {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| Error::file(p, e))?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v).map_err(|e| Error::Invalid(format!("zenoh configuration {k}: {e}")))
        };
        if let Some(endpoint) = endpoint {
            set(&mut config, "connect/endpoints", serde_json::json!([endpoint]).to_string())?;
        }
        set(&mut config, "scouting/multicast/enabled", "false".into())?;
        // A client of the bridges it names, never a peer: a peer also
        // connects to every peer a bridge tells it of (other tools, their
        // Zenoh sessions), and one that is stopped mid-way (SIGSTOP, a
        // hung host) held every later tool's status and record up past 10 s.
        set(&mut config, "mode", "\"client\"".into())?;
        let user = config
            .get_json("transport/auth/usrpwd/user")
            .ok()
            .and_then(|v| serde_json::from_str::<Option<String>>(&v).ok().flatten());
        if let Some(u) = user.as_deref().filter(|u| !remote::is_key_segment(u)) {
            return Err(Error::Invalid(format!("Zenoh user '{u}' cannot be part of a key")));
        }
        let host = host.unwrap_or("*");
        if host != "*" && !remote::is_key_segment(host) {
            return Err(Error::Invalid(format!("--host '{host}' cannot be part of a Zenoh key")));
        }
        let session = zenoh::open(config).wait().map_err(zerr("session"))?;
        Ok(Self { session, host: host.to_owned(), user })
    }

    fn key(&self, instance: &str, what: &str) -> Result<String, Error> {
        if !remote::is_key_segment(instance) {
            return Err(Error::Invalid(format!("instance '{instance}' cannot be part of a Zenoh key")));
        }
        Ok(remote::key(&self.host, instance, what))
    }

    /// The instance's next status (one is published every second).
    pub fn status(&self, instance: &str, timeout: Duration) -> Result<Status, Error> {
        let sub = self.session.declare_subscriber(self.key(instance, iox::STATUS)?).wait().map_err(zerr("status"))?;
        match sub.recv_timeout(timeout) {
            Ok(Some(sample)) => decode(&sample, "status"),
            _ => Err(Error::Invalid(format!(
                "no status of '{instance}' on host {} within {timeout:?}: is its bridge running and reachable?",
                self.host
            ))),
        }
    }

    /// The instance's stream `what` (`iox::TELEMETRY`, `iox::RECORD`)
    /// from now on: from the first batch after every serving bridge
    /// answered the sync query (`remote::SYNC`); what came before, while
    /// the subscription was still being routed, is dropped, so a gap
    /// counted later is one the bridge did not bridge.
    pub fn feed<T: Wire>(&self, instance: &str, what: &str) -> Result<Feed<T>, Error> {
        let sub = self
            .session
            .declare_subscriber(self.key(instance, what)?)
            .with(FifoChannel::new(STREAM_BUFFER))
            .wait()
            .map_err(zerr(what))?;
        let replies =
            self.session.get(self.key(instance, remote::SYNC)?).timeout(SYNC_TIMEOUT).wait().map_err(zerr("sync"))?;
        // Every reply, not the first: with several bridges each must answer.
        if std::iter::from_fn(|| replies.recv().ok()).filter(|r| r.result().is_ok()).count() == 0 {
            return Err(Error::Invalid(format!(
                "no bridge serving '{instance}' on host {} answered within {SYNC_TIMEOUT:?}",
                self.host
            )));
        }
        while let Ok(Some(_)) = sub.try_recv() {}
        Ok(Feed { sub, what: what.to_owned(), payload: std::marker::PhantomData })
    }

    /// What the running instance says of itself (build, profile, design),
    /// from its bridge (`remote::RUN`); `None` when none answered with one.
    pub fn run(&self, instance: &str, timeout: Duration) -> Result<Option<serde_json::Value>, Error> {
        let replies =
            self.session.get(self.key(instance, remote::RUN)?).timeout(timeout).wait().map_err(zerr("run"))?;
        Ok(std::iter::from_fn(|| replies.recv().ok())
            .find_map(|r| serde_json::from_slice(&r.result().ok()?.payload().to_bytes()).ok()))
    }

    /// Sends one command through the instance's bridge and waits for the answer.
    ///
    /// Without `--host`, the hosts serving the instance are asked first (their
    /// bridges' liveliness tokens): a command that would reach several is
    /// refused before it is sent, naming them.
    pub fn command(&self, instance: &str, command: &Command, timeout: Duration) -> Result<CommandReply, Error> {
        let key = if self.host == "*" {
            let hosts = self.hosts_serving(instance, timeout)?;
            match hosts.as_slice() {
                [] => return Err(Error::Invalid(format!("no bridge serving '{instance}' on any host answered"))),
                [one] => remote::command_key(one, instance, self.user.as_deref()),
                many => {
                    return Err(Error::Invalid(format!(
                        "'{instance}' runs on several hosts ({}): pick one with --host; nothing was sent",
                        many.join(", ")
                    )));
                }
            }
        } else {
            self.key(instance, iox::COMMAND)?; // refuses an instance that is no key segment
            remote::command_key(&self.host, instance, self.user.as_deref())
        };
        let replies = self
            .session
            .get(key)
            .payload(command.as_bytes().to_vec())
            .timeout(timeout)
            .wait()
            .map_err(zerr("command"))?;
        let mut answers = Vec::new();
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => answers.push((sample.key_expr().to_string(), decode::<CommandReply>(sample, "reply")?)),
                Err(e) => return Err(Error::Invalid(format!("the bridge answered with an error: {e:?}"))),
            }
        }
        match answers.len() {
            0 => Err(Error::Invalid(format!("no bridge serving '{instance}' on host {} answered", self.host))),
            1 => Ok(answers.remove(0).1),
            _ => Err(Error::Invalid(format!(
                "'{instance}' answered from several hosts ({}): pick one with --host (the command reached every one)",
                answers.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>().join(", ")
            ))),
        }
    }

    /// The hosts whose bridges serve `instance` now.
    fn hosts_serving(&self, instance: &str, timeout: Duration) -> Result<Vec<String>, Error> {
        let key = remote::liveliness_key("*", instance);
        let tokens = self.session.liveliness().get(key).timeout(timeout).wait().map_err(zerr("liveliness"))?;
        let mut hosts = std::collections::BTreeSet::new();
        while let Ok(reply) = tokens.recv() {
            if let Ok(sample) = reply.result()
                && let Some((host, _)) = remote::parse_liveliness_key(sample.key_expr().as_str())
            {
                hosts.insert(host.to_owned());
            }
        }
        Ok(hosts.into_iter().collect())
    }

    /// Every instance a bridge serves now, with its latest status.
    pub fn fleet(&self, timeout: Duration) -> Result<Vec<FleetRow>, Error> {
        let statuses = self.session.declare_subscriber("piezod/*/*/status").wait().map_err(zerr("status"))?;
        let tokens =
            self.session.liveliness().get(remote::ALL_INSTANCES).timeout(timeout).wait().map_err(zerr("fleet"))?;
        let mut rows = BTreeMap::new();
        while let Ok(reply) = tokens.recv() {
            if let Ok(sample) = reply.result()
                && let Some((host, instance)) = remote::parse_liveliness_key(sample.key_expr().as_str())
            {
                rows.insert(format!("{host}/{instance}"), FleetRow::of(host, instance, None));
            }
        }
        // Every status comes once a second: wait for each instance's first.
        let start = Instant::now();
        while start.elapsed() < timeout && rows.values().any(|r| r.state.is_none()) {
            if let Ok(Some(sample)) = statuses.recv_timeout(Duration::from_millis(50)) {
                let key = sample.key_expr().as_str().trim_end_matches("/status").trim_start_matches("piezod/");
                if let (Some(row), Ok(s)) = (rows.get_mut(key), decode::<Status>(&sample, "status")) {
                    row.fill(&s);
                }
            }
        }
        Ok(rows.into_values().collect())
    }
}

/// A remote subscriber's batches of `T`.
pub struct Feed<T> {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    what: String,
    payload: std::marker::PhantomData<T>,
}

impl<T> std::fmt::Debug for Feed<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Feed").field("what", &self.what).finish()
    }
}

impl<T: Wire> Feed<T> {
    /// The next batch, waiting at most `wait`.
    pub fn next(&self, wait: Duration) -> Result<Option<T>, Error> {
        match self.sub.recv_timeout(wait) {
            Ok(Some(sample)) => decode(&sample, &self.what).map(Some),
            Ok(None) => Ok(None),
            Err(e) => Err(Error::Invalid(format!("zenoh {}: {e}", self.what))),
        }
    }
}

/// One instance of `piezoctl fleet`.
#[derive(Debug, Clone, Serialize)]
pub struct FleetRow {
    pub host: String,
    pub instance: String,
    /// `None`: no status arrived in time.
    pub state: Option<&'static str>,
    pub rms_error_nm: Option<f64>,
    pub overruns: Option<u64>,
    pub fault: Option<String>,
}

impl FleetRow {
    /// The row of `instance` on `host`, with its status if one came.
    pub fn of(host: &str, instance: &str, status: Option<&Status>) -> Self {
        let (host, instance) = (host.to_owned(), instance.to_owned());
        let mut row = Self { host, instance, state: None, rms_error_nm: None, overruns: None, fault: None };
        if let Some(s) = status {
            row.fill(s);
        }
        row
    }

    fn fill(&mut self, s: &Status) {
        self.state = Some(protocol::State::try_from(s.state).map_or("?", protocol::State::name));
        self.rms_error_nm = Some(s.rms_error_nm);
        self.overruns = Some(s.overruns);
        self.fault = Some(protocol::messages::text(&s.fault)).filter(|f| !f.is_empty());
    }
}

/// A sample's payload as `T`, refusing another type or size.
fn decode<T: Wire>(sample: &Sample, what: &str) -> Result<T, Error> {
    // The bridge's encoding: bytes, with the payload's type name as its schema.
    let expected = Encoding::APPLICATION_OCTET_STREAM.with_schema(T::wire_name());
    if sample.encoding() != &expected {
        return Err(Error::Invalid(format!("{what}: payload encoded as {}, expected {expected}", sample.encoding())));
    }
    let bytes = sample.payload().to_bytes();
    T::from_bytes(&bytes)
        .ok_or_else(|| Error::Invalid(format!("{what}: {} bytes, expected {}", bytes.len(), size_of::<T>())))
}
