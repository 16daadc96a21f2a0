//! The flight recorder's copy of every change handed to the RT thread, in
//! the order the RT thread takes them. Producers (the IPC thread, the IIC
//! learner) append under a lock while they queue; the RT thread never
//! touches the log: its cycle records say how many changes it took, and
//! the writer pairs the two in order, which gives each change its cycle.

use std::sync::{Mutex, PoisonError};

/// A change as the recorder keeps it: what it is, its integers and names
/// (`fields`, JSON), and every number replay needs bit for bit (`arrays`).
#[derive(Debug, Clone, PartialEq)]
pub struct ChangeRecord {
    pub kind: &'static str,
    pub fields: serde_json::Value,
    pub arrays: Vec<(&'static str, Vec<f64>)>,
}

impl ChangeRecord {
    pub fn new(kind: &'static str, fields: serde_json::Value) -> Self {
        Self { kind, fields, arrays: Vec::new() }
    }

    pub fn with_array(mut self, name: &'static str, values: Vec<f64>) -> Self {
        self.arrays.push((name, values));
        self
    }
}

/// A change the flight recorder keeps: its record is written when it is
/// queued (off the RT thread), and replay reads it back into the change.
pub trait Recorded: Sized {
    /// The recorder's copy (allocates).
    fn record(&self) -> ChangeRecord;
    /// The change a record describes, or why it cannot be one.
    fn from_record(r: &ChangeRecord) -> Result<Self, String>;
}

/// The recorder's name of a clear-fault request.
pub const CLEAR_FAULT: &str = "clear-fault";

/// The records appended since the writer last took them.
#[derive(Debug, Default)]
pub struct ChangeLog {
    entries: Mutex<Vec<ChangeRecord>>,
}

impl ChangeLog {
    /// Runs `queue` and, when it succeeds, appends `record` before any
    /// other producer can queue: the log's order is the queue's.
    pub fn logged<T>(&self, record: ChangeRecord, queue: impl FnOnce() -> Result<(), T>) -> Result<(), T> {
        let mut entries = self.entries.lock().unwrap_or_else(PoisonError::into_inner);
        queue()?;
        entries.push(record);
        Ok(())
    }

    /// Everything appended since the last take, oldest first.
    pub fn take(&self) -> Vec<ChangeRecord> {
        std::mem::take(&mut *self.entries.lock().unwrap_or_else(PoisonError::into_inner))
    }
}
