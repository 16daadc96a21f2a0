//! A recording's report: what it asked, what the file holds, what it
//! missed — printed by `piezoctl record`, written into the MCAP metadata
//! (`piezod.recording`, `piezod.result`) and as a CSV's sidecar.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;

use super::window::Loss;

/// What a recording holds and what it missed.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingReport {
    pub instance: String,
    pub session: u32,
    pub path: PathBuf,
    pub signals: Vec<String>,
    pub units: Vec<&'static str>,
    pub divider: u32,
    pub trigger: String,
    pub pre_s: f64,
    pub duration_s: Option<f64>,
    pub period_ns: i64,
    /// The cycle the trigger fired on (`None`: it never did).
    pub trigger_k: Option<u64>,
    pub trigger_realtime_ns: i64,
    /// The first and last k written.
    pub first_k: Option<u64>,
    pub last_k: Option<u64>,
    pub start_realtime_ns: i64,
    pub rows: u64,
    /// Rows missing inside the window, in all, and each gap.
    pub lost: u64,
    pub losses: Vec<Loss>,
    /// Why the file ends before its window did (`None`: complete).
    pub partial: Option<String>,
    pub bytes: u64,
    /// CPU time this tool took (user + system, every thread: receiving,
    /// windowing, encoding, compressing, writing), s.
    pub cpu_s: f64,
    pub host: String,
    pub piezoctl: &'static str,
    /// The file system could not keep a reserve: a full disk would fail the file.
    pub reserve_unsupported: bool,
}

impl RecordingReport {
    /// The `piezod.recording` metadata: what was asked.
    pub fn description(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("instance".into(), self.instance.clone());
        m.insert("session".into(), self.session.to_string());
        m.insert("signals".into(), self.signals.join(","));
        m.insert("units".into(), self.units.join(","));
        m.insert("divider".into(), self.divider.to_string());
        m.insert("trigger".into(), self.trigger.clone());
        m.insert("pre_s".into(), self.pre_s.to_string());
        m.insert("duration_s".into(), self.duration_s.map_or("until stopped".into(), |d| d.to_string()));
        m.insert("period_ns".into(), self.period_ns.to_string());
        m.insert("host".into(), self.host.clone());
        m.insert("piezoctl".into(), self.piezoctl.into());
        m
    }

    /// The `piezod.result` metadata: what the file holds.
    pub fn result(&self) -> BTreeMap<String, String> {
        let opt = |v: Option<u64>| v.map_or("none".into(), |k| k.to_string());
        let mut m = BTreeMap::new();
        m.insert("trigger_k".into(), opt(self.trigger_k));
        m.insert("first_k".into(), opt(self.first_k));
        m.insert("last_k".into(), opt(self.last_k));
        m.insert("rows".into(), self.rows.to_string());
        m.insert("lost".into(), self.lost.to_string());
        m.insert("losses".into(), serde_json::to_string(&self.losses).unwrap_or_default());
        m.insert("complete".into(), (self.partial.is_none() && self.lost == 0).to_string());
        m.insert("partial".into(), self.partial.clone().unwrap_or_default());
        m
    }
}
