//! Which rows of a recording go to the file, and what was lost: rows
//! arrive in batches; before the trigger the last `pre` cycles are kept in
//! a ring; from the trigger on, rows go out until `post` cycles past it.
//! Every jump in k that the divider does not explain is a loss, located
//! (first and last missing k) and given its cause: the daemon's RT ring
//! was full, batches did not reach this tool, or this tool's writer could
//! not keep up.

use std::collections::VecDeque;

use protocol::messages::{NOT_TRIGGERED, RecordBatch};
use serde::Serialize;

/// One recorded cycle: its k, its wake-up on the wall clock, its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub k: u64,
    pub realtime_ns: i64,
    pub values: Vec<f64>,
}

/// Why rows are missing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Cause {
    /// The daemon's RT thread found its ring full (the IPC thread stalled).
    RtRing,
    /// Batches did not reach this tool (its subscriber buffer was full).
    Transport,
    /// This tool's writer could not keep up (its queue was full).
    Writer,
}

/// Rows missing from a recording: k from `first_k` to `last_k`, `rows` of them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Loss {
    pub first_k: u64,
    pub last_k: u64,
    pub rows: u64,
    pub cause: Cause,
}

/// Where the recording is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for the trigger, keeping the pre-trigger ring.
    Armed,
    /// Writing rows, up to `until_k` (exclusive; `None`: until stopped).
    Recording { trigger_k: u64, until_k: Option<u64> },
    /// The post-trigger part is complete (or the session ended).
    Done,
}

/// The window's state.
#[derive(Debug)]
pub struct Window {
    divider: u64,
    pre_cycles: u64,
    post_cycles: Option<u64>,
    ring: VecDeque<Row>,
    pub phase: Phase,
    next_k: Option<u64>,
    next_sequence: u64,
    rt_dropped: u64,
    /// The wall clock minus the monotonic one, from the first batch (one
    /// offset for the whole file, so its times never step back).
    clock_offset_ns: Option<i64>,
    pub losses: Vec<Loss>,
}

impl Window {
    /// `pre_cycles`, `post_cycles`: of the loop (`post` `None`: until stopped).
    pub fn new(divider: u32, pre_cycles: u64, post_cycles: Option<u64>) -> Self {
        Self {
            divider: u64::from(divider.max(1)),
            pre_cycles,
            post_cycles,
            ring: VecDeque::new(),
            phase: Phase::Armed,
            next_k: None,
            next_sequence: 0,
            rt_dropped: 0,
            clock_offset_ns: None,
            losses: Vec::new(),
        }
    }

    /// Takes one batch of the session; returns the rows to write now.
    pub fn feed(&mut self, b: &RecordBatch) -> Vec<Row> {
        let offset = *self.clock_offset_ns.get_or_insert(b.realtime_ns - b.monotonic_ns);
        let transport_gap = b.sequence > self.next_sequence;
        self.next_sequence = b.sequence + 1;
        let rt_new = b.dropped_before.saturating_sub(self.rt_dropped);
        self.rt_dropped = self.rt_dropped.max(b.dropped_before);
        let n = (b.count as usize).min(b.k.len());
        let signals = (b.signals as usize).min(b.values[0].len());
        let mut out = Vec::new();
        for i in 0..n {
            let k = b.k[i];
            if let Some(expected) = self.next_k
                && k > expected
            {
                // The RT ring's count says how many of these it dropped
                // (it counts them at the source); the rest went missing in
                // transport.
                let cause = if rt_new > 0 && !transport_gap { Cause::RtRing } else { Cause::Transport };
                self.lose(expected, k - self.divider, cause);
            }
            self.next_k = Some(k + self.divider);
            // The batch names the trigger's cycle; its rows before it are pre-trigger rows.
            if b.trigger_k != NOT_TRIGGERED && k >= b.trigger_k && self.phase == Phase::Armed {
                let until_k = self.post_cycles.map(|p| b.trigger_k.saturating_add(p));
                self.phase = Phase::Recording { trigger_k: b.trigger_k, until_k };
                let from = b.trigger_k.saturating_sub(self.pre_cycles);
                out.extend(self.ring.drain(..).filter(|r| r.k >= from));
                self.clip_losses(from);
            }
            let row = Row { k, realtime_ns: b.t_ns[i] + offset, values: b.values[i][..signals].to_vec() };
            match self.phase {
                Phase::Armed => {
                    self.ring.push_back(row);
                    while self.ring.front().is_some_and(|r| r.k + self.pre_cycles < k) {
                        self.ring.pop_front();
                    }
                    self.clip_losses(k.saturating_sub(self.pre_cycles));
                }
                Phase::Recording { until_k: Some(until), .. } if k >= until => {
                    self.phase = Phase::Done;
                    break;
                }
                Phase::Recording { .. } => out.push(row),
                Phase::Done => break,
            }
        }
        if b.ended != 0 {
            self.phase = Phase::Done;
        }
        out
    }

    /// Records that rows `first_k..=last_k` (on the divider's grid) were lost to `cause`.
    pub fn lose(&mut self, first_k: u64, last_k: u64, cause: Cause) {
        if last_k < first_k {
            return;
        }
        let rows = (last_k - first_k) / self.divider + 1;
        // A loss that goes on from the last one, for the same cause, is the
        // same loss: a stall of seconds is one entry, not one per batch.
        if let Some(l) = self.losses.last_mut()
            && l.cause == cause
            && first_k == l.last_k + self.divider
        {
            l.last_k = last_k;
            l.rows += rows;
            return;
        }
        self.losses.push(Loss { first_k, last_k, rows, cause });
    }

    /// Before the trigger only losses inside the pre-trigger part count
    /// (older rows were never going to be written): cuts them to k ≥ `from`.
    fn clip_losses(&mut self, from: u64) {
        let d = self.divider;
        self.losses.retain_mut(|l| {
            let first = l.first_k + from.saturating_sub(l.first_k).div_ceil(d) * d;
            if first > l.last_k {
                return false;
            }
            l.rows = (l.last_k - first) / d + 1;
            l.first_k = first;
            true
        });
    }

    /// Rows lost, in all.
    pub fn lost(&self) -> u64 {
        self.losses.iter().map(|l| l.rows).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A batch of rows `ks` (one value: k), triggered at `trigger`.
    fn batch(sequence: u64, ks: &[u64], trigger: Option<u64>, dropped: u64) -> RecordBatch {
        let mut b =
            RecordBatch { sequence, count: ks.len() as u32, signals: 1, dropped_before: dropped, ..Default::default() };
        for (i, &k) in ks.iter().enumerate() {
            b.k[i] = k;
            b.t_ns[i] = k as i64 * 50_000;
            b.values[i][0] = k as f64;
        }
        b.trigger_k = trigger.unwrap_or(NOT_TRIGGERED);
        b
    }

    fn ks(rows: &[Row]) -> Vec<u64> {
        rows.iter().map(|r| r.k).collect()
    }

    #[test]
    fn the_window_holds_pre_trigger_rows_and_ends_post_trigger() {
        let mut w = Window::new(2, 6, Some(10));
        assert!(w.feed(&batch(0, &[0, 2, 4, 6, 8, 10], None, 0)).is_empty());
        // Trigger at 13 (between rows): rows from 7 on before it, up to 23.
        let out = w.feed(&batch(1, &[12, 14, 16, 18, 20, 22, 24, 26], Some(13), 0));
        assert_eq!(ks(&out), [8, 10, 12, 14, 16, 18, 20, 22]);
        assert_eq!(w.phase, Phase::Done);
        assert_eq!(w.lost(), 0);
        // With no pre-trigger part, a batch's rows before its trigger stay out.
        let mut w = Window::new(1, 0, None);
        assert_eq!(ks(&w.feed(&batch(0, &[5, 6, 7, 8], Some(7), 0))), [7, 8]);
    }

    #[test]
    fn gaps_are_located_and_blamed_on_their_cause() {
        let mut w = Window::new(1, 0, None);
        w.feed(&batch(0, &[0, 1, 2], Some(0), 0));
        // The RT ring dropped 3..=5 (its count rose by 3).
        w.feed(&batch(1, &[6, 7], Some(0), 3));
        // Batch 2 never arrived: rows 8..=9 lost in transport.
        let out = w.feed(&batch(3, &[10, 11], Some(0), 3));
        assert_eq!(ks(&out), [10, 11]);
        assert_eq!(
            w.losses,
            [
                Loss { first_k: 3, last_k: 5, rows: 3, cause: Cause::RtRing },
                Loss { first_k: 8, last_k: 9, rows: 2, cause: Cause::Transport },
            ]
        );
        w.lose(12, 20, Cause::Writer);
        assert_eq!(w.lost(), 3 + 2 + 9);
        // A loss that goes on from the last, for the same cause, extends it;
        // another cause, or a row between them, makes a new one.
        w.lose(21, 30, Cause::Writer);
        w.lose(31, 31, Cause::Transport);
        w.lose(33, 34, Cause::Transport);
        let tail = Loss { first_k: 12, last_k: 30, rows: 19, cause: Cause::Writer };
        assert_eq!(
            w.losses[2..],
            [
                tail,
                Loss { first_k: 31, last_k: 31, rows: 1, cause: Cause::Transport },
                Loss { first_k: 33, last_k: 34, rows: 2, cause: Cause::Transport }
            ]
        );
    }

    #[test]
    fn an_ended_session_is_done_and_a_loss_before_the_pre_trigger_part_does_not_count() {
        let mut w = Window::new(1, 2, None);
        w.feed(&batch(0, &[0, 1], None, 0));
        w.feed(&batch(2, &[10, 11], None, 0));
        assert_eq!(w.lost(), 1, "of rows 2..=9 only 9 is still within the pre-trigger part of k = 11");
        let mut end = batch(3, &[12], Some(12), 0);
        end.ended = 1;
        assert_eq!(ks(&w.feed(&end)), [10, 11, 12]);
        assert!(w.losses.is_empty(), "the trigger at 12 keeps k ≥ 10: nothing it wanted was lost");
        assert_eq!(w.phase, Phase::Done);
    }
}
