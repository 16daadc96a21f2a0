//! The composition root of piezod: takes what [`assemble`](crate::assemble)
//! built, sets the process up for real time (memory lock, DMA latency,
//! signals), starts the RT, IPC and learner threads, and supervises them
//! from the main thread — systemd notify, the live line, the status, and the
//! RT thread's event records turned into `tracing` events — until a signal,
//! the duration, or the loop ends.

mod blackbox;
pub mod claim;
mod report;
pub mod signals;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use protocol::iox::{Place, TransportError};
use protocol::notify::Notifier;
use protocol::signals::StageShape;
use protocol::{Axis, State};

use crate::assemble::{self, NanopositionerParts, OpensNanopositioner, OpensWalking, Prepared, WalkingParts};
use crate::backends::StageJob;
use crate::blackbox::design;
use crate::blackbox::header::{Build, ProfileText};
use crate::config::{Common, NanopositionerProfile, WalkingProfile};
use crate::error::Error;
use crate::logging;
use crate::rt::{self, Interval, RtOutcome, RtParams, RtShared, RtStation};
use crate::server::{self, IpcShared, LearnerInbox, StageRequests, Steering, TriggerDesk, WaveDesk};
use crate::stations::nanopositioner::IicStats;
use crate::stations::{NanopositionerStage, WalkingStage};
use blackbox::Writer;
pub use report::{RunReport, summary_text};

/// How `piezod run` was asked to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Set by a stop signal ([`signals::install`]).
    pub term: Arc<AtomicBool>,
    /// The instance's lock and where this run's IPC lives, checked every
    /// second ([`claim::Claim::check`]).
    pub claim: Arc<claim::Claim>,
    /// Stop after the loop has run this long (wall time from its first
    /// cycle, seen to 10 ms); `None`: until a signal.
    pub duration_s: Option<f64>,
    /// Refuse to run without SCHED_FIFO (and the other RT settings).
    pub require_rt: bool,
}

/// What every stage's run shares: the profile, what runs, the options
/// (with the signal flag).
struct Run<'a> {
    common: &'a Common,
    controller: &'static str,
    backend: &'static str,
    opts: &'a RunOptions,
    process_degraded: Vec<String>,
    /// Protective limits the profile switched off (warned at start, in every status line).
    limits_off: Vec<String>,
    ipc: Arc<IpcShared>,
}

/// `piezod run` as a [`StageJob`]: the stage built on its backend and run
/// until a signal, the duration, or the RT thread ends.
#[derive(Debug, Clone, Copy)]
pub struct Runs<'a>(pub &'a RunOptions);

impl StageJob for Runs<'_> {
    type Output = RunReport;

    fn walking<B: OpensWalking>(self, p: &WalkingProfile, backend: &B) -> Result<RunReport, Error> {
        run_walking(p, assemble::prepare_walking(p, backend, self.0.require_rt)?, self.0)
    }

    fn nanopositioner<B: OpensNanopositioner>(
        self,
        p: &NanopositionerProfile,
        backend: &B,
    ) -> Result<RunReport, Error> {
        run_nanopositioner(p, assemble::prepare_nanopositioner(p, backend, self.0.require_rt)?, self.0)
    }
}

/// Runs the walking piezo until a signal, the duration, or the RT thread ends.
fn run_walking<S: WalkingStage + Send + 'static>(
    p: &WalkingProfile,
    prepared: Prepared<WalkingParts<S>>,
    opts: &RunOptions,
) -> Result<RunReport, Error> {
    let (run, parts, rt) = Run::set_up(&p.common, prepared, opts)?;
    run.walking(p, parts, rt)
}

/// Runs the nanopositioner until a signal, the duration, or the RT thread ends.
fn run_nanopositioner<S: NanopositionerStage + Send + 'static>(
    p: &NanopositionerProfile,
    prepared: Prepared<NanopositionerParts<S>>,
    opts: &RunOptions,
) -> Result<RunReport, Error> {
    let (run, parts, rt) = Run::set_up(&p.common, prepared, opts)?;
    run.nanopositioner(p, parts, rt)
}

impl<'a> Run<'a> {
    /// The process set up for real time, whichever the stage.
    fn set_up<P>(
        common: &'a Common,
        prepared: Prepared<P>,
        opts: &'a RunOptions,
    ) -> Result<(Self, P, RtParams), Error> {
        let Prepared { parts, rt, controller, backend } = prepared;
        for w in &common.warnings {
            tracing::warn!("protective limit switched off by the profile: {w}");
        }
        let mut process_degraded = Vec::new();
        if let Err(e) = rt::lock_memory() {
            process_degraded.push(e.to_string());
        }
        let _dma = rt::hold_dma_latency_zero().map_err(|e| process_degraded.push(e.to_string())).ok();
        if opts.require_rt && !process_degraded.is_empty() {
            return Err(Error::Setup(format!(
                "refusing to run without real-time settings (--require-rt): {}",
                process_degraded.join("; ")
            )));
        }
        let limits_off = common.warnings.clone();
        Ok((Run { common, controller, backend, opts, process_degraded, limits_off, ipc: IpcShared::new() }, parts, rt))
    }
}

impl Run<'_> {
    fn walking<S: WalkingStage + Send + 'static>(
        self,
        profile: &WalkingProfile,
        p: WalkingParts<S>,
        rt: RtParams,
    ) -> Result<RunReport, Error> {
        let c = self.common;
        let validator = assemble::walking_validator(profile, *p.design, &p.plan)?;
        let what = (self.controller, self.backend);
        let shape = StageShape { walking: true, axes: 1 };
        self.describe(&design::walking(profile), shape)?;
        let recorder = Writer::start(c, design::walking(profile), what, p.station.device_info(), &p.shared)?;
        let save = recorder.as_ref().map(Writer::save_requests);
        let steering = Steering::new(validator, Arc::clone(&p.shared), save, shape);
        self.ipc.announce(shape);
        let ipc = spawn_ipc(&c.daemon().instance, &self.opts.claim.place, &self.ipc, steering)?;
        let station = spawn_rt(*p.station, rt, &p.shared, c.daemon().rt_stack_kib * 1024)?;
        self.supervise(station, ipc, &p.shared, None, &[], recorder)
    }

    fn nanopositioner<S: NanopositionerStage + Send + 'static>(
        self,
        profile: &NanopositionerProfile,
        p: NanopositionerParts<S>,
        rt: RtParams,
    ) -> Result<RunReport, Error> {
        let c = self.common;
        let (requests, inbox) = std::sync::mpsc::sync_channel(8);
        let stop = Arc::new(AtomicBool::new(false));
        let learner = {
            let (learner, stop) = (p.learners, Arc::clone(&stop));
            std::thread::Builder::new()
                .name("piezod-iic".into())
                .spawn(move || learner.run(inbox, stop))
                .map_err(|e| Error::Setup(format!("cannot start the IIC learner: {e}")))?
        };
        let what = (self.controller, self.backend);
        let shape = StageShape { walking: false, axes: p.stats.len().max(1) };
        self.describe(&design::nanopositioner(profile), shape)?;
        let recorder = Writer::start(c, design::nanopositioner(profile), what, p.station.device_info(), &p.shared)?;
        let save = recorder.as_ref().map(Writer::save_requests);
        let waves = WaveDesk::new(profile.iic.clone(), c.rate.hz());
        let triggers = TriggerDesk::new(c.rate.hz(), p.station.device_info().output_lines);
        let learners = LearnerInbox { learners: requests, waves, triggers };
        let inbox = Steering::new(learners, Arc::clone(&p.shared), save, shape);
        self.ipc.announce(shape);
        let ipc = spawn_ipc(&c.daemon().instance, &self.opts.claim.place, &self.ipc, inbox)?;
        let station = spawn_rt(*p.station, rt, &p.shared, c.daemon().rt_stack_kib * 1024)?;
        self.supervise(station, ipc, &p.shared, Some((learner, stop)), &p.stats, recorder)
    }

    /// What this run says of itself to the tools on its host (the data
    /// recorder's files carry it): the build, the profile as it runs, the design.
    fn describe(&self, design: &serde_json::Value, shape: StageShape) -> Result<(), Error> {
        let c = self.common;
        let run = serde_json::json!({
            "instance": c.daemon().instance,
            "pid": std::process::id(),
            // The kernel's name for this host: a recording made through a
            // bridge names the daemon's host, not the tool's.
            "host": std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_owned()).unwrap_or_default(),
            "controller": self.controller,
            "backend": self.backend,
            "sample_rate_hz": c.rate.hz(),
            "axes": shape.axes,
            "build": Build::this(),
            "profile": ProfileText::of(&c.file),
            "design": design,
        });
        self.opts.claim.describe(&run.to_string())
    }

    /// The main thread's loop: every 10 ms until the RT thread ends.
    fn supervise<C>(
        self,
        rt_handle: JoinHandle<RtOutcome>,
        ipc_handle: JoinHandle<Result<(), TransportError>>,
        shared: &RtShared<C>,
        learner: Option<(JoinHandle<()>, Arc<AtomicBool>)>,
        iic: &[Arc<IicStats>],
        recorder: Option<Writer>,
    ) -> Result<RunReport, Error> {
        let (c, rate) = (self.common, self.common.rate);
        let instance = c.daemon().instance.as_str();
        let notifier = Notifier::from_env();
        // When the loop was first seen cycling: the duration counts from there.
        let mut started: Option<Instant> = None;
        let mut ready_sent = false;
        // The live line of an interval before READY=1: systemd hears it after.
        let mut unsent_status: Option<String> = None;
        let mut last_ping = Instant::now();
        let mut last_pinged_cycles = 0;
        let mut last_interval: Option<Interval> = None;
        let mut last_fault: Option<String> = None;
        let mut events = logging::RtEventLog::new(instance, rate);
        if let Some(w) = &recorder {
            events = events.with_fault_dumps(w.fault_dumps());
        }
        let mut learner_states = vec![None; iic.len()];
        let mut last_claim_check = Instant::now();
        let mut claim_lost = None;
        while !rt_handle.is_finished() {
            std::thread::sleep(Duration::from_millis(10));
            if started.is_none() && shared.cycles.load(Ordering::Acquire) > 0 {
                started = Some(Instant::now());
            }
            let elapsed_s = started.map_or(0.0, |t| t.elapsed().as_secs_f64());
            let stop_due =
                self.opts.term.load(Ordering::Relaxed) || self.opts.duration_s.is_some_and(|d| elapsed_s >= d);
            if stop_due && !shared.stop.swap(true, Ordering::AcqRel) {
                tracing::info!(instance, "stopping: outputs ramp to daemon.safe_v = {} V", c.daemon().safe_v);
                notifier.send("STOPPING=1");
            }
            // Ready once the status clients are given says the loop runs
            // (published after its first interval), not before: whoever
            // waits for READY may ask the status at once.
            let published = State::try_from(self.ipc.published_state.load(Ordering::Acquire));
            let serving = matches!(published, Ok(State::Active | State::Fault | State::Stopping));
            if !ready_sent && serving {
                ready_sent = true;
                notifier.send("READY=1");
                if let Some(line) = unsent_status.take() {
                    notifier.send(&format!("STATUS={line}"));
                }
            }
            if let Some(fault) = events.drain(&shared.events, c.daemon().safe_v) {
                last_fault = Some(fault);
            }
            for (axis, (st, seen)) in iic.iter().zip(&mut learner_states).enumerate() {
                if *seen != Some(st.state()) {
                    *seen = Some(st.state());
                    log_learner(instance, axis, st);
                }
            }
            while let Some(i) = shared.intervals.pop() {
                // The RT thread recorded a fault before the interval that
                // shows it: drained after the pop, the status has its reason.
                if let Some(fault) = events.drain(&shared.events, c.daemon().safe_v) {
                    last_fault = Some(fault);
                }
                let line = report::live_line(&i, rate, iic, &self.limits_off);
                crate::console::line(&line);
                if ready_sent {
                    notifier.send(&format!("STATUS={line}"));
                } else {
                    unsent_status = Some(line);
                }
                let dropped = shared.telemetry_dropped.load(Ordering::Relaxed);
                report::publish_status(&self.ipc, dropped, &i, last_fault.as_deref(), iic, &shared.on_target);
                last_interval = Some(i);
            }
            if last_claim_check.elapsed() >= Duration::from_secs(1) {
                last_claim_check = Instant::now();
                match self.opts.claim.check() {
                    Ok(None) => {}
                    Ok(Some(repaired)) => tracing::warn!(instance, "{repaired}"),
                    Err(lost) if claim_lost.is_none() => {
                        tracing::error!(instance, "{lost}");
                        shared.stop.store(true, Ordering::Release);
                        claim_lost = Some(lost);
                    }
                    Err(_) => {}
                }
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
        let outcome = rt_handle.join().map_err(|_| Error::Setup("the RT thread panicked".into()))?;
        events.drain(&shared.events, c.daemon().safe_v);
        let dumps = recorder.map(|w| w.finish(outcome.fault.is_some())).unwrap_or_default();
        if let Some((handle, stop)) = learner {
            stop.store(true, Ordering::Release);
            let _ = handle.join();
        }
        self.ipc.stop.store(true, Ordering::Release);
        if let Ok(Err(e)) = ipc_handle.join() {
            tracing::error!(instance, error = %e, "the IPC thread failed");
        }
        if outcome.refused {
            return Err(Error::Setup(format!(
                "refusing to run without real-time scheduling (--require-rt): {}",
                outcome.degraded.join("; ")
            )));
        }
        if let Some(reason) = outcome.start_failed {
            return Err(Error::Setup(format!("the stage did not start on the RT thread: {reason}")));
        }
        let mut degraded = self.process_degraded;
        degraded.extend(outcome.degraded.iter().cloned());
        degraded.extend(claim_lost);
        let final_state = match shared.state() {
            State::Stopping if outcome.fault.is_none() => "stopped",
            s => s.name(),
        };
        Ok(RunReport {
            instance: instance.to_owned(),
            controller: self.controller,
            backend: self.backend,
            final_state,
            // The last fault's message, with its dump's path when it has one.
            fault: outcome.fault.map(|f| {
                let text = f.to_string();
                last_fault.filter(|m| m.starts_with(&text)).unwrap_or(text)
            }),
            faults_cleared: outcome.faults_cleared,
            cycles: outcome.cycles,
            run_time_s: rate.time_s(outcome.cycles),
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
            limits_off: self.limits_off,
            final_volts: outcome.final_volts,
            outputs_unconfirmed_cycles: outcome.unconfirmed_cycles,
            intervals_dropped: shared.intervals_dropped.load(Ordering::Relaxed),
            telemetry_dropped: shared.telemetry_dropped.load(Ordering::Relaxed),
            telemetry_batches: self.ipc.batches.load(Ordering::Relaxed),
            subscriber_lost_batches: self.ipc.subscriber_lost.load(Ordering::Relaxed),
            changes_applied: shared.changes_applied.load(Ordering::Acquire),
            events_dropped: shared.events.dropped(),
            iic_state: iic.first().map(|s| s.state().name()),
            iic_iterations: iic.first().map(|s| s.iteration.load(Ordering::Relaxed)),
            iic_trial_rms_nm: iic.first().map(|s| s.trial_rms_nm()),
            blackbox_dumps: dumps.iter().map(|p| p.display().to_string()).collect(),
            blackbox_incomplete_from: shared.blackbox.incomplete_from(),
        })
    }
}

fn log_learner(instance: &str, axis: usize, iic: &IicStats) {
    let iteration = iic.iteration.load(Ordering::Relaxed);
    let axis = Axis::try_from(axis as u32).map_or("?", Axis::name);
    tracing::info!(instance, axis, learner = iic.state().name(), iteration, "IIC learner state");
}

/// Starts the RT thread with its own stack size.
fn spawn_rt<T: RtStation + Send + 'static>(
    station: T,
    rt: RtParams,
    shared: &Arc<RtShared<T::Change>>,
    stack_bytes: usize,
) -> Result<JoinHandle<RtOutcome>, Error> {
    let shared = Arc::clone(shared);
    std::thread::Builder::new()
        .name("piezod-rt".into())
        .stack_size(stack_bytes)
        .spawn(move || rt::run(station, rt, shared))
        .map_err(|e| Error::Setup(format!("cannot start the RT thread: {e}")))
}

/// Starts the IPC thread and waits until its services exist.
/// Longest the iceoryx2 services may take to come up.
const IPC_SETUP_TIMEOUT: Duration = Duration::from_secs(10);

fn spawn_ipc<S: StageRequests + 'static>(
    instance: &str,
    place: &Place,
    ipc: &Arc<IpcShared>,
    steering: Steering<S>,
) -> Result<JoinHandle<Result<(), TransportError>>, Error> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let (instance, place, rt, ipc) = (instance.to_owned(), place.clone(), steering.shared(), Arc::clone(ipc));
    let handle = std::thread::Builder::new()
        .name("piezod-ipc".into())
        .spawn(move || server::run(&instance, &place, &rt, &ipc, steering, ready_tx))
        .map_err(|e| Error::Setup(format!("cannot start the IPC thread: {e}")))?;
    // Bounded: shared memory another process damaged must not hang the
    // start (the IPC thread is left behind; the process ends with the error).
    match ready_rx.recv_timeout(IPC_SETUP_TIMEOUT) {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(e.into()),
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Err(Error::Setup(format!(
            "the IPC services did not come up within {IPC_SETUP_TIMEOUT:?} (damaged iceoryx2 files? see deploy/SECURITY.md)"
        ))),
        Err(_) => Err(Error::Setup("the IPC thread ended before its services were up".into())),
    }
}
