//! Reading a file someone named without trusting it: a profile, a dump's
//! file, a filter's taps. Only a regular file, at most `limit` bytes, and
//! both checked on the descriptor that is read (a path swapped between a
//! check and the open changes nothing). The open never waits, so a FIFO or
//! a device is refused instead of hanging the reader.

use std::fs::{File, OpenOptions};
use std::io::Read as _;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::Path;

/// Whether a symlink at the path itself may be followed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Links {
    /// A user's own file: a link to it is as good as the file.
    Follow,
    /// A file inside a directory read as a whole (a dump): a link could
    /// point anywhere, so it is refused.
    Refuse,
}

/// Why a file was not read.
#[derive(Debug, thiserror::Error)]
pub enum BoundedReadError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("not a regular file")]
    NotRegular,
    #[error("{len} bytes, more than {limit}")]
    TooLarge { len: u64, limit: u64 },
    #[error("grew beyond {limit} bytes while being read")]
    Grew { limit: u64 },
}

/// The whole file at `path`, if it is a regular file of at most `limit` bytes.
pub fn read(path: &Path, limit: u64, links: Links) -> Result<Vec<u8>, BoundedReadError> {
    let no_follow = if links == Links::Refuse { libc::O_NOFOLLOW } else { 0 };
    let f: File = OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK | no_follow).open(path)?;
    let meta = f.metadata()?;
    if !meta.is_file() {
        return Err(BoundedReadError::NotRegular);
    }
    if meta.len() > limit {
        return Err(BoundedReadError::TooLarge { len: meta.len(), limit });
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    f.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(BoundedReadError::Grew { limit });
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("piezod-bounded-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn reads_a_file_within_its_limit_and_refuses_one_beyond() {
        let p = dir().join("small");
        std::fs::write(&p, b"12345").unwrap();
        assert_eq!(read(&p, 5, Links::Refuse).unwrap(), b"12345");
        assert!(matches!(read(&p, 4, Links::Follow), Err(BoundedReadError::TooLarge { len: 5, limit: 4 })));
    }

    #[test]
    fn refuses_a_directory_a_fifo_without_waiting_and_a_link_when_told() {
        let d = dir();
        assert!(matches!(read(&d, 1 << 20, Links::Follow), Err(BoundedReadError::NotRegular)));
        let fifo = d.join("fifo");
        let _ = std::fs::remove_file(&fifo);
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        assert!(matches!(read(&fifo, 1 << 20, Links::Follow), Err(BoundedReadError::NotRegular)));
        let target = d.join("target");
        std::fs::write(&target, b"x").unwrap();
        let link = d.join("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&target, &link).unwrap();
        assert_eq!(read(&link, 8, Links::Follow).unwrap(), b"x");
        assert!(matches!(read(&link, 8, Links::Refuse), Err(BoundedReadError::Io(_))));
    }
}
