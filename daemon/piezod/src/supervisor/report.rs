//! What the supervisor says about a run: the live line (also systemd's
//! STATUS), the status the IPC thread publishes, and the final report.

use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use protocol::{Axis, messages};
use serde::Serialize;

use crate::config::Rate;
use crate::rt::Interval;
use crate::rt::on_target::OnTargetShared;
use crate::server::IpcShared;
use crate::stations::nanopositioner::IicStats;

/// The final report of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub instance: String,
    pub controller: &'static str,
    /// The HAL backend that drove the stage.
    pub backend: &'static str,
    /// "stopped" after a clean stop, "fault" when it ended in one.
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
    /// Protective limits the profile switched off.
    pub limits_off: Vec<String>,
    /// The outputs the device last confirmed (written and sent).
    pub final_volts: [f64; 4],
    /// The last cycles in a row whose safe outputs the device did not
    /// confirm; non-zero: `final_volts` is older than the end of the run.
    pub outputs_unconfirmed_cycles: u64,
    pub intervals_dropped: u64,
    /// Telemetry samples the ring could not take (the IPC thread fell behind).
    pub telemetry_dropped: u64,
    pub telemetry_batches: u64,
    /// Batches slow or dead subscribers had no room for (summed over them).
    pub subscriber_lost_batches: u64,
    /// Validated changes the RT thread applied.
    pub changes_applied: u64,
    /// Event records of the RT thread its ring had no room for.
    pub events_dropped: u64,
    /// The flight recorder's dumps written in this run.
    pub blackbox_dumps: Vec<String>,
    /// The first cycle the recorder lost (its writer fell behind), if any.
    pub blackbox_incomplete_from: Option<u64>,
    /// Nanopositioner: the learner's state, iterations and last trial's rms error.
    pub iic_state: Option<&'static str>,
    pub iic_iterations: Option<u64>,
    pub iic_trial_rms_nm: Option<f64>,
}

/// The learners' part of the live summary: x's, then each further axis's.
fn iic_line(axes: &[Arc<IicStats>]) -> String {
    let mut line = String::new();
    for (i, s) in axes.iter().enumerate() {
        let rms = s.trial_rms_nm();
        let rms = if rms.is_finite() && rms > 0.0 { format!(" trial rms {rms:.2} nm") } else { String::new() };
        let _ = match i {
            0 => write!(line, "IIC {} iteration {}{rms}", s.state().name(), s.iteration.load(Ordering::Relaxed)),
            _ => write!(line, "  {}: {}{rms}", Axis::ALL.get(i).map_or("?", |a| a.name()), s.state().name()),
        };
    }
    line
}

/// The status the IPC thread publishes next.
pub(super) fn publish_status(
    ipc: &IpcShared,
    telemetry_dropped: u64,
    i: &Interval,
    fault: Option<&str>,
    iic: &[Arc<IicStats>],
    on_target: &OnTargetShared,
) {
    if let Ok(mut s) = ipc.status.lock() {
        s.on_target = on_target.bits.load(Ordering::Relaxed);
        if let Some(st) = iic.first() {
            s.iic_state = st.state.load(Ordering::Relaxed);
            s.iic_iteration = st.iteration.load(Ordering::Relaxed);
            s.iic_trial_rms_nm = st.trial_rms_nm();
            s.iic_trial_samples = st.trial_samples.load(Ordering::Relaxed);
        }
        s.axes = iic.len().max(1) as u32;
        for (i, st) in iic.iter().skip(1).take(2).enumerate() {
            s.more_axes_iic_state[i] = st.state.load(Ordering::Relaxed);
            s.more_axes_trial_rms_nm[i] = st.trial_rms_nm();
        }
        s.sequence = s.sequence.wrapping_add(1);
        s.state = i.state as u32;
        s.cycles = i.cycles;
        s.overruns = i.overruns_total;
        s.telemetry_dropped = telemetry_dropped;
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
pub(super) fn live_line(i: &Interval, rate: Rate, iic: &[Arc<IicStats>], limits_off: &[String]) -> String {
    let mut s = format!("[{:>8.1} s] {:<8}", rate.time_s(i.cycles), i.state.name());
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
    if !iic.is_empty() {
        let _ = write!(s, "  {}", iic_line(iic));
    }
    if !limits_off.is_empty() {
        let _ = write!(s, "  LIMITS OFF: {}", limits_off.join("; "));
    }
    s
}

/// The final summary as text.
pub fn summary_text(r: &RunReport) -> String {
    let mut s = format!(
        "piezod {}: {} cycles ({:.2} s) of {} on {}, {}\n",
        r.instance, r.cycles, r.run_time_s, r.controller, r.backend, r.final_state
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
    if r.outputs_unconfirmed_cycles > 0 {
        let _ = writeln!(
            s,
            "  NOT CONFIRMED       for the last {} cycles: the device's own watchdog holds the outputs",
            r.outputs_unconfirmed_cycles
        );
    }
    if r.degraded.is_empty() {
        let _ = writeln!(s, "  real time           SCHED_FIFO, memory locked, DMA latency held");
    } else {
        let _ = writeln!(s, "  real time           DEGRADED: {}", r.degraded.join("; "));
    }
    if !r.limits_off.is_empty() {
        let _ = writeln!(s, "  limits switched off {}", r.limits_off.join("; "));
    }
    s
}
