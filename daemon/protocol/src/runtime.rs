//! Where a piezod instance's IPC lives, found the same way by the daemon
//! and by every tool: a runtime directory the service owns (not iceoryx2's
//! shared `/tmp/iceoryx2`), and in it, per instance, the iceoryx2 prefix of
//! the running daemon (`<instance>.prefix`, written at its start). See
//! deploy/SECURITY.md for the trust model this gives.
//!
//! The directory, first match:
//! 1. `$PIEZOD_RUNTIME_DIR`;
//! 2. `/run/piezod` if it exists (systemd's `RuntimeDirectory=piezod`);
//! 3. `$XDG_RUNTIME_DIR/piezod` (a desktop session's own directory);
//! 4. `<temp dir>/piezod-<uid>`.

use std::io;
use std::os::unix::fs::MetadataExt as _;
use std::path::{Path, PathBuf};

/// The runtime directory of this user's (or the service's) piezod.
pub fn runtime_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("PIEZOD_RUNTIME_DIR") {
        return dir.into();
    }
    let system = Path::new("/run/piezod");
    if system.is_dir() {
        return system.into();
    }
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR") {
        return Path::new(&dir).join("piezod");
    }
    // SAFETY: getuid cannot fail and touches no memory.
    std::env::temp_dir().join(format!("piezod-{}", unsafe { libc::getuid() }))
}

/// The file that names a running instance's iceoryx2 prefix.
pub fn prefix_file(dir: &Path, instance: &str) -> PathBuf {
    dir.join(format!("{instance}.prefix"))
}

/// The iceoryx2 root directory inside the runtime directory.
pub fn iceoryx2_root(dir: &Path) -> PathBuf {
    dir.join("iox2")
}

/// The start of every iceoryx2 file name of `instance`, whatever its run:
/// `.` cannot occur in an instance name, so no instance's start is
/// another's.
pub fn instance_stem(instance: &str) -> String {
    format!("piezod.{instance}.")
}

/// Why a running instance's prefix could not be read.
#[derive(Debug)]
pub enum Unreachable {
    /// No daemon of that instance runs (or it never started here).
    NotRunning {
        dir: PathBuf,
    },
    /// The runtime directory is not this user's to read.
    PermissionDenied {
        dir: PathBuf,
        group: String,
    },
    Other {
        path: PathBuf,
        error: io::Error,
    },
}

impl std::fmt::Display for Unreachable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unreachable::NotRunning { dir } => write!(f, "not running (nothing in {})", dir.display()),
            Unreachable::PermissionDenied { dir, group } => write!(
                f,
                "permission denied: {} belongs to group {group} and you are not in it (see deploy/SECURITY.md)",
                dir.display()
            ),
            Unreachable::Other { path, error } => write!(f, "{}: {error}", path.display()),
        }
    }
}

/// The iceoryx2 prefix the running `instance` uses.
pub fn running_prefix(dir: &Path, instance: &str) -> Result<String, Unreachable> {
    let path = prefix_file(dir, instance);
    match std::fs::read_to_string(&path) {
        Ok(prefix) if prefix.starts_with(&instance_stem(instance)) => Ok(prefix.trim_end().to_owned()),
        Ok(_) => {
            Err(Unreachable::Other { path, error: io::Error::new(io::ErrorKind::InvalidData, "not a piezod prefix") })
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => Err(Unreachable::NotRunning { dir: dir.to_owned() }),
        Err(e) if e.kind() == io::ErrorKind::PermissionDenied => {
            Err(Unreachable::PermissionDenied { dir: dir.to_owned(), group: owning_group(dir) })
        }
        Err(error) => Err(Unreachable::Other { path, error }),
    }
}

/// The name of the group that owns `dir` (its number if /etc/group lacks it).
pub fn owning_group(dir: &Path) -> String {
    let Ok(gid) = std::fs::metadata(dir).map(|m| m.gid()) else { return "?".into() };
    std::fs::read_to_string("/etc/group")
        .ok()
        .and_then(|groups| {
            groups.lines().find_map(|line| {
                let mut fields = line.split(':');
                let name = fields.next()?;
                (fields.nth(1)?.parse::<u32>().ok()? == gid).then(|| name.to_owned())
            })
        })
        .unwrap_or_else(|| gid.to_string())
}
