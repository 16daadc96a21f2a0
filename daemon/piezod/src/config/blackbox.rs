//! The `[blackbox]` section: how much of the loop's history the flight
//! recorder keeps, and when it writes it out.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use profile_bounds::{Bound, Bounded};

use super::rate::Rate;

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
    /// Where dumps go; none: beside the log ([`directory`](Self::directory)).
    pub dir: Option<PathBuf>,
    /// The instance's dumps kept there at most, by count and by size: the
    /// oldest go first (the newest always stays).
    pub max_dumps: usize,
    pub max_bytes: u64,
}

/// The range of each of its numbers.
impl Bounded for BlackboxConfig {
    const BOUNDS: &'static [Bound] =
        &[Bound::new("seconds", 0.0, 60.0), Bound::new("max_dumps", 1.0, 10_000.0), Bound::new("max_bytes", 1e6, 1e13)];
}

impl Default for BlackboxConfig {
    fn default() -> Self {
        Self { seconds: 10.0, dump_on_stop: false, dir: None, max_dumps: 20, max_bytes: 1 << 30 }
    }
}

/// A dump's name beyond the instance: `-<UTC time to the ms>-<tag>.blackbox`,
/// with the longest tag (`request`).
pub const DUMP_NAME_SUFFIX_BYTES: usize = "-20261217T135000.000Z-request.blackbox".len();

impl BlackboxConfig {
    /// The length of the longest dump path for `instance`:
    /// `<directory>/<instance><suffix>`. It must fit a save's answer.
    pub fn longest_dump_path(&self, instance: &str) -> usize {
        self.directory().as_os_str().len() + 1 + instance.len() + DUMP_NAME_SUFFIX_BYTES
    }

    /// Cycle records the history holds at `rate`.
    pub fn cycles(&self, rate: Rate) -> usize {
        rate.samples_in(self.seconds)
    }

    /// The RT thread's ring: a quarter second of cycles (the writer drains
    /// it every 10 ms), none without a recorder.
    pub fn ring_cycles(&self, rate: Rate) -> usize {
        if self.seconds > 0.0 { rate.samples_in(0.25) } else { 0 }
    }

    /// Where dumps go: `dir`, else beside the log — systemd's
    /// `$LOGS_DIRECTORY/blackbox` (`LogsDirectory=piezod`: /var/log/piezod)
    /// — else the user's state directory (`$XDG_STATE_HOME/piezod/blackbox`,
    /// by default `~/.local/state/piezod/blackbox`).
    pub fn directory(&self) -> PathBuf {
        let env = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty()).map(PathBuf::from);
        // systemd may list several directories, colon-separated; the first is ours.
        let logs = env("LOGS_DIRECTORY").and_then(|d| d.to_str().and_then(|d| d.split(':').next()).map(PathBuf::from));
        self.dir.clone().unwrap_or_else(|| match logs {
            Some(dir) => dir.join("blackbox"),
            None => env("XDG_STATE_HOME")
                .or_else(|| env("HOME").map(|h| h.join(".local/state")))
                .unwrap_or_else(std::env::temp_dir)
                .join("piezod/blackbox"),
        })
    }
}
