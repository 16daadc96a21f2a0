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
//!
//! Whichever it is, it is used only as verified ([`open_dir`]): a real
//! directory (never a symlink), writable by its owner alone, and owned by
//! this user — or, for `/run/piezod`, where only root creates, by the
//! service. A directory another user planted (the fallback in a world-
//! writable temp directory is where one could) is refused, naming its owner.

use std::ffi::CString;
use std::io;
use std::os::fd::{FromRawFd as _, OwnedFd};
use std::os::unix::ffi::OsStrExt as _;
use std::os::unix::fs::{DirBuilderExt as _, MetadataExt as _};
use std::path::{Path, PathBuf};

/// The systemd service's runtime directory (`RuntimeDirectory=piezod`).
pub const SYSTEM_DIR: &str = "/run/piezod";

/// Who opens the runtime directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Opener {
    /// The daemon: it creates the directory if missing and writes in it, so
    /// it must be its own (root may use the service's `/run/piezod`).
    Daemon,
    /// A tool: it only reads; a directory named for it (`PIEZOD_RUNTIME_DIR`,
    /// `/run/piezod`) may be the service's, the fallback in the temporary
    /// directory — where anyone can create — must be its own or root's.
    Tool,
}

/// The runtime directory of this user's (or the service's) piezod.
pub fn runtime_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("PIEZOD_RUNTIME_DIR") {
        return dir.into();
    }
    let system = Path::new(SYSTEM_DIR);
    if system.is_dir() {
        return system.into();
    }
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR") {
        return Path::new(&dir).join("piezod");
    }
    fallback_dir()
}

/// `<temp dir>/piezod-<uid>`: the last resort, in a directory anyone may
/// write to.
fn fallback_dir() -> PathBuf {
    // SAFETY: getuid cannot fail and touches no memory.
    std::env::temp_dir().join(format!("piezod-{}", unsafe { libc::getuid() }))
}

/// Mode of a runtime directory piezod creates itself: the owner, and the
/// owning group read (systemd's `RuntimeDirectoryMode=0750` does the same).
const DIR_MODE: u32 = 0o750;

/// The effective user id.
pub fn euid() -> u32 {
    // SAFETY: geteuid cannot fail and touches no memory.
    unsafe { libc::geteuid() }
}

/// Opens `dir` as [`Opener`] may trust it: created fresh (owner and group
/// only) by the daemon when missing, then opened without following a
/// symlink and checked on the open descriptor — a directory, no write bits
/// for group or others, the right owner. The error names what is wrong and
/// whose the directory is.
pub fn open_dir(dir: &Path, opener: Opener) -> Result<OwnedFd, String> {
    if opener == Opener::Daemon && std::fs::symlink_metadata(dir).is_err() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(DIR_MODE)
            .create(dir)
            .map_err(|e| format!("cannot create the runtime directory {}: {e}", dir.display()))?;
    }
    let path = CString::new(dir.as_os_str().as_bytes()).map_err(|e| format!("{}: {e}", dir.display()))?;
    // SAFETY: open(2) on a NUL-terminated path; the descriptor returned is
    // owned by the OwnedFd below and by nothing else.
    let fd =
        unsafe { libc::open(path.as_ptr(), libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC) };
    if fd < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::PermissionDenied {
            return Err(format!(
                "permission denied: {} belongs to group {} and you are not in it (see deploy/SECURITY.md)",
                dir.display(),
                owning_group(dir)
            ));
        }
        let why = if e.raw_os_error() == Some(libc::ELOOP) || e.raw_os_error() == Some(libc::ENOTDIR) {
            "not a directory (a symlink or a file: refused, someone may have planted it)".to_string()
        } else {
            e.to_string()
        };
        return Err(format!("runtime directory {}: {why}", dir.display()));
    }
    // SAFETY: fd is a fresh descriptor nothing else owns.
    let fd = unsafe { OwnedFd::from_raw_fd(fd) };
    let meta = std::fs::File::from(fd.try_clone().map_err(|e| e.to_string())?).metadata().map_err(|e| e.to_string())?;
    let me = euid();
    let owner_ok = match opener {
        Opener::Daemon => meta.uid() == me || me == 0 && dir == Path::new(SYSTEM_DIR),
        Opener::Tool => meta.uid() == me || meta.uid() == 0 || dir != fallback_dir(),
    };
    if !owner_ok {
        return Err(format!(
            "runtime directory {} belongs to {} (uid {}), not to this user (uid {me}): another user may have planted \
             it; remove it, or set PIEZOD_RUNTIME_DIR to a directory of your own (deploy/SECURITY.md)",
            dir.display(),
            user_name(meta.uid()),
            meta.uid()
        ));
    }
    if meta.mode() & 0o022 != 0 {
        return Err(format!(
            "runtime directory {} is writable by {} (mode {:o}): anyone there could plant files; refused \
             (chmod go-w, or remove it and let piezod create it)",
            dir.display(),
            if meta.mode() & 0o002 != 0 { "everyone" } else { "its group" },
            meta.mode() & 0o7777
        ));
    }
    Ok(fd)
}

/// The name of user `uid` (its number if /etc/passwd lacks it).
fn user_name(uid: u32) -> String {
    format!("user {}", name_in("/etc/passwd", uid).unwrap_or_else(|| uid.to_string()))
}

/// The name an `/etc/passwd`- or `/etc/group`-like file gives the id `id`
/// (name in the first field, the id in the third).
fn name_in(file: &str, id: u32) -> Option<String> {
    std::fs::read_to_string(file).ok().and_then(|entries| {
        entries.lines().find_map(|line| {
            let mut fields = line.split(':');
            let name = fields.next()?;
            (fields.nth(1)?.parse::<u32>().ok()? == id).then(|| name.to_owned())
        })
    })
}

/// The file that names a running instance's iceoryx2 prefix.
pub fn prefix_file(dir: &Path, instance: &str) -> PathBuf {
    dir.join(format!("{instance}.prefix"))
}

/// The file that names a running instance's process id, written at its
/// start after its prefix.
pub fn pid_file(dir: &Path, instance: &str) -> PathBuf {
    dir.join(format!("{instance}.pid"))
}

/// What a running instance says of itself for the tools on its host
/// (build, profile, design: the data recorder puts it into its files),
/// JSON, written at its start and removed with its pid.
pub fn run_file(dir: &Path, instance: &str) -> PathBuf {
    dir.join(format!("{instance}.run.json"))
}

/// Largest run description read (a profile and its design fit in a few kB).
const MAX_RUN_BYTES: u64 = 4 << 20;

/// What the running instance says of itself (its [`run_file`]), when it is
/// the run the pid file names: a description left by an earlier run (a
/// kill leaves both behind, a new run rewrites the pid first) is not
/// this run's. `None` for a daemon that wrote none.
pub fn current_run(dir: &Path, instance: &str) -> Option<serde_json::Value> {
    use crate::bounded_file::{Links, read};
    let pid = std::fs::read_to_string(pid_file(dir, instance)).ok()?;
    let bytes = read(&run_file(dir, instance), MAX_RUN_BYTES, Links::Refuse).ok()?;
    let run: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    (run["pid"].as_u64() == pid.trim().parse().ok()).then_some(run)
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
    /// Its last run ended without cleaning up (killed, or the host lost
    /// power): its files stay until the next start sweeps them.
    Ended {
        pid: u32,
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
            Unreachable::Ended { pid } => {
                write!(f, "not running (its last run, pid {pid}, ended without stopping; the next start cleans up)")
            }
            Unreachable::PermissionDenied { dir, group } => write!(
                f,
                "permission denied: {} belongs to group {group} and you are not in it (see deploy/SECURITY.md)",
                dir.display()
            ),
            Unreachable::Other { path, error } => write!(f, "{}: {error}", path.display()),
        }
    }
}

/// The iceoryx2 prefix the running `instance` uses, from a directory
/// this user may trust ([`open_dir`] as a tool).
///
/// The pid is read first, and a run whose process is gone is not running:
/// a tool that used a killed run's prefix would leave iceoryx2 files under
/// it that a restart has already swept (the daemon writes its pid after
/// the sweep and its prefix, so a live pid always comes with its prefix).
pub fn running_prefix(dir: &Path, instance: &str) -> Result<String, Unreachable> {
    let path = prefix_file(dir, instance);
    if dir.exists() {
        open_dir(dir, Opener::Tool)
            .map_err(|why| Unreachable::Other { path: path.clone(), error: io::Error::other(why) })?;
    }
    if let Some(pid) = std::fs::read_to_string(pid_file(dir, instance)).ok().and_then(|p| p.trim().parse().ok())
        && !alive(pid)
    {
        return Err(Unreachable::Ended { pid });
    }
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

/// Whether process `pid` exists: signal 0 checks without sending, and
/// answers EPERM for another user's process (also where /proc hides it).
fn alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else { return false };
    // SAFETY: kill(2) with signal 0 sends nothing; it only checks the pid.
    pid > 0 && (unsafe { libc::kill(pid, 0) } == 0 || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
}

/// The name of the group that owns `dir` (its number if /etc/group lacks it).
pub fn owning_group(dir: &Path) -> String {
    let Ok(gid) = std::fs::metadata(dir).map(|m| m.gid()) else { return "?".into() };
    name_in("/etc/group", gid).unwrap_or_else(|| gid.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt as _;

    #[test]
    fn a_killed_runs_prefix_is_not_used() {
        let dir = std::env::temp_dir().join(format!("piezod-unit-{}-runtime", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::fs::write(prefix_file(&dir, "x"), "piezod.x.0123456789abcdef.\n").unwrap();
        let mut gone = std::process::Command::new("true").spawn().unwrap();
        gone.wait().unwrap();
        std::fs::write(pid_file(&dir, "x"), gone.id().to_string()).unwrap();
        let e = running_prefix(&dir, "x").unwrap_err();
        assert!(matches!(e, Unreachable::Ended { pid } if pid == gone.id()), "{e}");
        assert!(e.to_string().contains("ended without stopping"), "{e}");
        std::fs::write(pid_file(&dir, "x"), std::process::id().to_string()).unwrap();
        assert_eq!(running_prefix(&dir, "x").unwrap(), "piezod.x.0123456789abcdef.");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
