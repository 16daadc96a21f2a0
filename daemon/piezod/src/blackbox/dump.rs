//! A dump on disk: a directory `NAME.blackbox/` holding `header.json`,
//! `cycles.npy` (one row per cycle, [`npy::COLUMNS`]), `changes.json`
//! (every change with the cycle it was applied before), each change's
//! buffers as `changes/N-NAME.npy`, and, when the window starts after cycle
//! 0, `checkpoint.bin`: the controller's state there (postcard). numpy reads every file but the JSON
//! ones, which any JSON reader does.

use std::fs;
use std::path::Path;

use serde_json::{Value, json};

use super::header::Header;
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

/// Writes `dump` into the directory `dir` (created; an existing one is refused).
pub fn write(dir: &Path, dump: &Dump) -> Result<(), String> {
    let err = |what: &str, e: std::io::Error| format!("{}: {what}: {e}", dir.display());
    fs::create_dir_all(dir.parent().unwrap_or(Path::new("."))).map_err(|e| err("parent directory", e))?;
    fs::create_dir(dir).map_err(|e| err("create", e))?;
    fs::create_dir(dir.join("changes")).map_err(|e| err("create changes/", e))?;
    let mut listed = Vec::new();
    for (i, (k, c)) in dump.changes.iter().enumerate() {
        let mut arrays = serde_json::Map::new();
        for (name, values) in &c.arrays {
            let file = format!("changes/{i}-{name}.npy");
            fs::write(dir.join(&file), npy::encode_f64(values)).map_err(|e| err(&file, e))?;
            arrays.insert((*name).to_string(), Value::String(file));
        }
        listed.push(json!({ "k": k, "kind": c.kind, "fields": c.fields, "arrays": arrays }));
    }
    let text = |v: &Value| serde_json::to_string_pretty(v).unwrap_or_default();
    fs::write(dir.join("changes.json"), text(&Value::Array(listed))).map_err(|e| err("changes.json", e))?;
    fs::write(dir.join("cycles.npy"), npy::encode(dump.cycles.iter().copied())).map_err(|e| err("cycles.npy", e))?;
    if let Some(bytes) = &dump.checkpoint {
        fs::write(dir.join("checkpoint.bin"), bytes).map_err(|e| err("checkpoint.bin", e))?;
    }
    let header = serde_json::to_value(&dump.header).map_err(|e| e.to_string())?;
    fs::write(dir.join("header.json"), text(&header)).map_err(|e| err("header.json", e))
}

/// Reads a dump [`write`] wrote.
pub fn read(dir: &Path) -> Result<Dump, String> {
    let file = |name: &str| fs::read(dir.join(name)).map_err(|e| format!("{}: {e}", dir.join(name).display()));
    let header: Header = serde_json::from_slice(&file("header.json")?).map_err(|e| format!("header.json: {e}"))?;
    if header.format != super::header::FORMAT {
        return Err(format!(
            "{} is format {}; this piezod reads {}",
            dir.display(),
            header.format,
            super::header::FORMAT
        ));
    }
    let cycles = npy::decode(&file("cycles.npy")?).map_err(|e| format!("cycles.npy: {e}"))?;
    let listed: Vec<Value> =
        serde_json::from_slice(&file("changes.json")?).map_err(|e| format!("changes.json: {e}"))?;
    let mut changes = Vec::new();
    for c in listed {
        let k = c["k"].as_u64().ok_or("changes.json: a change without its cycle k")?;
        let kind = KINDS
            .iter()
            .find(|n| c["kind"].as_str() == Some(n))
            .ok_or_else(|| format!("changes.json: unknown kind {}", c["kind"]))?;
        let mut record = ChangeRecord::new(kind, c["fields"].clone());
        for (name, path) in c["arrays"].as_object().into_iter().flatten() {
            let name =
                ARRAYS.iter().find(|n| *n == name).ok_or_else(|| format!("changes.json: unknown array {name}"))?;
            let values = npy::decode_f64(&file(path.as_str().unwrap_or_default())?)?;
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
    crate::stations::nanopositioner::RECORD,
];
const ARRAYS: &[&str] = &["feedforward", "reference", "feedback"];
