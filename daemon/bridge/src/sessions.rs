//! The bridge's one Zenoh session and the instances it serves: which runs
//! to attach to (every half second: the named instances, or every
//! `<instance>.prefix` in piezod's runtime directory), the relays' pumping,
//! and the bridge's own status.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::{Duration, Instant};

use protocol::iox::Place;
use protocol::remote;
use protocol::runtime;
use zenoh::Wait;
use zenoh::pubsub::Publisher;

use crate::counters::Counters;
use crate::relay::Relay;
use crate::steering::Steering;

/// How often the runtime directory is looked at again.
const SCAN: Duration = Duration::from_millis(500);
/// How often the bridge's own status is published.
const STATUS: Duration = Duration::from_secs(1);
/// The pause between two passes over the relays (piezod signals no event
/// to wait on). At 20 kHz a batch comes every 3.2 ms; 250 µs keeps the
/// added latency small (p50 ≈ 0.38 ms end to end on loopback) for ≈ 10 % of
/// a core; 1 ms halved the CPU and doubled the latency (docs/bridge.md).
const PASS: Duration = Duration::from_micros(250);

/// The Zenoh configuration: the file's, or Zenoh's default (a peer), with
/// the endpoints and the scouting the flags give.
pub fn zenoh_config(
    file: Option<&Path>,
    connect: &[String],
    listen: &[String],
    multicast: Option<bool>,
) -> Result<zenoh::Config, String> {
    let mut config = match file {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| format!("{}: {e}", p.display()))?,
        None => zenoh::Config::default(),
    };
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    if !connect.is_empty() {
        config.insert_json5("connect/endpoints", &json(connect)).map_err(|e| format!("--connect: {e}"))?;
    }
    if !listen.is_empty() {
        config.insert_json5("listen/endpoints", &json(listen)).map_err(|e| format!("--listen: {e}"))?;
    }
    if let Some(on) = multicast {
        config.insert_json5("scouting/multicast/enabled", &on.to_string()).map_err(|e| format!("--multicast: {e}"))?;
    }
    for (key, zenoh_default, ours) in DROP_QUEUES {
        let key = format!("transport/link/tx/queue/{key}");
        if config.get_json(&key).is_ok_and(|v| v == zenoh_default) {
            config.insert_json5(&key, ours).map_err(|e| format!("{key}: {e}"))?;
        }
    }
    Ok(config)
}

/// Telemetry is published with congestion control *drop*
/// ([`crate::relay::Relay::open`]): a subscriber that stops reading loses
/// its own batches, never the others'. Zenoh's defaults (2 batches queued
/// per link, 1 ms before a drop) also dropped batches when the bridge's own
/// Zenoh threads were held up for a few ms, as a loaded VM does; 16 queued
/// batches (Zenoh's most; allocated only when used) and 20 ms ride that
/// out. Only the first put to a stopped subscriber waits the 20 ms: Zenoh
/// then drops at once until that link drains. A configuration file that
/// sets other values keeps them.
const DROP_QUEUES: [(&str, &str, &str); 2] =
    [("size/data", "2", "16"), ("congestion_control/drop/wait_before_drop", "1000", "20000")];

pub struct Bridge {
    session: zenoh::Session,
    host: String,
    steering: Steering,
    /// The instances named on the command line; empty: all found.
    wanted: Vec<String>,
    relays: BTreeMap<String, Relay>,
    /// The counters of instances between two runs, so that they add up.
    resting: BTreeMap<String, Counters>,
    /// Runs whose daemon fell silent: not attached to again.
    ended: BTreeSet<String>,
    status_out: Publisher<'static>,
    last_scan: Option<Instant>,
    last_status: Instant,
    /// Attachments and detachments so far: [`Self::summary`] changes with it.
    changes: u64,
}

impl std::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bridge").field("host", &self.host).field("relays", &self.relays).finish()
    }
}

impl Bridge {
    /// `connects`: the configuration names endpoints to connect to; the
    /// first scan then waits (at most 5 s) until a peer or router is
    /// reached, so that another bridge's tokens are seen before this one
    /// attaches.
    pub fn open(
        config: zenoh::Config,
        host: String,
        wanted: Vec<String>,
        steering: Steering,
        connects: bool,
    ) -> Result<Self, String> {
        let session = zenoh::open(config).wait().map_err(|e| format!("zenoh session: {e}"))?;
        let start = Instant::now();
        while connects && start.elapsed() < Duration::from_secs(5) {
            let info = session.info();
            if info.peers_zid().wait().next().is_some() || info.routers_zid().wait().next().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let status_out = session
            .declare_publisher(remote::bridge_status_key(&host))
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| format!("zenoh status publisher: {e}"))?;
        tracing::info!(host, zid = %session.zid(), ?steering, "bridge up");
        Ok(Self {
            session,
            host,
            steering,
            wanted,
            relays: BTreeMap::new(),
            resting: BTreeMap::new(),
            ended: BTreeSet::new(),
            status_out,
            // The first scan waits a period: the connections to other
            // bridges are up by then, and a second bridge of an instance
            // sees the first one's token and stands by.
            last_scan: Some(Instant::now()),
            last_status: Instant::now(),
            changes: 0,
        })
    }

    /// One pass: attach and detach as runs come and go, relay everything
    /// waiting, publish the bridge's status when due, then a short pause.
    pub fn pump(&mut self) {
        if self.last_scan.is_none_or(|t| t.elapsed() >= SCAN) {
            self.scan();
            self.last_scan = Some(Instant::now());
        }
        self.relays.values_mut().for_each(Relay::pump);
        if self.last_status.elapsed() >= STATUS {
            self.publish_status();
            self.last_status = Instant::now();
        }
        std::thread::sleep(PASS);
    }

    /// Whether it serves what it was asked to: every instance named on the
    /// command line attached (none named: every one found, from the start).
    pub fn serving(&self) -> bool {
        self.wanted.iter().all(|n| self.relays.contains_key(n))
    }

    /// Counts attachments and detachments: whoever shows [`Self::summary`]
    /// asks for it again only when this has changed.
    pub fn changes(&self) -> u64 {
        self.changes
    }

    /// What it serves, for systemd's `STATUS=` (shown by `systemctl
    /// status`): each attached instance with how many times it was attached
    /// (a new run of its daemon is a new attachment), or that it stands by.
    pub fn summary(&self) -> String {
        if self.relays.is_empty() {
            return "serving nothing yet".into();
        }
        let each = self.relays.iter().map(|(n, r)| format!("{n} (attachment {})", r.counters.attachments));
        format!("serving {}", each.collect::<Vec<_>>().join(", "))
    }

    /// Ends every relay (their liveliness tokens go with them) and the session.
    pub fn close(mut self) {
        let names: Vec<String> = self.relays.keys().cloned().collect();
        names.iter().for_each(|n| self.detach(n, "the bridge stops"));
        self.publish_status();
        let _ = self.session.close().wait();
    }

    fn scan(&mut self) {
        let dir = runtime::runtime_dir();
        let names = if self.wanted.is_empty() { found(&dir) } else { self.wanted.clone() };
        let gone: Vec<String> = self.relays.keys().filter(|n| !names.contains(n)).cloned().collect();
        gone.iter().for_each(|n| self.detach(n, "its prefix file is gone"));
        for name in names {
            let Ok(prefix) = runtime::running_prefix(&dir, &name) else {
                if self.relays.contains_key(&name) {
                    self.detach(&name, "it no longer runs");
                }
                continue;
            };
            match self.relays.get(&name) {
                Some(r) if r.prefix == prefix && r.alive() => continue,
                Some(r) if r.prefix == prefix => {
                    self.ended.insert(prefix.clone());
                    self.detach(&name, "its status fell silent");
                    continue;
                }
                Some(_) => self.detach(&name, "a new run started"),
                None if self.ended.contains(&prefix) => continue,
                None => {}
            }
            match Relay::open(
                &self.session,
                &self.host,
                &name,
                Place { dir: dir.clone(), prefix },
                self.steering.clone(),
            ) {
                Ok(mut relay) => {
                    relay.counters = self.resting.remove(&name).unwrap_or_default();
                    relay.counters.attachments += 1;
                    self.relays.insert(name, relay);
                    self.changes += 1;
                }
                // Starting up or stopping: the next scan tries again.
                Err(e) => tracing::debug!(instance = name, "not attached yet: {e}"),
            }
        }
    }

    fn detach(&mut self, name: &str, why: &str) {
        if let Some(relay) = self.relays.remove(name) {
            tracing::info!(instance = name, prefix = relay.prefix, counters = ?relay.counters, "detached: {why}");
            self.resting.insert(name.to_owned(), relay.counters);
            self.changes += 1;
        }
    }

    fn publish_status(&self) {
        let instances: BTreeMap<&str, (&Counters, bool)> = self
            .relays
            .iter()
            .map(|(n, r)| (n.as_str(), (&r.counters, true)))
            .chain(self.resting.iter().map(|(n, c)| (n.as_str(), (c, false))))
            .collect();
        let body = serde_json::json!({
            "host": self.host,
            "instances": instances.iter().map(|(n, (c, attached))| (n.to_string(), serde_json::json!({
                "attached": attached, "counters": c,
            }))).collect::<serde_json::Map<_, _>>(),
        });
        let _ = self.status_out.put(body.to_string()).wait();
    }
}

/// Every instance with a prefix file in `dir`.
fn found(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| n.strip_suffix(".prefix").map(str::to_owned))
        .filter(|n| remote::is_key_segment(n))
        .collect()
}
