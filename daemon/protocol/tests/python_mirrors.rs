//! `python/piezod/messages.py` says exactly what `messages` says: the
//! ctypes mirrors are loaded by the system Python (only ctypes needed) and
//! every size, field offset and iceoryx2 type name is compared with the
//! Rust side, as `c_header` does for the C header.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use std::mem::{offset_of, size_of};
use std::process::Command as Process;

use iceoryx2::prelude::ZeroCopySend;
use protocol::messages::*;

const MIRRORS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../python/piezod/messages.py");

/// `"Type.field offset"` and `"Type size"` lines, as the Python side prints them.
macro_rules! layout {
    ($($rust:ty => $py:literal { $($field:ident),* $(,)? }),* $(,)?) => {{
        let mut v: Vec<String> = Vec::new();
        $(
            v.push(format!("{} size {}", $py, size_of::<$rust>()));
            $(v.push(format!("{}.{} {}", $py, stringify!($field), offset_of!($rust, $field)));)*
            // SAFETY: only reads the name.
            v.push(format!("{} name {}", $py, unsafe { <$rust as ZeroCopySend>::type_name() }));
        )*
        v
    }};
}

#[test]
fn the_python_mirrors_match_the_rust_messages() {
    let expected = layout! {
        AxisSample => "AxisSample" { r_nm, y_nm, e_nm, feedforward_v },
        TelemetrySample => "TelemetrySample" {
            k, t_ns, r_nm, y_nm, e_nm, w_nm, u_hz, alpha_rad, capacitive_nm, volts, delay_samples, flags,
            feedforward_v, trial, more_axes,
        },
        TelemetryBatch => "TelemetryBatch" { version, count, sequence, dropped_before, realtime_ns, samples },
        Status => "Status" {
            version, state, sequence, cycles, overruns, telemetry_dropped, telemetry_batches, subscribers,
            subscriber_lost_batches, rms_error_nm, delay_min, delay_max, wake_p99_us, wake_max_us, exec_max_us,
            iic_state, axes, iic_iteration, iic_trial_rms_nm, iic_trial_samples, more_axes_iic_state,
            more_axes_trial_rms_nm, fault,
        },
        Command => "Command" { version, kind, len, axis, args, data },
        CommandReply => "CommandReply" { version, accepted, code, reserved, text },
    };
    let script = format!(
        r#"
import importlib.util
spec = importlib.util.spec_from_file_location("messages", "{MIRRORS}")
m = importlib.util.module_from_spec(spec)
spec.loader.exec_module(m)
import ctypes
for cls in m.MESSAGES:
    print(cls.__name__, "size", ctypes.sizeof(cls))
    for name, _ in cls._fields_:
        print(f"{{cls.__name__}}.{{name}}", getattr(cls, name).offset)
    print(cls.__name__, "name", cls.type_name())
print("VERSION", m.VERSION)
"#
    );
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Process::new(&python).args(["-c", &script]).output();
    let out = out.unwrap_or_else(|e| panic!("no Python '{python}' ({e}): set PYTHON"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_owned).collect();
    let mut want = expected.clone();
    want.push(format!("VERSION {VERSION}"));
    let missing: Vec<&String> = want.iter().filter(|l| !got.contains(l)).collect();
    let extra: Vec<&String> = got.iter().filter(|l| !want.contains(l)).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "the mirrors are out of date:\nRust has {missing:?}\nPython has {extra:?}"
    );
}
