//! `piezoctl blackbox save [--out DIR]`: the running daemon writes its
//! flight recorder's window now; on the daemon's host the tool answers once
//! the dump is whole, and with `--out` copies it there (the daemon's own
//! copy stays beside its log).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use protocol::messages::Command;
use protocol::{Addressed, Axis, Request};

use super::{Link, send_command};
use crate::error::Error;

/// How long a dump may take to appear (10 s at 20 kHz is written in < 1 s).
const WRITE_TIMEOUT: Duration = Duration::from_secs(30);

/// Orders the dump; returns where it is (its copy with `out`).
pub fn save(link: &Link, instance: &str, out: Option<&Path>) -> Result<PathBuf, Error> {
    let command = Command::try_from(&Addressed { axis: Axis::X, request: Request::BlackboxSave })?;
    let reply = send_command(link, instance, command, Duration::from_secs(5))?;
    if reply.accepted != 1 {
        return Err(Error::Invalid(format!("refused (code {}): {}", reply.code, reply.text())));
    }
    let path = PathBuf::from(reply.text());
    if matches!(link, Link::Remote(_)) {
        return match out {
            None => Ok(path),
            Some(_) => Err(Error::Invalid(format!(
                "the dump is on the daemon's host, at {}: --out works on that host",
                path.display()
            ))),
        };
    }
    // On this host the answer comes once the dump is whole: it appears
    // under its name (renamed from `.partial`) when written.
    let started = Instant::now();
    while !path.join("header.json").is_file() {
        if started.elapsed() > WRITE_TIMEOUT {
            return Err(Error::Invalid(format!("{} did not appear within {WRITE_TIMEOUT:?}", path.display())));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let Some(out) = out else { return Ok(path) };
    copy_dir(&path, out)
        .map_err(|e| Error::Invalid(format!("copying {} to {}: {e}", path.display(), out.display())))?;
    Ok(out.to_path_buf())
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), target)?;
        }
    }
    Ok(())
}
