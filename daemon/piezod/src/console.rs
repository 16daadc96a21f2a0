//! stdout and stderr that never panic. `println!` panics when the write
//! fails: `piezod run | head -n 2` (a closed pipe: Rust ignores SIGPIPE, so
//! the write returns EPIPE), a full disk, a closed journal stream. The
//! daemon's output is a courtesy; the loop must not die of it, so a failed
//! write is dropped.

use std::io::Write as _;

/// `text` and a newline on stdout; errors are dropped.
pub fn line(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}").and_then(|()| out.flush());
}

/// `text` as it is on stdout; errors are dropped.
pub fn text(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
}

/// `text` and a newline on stderr; errors are dropped.
pub fn error(text: &str) {
    let _ = writeln!(std::io::stderr().lock(), "{text}");
}
