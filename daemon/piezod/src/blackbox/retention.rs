//! How much of the disk the flight recorder may take: after each dump, the
//! oldest of the instance's dumps in its directory go until at most
//! `blackbox.max_dumps` of them remain, holding at most `blackbox.max_bytes`
//! (the newest always stays). Only this instance's dumps are touched —
//! directories named `<instance>-….blackbox`, never a symlink —, and only in
//! the recorder's own directory (a dump saved elsewhere with `--out` is the
//! user's).

use std::path::{Path, PathBuf};

/// The limits, and whose dumps they count.
#[derive(Debug, Clone, PartialEq)]
pub struct Retention {
    pub instance: String,
    pub max_dumps: usize,
    pub max_bytes: u64,
}

/// Bytes of the files of a dump (its top level and `changes/`).
fn size_of_dump(dir: &Path) -> u64 {
    let sum = |d: &Path| -> u64 {
        std::fs::read_dir(d)
            .map(|es| es.flatten().filter_map(|e| e.metadata().ok()).filter(|m| m.is_file()).map(|m| m.len()).sum())
            .unwrap_or(0)
    };
    sum(dir) + sum(&dir.join("changes"))
}

impl Retention {
    /// Removes the oldest dumps of the instance in `dir` beyond the limits;
    /// returns what it removed.
    pub fn apply(&self, dir: &Path) -> Vec<PathBuf> {
        let stem = format!("{}-", self.instance);
        let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
        let mut dumps: Vec<(String, PathBuf)> = entries
            .flatten()
            .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
            .filter_map(|e| e.file_name().into_string().ok().map(|n| (n, e.path())))
            .filter(|(n, _)| n.starts_with(&stem) && n.ends_with(".blackbox"))
            .collect();
        // The name carries the UTC time it was written: oldest first.
        dumps.sort();
        let mut sizes: Vec<u64> = dumps.iter().map(|(_, p)| size_of_dump(p)).collect();
        let mut total: u64 = sizes.iter().sum();
        let mut removed = Vec::new();
        while dumps.len() > 1 && (dumps.len() > self.max_dumps || total > self.max_bytes) {
            let (_, oldest) = dumps.remove(0);
            total -= sizes.remove(0);
            if std::fs::remove_dir_all(&oldest).is_ok() {
                removed.push(oldest);
            }
        }
        removed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oldest_of_the_instance_go_and_nothing_else() {
        let dir = std::env::temp_dir().join(format!("piezod-retention-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for name in ["a-1.blackbox", "a-2.blackbox", "a-3.blackbox", "b-1.blackbox", "a-9.other"] {
            std::fs::create_dir_all(dir.join(name).join("changes")).unwrap();
            std::fs::write(dir.join(name).join("cycles.npy"), vec![0u8; 1000]).unwrap();
        }
        std::os::unix::fs::symlink(dir.join("a-1.blackbox"), dir.join("a-0.blackbox")).unwrap();
        let r = Retention { instance: "a".into(), max_dumps: 2, max_bytes: u64::MAX };
        assert_eq!(r.apply(&dir), [dir.join("a-1.blackbox")]);
        let by_size = Retention { max_dumps: 100, max_bytes: 1500, ..r };
        assert_eq!(by_size.apply(&dir), [dir.join("a-2.blackbox")], "the newest stays");
        for kept in ["a-3.blackbox", "b-1.blackbox", "a-9.other"] {
            assert!(dir.join(kept).exists(), "{kept}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
