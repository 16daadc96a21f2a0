//! The data recorder's RT half: a recording's orders come in through a
//! bounded queue ([`Order`]), and once armed, every cycle (in every state)
//! the RT thread copies the named signals' values into a preallocated row
//! and pushes it to a bounded ring ([`RecordRow`]) — or counts it dropped
//! when the ring is full. It watches the trigger on every cycle, divided
//! or not, so a row names the cycle the trigger fired on. Fixed size
//! throughout: nothing here allocates, locks or blocks.

use std::sync::atomic::{AtomicI64, AtomicU32, Ordering};

use crossbeam_queue::ArrayQueue;
use protocol::State;
use protocol::messages::{NOT_TRIGGERED, RECORD_SIGNALS, TelemetrySample};
use protocol::signals::{Signal, Stamps, Trigger};

/// What a recording records, as the RT thread keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordSpec {
    /// Its number (never 0).
    pub session: u32,
    /// The first `n` are the signals, in the request's order.
    pub signals: [Signal; RECORD_SIGNALS],
    pub n: usize,
    /// One row every `divider` cycles, from the first armed cycle on.
    pub divider: u32,
    pub trigger: Trigger,
}

/// What the IPC thread orders the recorder.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)] // inline on purpose: a boxed spec would be freed on the RT thread
pub enum Order {
    /// Start recording (ends a recording still running).
    Arm(RecordSpec),
    /// Fire the recording's `command` trigger.
    Fire { session: u32 },
    /// End the recording; its last row says so.
    Disarm { session: u32 },
}

/// One recorded cycle, or a recording's end (`ended`, no values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordRow {
    pub session: u32,
    /// The loop's cycle (the flight recorder's k).
    pub k: u64,
    /// CLOCK_MONOTONIC at the cycle's wake-up.
    pub t_ns: i64,
    /// Rows of the session the ring had no room for, before this one.
    pub dropped_before: u64,
    /// The cycle the trigger fired on ([`NOT_TRIGGERED`] before).
    pub trigger_k: u64,
    pub ended: bool,
    /// Valid entries of `values`.
    pub signals: u32,
    pub values: [f64; RECORD_SIGNALS],
}

/// What the recorder's two halves share.
#[derive(Debug)]
pub struct RecorderShared {
    pub orders: ArrayQueue<Order>,
    pub rows: ArrayQueue<RecordRow>,
    /// The session the RT thread records (0: none): the IPC thread's
    /// acknowledgement of its orders.
    pub armed: AtomicU32,
    /// The loop's period, set as it starts.
    pub period_ns: AtomicI64,
}

impl RecorderShared {
    /// `rows`: the ring's length in rows (a second of the loop, like the
    /// telemetry ring: as long as the IPC thread may stall unnoticed).
    pub fn new(rows: usize) -> Self {
        Self {
            orders: ArrayQueue::new(8),
            rows: ArrayQueue::new(rows.max(1)),
            armed: AtomicU32::new(0),
            period_ns: AtomicI64::new(0),
        }
    }

    /// The session the RT thread is recording (0: none).
    pub fn armed(&self) -> u32 {
        self.armed.load(Ordering::Acquire)
    }
}

/// What one cycle offers the recorder.
#[derive(Debug, Clone, Copy)]
pub struct Cycle<'a> {
    pub k: u64,
    pub t_ns: i64,
    /// The cycle's telemetry (a cycle that measured nothing: NaN
    /// measurements and its outputs, see [`held_sample`]).
    pub sample: &'a TelemetrySample,
    pub stamps: Stamps,
}

/// A cycle without a measurement (Fault, Stopping): its outputs and the
/// last trial; every measured quantity NaN.
pub fn held_sample(volts: [f64; 4], trial: u64) -> TelemetrySample {
    let nan = f64::NAN;
    let mut s = TelemetrySample {
        r_nm: nan,
        y_nm: nan,
        e_nm: nan,
        w_nm: nan,
        u_hz: nan,
        alpha_rad: nan,
        capacitive_nm: nan,
        feedforward_v: nan,
        volts,
        trial,
        ..TelemetrySample::default()
    };
    for a in &mut s.more_axes {
        *a = protocol::messages::AxisSample { r_nm: nan, y_nm: nan, e_nm: nan, feedforward_v: nan };
    }
    s
}

/// The RT thread's recorder state (fixed size).
#[derive(Debug, Default)]
pub struct Recorder {
    spec: Option<RecordSpec>,
    /// Cycles until the next row (0: this one).
    countdown: u32,
    trigger_k: Option<u64>,
    /// A `command` trigger ordered, fired on the next cycle.
    fire: bool,
    /// The trigger signal's value in the previous cycle (NaN: none yet).
    before: f64,
    /// The previous cycle's trial and state (`None`: the first armed cycle).
    last: Option<(u64, u32)>,
    dropped: u64,
    /// A session whose end row the ring had no room for yet.
    end_pending: Option<u32>,
    /// The last trial an Active cycle reported, for cycles that measure nothing.
    pub last_trial: u64,
}

impl Recorder {
    /// Takes the IPC thread's orders, then records `c` when armed.
    #[inline]
    pub fn cycle(&mut self, c: &Cycle<'_>, shared: &RecorderShared) {
        while let Some(order) = shared.orders.pop() {
            self.take(order, c, shared);
        }
        if let Some(session) = self.end_pending
            && push_end(session, c, self.dropped, shared)
        {
            self.end_pending = None;
        }
        let Some(spec) = self.spec else { return };
        if self.trigger_k.is_none() && self.fires(&spec, c) {
            self.trigger_k = Some(c.k);
        }
        if self.countdown > 0 {
            self.countdown -= 1;
            return;
        }
        self.countdown = spec.divider.max(1) - 1;
        let mut row = RecordRow {
            session: spec.session,
            k: c.k,
            t_ns: c.t_ns,
            dropped_before: self.dropped,
            trigger_k: self.trigger_k.unwrap_or(NOT_TRIGGERED),
            ended: false,
            signals: spec.n as u32,
            values: [0.0; RECORD_SIGNALS],
        };
        for (v, s) in row.values.iter_mut().zip(&spec.signals[..spec.n]) {
            *v = s.value(c.sample, &c.stamps);
        }
        if shared.rows.push(row).is_err() {
            self.dropped += 1;
        }
    }

    /// Whether this cycle has anything for the recorder: an order, a
    /// recording, or an end row still to hand over. Cheap, so a cycle
    /// without a recording copies nothing.
    #[inline]
    pub fn wanted(&self, shared: &RecorderShared) -> bool {
        self.spec.is_some() || self.end_pending.is_some() || !shared.orders.is_empty()
    }

    /// The loop ends: the recording ends with it (its end row, if the ring has room).
    pub fn end(&mut self, c: &Cycle<'_>, shared: &RecorderShared) {
        if let Some(spec) = self.spec.take() {
            push_end(spec.session, c, self.dropped, shared);
        }
        shared.armed.store(0, Ordering::Release);
    }

    fn take(&mut self, order: Order, c: &Cycle<'_>, shared: &RecorderShared) {
        match order {
            Order::Arm(spec) => {
                if let Some(old) = self.spec {
                    self.finish(old.session, c, shared);
                }
                *self = Self { spec: Some(spec), before: f64::NAN, last_trial: self.last_trial, ..Self::default() };
                shared.armed.store(spec.session, Ordering::Release);
            }
            Order::Fire { session } => self.fire |= self.spec.is_some_and(|s| s.session == session),
            Order::Disarm { session } if self.spec.is_some_and(|s| s.session == session) => {
                self.finish(session, c, shared);
            }
            Order::Disarm { .. } => {}
        }
    }

    /// Ends `session`: no more rows, and its end row (now or, the ring
    /// full, on a later cycle).
    fn finish(&mut self, session: u32, c: &Cycle<'_>, shared: &RecorderShared) {
        self.spec = None;
        shared.armed.store(0, Ordering::Release);
        if !push_end(session, c, self.dropped, shared) {
            self.end_pending = Some(session);
        }
    }

    /// Whether the trigger fires on this cycle.
    fn fires(&mut self, spec: &RecordSpec, c: &Cycle<'_>) -> bool {
        let (trial, state) = (c.sample.trial, c.stamps.state);
        let last = self.last.replace((trial, state));
        match spec.trigger {
            Trigger::Immediate => true,
            Trigger::Command => std::mem::take(&mut self.fire),
            Trigger::Threshold { signal, edge, level } => {
                let now = signal.value(c.sample, &c.stamps);
                let before = std::mem::replace(&mut self.before, now);
                edge.crossed(before, now, level)
            }
            Trigger::Fault => state == State::Fault as u32,
            Trigger::Trial => last.is_some_and(|(t, _)| trial > t),
        }
    }
}

/// Pushes `session`'s end row; false when the ring had no room.
fn push_end(session: u32, c: &Cycle<'_>, dropped: u64, shared: &RecorderShared) -> bool {
    let end = RecordRow {
        session,
        k: c.k,
        t_ns: c.t_ns,
        dropped_before: dropped,
        trigger_k: NOT_TRIGGERED,
        ended: true,
        signals: 0,
        values: [0.0; RECORD_SIGNALS],
    };
    shared.rows.push(end).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::signals::{Edge, StageShape};

    const THREE: StageShape = StageShape { walking: false, axes: 3 };

    fn spec(session: u32, names: &str, divider: u32, trigger: Trigger) -> RecordSpec {
        let list = Signal::parse_list(names, THREE).unwrap();
        let mut signals = [list[0]; RECORD_SIGNALS];
        signals[..list.len()].copy_from_slice(&list);
        RecordSpec { session, signals, n: list.len(), divider, trigger }
    }

    /// Runs cycles k = 0.. with e_nm = `e(k)`, state Active unless `fault(k)`.
    fn run(
        r: &mut Recorder,
        shared: &RecorderShared,
        ks: std::ops::Range<u64>,
        e: impl Fn(u64) -> f64,
        fault: impl Fn(u64) -> bool,
    ) {
        for k in ks {
            let sample = TelemetrySample { e_nm: e(k), trial: k / 10, ..Default::default() };
            let state = if fault(k) { State::Fault } else { State::Active } as u32;
            let stamps = Stamps { state, ..Default::default() };
            r.cycle(&Cycle { k, t_ns: k as i64 * 50_000, sample: &sample, stamps }, shared);
        }
    }

    fn rows(shared: &RecorderShared) -> Vec<RecordRow> {
        std::iter::from_fn(|| shared.rows.pop()).collect()
    }

    #[test]
    fn a_threshold_fires_on_the_first_crossing_cycle_and_rows_follow_the_divider() {
        let shared = RecorderShared::new(1000);
        let mut r = Recorder::default();
        let t = Trigger::Threshold {
            signal: Signal::parse_list("x.e_nm", THREE).unwrap()[0],
            edge: Edge::Rising,
            level: 5.0,
        };
        shared.orders.push(Order::Arm(spec(7, "e_nm,state", 3, t))).unwrap();
        // e rises above 5 at k = 13 (not a row of divider 3 from k = 0).
        run(&mut r, &shared, 0..30, |k| if k >= 13 { 6.0 } else { 0.0 }, |_| false);
        assert_eq!(shared.armed(), 7);
        let got = rows(&shared);
        assert_eq!(got.iter().map(|r| r.k).collect::<Vec<_>>(), (0..30).step_by(3).collect::<Vec<_>>());
        assert!(got.iter().all(|r| r.session == 7 && !r.ended));
        assert!(got.iter().filter(|r| r.k < 13).all(|r| r.trigger_k == NOT_TRIGGERED));
        assert!(got.iter().filter(|r| r.k >= 13).all(|r| r.trigger_k == 13));
        assert_eq!(got[5].values[..4], [6.0, 0.0, 0.0, State::Active as u32 as f64], "x, y, z e_nm, then state");
    }

    #[test]
    fn command_fault_and_trial_triggers_fire_where_they_happen() {
        let shared = RecorderShared::new(1000);
        let cases: [(Trigger, u64); 3] = [(Trigger::Command, 4), (Trigger::Fault, 17), (Trigger::Trial, 10)];
        for (i, (trigger, expected)) in cases.into_iter().enumerate() {
            let mut r = Recorder::default();
            let session = i as u32 + 1;
            shared.orders.push(Order::Arm(spec(session, "e_nm", 1, trigger))).unwrap();
            run(&mut r, &shared, 0..4, |_| 0.0, |k| k >= 17);
            shared.orders.push(Order::Fire { session }).unwrap();
            run(&mut r, &shared, 4..30, |_| 0.0, |k| k >= 17);
            let last = rows(&shared).pop().unwrap();
            assert_eq!(last.trigger_k, expected, "{trigger}");
        }
    }

    #[test]
    fn a_full_ring_counts_each_dropped_row_and_the_end_row_waits_for_room() {
        let shared = RecorderShared::new(4);
        let mut r = Recorder::default();
        shared.orders.push(Order::Arm(spec(2, "e_nm", 1, Trigger::Immediate))).unwrap();
        run(&mut r, &shared, 0..10, |k| k as f64, |_| false);
        shared.orders.push(Order::Disarm { session: 2 }).unwrap();
        run(&mut r, &shared, 10..11, |_| 0.0, |_| false);
        assert_eq!(shared.armed(), 0);
        let first = rows(&shared);
        assert_eq!(first.iter().map(|r| r.k).collect::<Vec<_>>(), [0, 1, 2, 3], "the ring held four");
        run(&mut r, &shared, 11..12, |_| 0.0, |_| false);
        let end = rows(&shared);
        assert_eq!(end.len(), 1);
        assert!(end[0].ended && end[0].session == 2);
        assert_eq!(end[0].dropped_before, 6, "rows 4..10 had no room");
    }
}
