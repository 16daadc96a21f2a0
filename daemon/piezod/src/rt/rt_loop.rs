//! The real-time thread: absolute-deadline periodic loop, lifecycle, safe
//! stop, and allocation-free statistics handed over through lock-free queues.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use hal::DAC_CHANNELS;
use protocol::State;
use protocol::signals::Stamps;
use serde::{Deserialize, Serialize};

use super::alloc_counter::count_allocations;
use super::blackbox::{CycleRecord, FLAG_LATE_FAULT, FLAG_OVERRUN_FAULT, FLAG_STOP_SEEN};
use super::cycle::{Lifecycle, LifecycleLimits};
use super::events::EventKind;
use super::histogram::LatencyHistogram;
use super::lifecycle::FaultReason;
use super::on_target::OnTarget;
use super::os;
use super::recording::{Cycle, Recorder, held_sample};
use super::shared::{Interval, RtShared};
use super::station::RtStation;

/// What to do when a cycle ends after the next deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OverrunPolicy {
    /// Stay on the grid: the late cycles run at once, back to back.
    CatchUp,
    /// Skip to the next future grid point; the missed periods are counted.
    Skip,
}

/// How the RT thread runs.
#[derive(Debug, Clone)]
pub struct RtParams {
    pub period_ns: i64,
    pub priority: i32,
    pub cpu: Option<usize>,
    pub prefault_stack_bytes: usize,
    pub overrun_policy: OverrunPolicy,
    pub max_consecutive_overruns: u64,
    /// A wake-up this many periods late is a stall: its missed cycles are
    /// skipped (not replayed back to back) and, when overruns are faults,
    /// it is a fault at once.
    pub max_lateness_periods: u64,
    /// Whether too many consecutive overruns are a fault. Off for the
    /// simulator without `--require-rt`: there a late cycle harms no
    /// hardware, and laptops and CI machines give no latency guarantee.
    pub fault_on_overruns: bool,
    /// Cycles per interval summary (one second).
    pub summary_cycles: u64,
    pub lifecycle: LifecycleLimits,
    pub require_rt: bool,
}

/// Everything the RT thread knows when it ends.
#[derive(Debug, Clone)]
pub struct RtOutcome {
    /// Real-time setup steps that failed (empty: fully real-time).
    pub degraded: Vec<String>,
    /// True when the loop did not run (`require_rt` and `degraded`).
    pub refused: bool,
    pub wake: LatencyHistogram,
    pub exec: LatencyHistogram,
    pub cycles: u64,
    pub overruns: u64,
    pub skipped_periods: u64,
    /// The fault the loop is in when it ends (`None` after a cleared one).
    pub fault: Option<FaultReason>,
    pub faults_cleared: u64,
    /// Heap allocations made by the RT thread inside the loop.
    pub rt_allocations: u64,
    /// The outputs the device last confirmed (written and sent).
    pub final_volts: [f64; DAC_CHANNELS],
    /// The last cycles in a row whose safe outputs the device did not
    /// confirm (≥ the dead-link limit: the loop gave up on the link).
    pub unconfirmed_cycles: u64,
    /// Why the stage could not start (its bring-up's last step failed on
    /// this thread): the loop did not run.
    pub start_failed: Option<FaultReason>,
}

/// Sets the thread up for real time, then runs the loop until stopped.
pub fn run<T: RtStation>(mut station: T, p: RtParams, shared: Arc<RtShared<T::Change>>) -> RtOutcome {
    let mut degraded = Vec::new();
    os::prefault_stack(p.prefault_stack_bytes);
    if let Err(e) = os::set_fifo_priority(p.priority) {
        degraded.push(e.to_string());
    }
    if let Some(cpu) = p.cpu
        && let Err(e) = os::pin_to_cpu(cpu)
    {
        degraded.push(e.to_string());
    }
    // Real time means one CPU of its own: other threads and migrations
    // would otherwise share the loop's.
    if p.cpu.is_none() && os::single_cpu().is_none() {
        degraded.push("the RT thread is not pinned to one CPU: set daemon.rt_cpu (or the unit's CPUAffinity=)".into());
    }
    let mut out = RtOutcome {
        refused: p.require_rt && !degraded.is_empty(),
        degraded,
        wake: LatencyHistogram::default(),
        exec: LatencyHistogram::default(),
        cycles: 0,
        overruns: 0,
        skipped_periods: 0,
        fault: None,
        faults_cleared: 0,
        rt_allocations: 0,
        final_volts: station.last_volts(),
        unconfirmed_cycles: 0,
        start_failed: None,
    };
    if out.refused {
        return out;
    }
    // The stage's last bring-up step, here: its first cycle follows it
    // within a period.
    if let Err(reason) = station.start() {
        out.start_failed = Some(reason);
        return out;
    }
    shared.recorder.period_ns.store(p.period_ns, Ordering::Release);
    let mut lp = Loop::default();
    let ((), allocations) = count_allocations(|| lp.run(&mut station, &p, &shared, &mut out));
    out.rt_allocations = allocations;
    out.final_volts = station.last_volts();
    out
}

/// The loop's running accumulators (fixed size).
#[derive(Debug, Default)]
struct Loop {
    interval_wake: LatencyHistogram,
    interval_exec_max_ns: i64,
    interval_sum_e2: f64,
    interval_n: u64,
    interval_delay: Option<(usize, usize)>,
    consecutive_overruns: u64,
    recorder: Recorder,
    on_target: OnTarget,
}

impl Loop {
    fn run<T: RtStation>(&mut self, station: &mut T, p: &RtParams, shared: &RtShared<T::Change>, out: &mut RtOutcome) {
        let mut deadline = os::monotonic_ns() + p.period_ns;
        let mut life = Lifecycle::start(station, p.lifecycle, deadline, shared);
        loop {
            os::sleep_until(deadline);
            let wake = os::monotonic_ns();
            life.now_ns = wake;
            let mut record = CycleRecord { k: out.cycles, wake_ns: wake, deadline_ns: deadline, ..Default::default() };
            out.wake.record(wake - deadline);
            self.interval_wake.record(wake - deadline);
            let late_periods = u64::try_from((wake - deadline) / p.period_ns).unwrap_or(0);
            record.late_periods = u32::try_from(late_periods).unwrap_or(u32::MAX);
            if late_periods >= p.max_lateness_periods {
                // A stall: its cycles would run back to back on stale
                // readings. Skip to the grid point of now and count them.
                deadline += late_periods as i64 * p.period_ns;
                out.skipped_periods += late_periods;
                life.event(EventKind::Stalled { periods: late_periods }, shared);
                if p.fault_on_overruns && life.fault(FaultReason::Late { periods: late_periods }, station, shared) {
                    record.flags |= FLAG_LATE_FAULT;
                }
            }
            let stop = shared.stop.load(Ordering::Acquire);
            if stop {
                record.flags |= FLAG_STOP_SEEN;
            }
            let mut step = life.step(station, stop, shared);
            record.changes = step.changes;
            if let Some(s) = step.sample.as_mut() {
                self.on_target.update(s, &shared.on_target);
                self.recorder.last_trial = s.trial;
                self.account(s.e_nm, s.delay_samples as usize);
                if shared.telemetry.push(*s).is_err() {
                    shared.telemetry_dropped.fetch_add(1, Ordering::Relaxed);
                }
            } else {
                self.on_target.clear(&shared.on_target);
            }

            let done = os::monotonic_ns();
            out.exec.record(done - wake);
            self.interval_exec_max_ns = self.interval_exec_max_ns.max(done - wake);
            out.cycles += 1;
            life.k = out.cycles;
            shared.cycles.store(out.cycles, Ordering::Release);

            // One period on, nudged into phase with the device's clock
            // (EtherCAT DC; 0 for the simulator).
            deadline += p.period_ns + station.phase_correction_ns();
            if done > deadline {
                out.overruns += 1;
                self.consecutive_overruns += 1;
                if p.overrun_policy == OverrunPolicy::Skip {
                    let missed = (done - deadline) / p.period_ns + 1;
                    deadline += missed * p.period_ns;
                    out.skipped_periods += missed as u64;
                }
                if p.fault_on_overruns && self.consecutive_overruns > p.max_consecutive_overruns {
                    let reason = FaultReason::Overruns { consecutive: self.consecutive_overruns };
                    if life.fault(reason, station, shared) {
                        record.flags |= FLAG_OVERRUN_FAULT;
                    }
                }
            } else {
                if self.consecutive_overruns > 0 {
                    life.event(EventKind::OverrunBurst { cycles: self.consecutive_overruns }, shared);
                }
                self.consecutive_overruns = 0;
            }
            record.exec_ns = done - wake;
            record.state = life.state() as u8;
            record.fault = life.fault_code();
            record.io = station.take_io();
            shared.blackbox.push(record);
            // After the cycle's outputs are out: a recording's copy delays
            // nothing the device sees; its time is not in `exec_ns` (the
            // next wake-up's lateness would show it).
            if self.recorder.wanted(&shared.recorder) {
                let held;
                let sample = match &step.sample {
                    Some(s) => s,
                    None => {
                        held = held_sample(station.last_volts(), self.recorder.last_trial);
                        &held
                    }
                };
                let stamps = Stamps {
                    wake_late_ns: wake - record.deadline_ns,
                    exec_ns: record.exec_ns,
                    state: record.state as u32,
                    fault: record.fault,
                };
                let cycle = Cycle { k: record.k, t_ns: wake, sample, stamps };
                self.recorder.cycle(&cycle, &shared.recorder);
                if step.end {
                    self.recorder.end(&cycle, &shared.recorder);
                }
            }
            if step.end {
                break;
            }
            if out.cycles.is_multiple_of(p.summary_cycles) {
                self.publish(life.state(), out, shared);
            }
        }
        out.fault = life.fault;
        out.faults_cleared = life.faults_cleared;
        out.unconfirmed_cycles = life.unconfirmed_cycles();
        shared.set_state(life.state());
    }

    #[inline]
    /// `delay_samples` 0: no memory-loop delay this cycle.
    fn account(&mut self, e_nm: f64, delay_samples: usize) {
        self.interval_sum_e2 += e_nm * e_nm;
        self.interval_n += 1;
        let n = delay_samples;
        if n > 0 {
            self.interval_delay = Some(self.interval_delay.map_or((n, n), |(lo, hi)| (lo.min(n), hi.max(n))));
        }
    }

    fn publish<C>(&mut self, state: State, out: &RtOutcome, shared: &RtShared<C>) {
        let interval = Interval {
            cycles: out.cycles,
            state,
            rms_error_nm: if self.interval_n > 0 {
                (self.interval_sum_e2 / self.interval_n as f64).sqrt()
            } else {
                f64::NAN
            },
            delay_range: self.interval_delay,
            overruns_total: out.overruns,
            wake_p99_us: self.interval_wake.quantile_us(0.99),
            wake_max_us: self.interval_wake.max_us(),
            exec_max_us: self.interval_exec_max_ns as f64 / 1000.0,
        };
        if shared.intervals.push(interval).is_err() {
            shared.intervals_dropped.fetch_add(1, Ordering::Relaxed);
        }
        self.interval_wake.reset();
        self.interval_exec_max_ns = 0;
        self.interval_sum_e2 = 0.0;
        self.interval_n = 0;
        self.interval_delay = None;
    }
}
