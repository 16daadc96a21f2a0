//! `python/piezod/messages.py` says exactly what `messages` says: the
//! ctypes mirrors are loaded by the system Python (only ctypes needed) and
//! every size, field offset and iceoryx2 type name is compared with the
//! Rust side, as `c_header` does for the C header.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::Command as Process;

use protocol::messages::VERSION;
use protocol::signals::{Quantity, Scope};

const MIRRORS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../python/piezod/messages.py");

#[test]
fn the_python_mirrors_match_the_rust_messages() {
    // `Type size N`, `Type.field offset`, `Type name T` lines, as the Python side prints them.
    let mut expected = Vec::new();
    for l in common::layouts() {
        expected.push(format!("{} size {}", l.rust, l.size));
        expected.extend(l.fields.iter().map(|(f, o)| format!("{}.{f} {o}", l.rust)));
        expected.push(format!("{} name {}", l.rust, l.type_name));
    }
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
for i, name in enumerate(m.SIGNALS):
    scope = "loop" if name in m.LOOP_SIGNALS else "walking" if name in m.WALKING_SIGNALS else "other"
    print("SIGNAL", i, name, scope)
"#
    );
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Process::new(&python).args(["-c", &script]).output();
    let out = out.unwrap_or_else(|e| panic!("no Python '{python}' ({e}): set PYTHON"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_owned).collect();
    let mut want = expected.clone();
    want.push(format!("VERSION {VERSION}"));
    for (i, q) in Quantity::ALL.iter().enumerate() {
        let scope = match q.scope() {
            Scope::Loop => "loop",
            Scope::Walking => "walking",
            Scope::EveryAxis | Scope::NanopositionerAxis => "other",
        };
        want.push(format!("SIGNAL {i} {} {scope}", q.name()));
    }
    let missing: Vec<&String> = want.iter().filter(|l| !got.contains(l)).collect();
    let extra: Vec<&String> = got.iter().filter(|l| !want.contains(l)).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "the mirrors are out of date:\nRust has {missing:?}\nPython has {extra:?}"
    );
}
