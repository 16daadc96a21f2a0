//! The bridge's command line refuses what cannot become a Zenoh key, and
//! says so, before it opens anything. (Also: this integration test makes
//! `cargo test --workspace` build the binary that `tests/tests/bridge.rs`
//! runs.)

#![allow(clippy::unwrap_used)]

use std::process::Command;

#[test]
fn a_host_or_instance_that_cannot_be_a_key_is_refused_by_name() {
    let bridge = env!("CARGO_BIN_EXE_piezod-bridge");
    for args in [["--host", "lab/3"], ["--instance", "stage*"]] {
        let out = Command::new(bridge).args(args).args(["--multicast", "off", "--duration", "1"]).output().unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(args[1]) && err.contains("cannot be part of a Zenoh key"), "{err}");
    }
    let out = Command::new(bridge).args(["--multicast", "maybe"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "a usage error");
}
