//! `examples/c/piezod_messages.h` says exactly what `ipc::messages` says:
//! the header is compiled with the system C compiler and every size, field
//! offset, constant and iceoryx2 type name is compared with the Rust side.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::process::Command as Process;

use protocol::messages::*;
use protocol::{Axis, CommandKind, LearnerState, Reject, State};

const HEADER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/c/piezod_messages.h");

#[test]
fn the_c_header_matches_the_rust_messages() {
    // `(C expression, value)` pairs: sizes and offsets of every field.
    let mut expected: Vec<(String, String)> = Vec::new();
    let mut names = Vec::new();
    for l in common::layouts() {
        expected.push((format!("sizeof({})", l.c), l.size.to_string()));
        expected.extend(l.fields.iter().map(|(f, o)| (format!("offsetof({}, {f})", l.c), o.to_string())));
        names.push((format!("PIEZOD_{}_TYPE_NAME", l.c.trim_start_matches("piezod_").to_uppercase()), l.type_name));
    }
    let mut constants: Vec<(String, u32)> = [
        ("PIEZOD_VERSION", VERSION),
        ("PIEZOD_BATCH_SAMPLES", BATCH_SAMPLES as u32),
        ("PIEZOD_TEXT_BYTES", TEXT_BYTES as u32),
        ("PIEZOD_COMMAND_DATA", COMMAND_DATA as u32),
        ("PIEZOD_RECORD_SIGNALS", RECORD_SIGNALS as u32),
        ("PIEZOD_RECORD_ROWS", RECORD_ROWS as u32),
        ("PIEZOD_FLAG_RC_ACTIVE", FLAG_RC_ACTIVE),
        ("PIEZOD_FLAG_RC_TRIPPED", FLAG_RC_TRIPPED),
        ("PIEZOD_FLAG_DELAY_CLAMPED", FLAG_DELAY_CLAMPED),
        ("PIEZOD_FLAG_LEARNING_STAGED", FLAG_LEARNING_STAGED),
        ("PIEZOD_FLAG_IIC_IDENTIFYING", FLAG_IIC_IDENTIFYING),
        ("PIEZOD_FLAG_IIC_MEASURING", FLAG_IIC_MEASURING),
        ("PIEZOD_FLAG_IIC_LEARNING_OFF", FLAG_IIC_LEARNING_OFF),
        ("PIEZOD_FLAG_AT_TRAVEL_LIMIT", FLAG_AT_TRAVEL_LIMIT),
        ("PIEZOD_FLAG_OUTPUT_SATURATED", FLAG_OUTPUT_SATURATED),
        ("PIEZOD_FLAG_INPUTS_HELD", FLAG_INPUTS_HELD),
        ("PIEZOD_FLAG_ON_TARGET_X", FLAG_ON_TARGET_X),
        ("PIEZOD_FLAG_ON_TARGET_Y", FLAG_ON_TARGET_Y),
        ("PIEZOD_FLAG_ON_TARGET_Z", FLAG_ON_TARGET_Z),
        ("PIEZOD_LINE_PIXEL_CLOCK", LINE_PIXEL_CLOCK),
        ("PIEZOD_LINE_LINE_CLOCK", LINE_LINE_CLOCK),
        ("PIEZOD_LINE_FRAME_CLOCK", LINE_FRAME_CLOCK),
    ]
    .iter()
    .map(|(c, v)| (c.to_string(), *v))
    .collect();
    // Every wire enum's variants, named as the header names them.
    let macro_name = |prefix: &str, name: &str| format!("{prefix}_{}", name.replace(['-', ' '], "_").to_uppercase());
    constants.extend(CommandKind::ALL.iter().map(|k| (macro_name("PIEZOD_CMD", k.name()), *k as u32)));
    constants.extend(Reject::ALL.iter().map(|r| (macro_name("PIEZOD_REJECT", r.name()), *r as u32)));
    constants.extend(State::ALL.iter().map(|s| (macro_name("PIEZOD_STATE", s.name()), *s as u32)));
    constants.extend(LearnerState::ALL.iter().map(|s| (macro_name("PIEZOD_LEARNER", s.name()), *s as u32)));
    constants.extend(Axis::ALL.iter().map(|a| (macro_name("PIEZOD_AXIS", a.name()), *a as u32)));
    expected.extend(constants.iter().map(|(c, v)| (format!("(unsigned long) {c}"), v.to_string())));

    let dir = std::env::temp_dir().join(format!("piezod-c-header-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut program = format!("#include <stddef.h>\n#include <stdio.h>\n#include \"{HEADER}\"\nint main(void) {{\n");
    for (expr, _) in &expected {
        program += &format!("    printf(\"%lu\\n\", (unsigned long) {expr});\n");
    }
    for (name, _) in &names {
        program += &format!("    printf(\"%s\\n\", {name});\n");
    }
    program += "    return 0;\n}\n";
    let (source, binary) = (dir.join("layout.c"), dir.join("layout"));
    std::fs::write(&source, program).unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let built = Process::new(&cc).args(["-std=c11", "-Wall", "-Werror", "-o"]).arg(&binary).arg(&source).output();
    let built = built.unwrap_or_else(|e| panic!("no C compiler '{cc}' ({e}): set CC"));
    assert!(built.status.success(), "{}", String::from_utf8_lossy(&built.stderr));
    let out = Process::new(&binary).output().unwrap();
    let lines: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_owned).collect();
    let want = expected
        .iter()
        .map(|(e, v)| (e.clone(), v.clone()))
        .chain(names.iter().map(|(n, v)| (n.to_string(), v.clone())));
    let mismatches: Vec<String> = want
        .zip(&lines)
        .filter(|((_, v), got)| v != *got)
        .map(|((e, v), got)| format!("{e}: C says {got}, Rust {v}"))
        .collect();
    assert_eq!(lines.len(), expected.len() + names.len());
    assert!(mismatches.is_empty(), "the header is out of date:\n{}", mismatches.join("\n"));
}
