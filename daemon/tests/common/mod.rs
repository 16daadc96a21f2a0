//! Helpers of the tests that start the real binaries.

#![allow(dead_code)] // each test file uses its own subset
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::{Command, Output};

pub const PROFILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/walking-piezo-dvrc.toml");

/// The shipped profile with a daemon instance name of its own (tests run in
/// parallel and must never share an iceoryx2 service), one key replaced
/// (`from` → `to`, so TOML sees no duplicate) and `extra` appended.
pub fn config_with(name: &str, from: &str, to: &str, extra: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("piezod-test-{}-{name}.toml", std::process::id()));
    let base = std::fs::read_to_string(PROFILE).unwrap();
    assert!(base.contains(from), "profile lacks {from}");
    let unique = format!("instance = \"test-{}-{name}\"", std::process::id());
    let text = base.replacen(from, to, 1).replacen("instance = \"walking-piezo\"", &unique, 1);
    std::fs::write(&path, format!("{text}\n{extra}\n")).unwrap();
    path
}

pub fn config(name: &str, extra: &str) -> PathBuf {
    config_with(name, "", "", extra)
}

pub fn config_replacing(name: &str, from: &str, to: &str) -> PathBuf {
    config_with(name, from, to, "")
}

pub fn arg(path: &std::path::Path) -> &str {
    path.to_str().unwrap()
}

pub fn piezod(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_piezod")).args(args).output().unwrap()
}

pub fn json(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("no JSON summary ({e}) in:\n{stdout}"))
}
