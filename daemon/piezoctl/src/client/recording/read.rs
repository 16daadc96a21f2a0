//! Reading a data-recorder MCAP back (for `piezoctl plot` and checks): every
//! chunk's CRC verified, each signal group's rows by k, the metadata.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::read::Options;

use crate::error::Error;

/// One group's rows: k, the wall time, and each quantity's values by name.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Group {
    pub k: Vec<u64>,
    pub t_ns: Vec<u64>,
    pub values: BTreeMap<String, Vec<f64>>,
}

/// A recording as read.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Recorded {
    /// By topic: `/x`, `/y`, `/z`, `/loop`.
    pub groups: BTreeMap<String, Group>,
    /// By name (`piezod.recording`, `piezod.result`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The `/recorder/loss` messages, as JSON.
    pub losses: Vec<serde_json::Value>,
}

impl Recorded {
    /// A value of the `piezod.result` metadata.
    pub fn result(&self, key: &str) -> Option<&str> {
        self.metadata.get("piezod.result")?.get(key).map(String::as_str)
    }
}

/// Reads a data-recorder CSV (`k,t_realtime_ns,` then the signals' full
/// names): a column `y.e_nm` goes to group `/y` as `e_nm`, a loop's to `/loop`.
pub fn read_csv(path: &Path) -> Result<Recorded, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::file(path, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    if header.get(..2) != Some(&["k", "t_realtime_ns"][..]) {
        return Err(Error::file(path, "not a data-recorder CSV (its header starts k,t_realtime_ns)"));
    }
    let place = |name: &str| match name.split_once('.') {
        Some((axis, q)) => (format!("/{axis}"), q.to_owned()),
        None => ("/loop".to_owned(), name.to_owned()),
    };
    let mut out = Recorded::default();
    for (i, line) in lines.enumerate() {
        let bad = || Error::file(path, format!("line {} is malformed", i + 2));
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != header.len() {
            return Err(bad());
        }
        let k: u64 = fields[0].parse().map_err(|_| bad())?;
        let t: u64 = fields[1].parse().map_err(|_| bad())?;
        let mut seen = std::collections::BTreeSet::new();
        for (name, v) in header[2..].iter().zip(&fields[2..]) {
            let (topic, quantity) = place(name);
            let group = out.groups.entry(topic.clone()).or_default();
            if seen.insert(topic) {
                group.k.push(k);
                group.t_ns.push(t);
            }
            group.values.entry(quantity).or_default().push(v.parse().map_err(|_| bad())?);
        }
    }
    Ok(out)
}

/// Reads `path`; a chunk whose CRC does not match, or a file without its
/// summary, is an error.
pub fn read(path: &Path) -> Result<Recorded, Error> {
    let err = |e: mcap::McapError| Error::file(path, e);
    let buf = std::fs::read(path).map_err(|e| Error::file(path, e))?;
    let summary = mcap::Summary::read(&buf)
        .map_err(err)?
        .ok_or_else(|| Error::file(path, "no MCAP summary: the file did not end properly"))?;
    let mut out = Recorded::default();
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(&buf, index).map_err(err)?;
        out.metadata.insert(m.name, m.metadata);
    }
    for message in mcap::MessageStream::new_with_options(&buf, Options::ValidateChunkCrcs.into()).map_err(err)? {
        let message = message.map_err(err)?;
        let row: serde_json::Value = serde_json::from_slice(&message.data)
            .map_err(|e| Error::file(path, format!("a message is not JSON: {e}")))?;
        let topic = message.channel.topic.as_str();
        if topic.starts_with("/recorder/") {
            if topic == "/recorder/loss" {
                out.losses.push(row);
            }
            continue;
        }
        let group = out.groups.entry(topic.to_owned()).or_default();
        let Some(fields) = row.as_object() else { continue };
        group.k.push(fields.get("k").and_then(serde_json::Value::as_u64).unwrap_or(u64::MAX));
        group.t_ns.push(message.log_time);
        for (name, v) in fields.iter().filter(|(n, _)| *n != "k") {
            group.values.entry(name.clone()).or_default().push(v.as_f64().unwrap_or(f64::NAN));
        }
    }
    Ok(out)
}
