//! The `[blackbox]` section: how much of the loop's history the flight
//! recorder keeps, and when it writes it out.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// The flight recorder. Every cycle of the last `seconds` is kept in
/// memory; a fault (always), a clean stop (`dump_on_stop`) or `piezoctl
/// blackbox save` writes it to `dir`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlackboxConfig {
    /// History kept, in seconds of cycles (0: no recorder).
    pub seconds: f64,
    /// Also write a dump when the run ends cleanly.
    pub dump_on_stop: bool,
    /// Where dumps go; none: `$STATE_DIRECTORY/blackbox` under systemd,
    /// else `piezod-blackbox` in the working directory.
    pub dir: Option<PathBuf>,
}

impl Default for BlackboxConfig {
    fn default() -> Self {
        Self { seconds: 10.0, dump_on_stop: false, dir: None }
    }
}

impl BlackboxConfig {
    /// Cycle records the history holds at `sample_rate_hz`.
    pub fn cycles(&self, sample_rate_hz: f64) -> usize {
        (self.seconds * sample_rate_hz).ceil() as usize
    }

    /// The RT thread's ring: a quarter second of cycles (the writer drains
    /// it every 10 ms), none without a recorder.
    pub fn ring_cycles(&self, sample_rate_hz: f64) -> usize {
        if self.seconds > 0.0 { (sample_rate_hz / 4.0).ceil() as usize } else { 0 }
    }

    /// Where dumps go.
    pub fn directory(&self) -> PathBuf {
        self.dir.clone().unwrap_or_else(|| match std::env::var_os("STATE_DIRECTORY") {
            // systemd may list several, colon-separated; the first is ours.
            Some(dirs) => {
                let first = dirs.to_string_lossy().split(':').next().unwrap_or_default().to_string();
                PathBuf::from(first).join("blackbox")
            }
            None => PathBuf::from("piezod-blackbox"),
        })
    }
}
