//! The instance claimed before the stage is opened: a lock the kernel
//! holds (`flock` on `<runtime dir>/<instance>.lock`, released when the
//! process ends however it ends), a fresh iceoryx2 prefix for this run,
//! and a sweep of what earlier runs of the instance left.
//!
//! Nothing here uses a file another user could have planted: the runtime
//! directory is opened as verified ([`runtime::open_dir`]: ours, a real
//! directory, writable by us alone), and every file in it is opened under
//! that descriptor (`openat`, `O_NOFOLLOW`). The lock file is the owner's
//! alone (0600): `flock` needs only read access, so a group member who could
//! open it could hold it and block the service's restart. A lock file
//! deleted or replaced while the daemon runs would let a second daemon
//! start beside it; so the start refuses when `<instance>.pid` names a live
//! piezod, and [`Claim::check`] (every second) puts a missing lock file back
//! under its lock, or ends the run safely when another process holds the
//! one now at the path.

use std::ffi::CString;
use std::fs::File;
use std::io::{Read as _, Write as _};
use std::os::fd::{AsRawFd as _, FromRawFd as _, OwnedFd};
use std::os::unix::fs::MetadataExt as _;
use std::path::PathBuf;
use std::sync::Mutex;

use protocol::iox::Place;
use protocol::runtime::{self, Opener};

use crate::error::Error;

/// Held for the daemon's life: dropping it (or dying) releases the instance.
#[derive(Debug)]
pub struct Claim {
    dir: OwnedFd,
    instance: String,
    /// The locked file, and every earlier one a check found deleted (still
    /// held: their locks cost nothing).
    lock: Mutex<Vec<File>>,
    pub place: Place,
}

/// One file under the verified directory, never through a symlink.
fn open_at(dir: &OwnedFd, name: &str, flags: i32, mode: u32) -> std::io::Result<File> {
    let name = CString::new(name).map_err(std::io::Error::other)?;
    // SAFETY: openat(2) on a directory descriptor we own and a NUL-terminated
    // name; the returned descriptor is owned by the File and nothing else.
    let fd = unsafe {
        libc::openat(dir.as_raw_fd(), name.as_ptr(), flags | libc::O_NOFOLLOW | libc::O_CLOEXEC, mode as libc::c_uint)
    };
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: fd is fresh and owned by nothing else.
    Ok(unsafe { File::from(OwnedFd::from_raw_fd(fd)) })
}

/// The inode `name` names in the directory now (without following a
/// symlink), if any.
fn inode_at(dir: &OwnedFd, name: &str) -> Option<(u64, u64)> {
    let name = CString::new(name).ok()?;
    // SAFETY: fstatat(2) writes a stat into `st`, a plain-data value.
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    // SAFETY: as above; the name is NUL-terminated, the descriptor ours.
    let rc = unsafe { libc::fstatat(dir.as_raw_fd(), name.as_ptr(), &raw mut st, libc::AT_SYMLINK_NOFOLLOW) };
    (rc == 0).then_some((st.st_dev, st.st_ino))
}

fn inode_of(f: &File) -> Option<(u64, u64)> {
    f.metadata().ok().map(|m| (m.dev(), m.ino()))
}

/// Takes the kernel lock of the file, without waiting.
fn try_lock(f: &File) -> bool {
    // SAFETY: flock on a descriptor the File owns.
    unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) == 0 }
}

/// Writes `text` whole as `name`, through a temporary renamed over it: a
/// reader never sees half of it.
fn replace_at(dir: &OwnedFd, name: &str, text: &str) -> std::io::Result<()> {
    let partial = format!("{name}.new");
    let mut f = open_at(dir, &partial, libc::O_WRONLY | libc::O_CREAT | libc::O_TRUNC, 0o640)?;
    // The mode asked for is masked by the umask; the one wanted is set.
    f.set_permissions(std::os::unix::fs::PermissionsExt::from_mode(0o640))?;
    f.write_all(text.as_bytes())?;
    let (from, to) =
        (CString::new(partial).map_err(std::io::Error::other)?, CString::new(name).map_err(std::io::Error::other)?);
    // SAFETY: renameat(2) within one directory descriptor we own.
    if unsafe { libc::renameat(dir.as_raw_fd(), from.as_ptr(), dir.as_raw_fd(), to.as_ptr()) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Whether `pid` is a live piezod other than this process.
fn live_piezod(pid: u32) -> bool {
    if pid == std::process::id() {
        return false;
    }
    let exe = |p: &str| std::fs::read_link(format!("/proc/{p}/exe")).ok();
    exe(&pid.to_string()).is_some_and(|theirs| exe("self").is_some_and(|ours| theirs == ours))
}

impl Claim {
    /// Claims `instance` in this host's runtime directory.
    pub fn take(instance: &str) -> Result<Self, Error> {
        let path = runtime::runtime_dir();
        let dir = runtime::open_dir(&path, Opener::Daemon).map_err(Error::Setup)?;
        let lock_name = format!("{instance}.lock");
        let lock_path = path.join(&lock_name);
        let running = |pid: &str| {
            Error::Setup(format!("instance '{instance}' is already running (pid {pid}; lock {})", lock_path.display()))
        };
        // A running daemon of the instance, by its pid file, is refused
        // before the lock file is touched: a start beside it never holds
        // a lock file at the path, so the running daemon's check (which
        // puts back a lock file deleted under it) never finds one held.
        let pid_name = format!("{instance}.pid");
        let mut holder = String::new();
        if let Ok(f) = open_at(&dir, &pid_name, libc::O_RDONLY, 0) {
            let _ = f.take(32).read_to_string(&mut holder);
        }
        if holder.trim().parse().is_ok_and(live_piezod) {
            return Err(running(holder.trim()));
        }
        let mut lock = open_at(&dir, &lock_name, libc::O_RDWR | libc::O_CREAT, 0o600)
            .map_err(|e| Error::Setup(format!("{}: {e}", lock_path.display())))?;
        // An older piezod made it 0640: the group could hold it.
        lock.set_permissions(std::os::unix::fs::PermissionsExt::from_mode(0o600))
            .map_err(|e| Error::Setup(format!("{}: {e}", lock_path.display())))?;
        if !try_lock(&lock) {
            let mut pid = String::new();
            let _ = (&lock).take(32).read_to_string(&mut pid);
            return Err(running(pid.trim()));
        }
        if inode_at(&dir, &lock_name) != inode_of(&lock) {
            return Err(Error::Setup(format!("{} was replaced while piezod took it: try again", lock_path.display())));
        }
        let pid = std::process::id().to_string();
        lock.set_len(0)
            .and_then(|()| lock.write_all(pid.as_bytes()))
            .map_err(|e| Error::Setup(format!("{}: {e}", lock_path.display())))?;
        // In this order: a tool reads the pid before the prefix, so while
        // the pid is a dead run's it touches nothing the sweep would miss,
        // and once it is ours the prefix is too.
        let prefix = format!("{}{:016x}.", runtime::instance_stem(instance), random_u64()?);
        sweep(&path, instance);
        replace_at(&dir, &format!("{instance}.prefix"), &prefix)
            .map_err(|e| Error::Setup(format!("{}: {e}", runtime::prefix_file(&path, instance).display())))?;
        replace_at(&dir, &pid_name, &pid)
            .map_err(|e| Error::Setup(format!("{}: {e}", runtime::pid_file(&path, instance).display())))?;
        Ok(Self {
            dir,
            instance: instance.to_owned(),
            lock: Mutex::new(vec![lock]),
            place: Place { dir: path, prefix },
        })
    }

    /// Whether the lock still guards the instance. A lock file deleted under
    /// us is put back and locked again (`Ok(Some(what happened))`); one that
    /// another process holds at the path is an error: another daemon may be
    /// driving the stage, and this one must stop.
    pub fn check(&self) -> Result<Option<String>, String> {
        let name = format!("{}.lock", self.instance);
        let mut held = self.lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let now = inode_at(&self.dir, &name);
        if now.is_some() && now == held.last().and_then(inode_of) {
            return Ok(None);
        }
        let f = open_at(&self.dir, &name, libc::O_RDWR | libc::O_CREAT, 0o600).map_err(|e| format!("{name}: {e}"))?;
        if !try_lock(&f) {
            return Err(format!(
                "the lock file {name} was replaced and another process holds it: a second daemon may drive \
                 this stage; stopping safely"
            ));
        }
        let _ = (&f).write_all(std::process::id().to_string().as_bytes());
        held.push(f);
        Ok(Some(format!("the lock file {name} was removed or replaced; piezod locked it again")))
    }

    /// Writes what this run says of itself (`runtime::run_file`) for the
    /// tools on this host; it goes with the run.
    pub fn describe(&self, json: &str) -> Result<(), Error> {
        let name = format!("{}.run.json", self.instance);
        replace_at(&self.dir, &name, json).map_err(|e| Error::Setup(format!("{name}: {e}")))
    }

    fn remove(&self, name: &str) {
        let Ok(name) = CString::new(name) else { return };
        // SAFETY: unlinkat(2) within the directory descriptor we own.
        unsafe { libc::unlinkat(self.dir.as_raw_fd(), name.as_ptr(), 0) };
    }
}

impl Drop for Claim {
    /// The prefix and the pid go with the run: a tool then says "not running".
    /// So does what iceoryx2 leaves of this run in `/dev/shm` (its global
    /// management segment, 0666, outlives its nodes): the IPC has ended by now.
    fn drop(&mut self) {
        self.remove(&format!("{}.prefix", self.instance));
        self.remove(&format!("{}.run.json", self.instance));
        self.remove(&format!("{}.pid", self.instance));
        let Ok(entries) = std::fs::read_dir("/dev/shm") else { return };
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&self.place.prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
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
fn sweep(dir: &std::path::Path, instance: &str) {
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
