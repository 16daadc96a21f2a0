//! The instance claimed before the stage is opened: a lock the kernel
//! holds (`flock` on `<runtime dir>/<instance>.lock`, released when the
//! process ends however it ends), a fresh iceoryx2 prefix for this run,
//! and a sweep of what earlier runs of the instance left. One daemon per
//! instance, whatever `/tmp` cleaners or other users do: the lock is not a
//! file's existence but a kernel lock on it, and the directory is the
//! service's own (deploy/SECURITY.md).

use std::fs::{File, OpenOptions};
use std::io::{Read as _, Write as _};
use std::os::fd::AsRawFd as _;
use std::os::unix::fs::{DirBuilderExt as _, OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

use protocol::iox::Place;
use protocol::runtime;

use crate::error::Error;

/// Held for the daemon's life: dropping it (or dying) releases the instance.
#[derive(Debug)]
pub struct Claim {
    _lock: File,
    pub place: Place,
    prefix_file: PathBuf,
}

/// Mode of a runtime directory piezod creates itself: the owner, and the
/// owning group read (systemd's `RuntimeDirectoryMode=0750` does the same).
const DIR_MODE: u32 = 0o750;

impl Claim {
    /// Claims `instance` in this host's runtime directory.
    pub fn take(instance: &str) -> Result<Self, Error> {
        let dir = runtime::runtime_dir();
        ensure_dir(&dir)?;
        let lock_path = dir.join(format!("{instance}.lock"));
        let mut lock = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o640)
            .open(&lock_path)
            .map_err(|e| refused(&dir, &lock_path, e))?;
        // SAFETY: flock on a descriptor this function owns.
        if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let mut pid = String::new();
            let _ = lock.read_to_string(&mut pid);
            return Err(Error::Setup(format!(
                "instance '{instance}' is already running (pid {}; lock {})",
                pid.trim(),
                lock_path.display()
            )));
        }
        lock.set_len(0)
            .and_then(|()| write!(lock, "{}", std::process::id()))
            .map_err(|e| refused(&dir, &lock_path, e))?;
        let prefix = format!("{}{:016x}.", runtime::instance_stem(instance), random_u64()?);
        sweep(&dir, instance);
        let prefix_file = runtime::prefix_file(&dir, instance);
        // Written whole, then renamed: a tool never reads half a prefix.
        let partial = dir.join(format!("{instance}.prefix.new"));
        std::fs::write(&partial, &prefix)
            .and_then(|()| std::fs::set_permissions(&partial, std::fs::Permissions::from_mode(0o640)))
            .and_then(|()| std::fs::rename(&partial, &prefix_file))
            .map_err(|e| refused(&dir, &prefix_file, e))?;
        Ok(Self { _lock: lock, place: Place { dir, prefix }, prefix_file })
    }
}

impl Drop for Claim {
    /// The prefix goes with the run: a tool then says "not running".
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.prefix_file);
    }
}

/// The runtime directory, created owner-and-group-only if it is missing.
fn ensure_dir(dir: &Path) -> Result<(), Error> {
    if dir.is_dir() {
        return Ok(());
    }
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(DIR_MODE)
        .create(dir)
        .map_err(|e| Error::Setup(format!("cannot create the runtime directory {}: {e}", dir.display())))
}

fn refused(dir: &Path, path: &Path, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::PermissionDenied {
        Error::Setup(format!(
            "permission denied: {} belongs to group {} and this user may not write it (see deploy/SECURITY.md)",
            dir.display(),
            runtime::owning_group(dir)
        ))
    } else {
        Error::Setup(format!("{}: {e}", path.display()))
    }
}

fn random_u64() -> Result<u64, Error> {
    let mut bytes = [0u8; 8];
    File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map_err(|e| Error::Setup(format!("/dev/urandom: {e}")))?;
    Ok(u64::from_ne_bytes(bytes))
}

/// Removes the iceoryx2 files earlier runs of `instance` left (a crash, a
/// SIGKILL): with the lock held, no other run of it is alive. Files of other
/// instances are never touched (their names start differently).
fn sweep(dir: &Path, instance: &str) {
    let stem = runtime::instance_stem(instance);
    let root = runtime::iceoryx2_root(dir);
    for place in [root.clone(), root.join("services"), root.join("nodes"), PathBuf::from("/dev/shm")] {
        let Ok(entries) = std::fs::read_dir(&place) else { continue };
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&stem) {
                let path = entry.path();
                let _ = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
            }
        }
    }
}
