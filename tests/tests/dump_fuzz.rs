//! Crafted flight-recorder dumps: every file of two real dumps
//! cut, flipped, deleted, or replaced by a directory, a FIFO, a symlink to a
//! device or a sparse 2 GiB file; rows with impossible call counts; change
//! arrays pointing out of the dump. `piezoctl replay` on each must answer —
//! an error naming the damage, or a verdict — and never panic or hang; a
//! dump from a host with more CPUs replays here.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use common::{IIC_PROFILE, copy_dump, dump_files, json, profile_with, spawn_run};

/// A dump of a short run of `profile` keeping `seconds` (at the stop).
fn source(name: &str, profile: &str, seconds: f64, run_s: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("piezod-test-fuzz-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let section = format!("[blackbox]\nseconds = {seconds}\ndump_on_stop = true\ndir = \"{}\"\n", dir.display());
    let cfg = profile_with(profile, name, "", "", &section);
    let s = json(&spawn_run(&cfg, run_s).wait_with_output().unwrap());
    PathBuf::from(s["blackbox_dumps"][0].as_str().unwrap())
}

/// What to do to one file of a copy.
#[derive(Debug, Clone)]
enum Harm {
    Cut(usize),
    Flip(usize),
    Delete,
    Directory,
    Fifo,
    Link(&'static str),
    Sparse,
}

fn harm(path: &Path, how: &Harm) {
    let len = std::fs::metadata(path).map(|m| m.len() as usize).unwrap_or(0);
    match how {
        Harm::Cut(at) => {
            std::fs::OpenOptions::new().write(true).open(path).unwrap().set_len((*at).min(len) as u64).unwrap()
        }
        Harm::Flip(at) => {
            let mut bytes = std::fs::read(path).unwrap();
            if let Some(b) = bytes.get_mut(*at % len.max(1)) {
                *b ^= 0x5a;
            }
            std::fs::write(path, bytes).unwrap();
        }
        Harm::Delete => std::fs::remove_file(path).unwrap(),
        Harm::Directory => {
            std::fs::remove_file(path).unwrap();
            std::fs::create_dir(path).unwrap();
        }
        Harm::Fifo => {
            std::fs::remove_file(path).unwrap();
            let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
            // SAFETY: mkfifo(3) on a NUL-terminated path.
            assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        }
        Harm::Link(to) => {
            std::fs::remove_file(path).unwrap();
            std::os::unix::fs::symlink(to, path).unwrap();
        }
        Harm::Sparse => std::fs::OpenOptions::new().write(true).open(path).unwrap().set_len(2 << 30).unwrap(),
    }
}

/// `piezoctl replay` in process, on a thread of its own: its answer, or
/// `None` for a hang (30 s); a panic fails the test.
fn replay(dump: &Path) -> Option<Result<String, String>> {
    let (tx, rx) = mpsc::channel();
    let dump = dump.to_owned();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(|| piezoctl::replay::run(&dump, None, true));
        let _ = tx.send(r.map(|r| r.map(|code| format!("{code:?}")).map_err(|e| e.to_string())));
    });
    match rx.recv_timeout(Duration::from_secs(30)) {
        Ok(Ok(answer)) => Some(answer),
        Ok(Err(_)) => panic!("replay panicked"),
        Err(_) => None,
    }
}

/// The header without its file hashes (an earlier format's dump), so the
/// decoders themselves meet the damage.
fn unhashed(dump: &Path) {
    let path = dump.join("header.json");
    let mut h: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    h.as_object_mut().unwrap().remove("files");
    std::fs::write(path, serde_json::to_vec(&h).unwrap()).unwrap();
}

#[test]
fn no_crafted_dump_panics_or_hangs_and_damage_is_reported_as_damage() {
    // The nanopositioner's dump has change arrays (the learner's loads);
    // the walking one keeps 0.25 s of 1.5 s, so it has a checkpoint.
    let nano = source("fuzz-iic", IIC_PROFILE, 20.0, "1");
    let walk = source("fuzz-walk", common::PROFILE, 0.25, "1.5");
    assert!(dump_files(&walk).contains(&"checkpoint.bin".to_string()));
    let work = std::env::temp_dir().join(format!("piezod-test-fuzz-{}-cases", std::process::id()));
    let harms = [
        Harm::Cut(0),
        Harm::Cut(1),
        Harm::Cut(100),
        Harm::Cut(1000),
        Harm::Cut(usize::MAX - 1),
        Harm::Flip(7),
        Harm::Flip(70),
        Harm::Flip(130),
        Harm::Flip(700),
        Harm::Flip(2001),
        Harm::Flip(40_000),
        Harm::Flip(usize::MAX / 3),
        Harm::Delete,
        Harm::Directory,
        Harm::Fifo,
        Harm::Link("/dev/zero"),
        Harm::Link("/etc/passwd"),
        Harm::Sparse,
    ];
    let mut cases = 0;
    let mut damaged = 0;
    for src in [&nano, &walk] {
        // Every file of the walking dump; of the nanopositioner's, all but
        // the many arrays (two of them).
        let mut names = dump_files(src);
        let arrays: Vec<String> = names.iter().filter(|n| n.starts_with("changes/")).cloned().collect();
        names.retain(|n| !n.starts_with("changes/"));
        names.extend(arrays.into_iter().take(2));
        for name in &names {
            for how in &harms {
                let case = work.join(format!("{cases}.blackbox"));
                let _ = std::fs::remove_dir_all(&case);
                copy_dump(src, &case);
                let before = std::fs::read(case.join(name)).ok();
                harm(&case.join(name), how);
                // (Never read the FIFO or the links here: the test would wait.)
                let after = matches!(how, Harm::Cut(_) | Harm::Flip(_)).then(|| std::fs::read(case.join(name)).ok());
                let answer = replay(&case).unwrap_or_else(|| panic!("{name} {how:?}: replay hung"));
                if answer.as_ref().is_err_and(|e| e.contains("damaged")) {
                    damaged += 1;
                }
                // A harm that leaves the bytes alone is none (a cut beyond
                // the end); the header has no hash of its own, so a flipped
                // byte there may still read (a value changed: the replay's
                // verdict says what it makes of it). Anything else is an error.
                let noop = after == Some(before);
                let header_flip = name == "header.json" && matches!(how, Harm::Flip(_));
                assert!(noop || header_flip || answer.is_err(), "{name} {how:?}: {answer:?}");
                cases += 1;
            }
        }
    }
    // Rows that claim more calls than a row holds; arrays pointing out of
    // the dump — with the hashes gone, so the decoders meet them.
    let row_calls_at = |dump: &Path| {
        let bytes = std::fs::read(dump.join("cycles.npy")).unwrap();
        let body = u16::from_le_bytes([bytes[8], bytes[9]]) as usize + 10;
        // k, wake, deadline, exec (4 × 8), late (4), state..changes (4),
        // counts (8), counts_status (1), sensors (3 × 8), their status (3), calls (IO_CALLS).
        body + 32 + 4 + 4 + 8 + 1 + 24 + 3 + piezod::rt::IO_CALLS
    };
    for n_calls in [piezod::rt::IO_CALLS as u8 + 1, 200, 255] {
        let case = work.join(format!("{cases}.blackbox"));
        copy_dump(&walk, &case);
        unhashed(&case);
        let at = row_calls_at(&case);
        let mut bytes = std::fs::read(case.join("cycles.npy")).unwrap();
        bytes[at] = n_calls;
        std::fs::write(case.join("cycles.npy"), bytes).unwrap();
        let answer = replay(&case).expect("no hang");
        assert!(answer.as_ref().is_err_and(|e| e.contains("n_calls")), "n_calls {n_calls}: {answer:?}");
        cases += 1;
    }
    let array = dump_files(&nano).into_iter().find(|n| n.starts_with("changes/")).unwrap();
    for outside in ["../x", "/etc/passwd", "changes/../../header.json", "header.json", "changes/0-feedforward.npy/"] {
        let case = work.join(format!("{cases}.blackbox"));
        copy_dump(&nano, &case);
        unhashed(&case);
        let text = std::fs::read_to_string(case.join("changes.json")).unwrap();
        std::fs::write(case.join("changes.json"), text.replacen(&array, outside, 1)).unwrap();
        let answer = replay(&case).expect("no hang");
        assert!(answer.as_ref().is_err_and(|e| e.contains("refused")), "{outside}: {answer:?}");
        cases += 1;
    }
    // A dump from a host with more CPUs than this one replays here.
    let case = work.join(format!("{cases}.blackbox"));
    copy_dump(&walk, &case);
    let path = case.join("header.json");
    let mut h: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let toml = h["profile"]["toml"].as_str().unwrap().replace("[daemon]\n", "[daemon]\nrt_cpu = 255\n");
    h["profile"]["toml"] = toml.into();
    std::fs::write(&path, serde_json::to_vec(&h).unwrap()).unwrap();
    let success = format!("{:?}", std::process::ExitCode::SUCCESS);
    assert_eq!(replay(&case), Some(Ok(success)), "pinned to CPU 255 elsewhere");
    cases += 1;
    println!("{cases} crafted dumps: none panicked or hung, {damaged} reported as damaged");
    assert!(cases >= 150, "{cases}");
    assert!(damaged >= 60, "{damaged} of {cases} named as damage");
    let _ = std::fs::remove_dir_all(&work);
}
