//! A dump on disk: a directory `NAME.blackbox/` holding `header.json`,
//! `cycles.npy` (one row per cycle, [`npy::COLUMNS`]), `changes.json`
//! (every change with the cycle it was applied before), each change's
//! buffers as `changes/N-NAME.npy`, and, when the window starts after cycle
//! 0, `checkpoint.bin`: the controller's state there (postcard). numpy reads every file but the JSON
//! ones, which any JSON reader does.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use serde_json::{Value, json};

use super::header::{Header, fnv1a64};
use super::npy;
use crate::rt::{ChangeRecord, CycleRecord};

/// A recording: its header, its cycles, and its changes with the cycle
/// each was taken before.
#[derive(Debug, Clone, PartialEq)]
pub struct Dump {
    pub header: Header,
    pub cycles: Vec<CycleRecord>,
    pub changes: Vec<(u64, ChangeRecord)>,
    /// The controller's state before the first cycle (`checkpoint.bin`), when that is not cycle 0.
    pub checkpoint: Option<Vec<u8>>,
}

/// Largest file of a dump piezod reads (a 10 s window at 100 kHz is 126 MB
/// of cycles); a larger one is refused before any byte is read.
const MAX_FILE_BYTES: u64 = 1 << 30;

/// Writes `dump` into the directory `dir` (created; an existing one is
/// refused). The header goes last, with every other file's hash.
///
/// Written as `<dir>.partial` and renamed when whole: a reader, the log and
/// the retention only ever see complete dumps, and a failed write (a full
/// disk, EFBIG) leaves nothing behind.
pub fn write(dir: &Path, dump: &Dump) -> Result<(), String> {
    let err = |what: &str, e: std::io::Error| format!("{}: {what}: {e}", dir.display());
    fs::create_dir_all(dir.parent().unwrap_or(Path::new("."))).map_err(|e| err("parent directory", e))?;
    if dir.exists() {
        return Err(format!("{}: exists already", dir.display()));
    }
    let mut partial = dir.as_os_str().to_owned();
    partial.push(".partial");
    let partial = std::path::PathBuf::from(partial);
    fs::create_dir(&partial).map_err(|e| err("create", e))?;
    let written = write_into(&partial, dump).and_then(|()| fs::rename(&partial, dir).map_err(|e| err("rename", e)));
    if written.is_err() {
        let _ = fs::remove_dir_all(&partial);
    }
    written
}

fn write_into(dir: &Path, dump: &Dump) -> Result<(), String> {
    let err = |what: &str, e: std::io::Error| format!("{}: {what}: {e}", dir.display());
    fs::create_dir(dir.join("changes")).map_err(|e| err("create changes/", e))?;
    let mut files = BTreeMap::new();
    let mut put = |name: &str, bytes: Vec<u8>| {
        files.insert(name.to_owned(), format!("{:016x}", fnv1a64(&bytes)));
        fs::write(dir.join(name), bytes).map_err(|e| err(name, e))
    };
    let mut listed = Vec::new();
    for (i, (k, c)) in dump.changes.iter().enumerate() {
        let mut arrays = serde_json::Map::new();
        for (name, values) in &c.arrays {
            let file = array_file(i, name);
            put(&file, npy::encode_f64(values))?;
            arrays.insert((*name).to_string(), Value::String(file));
        }
        listed.push(json!({ "k": k, "kind": c.kind, "fields": c.fields, "arrays": arrays }));
    }
    let text = |v: &Value| serde_json::to_string_pretty(v).unwrap_or_default().into_bytes();
    put("changes.json", text(&Value::Array(listed)))?;
    put("cycles.npy", npy::encode(dump.cycles.iter().copied()))?;
    if let Some(bytes) = &dump.checkpoint {
        put("checkpoint.bin", bytes.clone())?;
    }
    let header = Header { files, ..dump.header.clone() };
    let header = serde_json::to_value(&header).map_err(|e| e.to_string())?;
    fs::write(dir.join("header.json"), text(&header)).map_err(|e| err("header.json", e))
}

/// The one name a change's array may have in a dump.
fn array_file(index: usize, name: &str) -> String {
    format!("changes/{index}-{name}.npy")
}

/// A regular file of the dump, bounded before it is read: never through a
/// symlink, never a FIFO or device.
fn read_bounded(dir: &Path, name: &str) -> Result<Vec<u8>, String> {
    let path = dir.join(name);
    protocol::bounded_file::read(&path, MAX_FILE_BYTES, protocol::bounded_file::Links::Refuse).map_err(|e| {
        format!("{}: {e}: refused (a dump holds regular files of at most {MAX_FILE_BYTES} bytes)", path.display())
    })
}

/// Reads a dump [`write`] wrote: only its own files, each bounded and, when
/// the header lists it, checked against its hash.
pub fn read(dir: &Path) -> Result<Dump, String> {
    let header: Header =
        serde_json::from_slice(&read_bounded(dir, "header.json")?).map_err(|e| format!("header.json: {e}"))?;
    if header.format != super::header::FORMAT {
        return Err(format!(
            "{} is format {}; this piezod reads {}",
            dir.display(),
            header.format,
            super::header::FORMAT
        ));
    }
    let file = |name: &str| -> Result<Vec<u8>, String> {
        let bytes = read_bounded(dir, name)?;
        match header.files.get(name) {
            Some(want) if *want != format!("{:016x}", fnv1a64(&bytes)) => Err(format!(
                "{}: damaged (its hash differs from the header's: changed or cut after it was written)",
                dir.join(name).display()
            )),
            _ => Ok(bytes),
        }
    };
    let cycles = npy::decode(&file("cycles.npy")?).map_err(|e| format!("cycles.npy: {e}"))?;
    let listed: Vec<Value> =
        serde_json::from_slice(&file("changes.json")?).map_err(|e| format!("changes.json: {e}"))?;
    let mut changes = Vec::new();
    for (i, c) in listed.into_iter().enumerate() {
        let k = c["k"].as_u64().ok_or("changes.json: a change without its cycle k")?;
        let kind = KINDS
            .iter()
            .find(|n| c["kind"].as_str() == Some(n))
            .ok_or_else(|| format!("changes.json: unknown kind {}", c["kind"]))?;
        let mut record = ChangeRecord::new(kind, c["fields"].clone());
        for (name, path) in c["arrays"].as_object().into_iter().flatten() {
            let name =
                ARRAYS.iter().find(|n| *n == name).ok_or_else(|| format!("changes.json: unknown array {name}"))?;
            // Only the name the writer gives it: no path leaves the dump.
            let expected = array_file(i, name);
            if path.as_str() != Some(expected.as_str()) {
                return Err(format!("changes.json: change {i}'s {name} is {path}, not {expected}: refused"));
            }
            let values = npy::decode_f64(&file(&expected)?).map_err(|e| format!("{expected}: {e}"))?;
            record = record.with_array(name, values);
        }
        changes.push((k, record));
    }
    let checkpoint = header.checkpoint_k.map(|_| file("checkpoint.bin")).transpose()?;
    Ok(Dump { header, cycles, changes, checkpoint })
}

/// Every change kind a dump may hold (the names are `'static`, as the recorder's).
const KINDS: &[&str] = &[
    crate::rt::CLEAR_FAULT,
    crate::stations::walking::WALKING_CHANGE,
    crate::stations::nanopositioner::LOAD,
    crate::stations::nanopositioner::SPARE,
    crate::stations::nanopositioner::ACQUIRE,
    crate::stations::nanopositioner::TRIGGER,
];
const ARRAYS: &[&str] = &["feedforward", "reference", "feedback"];
