//! A file that keeps disk space reserved ahead of what it has written
//! (`fallocate` with `FALLOC_FL_KEEP_SIZE`), so that a full disk is seen
//! while there is still room to end the file properly: once the reserve
//! cannot grow, [`Reserved::full`] says so and the writer stops taking
//! rows, then finishes the file (an MCAP summary and footer, a CSV's last
//! line) inside the reserve. What is left of it is given back at the end.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Room kept beyond the file's end: the chunk being compressed (1 MiB
/// uncompressed at most), its message indexes and the summary.
pub const MARGIN: u64 = 4 << 20;
/// How far the reserve grows at a time (it falls back to what the margin
/// needs when that much is not free).
const STEP: u64 = 16 << 20;

/// The file with its reserve.
#[derive(Debug)]
pub struct Reserved {
    file: File,
    pos: u64,
    end: u64,
    reserved_to: u64,
    /// The reserve could not grow: end the recording.
    full: Arc<AtomicBool>,
    /// The file cannot reserve (a file system without `fallocate`, a
    /// pipe): a full disk then fails a write instead of ending the file cleanly.
    pub unsupported: bool,
}

impl Reserved {
    pub fn new(file: File) -> Self {
        let mut r =
            Self { file, pos: 0, end: 0, reserved_to: 0, full: Arc::new(AtomicBool::new(false)), unsupported: false };
        r.grow(0);
        r
    }

    /// Set once the disk is (nearly) full; shared with the recording's loop.
    pub fn full(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.full)
    }

    /// Keeps `MARGIN` reserved beyond `upto`.
    fn grow(&mut self, upto: u64) {
        if self.unsupported || self.full.load(Ordering::Relaxed) || upto + MARGIN <= self.reserved_to {
            return;
        }
        let needed = upto + MARGIN - self.reserved_to;
        for len in [STEP.max(needed), needed] {
            match allocate(&self.file, self.reserved_to, len) {
                Ok(()) => {
                    self.reserved_to += len;
                    return;
                }
                // No room: try the margin alone, then call the disk full.
                Err(e) if matches!(e.raw_os_error(), Some(libc::ENOSPC | libc::EDQUOT | libc::EFBIG)) => {}
                // This file cannot reserve (a file system without
                // fallocate, a pipe, a device): written without a reserve.
                Err(_) => {
                    self.unsupported = true;
                    return;
                }
            }
        }
        self.full.store(true, Ordering::Relaxed);
    }

    /// Gives back the reserve beyond the file's end.
    pub fn release(&mut self) -> io::Result<()> {
        self.flush()?;
        if self.reserved_to > self.end && !self.unsupported {
            let len = (self.reserved_to - self.end) as libc::off_t;
            // SAFETY: a plain fallocate on a file this struct owns.
            let r = unsafe {
                libc::fallocate(
                    self.file.as_raw_fd(),
                    libc::FALLOC_FL_PUNCH_HOLE | libc::FALLOC_FL_KEEP_SIZE,
                    self.end as libc::off_t,
                    len,
                )
            };
            if r != 0 {
                return Err(io::Error::last_os_error());
            }
            self.reserved_to = self.end;
        }
        match self.file.sync_data() {
            // A pipe or a character device has nothing to sync.
            Err(e) if e.raw_os_error() == Some(libc::EINVAL) => Ok(()),
            r => r,
        }
    }
}

/// Reserves `len` bytes at `offset` without changing the file's size.
fn allocate(file: &File, offset: u64, len: u64) -> io::Result<()> {
    // SAFETY: a plain fallocate on an open file.
    let r = unsafe {
        libc::fallocate(file.as_raw_fd(), libc::FALLOC_FL_KEEP_SIZE, offset as libc::off_t, len as libc::off_t)
    };
    if r == 0 { Ok(()) } else { Err(io::Error::last_os_error()) }
}

impl Write for Reserved {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.grow(self.pos + buf.len() as u64);
        let n = self.file.write(buf)?;
        self.pos += n as u64;
        self.end = self.end.max(self.pos);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Reserved {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.pos = self.file.seek(to)?;
        Ok(self.pos)
    }
}
