//! `piezoctl wave load|start|stop|show`: a wave file read here (its points
//! files with it), sent as its numbers in as many `wave-load` parts as it
//! needs under one token, and checked by the daemon, which answers the
//! last part with what it loaded; the others are one request each. Over
//! either transport.

use std::path::Path;

use protocol::messages::COMMAND_DATA;
use protocol::{Request, WAVE_PARTS};

use super::{Link, ask};
use crate::error::Error;

/// Loads the wave in `path` into the daemon (not playing); its answer.
pub fn load(link: &Link, instance: &str, path: &Path) -> Result<String, Error> {
    let file = crate::wave_file::read(path)?;
    let numbers = wave::wire::encode(&file).map_err(|e| Error::file(path, e))?;
    let chunks: Vec<&[f64]> = numbers.chunks(COMMAND_DATA).collect();
    let parts = u32::try_from(chunks.len()).ok().filter(|&p| p <= WAVE_PARTS).ok_or_else(|| {
        Error::file(path, format!("{} numbers: a wave travels in at most {WAVE_PARTS} × {COMMAND_DATA}", numbers.len()))
    })?;
    // Tells this upload from another one that might interleave (another tool, another host).
    let token = std::process::id()
        ^ (std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos()));
    let mut text = String::new();
    for (part, data) in chunks.into_iter().enumerate() {
        let request = Request::WaveLoad { part: part as u32, parts, token, data: data.to_vec() };
        text = ask(link, instance, request)?.text();
    }
    Ok(text)
}

/// `wave-start`, `wave-stop` or `wave-show`: the daemon's answer.
pub fn order(link: &Link, instance: &str, request: Request) -> Result<String, Error> {
    Ok(ask(link, instance, request)?.text())
}
