//! Where a recording's rows go: an MCAP file ([`McapSink`]: one JSON
//! channel per signal group with its JSON Schema, chunked, zstd-compressed
//! on request, every chunk with its CRC, the recording's description and
//! result as metadata records, and its losses and trigger on channels of
//! their own) or a CSV with a JSON sidecar ([`CsvSink`]). Both write
//! through a [`Reserved`] file, so a full disk ends them cleanly.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};
use protocol::signals::{Scope, Signal};

use super::report::RecordingReport;
use super::reserve::Reserved;
use super::window::Row;
use crate::error::Error;

/// A recording's file.
pub trait Sink: Send {
    /// Appends rows (in k order).
    fn rows(&mut self, rows: &[Row]) -> Result<(), Error>;
    /// Ends the file with the recording's report and what the daemon said
    /// of its run (build, profile, design); the file's size in bytes.
    fn finish(self: Box<Self>, report: &RecordingReport, run: Option<&serde_json::Value>) -> Result<u64, Error>;
    /// Set when the disk is (nearly) full.
    fn full(&self) -> Arc<AtomicBool>;
    /// The file cannot keep a reserve (a full disk then fails a write).
    fn reserve_unsupported(&self) -> bool;
}

/// Opens the sink `path`'s extension names (`.mcap` or `.csv`).
pub fn open(path: &Path, signals: &[Signal], compress: bool) -> Result<Box<dyn Sink>, Error> {
    let file = std::fs::File::create(path).map_err(|e| Error::file(path, e))?;
    let file = Reserved::new(file);
    match path.extension().and_then(|e| e.to_str()) {
        Some("mcap") => Ok(Box::new(McapSink::new(path, file, signals, compress)?)),
        Some("csv") => Ok(Box::new(CsvSink::new(path, file, signals)?)),
        _ => Err(Error::Invalid(format!("{}: a recording is written to F.mcap or F.csv", path.display()))),
    }
}

/// A channel's topic for a signal: its axis, or the loop's.
pub fn topic(s: Signal) -> String {
    match s.quantity.scope() {
        Scope::Loop => "/loop".to_owned(),
        _ => format!("/{}", s.axis),
    }
}

/// One channel: its id and which of a row's values it carries.
#[derive(Debug)]
struct Group {
    channel: u16,
    columns: Vec<(usize, &'static str)>,
    sequence: u32,
}

/// The MCAP file.
struct McapSink {
    path: PathBuf,
    writer: Writer<BufWriter<Reserved>>,
    groups: Vec<Group>,
    loss_channel: u16,
    trigger_channel: u16,
    full: Arc<AtomicBool>,
    unsupported_reserve: bool,
}

impl McapSink {
    fn new(path: &Path, file: Reserved, signals: &[Signal], compress: bool) -> Result<Self, Error> {
        let err = |e: mcap::McapError| Error::file(path, e);
        let (full, unsupported_reserve) = (file.full(), file.unsupported);
        let mut writer = WriteOptions::new()
            .compression(compress.then_some(Compression::Zstd))
            // One compressing thread, this one: the daemon's CPUs are the loop's.
            .compression_threads(0)
            .profile("piezod")
            .calculate_chunk_crcs(true)
            .calculate_data_section_crc(true)
            .calculate_summary_section_crc(true)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(err)?;
        let mut topics: Vec<String> = signals.iter().map(|&s| topic(s)).collect();
        topics.dedup();
        topics.sort();
        topics.dedup();
        let mut groups = Vec::new();
        for t in topics {
            let columns: Vec<(usize, &'static str)> = signals
                .iter()
                .enumerate()
                .filter(|&(_, &s)| topic(s) == t)
                .map(|(i, s)| (i, s.quantity.name()))
                .collect();
            let schema = schema_of(&t, &columns);
            let schema_id = writer
                .add_schema(&format!("piezod{}", t.replace('/', ".")), "jsonschema", schema.as_bytes())
                .map_err(err)?;
            let units: BTreeMap<String, String> =
                columns.iter().map(|&(i, n)| (n.to_owned(), signals[i].quantity.unit().to_owned())).collect();
            let meta = BTreeMap::from([("units".to_owned(), serde_json::to_string(&units).unwrap_or_default())]);
            let channel = writer.add_channel(schema_id, &t, "json", &meta).map_err(err)?;
            groups.push(Group { channel, columns, sequence: 0 });
        }
        let loss_schema = r#"{"type":"object","title":"piezod.Loss","properties":{"first_k":{"type":"integer"},"last_k":{"type":"integer"},"rows":{"type":"integer"},"cause":{"type":"string","enum":["rt-ring","transport","writer"]}}}"#;
        let id = writer.add_schema("piezod.Loss", "jsonschema", loss_schema.as_bytes()).map_err(err)?;
        let loss_channel = writer.add_channel(id, "/recorder/loss", "json", &BTreeMap::new()).map_err(err)?;
        let trigger_schema = r#"{"type":"object","title":"piezod.Trigger","properties":{"k":{"type":"integer"},"trigger":{"type":"string"}}}"#;
        let id = writer.add_schema("piezod.Trigger", "jsonschema", trigger_schema.as_bytes()).map_err(err)?;
        let trigger_channel = writer.add_channel(id, "/recorder/trigger", "json", &BTreeMap::new()).map_err(err)?;
        Ok(Self { path: path.to_owned(), writer, groups, loss_channel, trigger_channel, full, unsupported_reserve })
    }

    fn message(&mut self, channel: u16, sequence: u32, t_ns: i64, data: &[u8]) -> Result<(), Error> {
        let t = t_ns.max(0) as u64;
        let header = MessageHeader { channel_id: channel, sequence, log_time: t, publish_time: t };
        self.writer.write_to_known_channel(&header, data).map_err(|e| Error::file(&self.path, e))
    }
}

/// The `piezod.run` metadata: what the daemon said of its run, each value
/// a string (JSON where it is structured); the profile's text is the
/// `profile.toml` attachment.
fn run_metadata(run: &serde_json::Value) -> BTreeMap<String, String> {
    let text = |v: &serde_json::Value| v.as_str().map_or_else(|| v.to_string(), str::to_owned);
    let mut m: BTreeMap<String, String> = ["controller", "backend", "sample_rate_hz", "axes", "build", "design"]
        .into_iter()
        .map(|k| (k.to_owned(), text(&run[k])))
        .collect();
    m.insert("profile_fnv1a64".into(), text(&run["profile"]["fnv1a64"]));
    m
}

/// A group's JSON Schema: k and its quantities (null where the cycle
/// measured nothing).
fn schema_of(topic: &str, columns: &[(usize, &'static str)]) -> String {
    let mut props = serde_json::Map::new();
    props.insert("k".into(), serde_json::json!({"type": "integer", "description": "the loop's cycle"}));
    for &(_, name) in columns {
        props.insert(name.into(), serde_json::json!({"type": ["number", "null"]}));
    }
    serde_json::json!({"type": "object", "title": format!("piezod{topic}"), "properties": props}).to_string()
}

/// Appends `v` as JSON (NaN and infinities as null; finite floats in their
/// shortest form that reads back exactly).
fn put_number(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v:?}");
    } else {
        out.push_str("null");
    }
}

impl Sink for McapSink {
    fn rows(&mut self, rows: &[Row]) -> Result<(), Error> {
        let mut json = String::with_capacity(256);
        for r in rows {
            for g in 0..self.groups.len() {
                json.clear();
                let _ = write!(json, "{{\"k\":{}", r.k);
                for &(i, name) in &self.groups[g].columns {
                    let _ = write!(json, ",\"{name}\":");
                    put_number(&mut json, r.values[i]);
                }
                json.push('}');
                let (channel, sequence) = (self.groups[g].channel, self.groups[g].sequence);
                self.groups[g].sequence = sequence.wrapping_add(1);
                self.message(channel, sequence, r.realtime_ns, json.as_bytes())?;
            }
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>, report: &RecordingReport, run: Option<&serde_json::Value>) -> Result<u64, Error> {
        for (i, loss) in report.losses.iter().enumerate() {
            let data = serde_json::to_vec(loss).unwrap_or_default();
            let t = report.start_realtime_ns
                + loss.first_k.saturating_sub(report.first_k.unwrap_or(0)) as i64 * report.period_ns;
            self.message(self.loss_channel, i as u32, t, &data)?;
        }
        if let Some(k) = report.trigger_k {
            let data = serde_json::json!({"k": k, "trigger": report.trigger}).to_string();
            self.message(self.trigger_channel, 0, report.trigger_realtime_ns, data.as_bytes())?;
        }
        let mut records = vec![("piezod.recording", report.description()), ("piezod.result", report.result())];
        if let Some(run) = run {
            records.push(("piezod.run", run_metadata(run)));
            let profile = run["profile"]["toml"].as_str().unwrap_or_default();
            let t = report.start_realtime_ns.max(0) as u64;
            let attachment = mcap::Attachment {
                log_time: t,
                create_time: t,
                name: "profile.toml".into(),
                media_type: "application/toml".into(),
                data: std::borrow::Cow::Borrowed(profile.as_bytes()),
            };
            self.writer.attach(&attachment).map_err(|e| Error::file(&self.path, e))?;
        }
        for (name, value) in records {
            let metadata = Metadata { name: name.to_owned(), metadata: value };
            self.writer.write_metadata(&metadata).map_err(|e| Error::file(&self.path, e))?;
        }
        self.writer.finish().map_err(|e| Error::file(&self.path, e))?;
        let mut file = self.writer.into_inner().into_inner().map_err(|e| Error::file(&self.path, e.into_error()))?;
        file.release().map_err(|e| Error::file(&self.path, e))?;
        Ok(std::fs::metadata(&self.path).map_err(|e| Error::file(&self.path, e))?.len())
    }

    fn full(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.full)
    }

    fn reserve_unsupported(&self) -> bool {
        self.unsupported_reserve
    }
}

/// The CSV file: `k`, `t_realtime_ns`, then each signal by name; exact
/// floats (`NaN` where a cycle measured nothing); the report beside it as
/// `F.csv.json`.
struct CsvSink {
    path: PathBuf,
    out: BufWriter<Reserved>,
    full: Arc<AtomicBool>,
}

impl CsvSink {
    fn new(path: &Path, file: Reserved, signals: &[Signal]) -> Result<Self, Error> {
        let full = file.full();
        let mut out = BufWriter::with_capacity(1 << 20, file);
        let names: Vec<String> = signals.iter().map(|s| s.name()).collect();
        writeln!(out, "k,t_realtime_ns,{}", names.join(",")).map_err(|e| Error::file(path, e))?;
        Ok(Self { path: path.to_owned(), out, full })
    }
}

impl Sink for CsvSink {
    fn rows(&mut self, rows: &[Row]) -> Result<(), Error> {
        let mut line = String::with_capacity(256);
        for r in rows {
            line.clear();
            let _ = write!(line, "{},{}", r.k, r.realtime_ns);
            for v in &r.values {
                let _ = write!(line, ",{v:?}");
            }
            line.push('\n');
            self.out.write_all(line.as_bytes()).map_err(|e| Error::file(&self.path, e))?;
        }
        Ok(())
    }

    fn finish(self: Box<Self>, report: &RecordingReport, run: Option<&serde_json::Value>) -> Result<u64, Error> {
        let mut file = self.out.into_inner().map_err(|e| Error::file(&self.path, e.into_error()))?;
        file.release().map_err(|e| Error::file(&self.path, e))?;
        let sidecar = self.path.with_extension("csv.json");
        let mut value = serde_json::to_value(report).map_err(|e| Error::file(&sidecar, e))?;
        value["run"] = run.cloned().unwrap_or_default();
        let json = serde_json::to_string_pretty(&value).map_err(|e| Error::file(&sidecar, e))?;
        std::fs::write(&sidecar, json).map_err(|e| Error::file(&sidecar, e))?;
        Ok(std::fs::metadata(&self.path).map_err(|e| Error::file(&self.path, e))?.len())
    }

    fn full(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.full)
    }

    fn reserve_unsupported(&self) -> bool {
        self.out.get_ref().unsupported
    }
}

#[cfg(test)]
mod tests {
    use super::super::read::read;
    use super::super::window::{Cause, Loss};
    use super::*;
    use protocol::signals::StageShape;

    #[test]
    fn an_mcap_holds_each_group_and_its_losses_and_reads_back_exactly() {
        let path = std::env::temp_dir().join(format!("piezoctl-sink-{}.mcap", std::process::id()));
        let signals = Signal::parse_list("e_nm,state", StageShape { walking: false, axes: 2 }).unwrap();
        let mut sink = open(&path, &signals, true).unwrap();
        let row = |k: u64, e: f64| Row { k, realtime_ns: 1_000 + k as i64, values: vec![e, -e, 2.0] };
        sink.rows(&[row(10, 0.1), row(11, f64::NAN), row(15, 1e-300)]).unwrap();
        let loss = Loss { first_k: 12, last_k: 14, rows: 3, cause: Cause::Transport };
        let report = RecordingReport {
            instance: "i".into(),
            session: 1,
            path: path.clone(),
            signals: signals.iter().map(|s| s.name()).collect(),
            units: signals.iter().map(|s| s.quantity.unit()).collect(),
            divider: 1,
            trigger: "immediate".into(),
            pre_s: 0.0,
            duration_s: None,
            period_ns: 50_000,
            trigger_k: Some(10),
            trigger_realtime_ns: 1_010,
            first_k: Some(10),
            last_k: Some(15),
            start_realtime_ns: 1_010,
            rows: 3,
            lost: 3,
            losses: vec![loss],
            partial: None,
            bytes: 0,
            cpu_s: 0.0,
            host: String::new(),
            piezoctl: "test",
            reserve_unsupported: false,
        };
        sink.finish(&report, None).unwrap();
        let r = read(&path).unwrap();
        assert_eq!(r.groups.keys().collect::<Vec<_>>(), ["/loop", "/x", "/y"]);
        let x = &r.groups["/x"];
        assert_eq!((x.k.clone(), x.t_ns.clone()), (vec![10, 11, 15], vec![1_010, 1_011, 1_015]));
        let e = &x.values["e_nm"];
        assert!(e[0] == 0.1 && e[1].is_nan() && e[2] == 1e-300, "exact, and null for NaN: {e:?}");
        assert_eq!(r.groups["/y"].values["e_nm"][2], -1e-300);
        assert_eq!(r.losses, [serde_json::json!({"first_k": 12, "last_k": 14, "rows": 3, "cause": "transport"})]);
        assert_eq!((r.result("lost"), r.result("complete")), (Some("3"), Some("false")));
        let _ = std::fs::remove_file(&path);
    }
}
