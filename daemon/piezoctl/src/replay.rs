//! `piezoctl replay DUMP [--profile OTHER]`: a flight-recorder dump
//! re-run in virtual time (piezod's `blackbox::replay`), with what differs
//! between the recording's build and profile and this one said first.

use std::path::Path;
use std::process::ExitCode;

use piezod::blackbox::header::{Build, ProfileText};
use piezod::blackbox::replay::{Mode, Outcome, replay};
use piezod::blackbox::{Dump, dump};
use piezod::config::Config;
use serde_json::json;

use crate::error::Error;

/// What differs between the recording's build and this one.
fn build_notes(recorded: &Build) -> Vec<String> {
    let this = Build::this();
    let fields = [
        ("version", &recorded.version, &this.version),
        ("commit", &recorded.commit, &this.commit),
        ("compiler", &recorded.rustc, &this.rustc),
        ("target", &recorded.target, &this.target),
        ("target features", &recorded.target_features, &this.target_features),
        ("cargo profile", &recorded.profile, &this.profile),
    ];
    fields
        .iter()
        .filter(|(_, a, b)| a != b)
        .map(|(what, a, b)| format!("recorded with {what} {a}, replayed with {b}"))
        .collect()
}

/// Replays `path` (a dump, or its MCAP export: unpacked first, into a
/// directory removed after); exit 0 when identical (or, open loop, always),
/// 2 at a divergence.
pub fn run(path: &Path, profile: Option<&Path>, json: bool) -> Result<ExitCode, Error> {
    if path.is_file() && path.extension().is_some_and(|e| e == "mcap") {
        let scratch = std::env::temp_dir().join(format!("piezoctl-replay-{}", std::process::id()));
        let outcome = crate::blackbox_mcap::unpack(path, &scratch).and_then(|dir| run(&dir, profile, json));
        let _ = std::fs::remove_dir_all(&scratch);
        return outcome;
    }
    let d: Dump = dump::read(path)?;
    let h = &d.header;
    let recorded = Config::parse(&h.profile.toml).map_err(|e| format!("the recorded profile: {e}"))?;
    let mut notes = build_notes(&h.build);
    if ProfileText::of(&recorded).fnv1a64 != h.profile.fnv1a64 {
        notes.push("the recorded profile reads back differently in this build (a changed default?)".into());
    }
    let (cfg, mode) = match profile {
        Some(p) => (Config::load(p).map_err(piezod::error::Error::from)?, Mode::OpenLoop),
        None => (recorded, Mode::ClosedLoop),
    };
    if mode == Mode::OpenLoop && h.first_k > 0 {
        notes.push(format!(
            "the other profile starts at rest at cycle {} (its state cannot come from the recorded one's)",
            h.first_k
        ));
    }
    if mode == Mode::OpenLoop && ProfileText::of(&cfg).fnv1a64 != h.profile.fnv1a64 {
        notes.push(format!(
            "profile {} differs from the recorded one",
            profile.map(Path::display).unwrap_or_else(|| path.display())
        ));
    }
    if !json {
        notes.iter().for_each(|n| crate::say!("note: {n}"));
    }
    let out = replay(&d, &cfg, mode)?;
    let fs = h.sample_rate_hz;
    let text = verdict(&out, mode, fs);
    if json {
        let divergence = out.divergence.as_ref().map(
            |d| json!({ "k": d.k, "t_s": d.k as f64 / fs, "channel": d.channel, "expected": d.expected, "got": d.got }),
        );
        crate::say!(
            "{}",
            json!({ "identical": mode == Mode::ClosedLoop && out.divergence.is_none(), "cycles": out.cycles,
                "open_loop": mode == Mode::OpenLoop, "divergence": divergence, "notes": notes,
                "differing_cycles": out.differing_cycles, "max_abs_diff_v": out.max_abs_diff_v,
                "changes_refused": out.changes_refused, "stopped": out.stopped, "from_checkpoint": out.from_checkpoint,
                "verdict": text })
        );
    } else {
        crate::say!("{text}");
    }
    Ok(if out.divergence.is_some() { ExitCode::from(2) } else { ExitCode::SUCCESS })
}

/// The one-line answer.
fn verdict(out: &Outcome, mode: Mode, fs: f64) -> String {
    let mut stopped = out.stopped.as_ref().map(|s| format!(" ({s}: replayed up to there)")).unwrap_or_default();
    if let Some(k) = out.from_checkpoint {
        stopped += &format!(" from the checkpoint at cycle {k}");
    }
    match (&out.divergence, mode) {
        (Some(d), _) => format!(
            "diverged at cycle {} (t = {:.6} s) on {}: expected {}, got {}",
            d.k,
            d.k as f64 / fs,
            d.channel,
            d.expected,
            d.got
        ),
        (None, Mode::ClosedLoop) => format!("identical over {} cycles{stopped}", out.cycles),
        (None, Mode::OpenLoop) => format!(
            "open loop over {} cycles{stopped}: the recorded inputs through another profile; the real stage would \
             have reacted to different outputs, so this says what that controller would have commanded, not what \
             would have happened. Outputs differ in {} cycles; largest difference per channel {:?} V; {} recorded \
             changes this profile refused",
            out.cycles, out.differing_cycles, out.max_abs_diff_v, out.changes_refused
        ),
    }
}
