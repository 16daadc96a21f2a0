//! A flight-recorder dump as one MCAP file (`piezoctl blackbox export`), and
//! back (`piezoctl replay F.mcap`). The dump's files go in as attachments,
//! byte for byte, so a replay of the export unpacks exactly the dump it
//! was made from (the header's hashes check every file again); beside them
//! the cycles and changes are channels a viewer plots (`/blackbox/cycle`,
//! `/blackbox/change`), and the header's summary is the `piezod.blackbox`
//! metadata.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions};
use piezod::blackbox::{Dump, dump};

use crate::error::Error;

/// Writes the dump `dir` to the MCAP `out`; its size in bytes.
pub fn export(dir: &Path, out: &Path) -> Result<u64, Error> {
    let d: Dump = dump::read(dir)?;
    let h = &d.header;
    let err = |e: mcap::McapError| Error::file(out, e);
    let file = std::fs::File::create(out).map_err(|e| Error::file(out, e))?;
    let mut w = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .profile("piezod-blackbox")
        .create(BufWriter::new(file))
        .map_err(err)?;
    // The dump's wall clock: its last cycle woke at about the time it was written.
    let last_wake = d.cycles.last().map_or(0, |c| c.wake_ns);
    let offset = (h.written_unix_s * 1e9) as i64 - last_wake;
    let wall = |mono_ns: i64| (mono_ns + offset).max(0) as u64;
    let names = std::iter::once("header.json".to_owned()).chain(h.files.keys().cloned());
    for name in names {
        let data = std::fs::read(dir.join(&name)).map_err(|e| Error::file(&dir.join(&name), e))?;
        let media_type = if name.ends_with(".json") { "application/json" } else { "application/octet-stream" };
        let t = wall(last_wake);
        let a = Attachment { log_time: t, create_time: t, name, media_type: media_type.into(), data: Cow::Owned(data) };
        w.attach(&a).map_err(err)?;
    }
    let schema = |title: &str| format!(r#"{{"type":"object","title":"{title}"}}"#);
    let cycle_schema =
        w.add_schema("piezod.BlackboxCycle", "jsonschema", schema("piezod.BlackboxCycle").as_bytes()).map_err(err)?;
    let cycle = w.add_channel(cycle_schema, "/blackbox/cycle", "json", &BTreeMap::new()).map_err(err)?;
    let change_schema =
        w.add_schema("piezod.BlackboxChange", "jsonschema", schema("piezod.BlackboxChange").as_bytes()).map_err(err)?;
    let change = w.add_channel(change_schema, "/blackbox/change", "json", &BTreeMap::new()).map_err(err)?;
    for (i, c) in d.cycles.iter().enumerate() {
        let msg = serde_json::json!({
            "k": c.k, "state": c.state, "fault": c.fault, "flags": c.flags, "changes": c.changes,
            "late_periods": c.late_periods, "wake_late_us": (c.wake_ns - c.deadline_ns) as f64 / 1e3,
            "exec_us": c.exec_ns as f64 / 1e3,
        });
        let header = MessageHeader {
            channel_id: cycle,
            sequence: i as u32,
            log_time: wall(c.wake_ns),
            publish_time: wall(c.wake_ns),
        };
        w.write_to_known_channel(&header, msg.to_string().as_bytes()).map_err(err)?;
    }
    let wake_of = |k: u64| d.cycles.iter().find(|c| c.k >= k).map_or(last_wake, |c| c.wake_ns);
    for (i, (k, r)) in d.changes.iter().enumerate() {
        let msg = serde_json::json!({ "k": k, "kind": r.kind, "fields": r.fields });
        let t = wall(wake_of(*k));
        let header = MessageHeader { channel_id: change, sequence: i as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&header, msg.to_string().as_bytes()).map_err(err)?;
    }
    let text = |v: &dyn std::fmt::Display| v.to_string();
    let summary = BTreeMap::from([
        ("format".to_owned(), h.format.clone()),
        ("instance".to_owned(), h.instance.clone()),
        ("reason".to_owned(), h.reason.clone()),
        ("controller".to_owned(), h.controller.clone()),
        ("sample_rate_hz".to_owned(), text(&h.sample_rate_hz)),
        ("first_k".to_owned(), text(&h.first_k)),
        ("last_k".to_owned(), text(&h.last_k)),
        ("cycles".to_owned(), text(&h.cycles)),
        ("incomplete_from".to_owned(), h.incomplete_from.map_or_else(String::new, |k| k.to_string())),
        ("dump".to_owned(), dir.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())),
    ]);
    w.write_metadata(&Metadata { name: "piezod.blackbox".into(), metadata: summary }).map_err(err)?;
    w.finish().map_err(err)?;
    drop(w);
    Ok(std::fs::metadata(out).map_err(|e| Error::file(out, e))?.len())
}

/// Unpacks an exported dump into a new directory under `into`: only the
/// files a dump has (the header's list), never a path out of it. Returns
/// the dump's directory.
pub fn unpack(mcap_path: &Path, into: &Path) -> Result<PathBuf, Error> {
    let err = |e: mcap::McapError| Error::file(mcap_path, e);
    let buf = std::fs::read(mcap_path).map_err(|e| Error::file(mcap_path, e))?;
    let summary = mcap::Summary::read(&buf).map_err(err)?.ok_or_else(|| Error::file(mcap_path, "no MCAP summary"))?;
    let mut files = BTreeMap::new();
    for index in &summary.attachment_indexes {
        let a = mcap::read::attachment(&buf, index).map_err(err)?;
        files.insert(a.name.clone(), a.data.into_owned());
    }
    let header =
        files.get("header.json").ok_or_else(|| Error::file(mcap_path, "not an exported dump: no header.json"))?;
    let listed: serde_json::Value =
        serde_json::from_slice(header).map_err(|e| Error::file(mcap_path, format!("header.json: {e}")))?;
    let allowed = |name: &str| name == "header.json" || listed["files"].get(name).is_some();
    let safe = |name: &str| !name.starts_with('/') && name.split('/').all(|p| !p.is_empty() && p != "." && p != "..");
    let stem = mcap_path.file_stem().map_or_else(|| "export".into(), |s| s.to_string_lossy().into_owned());
    let dir = into.join(format!("{stem}.blackbox"));
    std::fs::create_dir_all(dir.join("changes")).map_err(|e| Error::file(&dir, e))?;
    for (name, data) in &files {
        if !(allowed(name) && safe(name)) {
            return Err(Error::file(mcap_path, format!("attachment {name}: not a file of the dump: refused")));
        }
        std::fs::write(dir.join(name), data).map_err(|e| Error::file(&dir.join(name), e))?;
    }
    Ok(dir)
}
