//! The iceoryx2 payloads piezod publishes and serves, shared by the daemon
//! and every tool. `#[repr(C)]`, fixed size, no pointers; each `type_name`
//! carries a version, and so does every message, so a tool built against
//! another layout is refused by iceoryx2 instead of misreading memory. A
//! Python `ctypes.Structure` with the same fields in the same order, and a
//! `type_name()` returning the same string, reads them.

use iceoryx2::prelude::ZeroCopySend;

/// Layout version of every message below.
pub const VERSION: u32 = 3;
/// Samples per telemetry batch.
pub const BATCH_SAMPLES: usize = 64;
/// Bytes of a reason or fault text (UTF-8, NUL-padded).
pub const TEXT_BYTES: usize = 128;

/// One control cycle as the RT thread saw it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("piezod::TelemetrySample::v4")]
pub struct TelemetrySample {
    /// Cycle index since the loop started.
    pub k: u64,
    /// CLOCK_MONOTONIC at the cycle's wake-up, ns.
    pub t_ns: i64,
    pub r_nm: f64,
    pub y_nm: f64,
    pub e_nm: f64,
    /// Repetitive controller output.
    pub w_nm: f64,
    pub u_hz: f64,
    pub alpha_rad: f64,
    pub capacitive_nm: f64,
    pub volts: [f64; 4],
    /// Memory-loop delay N(α) used, 0 when none.
    pub delay_samples: u32,
    /// Bit 0: RC active; bit 1: RC tripped; bit 2: delay clamped; bit 3: a
    /// new L (and the gain that goes with it) settles, not yet in use;
    /// IIC: bit 4 identifying, bit 5 a measured trial, bit 6 learning off.
    pub flags: u32,
    /// The digital output lines the device took this cycle (bit i: line i;
    /// `LINE_*` say which is which); 0 on a stage without lines.
    pub lines: u32,
    /// Zero: keeps `feedforward_v` on its 8 bytes.
    pub reserved: u32,
    /// IIC: the feed-forward part of `volts[0]`.
    pub feedforward_v: f64,
    /// IIC: trials completed (the trial this sample belongs to).
    pub trial: u64,
    /// A three-axis nanopositioner's y and z (x is `r_nm`, `y_nm`, `e_nm`,
    /// `volts[0]`, `feedforward_v`; y and z drive `volts[1]` and `volts[2]`).
    /// Zero for a stage with one axis.
    pub more_axes: [AxisSample; 2],
}

impl TelemetrySample {
    /// Axis `i`'s reference, position, error and feed-forward (0 x, 1 y, 2 z).
    #[inline]
    pub fn axis(&self, i: usize) -> AxisSample {
        match i {
            0 => AxisSample { r_nm: self.r_nm, y_nm: self.y_nm, e_nm: self.e_nm, feedforward_v: self.feedforward_v },
            _ => self.more_axes[(i - 1).min(1)],
        }
    }
}

/// One further axis of a cycle: reference, measured position, error and
/// the feed-forward part of its output.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("piezod::AxisSample::v3")]
pub struct AxisSample {
    pub r_nm: f64,
    pub y_nm: f64,
    pub e_nm: f64,
    pub feedforward_v: f64,
}

pub const FLAG_RC_ACTIVE: u32 = 1;
pub const FLAG_RC_TRIPPED: u32 = 2;
pub const FLAG_DELAY_CLAMPED: u32 = 4;
pub const FLAG_LEARNING_STAGED: u32 = 8;
pub const FLAG_IIC_IDENTIFYING: u32 = 16;
pub const FLAG_IIC_MEASURING: u32 = 32;
pub const FLAG_IIC_LEARNING_OFF: u32 = 64;
/// The reference is held at a soft travel limit (it would go beyond).
pub const FLAG_AT_TRAVEL_LIMIT: u32 = 128;
/// The command exceeded the device's output range and was clamped to it.
pub const FLAG_OUTPUT_SATURATED: u32 = 256;
/// No new measurement this cycle: the fieldbus rode through a lost frame
/// (`ethercat.max_missed_frames`) and the loop ran on the last one.
pub const FLAG_INPUTS_HELD: u32 = 512;
/// On target: the axis's reference has held still and its measured
/// position stayed within the on-target window of it for the settling
/// time (x, or the walking piezo's position; then y, z).
pub const FLAG_ON_TARGET_X: u32 = 1024;
pub const FLAG_ON_TARGET_Y: u32 = 2048;
pub const FLAG_ON_TARGET_Z: u32 = 4096;

/// [`TelemetrySample::lines`]: a raster wave's pixel clock (a pulse as
/// each pixel of a trace starts), line clock (each trace) and frame clock
/// (each image's first trace), as `wave::ScanClocks` places them.
pub const LINE_PIXEL_CLOCK: u32 = 1;
pub const LINE_LINE_CLOCK: u32 = 2;
pub const LINE_FRAME_CLOCK: u32 = 4;
// The on-target flag of axis i (0 x, 1 y, 2 z) is `FLAG_ON_TARGET_X << i`.

/// Consecutive samples of one stretch of cycles.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("piezod::TelemetryBatch::v4")]
pub struct TelemetryBatch {
    pub version: u32,
    /// Valid entries of `samples`.
    pub count: u32,
    /// Increments by one per batch: a gap means batches lost to a slow subscriber.
    pub sequence: u64,
    /// Samples the RT thread could not hand over (ring full) since start: a
    /// jump of `k` that this does not explain was lost in transport.
    pub dropped_before: u64,
    /// CLOCK_REALTIME when the batch was published, ns (for wall-clock stamps).
    pub realtime_ns: i64,
    pub samples: [TelemetrySample; BATCH_SAMPLES],
}

impl Default for TelemetryBatch {
    fn default() -> Self {
        Self {
            version: VERSION,
            count: 0,
            sequence: 0,
            dropped_before: 0,
            realtime_ns: 0,
            samples: [TelemetrySample::default(); BATCH_SAMPLES],
        }
    }
}

/// Once a second: the daemon's state and statistics.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("piezod::Status::v3")]
pub struct Status {
    pub version: u32,
    /// [`State`](crate::State) as its number (0 unconfigured … 4 stopping).
    pub state: u32,
    pub sequence: u64,
    pub cycles: u64,
    pub overruns: u64,
    pub telemetry_dropped: u64,
    pub telemetry_batches: u64,
    /// Telemetry subscribers connected at the last publish.
    pub subscribers: u64,
    /// Batches not delivered because a subscriber's buffer was full (or the
    /// publish itself failed: lost to each), summed over subscribers since
    /// start: what slow (or dead, until cleaned up) subscribers lost. The
    /// loop and the other subscribers lose nothing.
    pub subscriber_lost_batches: u64,
    pub rms_error_nm: f64,
    pub delay_min: u32,
    pub delay_max: u32,
    pub wake_p99_us: f64,
    pub wake_max_us: f64,
    pub exec_max_us: f64,
    /// Nanopositioner: the learner's state ([`LearnerState`](crate::LearnerState):
    /// 0 identifying, 1 learning, 2 off, 3 halted), iterations done, the last measured trial's rms
    /// error, and the trial length. Zero for the walking piezo.
    pub iic_state: u32,
    /// Axes the stage controls: 1, or 3 for a three-axis nanopositioner.
    pub axes: u32,
    /// 0 the walking piezo, 1 a nanopositioner (what the data recorder's
    /// signal names are looked up against).
    pub stage: u32,
    /// Bit i: axis i (x, y, z) is on target (`FLAG_ON_TARGET_X` shifted down to bit 0).
    pub on_target: u32,
    pub iic_iteration: u64,
    pub iic_trial_rms_nm: f64,
    pub iic_trial_samples: u64,
    /// A three-axis nanopositioner's y and z learners: state and the last
    /// measured trial's rms (x's are `iic_state` and `iic_trial_rms_nm`).
    pub more_axes_iic_state: [u32; 2],
    pub more_axes_trial_rms_nm: [f64; 2],
    pub fault: [u8; TEXT_BYTES],
}

impl Default for Status {
    fn default() -> Self {
        Self {
            version: VERSION,
            state: 0,
            sequence: 0,
            cycles: 0,
            overruns: 0,
            telemetry_dropped: 0,
            telemetry_batches: 0,
            subscribers: 0,
            subscriber_lost_batches: 0,
            rms_error_nm: f64::NAN,
            delay_min: 0,
            delay_max: 0,
            wake_p99_us: 0.0,
            wake_max_us: 0.0,
            exec_max_us: 0.0,
            iic_state: 0,
            axes: 1,
            stage: 0,
            on_target: 0,
            iic_iteration: 0,
            iic_trial_rms_nm: 0.0,
            iic_trial_samples: 0,
            more_axes_iic_state: [0; 2],
            more_axes_trial_rms_nm: [0.0; 2],
            fault: [0; TEXT_BYTES],
        }
    }
}

/// Entries of a command's array argument: a Q or L filter, or a per-bin
/// IIC gain array (`N/2 + 1` bins: trials of up to 8190 samples).
pub const COMMAND_DATA: usize = 4096;

/// A request to change the running loop on the wire. `kind` (a
/// [`CommandKind`](crate::CommandKind)) selects the meaning of `args` and of
/// the first `len` entries of `data`; [`Request`](crate::Request) is the one
/// place that knows it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("piezod::Command::v3")]
pub struct Command {
    pub version: u32,
    pub kind: u32,
    /// Valid entries of `data`.
    pub len: u32,
    /// The axis addressed ([`Axis`](crate::Axis): 0 x, 1 y, 2 z); 0 for a
    /// stage with one axis.
    pub axis: u32,
    pub args: [f64; 4],
    pub data: [f64; COMMAND_DATA],
}

impl Command {
    /// A command of `kind` with scalar arguments only.
    pub fn new(kind: u32, args: [f64; 4]) -> Self {
        Self { version: VERSION, kind, len: 0, axis: 0, args, data: [0.0; COMMAND_DATA] }
    }

    /// A command of `kind` carrying `data`; `None` when it does not fit.
    pub fn with_data(kind: u32, args: [f64; 4], data: &[f64]) -> Option<Self> {
        let mut c = Self::new(kind, args);
        c.data.get_mut(..data.len())?.copy_from_slice(data);
        c.len = data.len() as u32;
        Some(c)
    }

    /// The valid entries of `data` (a `len` beyond the array is cut).
    pub fn data(&self) -> &[f64] {
        &self.data[..(self.len as usize).min(COMMAND_DATA)]
    }
}

/// The daemon's answer to a [`Command`].
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("piezod::CommandReply::v3")]
pub struct CommandReply {
    pub version: u32,
    /// 1 accepted (applied at the next cycle), 0 rejected.
    pub accepted: u32,
    /// 0 ok; else a [`Reject`] code.
    pub code: u32,
    /// A number the acceptance returns: a recording's session (0: none).
    pub value: u32,
    pub text: [u8; TEXT_BYTES],
}

impl CommandReply {
    /// An acceptance, with what happens next.
    pub fn accepted(message: &str) -> Self {
        Self::new(true, 0, message)
    }

    /// A rejection with its code (see `Reject`).
    pub fn rejected(code: u32, message: &str) -> Self {
        Self::new(false, code, message)
    }

    fn new(accepted: bool, code: u32, message: &str) -> Self {
        let mut r = Self { version: VERSION, accepted: accepted as u32, code, value: 0, text: [0; TEXT_BYTES] };
        put_text(&mut r.text, message);
        r
    }

    /// The reply's text.
    pub fn text(&self) -> String {
        text(&self.text)
    }
}

/// Writes `s` into a NUL-padded text field, cut at a character boundary.
pub fn put_text(field: &mut [u8; TEXT_BYTES], s: &str) {
    field.fill(0);
    let mut end = s.len().min(TEXT_BYTES - 1);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    field[..end].copy_from_slice(&s.as_bytes()[..end]);
}

/// The text of a NUL-padded field.
pub fn text(field: &[u8; TEXT_BYTES]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(TEXT_BYTES);
    String::from_utf8_lossy(&field[..end]).into_owned()
}

/// Values per row of a recording: the signals it names, at most.
pub const RECORD_SIGNALS: usize = 32;
/// Rows per recording batch.
pub const RECORD_ROWS: usize = 64;
/// `RecordBatch::trigger_k` before the trigger.
pub const NOT_TRIGGERED: u64 = u64::MAX;

/// Consecutive rows of one recording (a `record-start` request's session):
/// per row its cycle k and the values of the signals the request named, in
/// its order. The rows of a divided recording are `divider` cycles apart.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("piezod::RecordBatch::v3")]
pub struct RecordBatch {
    pub version: u32,
    /// The recording this batch belongs to.
    pub session: u32,
    /// Increments by one per batch of the session, from 0: a gap means
    /// batches lost to a slow subscriber.
    pub sequence: u64,
    /// Valid rows.
    pub count: u32,
    /// Valid values per row.
    pub signals: u32,
    /// Rows the RT thread could not hand over (its ring full) since the
    /// session started: a jump of k this does not explain was lost in
    /// transport.
    pub dropped_before: u64,
    /// The cycle the trigger fired on ([`NOT_TRIGGERED`] before).
    pub trigger_k: u64,
    /// 1: the session is over (stopped, or its subscriber gone) and this
    /// is its last batch.
    pub ended: u32,
    pub reserved: u32,
    /// CLOCK_REALTIME and CLOCK_MONOTONIC at the publish, ns: a row's wall
    /// time is its `t_ns` + `realtime_ns` − `monotonic_ns`.
    pub realtime_ns: i64,
    pub monotonic_ns: i64,
    /// The loop's period, ns: rows are `k` × this apart on its grid.
    pub period_ns: i64,
    pub k: [u64; RECORD_ROWS],
    /// CLOCK_MONOTONIC at the row's cycle's wake-up, ns.
    pub t_ns: [i64; RECORD_ROWS],
    pub values: [[f64; RECORD_SIGNALS]; RECORD_ROWS],
}

impl Default for RecordBatch {
    fn default() -> Self {
        Self {
            version: VERSION,
            session: 0,
            sequence: 0,
            count: 0,
            signals: 0,
            dropped_before: 0,
            trigger_k: NOT_TRIGGERED,
            ended: 0,
            reserved: 0,
            realtime_ns: 0,
            monotonic_ns: 0,
            period_ns: 0,
            k: [0; RECORD_ROWS],
            t_ns: [0; RECORD_ROWS],
            values: [[0.0; RECORD_SIGNALS]; RECORD_ROWS],
        }
    }
}

/// Service names of one daemon instance.
pub fn service_name(instance: &str, what: &str) -> String {
    format!("piezod/{instance}/{what}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_fields_round_trip_and_cut_safely() {
        let mut f = [0u8; TEXT_BYTES];
        put_text(&mut f, "encoder jumped 20000.0 nm");
        assert_eq!(text(&f), "encoder jumped 20000.0 nm");
        put_text(&mut f, &"µ".repeat(100));
        assert!(text(&f).chars().all(|c| c == 'µ'));
    }

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<TelemetrySample>(), 8 * 13 + 8 + 8 + 16 + 2 * 32);
        assert_eq!(size_of::<TelemetryBatch>(), 32 + BATCH_SAMPLES * size_of::<TelemetrySample>());
        assert_eq!(align_of::<TelemetryBatch>(), 8);
    }
}
