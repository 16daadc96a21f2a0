//! piezod's runtime: design and check at start-up, one RT thread that owns
//! the hardware, and a supervisor on the main thread (signals, systemd,
//! live summary) that never touches the loop but through atomics and
//! bounded lock-free queues.

mod histogram;
mod iic_station;
mod lifecycle;
mod notify;
mod os;
mod prepare;
mod reference;
mod rt_loop;
mod station;

use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

pub use histogram::LatencyHistogram;
pub use iic_station::{FeedbackCoefficients, FromRt, IicLink, IicStation, MAX_FEEDBACK_SECTIONS, ToRt};
pub use lifecycle::{FaultReason, State};
pub use os::monotonic_ns;
pub use prepare::{Prepared, PreparedStage, prepare, walking_station};
pub use rt_loop::{Interval, OverrunPolicy, RtOutcome, RtParams, RtShared};
pub use station::{CycleSample, RtStation, SensorLimits, Station, StationChange};

use crate::config::Config;
use crate::iic_learner::{IicStats, LearnerState};
use crate::ipc::commands::Validator;
use crate::ipc::messages;
use crate::ipc::publisher::{self, IpcShared};
use crate::ipc::steering::Steering;
use notify::Notifier;

/// How `piezod run` was asked to run.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Stop after this long (wall time); `None`: until a signal.
    pub duration_s: Option<f64>,
    /// Refuse to run without SCHED_FIFO (and the other RT settings).
    pub require_rt: bool,
}

/// The final report of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub instance: String,
    pub controller: &'static str,
    pub final_state: &'static str,
    pub fault: Option<String>,
    pub faults_cleared: u64,
    pub cycles: u64,
    pub run_time_s: f64,
    pub rms_error_last_interval_nm: Option<f64>,
    pub delay_min: Option<usize>,
    pub delay_max: Option<usize>,
    pub overruns: u64,
    pub skipped_periods: u64,
    pub wake_latency_p50_us: f64,
    pub wake_latency_p99_us: f64,
    pub wake_latency_max_us: f64,
    /// Non-empty 1 µs bins `[µs, count]` of the wake-up latency.
    pub wake_latency_histogram_us: Vec<(usize, u64)>,
    pub wake_latency_overflow: u64,
    pub exec_time_p99_us: f64,
    pub exec_time_max_us: f64,
    pub rt_heap_allocations: u64,
    pub degraded: Vec<String>,
    pub final_volts: [f64; 4],
    pub intervals_dropped: u64,
    /// Telemetry samples the ring could not take (the IPC thread fell behind).
    pub telemetry_dropped: u64,
    pub telemetry_batches: u64,
    /// Batches slow or dead subscribers had no room for (summed over them).
    pub subscriber_lost_batches: u64,
    /// Validated changes the RT thread applied.
    pub changes_applied: u64,
    /// Nanopositioner: the learner's state, iterations and last trial's rms error.
    pub iic_state: Option<&'static str>,
    pub iic_iterations: Option<u64>,
    pub iic_trial_rms_nm: Option<f64>,
}

/// Runs the daemon until a signal, the duration, or the RT thread ends.
pub fn run(cfg: &Config, opts: &RunOptions) -> Result<RunReport, String> {
    let Prepared { stage, rt, controller } = prepare(cfg, opts.require_rt)?;
    let term = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&term)).map_err(|e| format!("signal handler: {e}"))?;
    }
    let mut process_degraded = Vec::new();
    if let Err(e) = os::lock_memory() {
        process_degraded.push(e);
    }
    let _dma = os::hold_dma_latency_zero().map_err(|e| process_degraded.push(e)).ok();
    if opts.require_rt && !process_degraded.is_empty() {
        return Err(format!(
            "refusing to run without real-time settings (--require-rt): {}",
            process_degraded.join("; ")
        ));
    }

    let fs = cfg.rt_loop.sample_rate_hz;
    // One second of telemetry: the IPC thread may stall that long unnoticed.
    let shared = RtShared::new(fs as usize);
    let ipc = IpcShared::new();
    let stack = cfg.daemon.rt_stack_kib * 1024;
    let learner_stop = Arc::new(AtomicBool::new(false));
    let (rt_handle, ipc_handle, learner, iic_stats) = match stage {
        PreparedStage::Walking { plan, design, station } => {
            let validator = Validator::new(
                cfg.dvrc_design_params(),
                *design,
                plan.kind,
                plan.delay_range,
                cfg.actuator.max_leg_frequency_hz,
                cfg.reference.velocity_um_s,
            )?;
            let ipc_handle = spawn_ipc(&cfg.daemon.instance, &shared, &ipc, Steering::Walking(Box::new(validator)))?;
            (spawn_rt(*station, rt, &shared, stack)?, ipc_handle, None, None)
        }
        PreparedStage::Nanopositioner { station, learner, stats } => {
            let (requests, inbox) = std::sync::mpsc::sync_channel(8);
            let stop = Arc::clone(&learner_stop);
            let learner = std::thread::Builder::new()
                .name("piezod-iic".into())
                .spawn(move || learner.run(inbox, stop))
                .map_err(|e| format!("cannot start the IIC learner: {e}"))?;
            let ipc_handle = spawn_ipc(&cfg.daemon.instance, &shared, &ipc, Steering::Nanopositioner(requests))?;
            (spawn_rt(*station, rt, &shared, stack)?, ipc_handle, Some(learner), Some(stats))
        }
    };

    let notifier = Notifier::from_env();
    let started = Instant::now();
    let mut ready_sent = false;
    let mut last_ping = Instant::now();
    let mut last_pinged_cycles = 0;
    let mut last_interval: Option<Interval> = None;
    let mut last_fault: Option<String> = None;
    while !rt_handle.is_finished() {
        std::thread::sleep(Duration::from_millis(10));
        let stop_due =
            term.load(Ordering::Relaxed) || opts.duration_s.is_some_and(|d| started.elapsed().as_secs_f64() >= d);
        if stop_due && !shared.stop.swap(true, Ordering::AcqRel) {
            notifier.send("STOPPING=1");
        }
        if !ready_sent && shared.state() != State::Inactive {
            ready_sent = true;
            notifier.send("READY=1");
        }
        while let Some(reason) = shared.faults.pop() {
            eprintln!("piezod: FAULT: {reason}; outputs driven to {} V", cfg.daemon.safe_v);
            last_fault = Some(reason.to_string());
        }
        while let Some(i) = shared.intervals.pop() {
            let line = live_line(&i, fs, iic_stats.as_deref());
            println!("{line}");
            notifier.send(&format!("STATUS={line}"));
            publish_status(&ipc, &shared, &i, last_fault.as_deref(), iic_stats.as_deref());
            last_interval = Some(i);
        }
        // The watchdog is fed only while the loop makes progress.
        if let Some(every) = notifier.watchdog_ping_interval() {
            let cycles = shared.cycles.load(Ordering::Acquire);
            if last_ping.elapsed() >= every && cycles > last_pinged_cycles {
                notifier.send("WATCHDOG=1");
                last_ping = Instant::now();
                last_pinged_cycles = cycles;
            }
        }
    }
    let outcome = rt_handle.join().map_err(|_| "the RT thread panicked".to_string())?;
    learner_stop.store(true, Ordering::Release);
    if let Some(l) = learner {
        let _ = l.join();
    }
    ipc.stop.store(true, Ordering::Release);
    let _ = ipc_handle.join();
    if outcome.refused {
        return Err(format!(
            "refusing to run without real-time scheduling (--require-rt): {}",
            outcome.degraded.join("; ")
        ));
    }
    let mut degraded = process_degraded;
    degraded.extend(outcome.degraded.iter().cloned());
    Ok(RunReport {
        instance: cfg.daemon.instance.clone(),
        controller,
        final_state: shared.state().name(),
        fault: outcome.fault.map(|f| f.to_string()),
        faults_cleared: outcome.faults_cleared,
        cycles: outcome.cycles,
        run_time_s: outcome.cycles as f64 / fs,
        rms_error_last_interval_nm: last_interval.map(|i| i.rms_error_nm).filter(|v| v.is_finite()),
        delay_min: last_interval.and_then(|i| i.delay_range).map(|r| r.0),
        delay_max: last_interval.and_then(|i| i.delay_range).map(|r| r.1),
        overruns: outcome.overruns,
        skipped_periods: outcome.skipped_periods,
        wake_latency_p50_us: outcome.wake.quantile_us(0.5),
        wake_latency_p99_us: outcome.wake.quantile_us(0.99),
        wake_latency_max_us: outcome.wake.max_us(),
        wake_latency_histogram_us: outcome.wake.nonzero_bins().collect(),
        wake_latency_overflow: outcome.wake.overflow(),
        exec_time_p99_us: outcome.exec.quantile_us(0.99),
        exec_time_max_us: outcome.exec.max_us(),
        rt_heap_allocations: outcome.rt_allocations,
        degraded,
        final_volts: outcome.final_volts,
        intervals_dropped: shared.intervals_dropped.load(Ordering::Relaxed),
        telemetry_dropped: shared.telemetry_dropped.load(Ordering::Relaxed),
        telemetry_batches: ipc.batches.load(Ordering::Relaxed),
        subscriber_lost_batches: ipc.subscriber_lost.load(Ordering::Relaxed),
        changes_applied: shared.changes_applied.load(Ordering::Acquire),
        iic_state: iic_stats.as_deref().map(|s| LearnerState::name(s.state.load(Ordering::Relaxed))),
        iic_iterations: iic_stats.as_deref().map(|s| s.iteration.load(Ordering::Relaxed)),
        iic_trial_rms_nm: iic_stats.as_deref().map(IicStats::trial_rms_nm),
    })
}

/// Starts the RT thread with its own stack size.
fn spawn_rt<T: RtStation + Send + 'static>(
    station: T,
    rt: RtParams,
    shared: &Arc<RtShared>,
    stack_bytes: usize,
) -> Result<std::thread::JoinHandle<RtOutcome>, String> {
    let shared = Arc::clone(shared);
    std::thread::Builder::new()
        .name("piezod-rt".into())
        .stack_size(stack_bytes)
        .spawn(move || rt_loop::run(station, rt, shared))
        .map_err(|e| format!("cannot start the RT thread: {e}"))
}

/// The learner's part of the live summary.
fn iic_line(s: &IicStats) -> String {
    let mut line = format!(
        "IIC {} iteration {}",
        LearnerState::name(s.state.load(Ordering::Relaxed)),
        s.iteration.load(Ordering::Relaxed)
    );
    if s.trial_rms_nm().is_finite() && s.trial_rms_nm() > 0.0 {
        let _ = write!(line, " trial rms {:.2} nm", s.trial_rms_nm());
    }
    line
}

/// Starts the IPC thread and waits until its services exist.
fn spawn_ipc(
    instance: &str,
    rt: &Arc<RtShared>,
    ipc: &Arc<IpcShared>,
    steering: Steering,
) -> Result<std::thread::JoinHandle<Result<(), String>>, String> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let (instance, rt, ipc) = (instance.to_owned(), Arc::clone(rt), Arc::clone(ipc));
    let handle = std::thread::Builder::new()
        .name("piezod-ipc".into())
        .spawn(move || publisher::run(&instance, &rt, &ipc, steering, ready_tx))
        .map_err(|e| format!("cannot start the IPC thread: {e}"))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(e),
        Err(_) => Err("the IPC thread ended before its services were up".into()),
    }
}

fn publish_status(ipc: &IpcShared, rt: &RtShared, i: &Interval, fault: Option<&str>, iic: Option<&IicStats>) {
    if let Ok(mut s) = ipc.status.lock() {
        if let Some(st) = iic {
            s.iic_state = st.state.load(Ordering::Relaxed);
            s.iic_iteration = st.iteration.load(Ordering::Relaxed);
            s.iic_trial_rms_nm = st.trial_rms_nm();
            s.iic_trial_samples = st.trial_samples.load(Ordering::Relaxed);
        }
        s.sequence = s.sequence.wrapping_add(1);
        s.state = i.state as u32;
        s.cycles = i.cycles;
        s.overruns = i.overruns_total;
        s.telemetry_dropped = rt.telemetry_dropped.load(Ordering::Relaxed);
        s.telemetry_batches = ipc.batches.load(Ordering::Relaxed);
        s.subscribers = ipc.subscribers.load(Ordering::Relaxed);
        s.subscriber_lost_batches = ipc.subscriber_lost.load(Ordering::Relaxed);
        s.rms_error_nm = i.rms_error_nm;
        (s.delay_min, s.delay_max) = i.delay_range.map_or((0, 0), |(a, b)| (a as u32, b as u32));
        s.wake_p99_us = i.wake_p99_us;
        s.wake_max_us = i.wake_max_us;
        s.exec_max_us = i.exec_max_us;
        messages::put_text(&mut s.fault, fault.unwrap_or(""));
    }
}

/// The one-line live summary (also the systemd STATUS), with the learner's
/// part for a nanopositioner.
fn live_line(i: &Interval, fs: f64, iic: Option<&IicStats>) -> String {
    let mut s = format!("[{:>8.1} s] {:<8}", i.cycles as f64 / fs, i.state.name());
    if i.rms_error_nm.is_finite() {
        let _ = write!(s, " rms {:>8.2} nm", i.rms_error_nm);
    }
    if let Some((lo, hi)) = i.delay_range {
        let _ = write!(s, "  N {lo}–{hi}");
    }
    let _ = write!(
        s,
        "  overruns {}  wake p99 {:.0} µs max {:.0} µs  exec max {:.1} µs",
        i.overruns_total, i.wake_p99_us, i.wake_max_us, i.exec_max_us
    );
    if let Some(st) = iic {
        let _ = write!(s, "  {}", iic_line(st));
    }
    s
}

/// The final summary as text.
pub fn summary_text(r: &RunReport) -> String {
    let mut s = format!(
        "piezod {}: {} cycles ({:.2} s) of {}, final state {}\n",
        r.instance, r.cycles, r.run_time_s, r.controller, r.final_state
    );
    let _ = writeln!(s, "  fault               {}", r.fault.as_deref().unwrap_or("none"));
    if let Some(e) = r.rms_error_last_interval_nm {
        let _ = writeln!(s, "  rms error (last s)  {e:.2} nm");
    }
    if let (Some(lo), Some(hi)) = (r.delay_min, r.delay_max) {
        let _ = writeln!(s, "  N(α) (last s)       {lo}–{hi}");
    }
    if let (Some(state), Some(i)) = (r.iic_state, r.iic_iterations) {
        let rms = r.iic_trial_rms_nm.map_or(String::new(), |e| format!(", last measured trial {e:.2} nm rms"));
        let _ = writeln!(s, "  IIC                 {state}, {i} iterations{rms}");
    }
    let _ = writeln!(s, "  overruns            {} ({} periods skipped)", r.overruns, r.skipped_periods);
    let _ = writeln!(
        s,
        "  wake-up latency     p50 {:.0} µs, p99 {:.0} µs, max {:.1} µs (wake − deadline, as cyclictest)",
        r.wake_latency_p50_us, r.wake_latency_p99_us, r.wake_latency_max_us
    );
    let _ = writeln!(s, "  execution time      p99 {:.0} µs, max {:.1} µs", r.exec_time_p99_us, r.exec_time_max_us);
    let _ = writeln!(s, "  RT heap allocations {}", r.rt_heap_allocations);
    let _ = writeln!(s, "  outputs at exit     {:?} V", r.final_volts);
    if r.degraded.is_empty() {
        let _ = writeln!(s, "  real time           SCHED_FIFO, memory locked, DMA latency held");
    } else {
        let _ = writeln!(s, "  real time           DEGRADED: {}", r.degraded.join("; "));
    }
    s
}
