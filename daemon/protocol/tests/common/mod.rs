#![allow(dead_code)] // each test file uses its own part of a layout
//! Every message's layout as the Rust side has it, for the tests that
//! compare a mirror with it (the C header, the Python ctypes classes).

use std::mem::{offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use protocol::messages::*;

/// One message: its Rust name, the C header's name for it, its size, its
/// fields with their offsets, and its iceoryx2 type name.
#[derive(Debug)]
pub struct Layout {
    pub rust: &'static str,
    pub c: &'static str,
    pub size: usize,
    pub fields: Vec<(&'static str, usize)>,
    pub type_name: String,
}

macro_rules! layouts {
    ($($rust:ident => $c:literal { $($field:ident),* $(,)? }),* $(,)?) => {
        vec![$(Layout {
            rust: stringify!($rust),
            c: $c,
            size: size_of::<$rust>(),
            fields: vec![$((stringify!($field), offset_of!($rust, $field))),*],
            // SAFETY: only reads the name; the layouts are what the tests check.
            type_name: unsafe { <$rust as ZeroCopySend>::type_name() }.to_owned(),
        }),*]
    };
}

/// Every message, field for field.
pub fn layouts() -> Vec<Layout> {
    layouts! {
        AxisSample => "piezod_axis_sample" { r_nm, y_nm, e_nm, feedforward_v },
        TelemetrySample => "piezod_telemetry_sample" {
            k, t_ns, r_nm, y_nm, e_nm, w_nm, u_hz, alpha_rad, capacitive_nm, volts, delay_samples, flags, lines,
            reserved, feedforward_v, trial, more_axes,
        },
        TelemetryBatch => "piezod_telemetry_batch" { version, count, sequence, dropped_before, realtime_ns, samples },
        Status => "piezod_status" {
            version, state, sequence, cycles, overruns, telemetry_dropped, telemetry_batches, subscribers,
            subscriber_lost_batches, rms_error_nm, delay_min, delay_max, wake_p99_us, wake_max_us, exec_max_us,
            iic_state, axes, stage, on_target, iic_iteration, iic_trial_rms_nm, iic_trial_samples, more_axes_iic_state,
            more_axes_trial_rms_nm, fault,
        },
        Command => "piezod_command" { version, kind, len, axis, args, data },
        CommandReply => "piezod_command_reply" { version, accepted, code, value, text },
        RecordBatch => "piezod_record_batch" {
            version, session, sequence, count, signals, dropped_before, trigger_k, ended, reserved, realtime_ns,
            monotonic_ns, period_ns, k, t_ns, values,
        },
    }
}
