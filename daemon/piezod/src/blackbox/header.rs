//! A dump's `header.json`: what produced the recording — the resolved
//! profile (canonical TOML and its hash), the build, the device, the
//! simulator's seed — and what the recording holds.

use serde::{Deserialize, Serialize};

use crate::config::{Common, Config, StageKind};
use crate::stations::DeviceInfo;

/// The format this piezod writes and reads.
pub const FORMAT: &str = "piezod-blackbox/1";

/// Which piezod recorded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Build {
    pub version: String,
    /// The git commit (`-dirty`: with uncommitted changes), or "unknown".
    pub commit: String,
    pub rustc: String,
    pub target: String,
    pub target_features: String,
    /// Cargo's profile: release or debug.
    pub profile: String,
}

impl Build {
    /// This binary.
    pub fn this() -> Self {
        Self {
            version: env!("CARGO_PKG_VERSION").into(),
            commit: env!("PIEZOD_COMMIT").into(),
            rustc: env!("PIEZOD_RUSTC").into(),
            target: env!("PIEZOD_TARGET").into(),
            target_features: env!("PIEZOD_TARGET_FEATURES").into(),
            profile: env!("PIEZOD_PROFILE").into(),
        }
    }
}

/// The profile as it ran, every default written out.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProfileText {
    pub toml: String,
    /// FNV-1a 64 of `toml`, in hex.
    pub fnv1a64: String,
}

impl ProfileText {
    pub fn of(cfg: &Config) -> Self {
        let toml = toml::to_string(cfg).unwrap_or_default();
        Self { fnv1a64: format!("{:016x}", fnv1a64(toml.as_bytes())), toml }
    }
}

pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// What the device was.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Device {
    /// The HAL backend's name (`sim`, `ethercat`, `ethercat-emulated`).
    pub backend: String,
    /// The simulator's noise seed, when the backend simulates.
    pub seed: Option<u64>,
    #[serde(flatten)]
    pub info: DeviceInfo,
}

/// `header.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub format: String,
    pub instance: String,
    /// Why the dump was written: the fault's text, "stop" or "request".
    pub reason: String,
    /// Seconds since the Unix epoch when it was written.
    pub written_unix_s: f64,
    pub sample_rate_hz: f64,
    pub stage: StageKind,
    pub controller: String,
    pub build: Build,
    pub profile: ProfileText,
    pub device: Device,
    /// The design's outputs as the controller stores them (L, Q, W, C_fb).
    pub design: serde_json::Value,
    /// The cycles held: `first_k` to `last_k`.
    pub first_k: u64,
    pub last_k: u64,
    pub cycles: u64,
    /// The first cycle the recorder lost (its writer fell behind): the
    /// recording is whole only before it.
    pub incomplete_from: Option<u64>,
    pub changes: usize,
    /// The cycle `checkpoint.bin` holds the controller's state before (the
    /// window's first, when it is not 0).
    pub checkpoint_k: Option<u64>,
    /// Why a window after cycle 0 has no checkpoint.
    pub checkpoint_note: Option<String>,
    /// The columns of `cycles.npy` and the codes they hold.
    pub columns: serde_json::Value,
    /// Every other file of the dump with its FNV-1a 64 (hex): a file changed
    /// or cut after it was written is reported as damaged, not replayed.
    #[serde(default)]
    pub files: std::collections::BTreeMap<String, String>,
}

/// The simulator's seed of a profile run on `backend`.
pub fn seed(common: &Common, backend: &str) -> Option<u64> {
    (backend != "ethercat").then_some(common.sim_seed)
}
