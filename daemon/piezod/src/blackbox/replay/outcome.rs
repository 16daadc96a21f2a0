//! What a replay found: the first divergence (closed loop) or the
//! differences counted (open loop), and the comparison of one cycle.

use hal::DAC_CHANNELS;
use protocol::State;

use crate::rt::{CycleRecord, IoRecord};

/// Where a replayed cycle first differed from the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub k: u64,
    pub channel: String,
    pub expected: String,
    pub got: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cycle {} on {}: expected {}, got {}", self.k, self.channel, self.expected, self.got)
    }
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Outcome {
    /// Cycles replayed.
    pub cycles: u64,
    pub divergence: Option<Divergence>,
    /// Open loop: per DAC channel, the largest |replayed − recorded| volts.
    pub max_abs_diff_v: [f64; DAC_CHANNELS],
    /// Open loop: cycles whose outputs differ.
    pub differing_cycles: u64,
    /// Changes the profile replayed refused (open loop).
    pub changes_refused: u64,
    /// Why the replay stopped before the recording's end.
    pub stopped: Option<String>,
    /// The replay started from the dump's checkpoint at this cycle.
    pub from_checkpoint: Option<u64>,
}

/// How to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The recorded profile: stop at the first difference.
    ClosedLoop,
    /// Another profile on the recorded inputs: count the differences.
    OpenLoop,
}

/// The first of a cycle's channels that differs from the recording.
pub(super) fn compare(
    rec: &CycleRecord,
    got: &IoRecord,
    state: State,
    fault: u8,
    mismatch: Option<&'static str>,
) -> Option<Divergence> {
    let d = |channel: &str, expected: String, got: String| {
        Some(Divergence { k: rec.k, channel: channel.into(), expected, got })
    };
    if let Some(what) = mismatch {
        return d("device calls", "the recorded calls".into(), what.into());
    }
    let e = &rec.io;
    if e.calls[..e.n_calls as usize] != got.calls[..got.n_calls as usize] {
        return d(
            "device calls",
            format!("{:02x?}", &e.calls[..e.n_calls as usize]),
            format!("{:02x?}", &got.calls[..got.n_calls as usize]),
        );
    }
    for (i, (a, b)) in e.volts.iter().zip(got.volts).enumerate() {
        if a.to_bits() != b.to_bits() {
            return d(
                &format!("volts[{i}]"),
                format!("{a:e} ({:#018x})", a.to_bits()),
                format!("{b:e} ({:#018x})", b.to_bits()),
            );
        }
    }
    if e.writes_hash != got.writes_hash {
        return d("writes", format!("{:#018x}", e.writes_hash), format!("{:#018x}", got.writes_hash));
    }
    if rec.state != state as u8 {
        let name = |s: u8| State::try_from(u32::from(s)).map_or("?", State::name);
        return d("state", name(rec.state).into(), state.name().into());
    }
    if rec.fault != fault {
        return d("fault", rec.fault.to_string(), fault.to_string());
    }
    None
}
