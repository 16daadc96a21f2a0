//! piezod's runtime: design and check at start-up, one RT thread that owns
//! the hardware, and a supervisor on the main thread (signals, systemd,
//! live summary) that never touches the loop but through atomics and
//! bounded lock-free queues.

mod histogram;
mod lifecycle;
mod notify;
mod os;
mod rt_loop;
mod station;

use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use control_core::design::{ControllerPlan, DvrcDesign, build_walking_controller};
use serde::Serialize;
use sim_hal::WalkingPiezoSim;

pub use histogram::LatencyHistogram;
pub use lifecycle::{FaultReason, State};
pub use os::monotonic_ns;
pub use rt_loop::{Interval, OverrunPolicy, RtOutcome, RtParams, RtShared};
pub use station::{CycleSample, SensorLimits, Station, StationChange};

use crate::config::{Config, StageKind};
use crate::ipc::commands::Validator;
use crate::ipc::messages;
use crate::ipc::publisher::{self, IpcShared};
use notify::Notifier;

/// How `piezod run` was asked to run.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Stop after this long (wall time); `None`: until a signal.
    pub duration_s: Option<f64>,
    /// Refuse to run without SCHED_FIFO (and the other RT settings).
    pub require_rt: bool,
}

/// Everything checked and built before the loop may start.
#[derive(Debug)]
pub struct Prepared {
    pub plan: ControllerPlan,
    pub design: DvrcDesign,
    pub station: Station<WalkingPiezoSim>,
    pub rt: RtParams,
}

/// Validates the config completely and builds the loop (the work of
/// `check-config`, and the first half of `run`). Errors name the field.
pub fn prepare(cfg: &Config, require_rt: bool) -> Result<Prepared, String> {
    if cfg.stage == StageKind::Nanopositioner {
        return Err("stage = \"nanopositioner\": piezod does not run robust IIC yet; \
                    `piezoctl simulate --config FILE` runs it against the simulated axis"
            .into());
    }
    let d = &cfg.daemon;
    if !(1..=99).contains(&d.rt_priority) {
        return Err(format!("daemon.rt_priority = {} must lie in 1..=99", d.rt_priority));
    }
    if d.rt_stack_kib < 256 {
        return Err(format!("daemon.rt_stack_kib = {} must be at least 256", d.rt_stack_kib));
    }
    let (lo, hi) = (cfg.actuator.min_v, cfg.actuator.max_v);
    if !(lo..=hi).contains(&d.safe_v) {
        return Err(format!("daemon.safe_v = {} V lies outside the actuator limits [{lo}, {hi}] V", d.safe_v));
    }
    for (name, v) in [("daemon.stop_ramp_s", d.stop_ramp_s), ("daemon.summary_interval_s", d.summary_interval_s)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{name} = {v} must be finite and ≥ 0"));
        }
    }
    if !(d.encoder_jump_limit_nm.is_finite() && d.encoder_jump_limit_nm > 0.0) {
        return Err(format!("daemon.encoder_jump_limit_nm = {} must be > 0", d.encoder_jump_limit_nm));
    }
    if !cfg.reference.velocity_um_s.is_finite() {
        return Err(format!("reference.velocity_um_s = {} must be finite", cfg.reference.velocity_um_s));
    }
    let params = cfg.dvrc_design_params();
    let design = DvrcDesign::new(&params).map_err(|e| format!("design: {e}"))?;
    let velocity_nm_s = cfg.reference.velocity_um_s * 1e3;
    let kind = cfg.repetitive.controller;
    let (controller, plan) = build_walking_controller(&params, &design, &cfg.actuator, kind, velocity_nm_s)
        .map_err(|e| format!("controller {}: {e}", kind.name()))?;
    let fs = params.sample_rate_hz;
    let stage = WalkingPiezoSim::new(&cfg.sim, fs).map_err(|e| format!("simulator: {e}"))?;
    let limits = SensorLimits { encoder_jump_nm: d.encoder_jump_limit_nm, stuck_cycles: d.encoder_stuck_cycles };
    let station = Station::new(stage, controller, velocity_nm_s, fs, limits, d.safe_v);
    let rt = RtParams {
        period_ns: (1e9 / fs).round() as i64,
        priority: d.rt_priority,
        cpu: d.rt_cpu,
        // A quarter of the stack: more than the loop uses (≈ 50 KiB), with
        // room for unoptimised builds, whose frames of the prefault are larger.
        prefault_stack_bytes: d.rt_stack_kib * 1024 / 4,
        overrun_policy: d.overrun_policy,
        max_consecutive_overruns: d.max_consecutive_overruns,
        // Only the simulator exists as a backend so far: see RtParams.
        fault_on_overruns: require_rt,
        summary_cycles: ((d.summary_interval_s * fs).round() as u64).max(1),
        stop_ramp_cycles: (d.stop_ramp_s * fs).round() as u64,
        require_rt,
    };
    Ok(Prepared { plan, design, station, rt })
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
}

/// Runs the daemon until a signal, the duration, or the RT thread ends.
pub fn run(cfg: &Config, opts: &RunOptions) -> Result<RunReport, String> {
    let prepared = prepare(cfg, opts.require_rt)?;
    let controller = prepared.plan.kind.name();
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
    let Prepared { station, rt, plan, design } = prepared;
    let validator = Validator::new(
        cfg.dvrc_design_params(),
        design,
        plan.kind,
        plan.delay_range,
        cfg.actuator.max_leg_frequency_hz,
    )?;
    let ipc_handle = spawn_ipc(&cfg.daemon.instance, &shared, &ipc, validator)?;
    let rt_shared = Arc::clone(&shared);
    let rt_handle = std::thread::Builder::new()
        .name("piezod-rt".into())
        .stack_size(cfg.daemon.rt_stack_kib * 1024)
        .spawn(move || rt_loop::run(station, rt, rt_shared))
        .map_err(|e| format!("cannot start the RT thread: {e}"))?;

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
            let line = live_line(&i, fs);
            println!("{line}");
            notifier.send(&format!("STATUS={line}"));
            publish_status(&ipc, &shared, &i, last_fault.as_deref());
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
    })
}

/// Starts the IPC thread and waits until its services exist.
fn spawn_ipc(
    instance: &str,
    rt: &Arc<RtShared>,
    ipc: &Arc<IpcShared>,
    validator: Validator,
) -> Result<std::thread::JoinHandle<Result<(), String>>, String> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let (instance, rt, ipc) = (instance.to_owned(), Arc::clone(rt), Arc::clone(ipc));
    let handle = std::thread::Builder::new()
        .name("piezod-ipc".into())
        .spawn(move || publisher::run(&instance, &rt, &ipc, validator, ready_tx))
        .map_err(|e| format!("cannot start the IPC thread: {e}"))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(e),
        Err(_) => Err("the IPC thread ended before its services were up".into()),
    }
}

fn publish_status(ipc: &IpcShared, rt: &RtShared, i: &Interval, fault: Option<&str>) {
    if let Ok(mut s) = ipc.status.lock() {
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

/// The one-line live summary (also the systemd STATUS).
fn live_line(i: &Interval, fs: f64) -> String {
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
