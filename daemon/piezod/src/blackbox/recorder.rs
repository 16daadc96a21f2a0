//! The flight recorder's writer: drains the RT thread's cycle records and
//! the change log into a window of the last `blackbox.seconds`, pairs each
//! change with the cycle that took it, and on request copies the window
//! into a [`Dump`] another thread writes — so the writer keeps draining
//! while a dump goes to disk.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

use serde_json::Value;

use super::dump::Dump;
use super::header::{Build, Device, FORMAT, Header, ProfileText};
use super::npy;
use super::replay::{Outcome, Replayer};
use crate::config::{Common, Rate, StageKind};
use crate::rt::{ChangeRecord, CycleRecord, RtShared};

/// What every dump of a run says of where it came from.
#[derive(Debug, Clone)]
pub struct Context {
    pub instance: String,
    pub rate: Rate,
    pub stage: StageKind,
    pub controller: String,
    pub profile: ProfileText,
    pub device: Device,
    pub design: Value,
    pub dir: PathBuf,
    pub retention: super::retention::Retention,
}

impl Context {
    /// The context of a run of the profile `common` is part of, whose
    /// design is `design` (`blackbox::design`'s, for its stage).
    pub fn new(common: &Common, controller: &str, device: Device, design: Value) -> Self {
        let (cfg, b) = (&common.file, &common.blackbox());
        Self {
            instance: common.daemon().instance.clone(),
            rate: common.rate,
            stage: cfg.stage,
            controller: controller.into(),
            profile: ProfileText::of(cfg),
            device,
            design,
            dir: b.directory(),
            retention: super::retention::Retention {
                instance: common.daemon().instance.clone(),
                max_dumps: b.max_dumps,
                max_bytes: b.max_bytes,
            },
        }
    }

    /// A new dump's path: `<dir>/<instance>-<UTC time>-<tag>.blackbox`.
    pub fn path(&self, tag: &str) -> PathBuf {
        self.dir.join(format!("{}-{}-{tag}.blackbox", self.instance, utc_stamp(SystemTime::now())))
    }
}

/// The window and what is still to be paired.
#[derive(Debug)]
pub struct Recorder {
    context: Context,
    window: VecDeque<CycleRecord>,
    capacity: usize,
    /// Logged changes the RT thread has not taken yet, oldest first.
    pending: VecDeque<ChangeRecord>,
    /// Changes taken, with their cycle, from the window's first cycle on.
    changes: VecDeque<(u64, ChangeRecord)>,
    batch: Vec<CycleRecord>,
    /// The recorded controller re-run on each cycle as it leaves the
    /// window: its state is the checkpoint a dump needs when its window
    /// starts after cycle 0 (and it checks, as it goes, that the run replays).
    shadow: Option<Replayer>,
    /// Why there is no shadow (any more).
    shadow_note: Option<String>,
    /// The cycle the shadow takes next: a gap (lost records) ends it.
    shadow_next: u64,
}

impl Recorder {
    /// How many of its dumps the instance keeps.
    pub fn retention(&self) -> super::retention::Retention {
        self.context.retention.clone()
    }

    /// Holds the last `capacity` cycles (allocated here, once).
    pub fn new(context: Context, capacity: usize) -> Self {
        Self {
            context,
            window: VecDeque::with_capacity(capacity),
            capacity: capacity.max(1),
            pending: VecDeque::new(),
            changes: VecDeque::new(),
            batch: Vec::new(),
            shadow: None,
            shadow_note: Some("no shadow was started".into()),
            shadow_next: 0,
        }
    }

    /// Re-runs the controller on every cycle leaving the window (`Err`: why it cannot).
    pub fn with_shadow(mut self, shadow: Result<Replayer, String>) -> Self {
        (self.shadow, self.shadow_note) = match shadow {
            Ok(s) => (Some(s), None),
            Err(e) => (None, Some(format!("the shadow could not be built: {e}"))),
        };
        self
    }

    /// The shadow takes the cycle leaving the window, with its changes.
    fn shadow_step(&mut self, r: &CycleRecord) {
        let mut taken = Vec::new();
        while self.changes.front().is_some_and(|(k, _)| *k == r.k) {
            taken.extend(self.changes.pop_front().map(|(_, c)| c));
        }
        let Some(shadow) = &mut self.shadow else { return };
        if r.k != self.shadow_next {
            self.shadow = None;
            self.shadow_note = Some(format!("the recording lost cycles from {} on", self.shadow_next));
            return;
        }
        self.shadow_next = r.k + 1;
        let mut out = Outcome::default();
        shadow.step(r, &taken.iter().collect::<Vec<_>>(), &mut out);
        if let Some(d) = out.divergence {
            tracing::warn!(instance = %self.context.instance, divergence = %d,
                "the flight recorder's shadow diverged from the run: later dumps carry no checkpoint");
            self.shadow = None;
            self.shadow_note = Some(format!("the shadow diverged at {d}"));
        }
    }

    /// Takes what the RT thread recorded since the last call.
    pub fn drain<C>(&mut self, shared: &RtShared<C>) {
        // The records first, then the log: a change the RT thread took is
        // in the log by then (its producer logs it under the lock it holds
        // while queueing).
        self.batch.clear();
        while let Some(r) = shared.blackbox.pop() {
            self.batch.push(r);
        }
        self.pending.extend(shared.change_log.take());
        let batch = std::mem::take(&mut self.batch);
        for &r in &batch {
            for _ in 0..r.changes {
                if let Some(c) = self.pending.pop_front() {
                    self.changes.push_back((r.k, c));
                }
            }
            if self.window.len() == self.capacity
                && let Some(old) = self.window.pop_front()
            {
                self.shadow_step(&old);
            }
            self.window.push_back(r);
        }
        self.batch = batch;
        let first = self.window.front().map_or(0, |r| r.k);
        while self.changes.front().is_some_and(|(k, _)| *k < first) {
            self.changes.pop_front();
        }
    }

    /// The window as a dump, `incomplete_from` the RT ring's first lost cycle.
    pub fn snapshot(&self, reason: &str, incomplete_from: Option<u64>) -> Dump {
        let c = &self.context;
        let (first_k, last_k) = (self.window.front().map_or(0, |r| r.k), self.window.back().map_or(0, |r| r.k));
        let (checkpoint, checkpoint_note) = match &self.shadow {
            _ if first_k == 0 => (None, None),
            Some(s) => match s.checkpoint() {
                Ok(bytes) => (Some(bytes), None),
                Err(e) => (None, Some(format!("the checkpoint could not be written: {e}"))),
            },
            None => (None, self.shadow_note.clone()),
        };
        let header = Header {
            format: FORMAT.into(),
            instance: c.instance.clone(),
            reason: reason.into(),
            written_unix_s: SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64()),
            sample_rate_hz: c.rate.hz(),
            stage: c.stage,
            controller: c.controller.clone(),
            build: Build::this(),
            profile: c.profile.clone(),
            device: c.device.clone(),
            design: c.design.clone(),
            first_k,
            last_k,
            cycles: self.window.len() as u64,
            incomplete_from,
            changes: self.changes.len(),
            checkpoint_k: checkpoint.as_ref().map(|_| first_k),
            checkpoint_note,
            columns: columns(),
            files: Default::default(),
        };
        let cycles = self.window.iter().copied().collect();
        Dump { header, cycles, changes: self.changes.iter().cloned().collect(), checkpoint }
    }
}

/// The columns and their codes, for a reader without our code.
fn columns() -> Value {
    let list: Vec<Value> = npy::COLUMNS.iter().map(|(n, t, c)| serde_json::json!([n, t, c])).collect();
    serde_json::json!({
        "list": list,
        "state": "protocol State: 0 unconfigured, 1 inactive, 2 active, 3 fault, 4 stopping",
        "fault": "0 none, 1 encoder error, 2 capacitive error, 3 DAC error, 4 cycle error, 5 non-finite reading, 6 encoder jump, 7 encoder stuck, 8 following error, 9 outside travel, 10 overruns, 11 late",
        "flags": "1 stop seen, 2 late fault before the cycle, 4 overrun fault after it",
        "status": "counts_status, sensor_status: 0 not read, else 1 + the result (0 ok, 1 timeout, 2 out of range, 3 disconnected, 4 overrun, 5 other)",
        "calls": "n_calls entries: high nibble 1 begin_cycle, 2 end_cycle, 3 write_volts; low nibble the result as above",
        "volts": "the outputs the device holds after the cycle (the last write taken and sent, carried over); writes_hash: FNV-1a over the bits of every write of the cycle",
    })
}

/// `YYYYmmddTHHMMSS.mmmZ` of `t` (civil date from days since the epoch,
/// after Howard Hinnant's algorithm).
pub fn utc_stamp(t: SystemTime) -> String {
    let d = t.duration_since(UNIX_EPOCH).unwrap_or_default();
    let (days, secs) = ((d.as_secs() / 86_400) as i64, d.as_secs() % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let (h, m, s) = (secs / 3600, secs / 60 % 60, secs % 60);
    format!("{year:04}{month:02}{day:02}T{h:02}{m:02}{s:02}.{:03}Z", d.subsec_millis())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn the_longest_dump_name_is_what_the_profile_rule_counts() {
        let name = format!("-{}-request.blackbox", utc_stamp(SystemTime::now()));
        assert_eq!(name.len(), crate::config::DUMP_NAME_SUFFIX_BYTES);
    }

    #[test]
    fn utc_stamps_are_civil_dates() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101T000000.000Z");
        // 2026-12-16 11:24:00.5 UTC.
        let t = UNIX_EPOCH + Duration::from_millis(1_797_420_240_500);
        assert_eq!(utc_stamp(t), "20261216T112400.500Z");
    }
}
