//! A status as the tools show it: one line for people ([`status_line`]),
//! or the fields for programs ([`StatusView`], `piezoctl status --json`).

use protocol::messages::{Status, text};
use protocol::{Axis, LearnerState, State};
use serde::Serialize;

/// `piezoctl status --json`: the status's fields under their own names
/// (numbers for the enums, as on the wire), the fault's text and the line.
#[derive(Debug, Clone, Serialize)]
pub struct StatusView {
    pub instance: String,
    pub state: u32,
    pub cycles: u64,
    pub rms_error_nm: f64,
    pub overruns: u64,
    pub telemetry_dropped: u64,
    pub subscribers: u64,
    pub subscriber_lost_batches: u64,
    pub iic_state: u32,
    pub iic_iteration: u64,
    pub iic_trial_rms_nm: f64,
    pub iic_trial_samples: u64,
    pub axes: u32,
    pub more_axes_iic_state: [u32; 2],
    pub more_axes_trial_rms_nm: [f64; 2],
    /// The axes on target at the status's second (`x`, `y`, `z`).
    pub on_target: Vec<&'static str>,
    pub fault: String,
    pub line: String,
}

impl StatusView {
    pub fn new(instance: &str, s: &Status) -> Self {
        Self {
            instance: instance.to_owned(),
            state: s.state,
            cycles: s.cycles,
            rms_error_nm: s.rms_error_nm,
            overruns: s.overruns,
            telemetry_dropped: s.telemetry_dropped,
            subscribers: s.subscribers,
            subscriber_lost_batches: s.subscriber_lost_batches,
            iic_state: s.iic_state,
            iic_iteration: s.iic_iteration,
            iic_trial_rms_nm: s.iic_trial_rms_nm,
            iic_trial_samples: s.iic_trial_samples,
            axes: s.axes,
            more_axes_iic_state: s.more_axes_iic_state,
            more_axes_trial_rms_nm: s.more_axes_trial_rms_nm,
            on_target: Axis::ALL.iter().filter(|a| s.on_target >> a.index() & 1 == 1).map(|a| a.name()).collect(),
            fault: text(&s.fault),
            line: status_line(s),
        }
    }
}

pub fn status_line(s: &Status) -> String {
    let fault = text(&s.fault);
    let iic = if s.iic_trial_samples > 0 {
        format!(
            " IIC {} iteration {} trial rms {:.2} nm (N = {})",
            LearnerState::try_from(s.iic_state).map_or("?", LearnerState::name),
            s.iic_iteration,
            s.iic_trial_rms_nm,
            s.iic_trial_samples
        )
    } else {
        String::new()
    };
    let more: String = (1..s.axes.min(3) as usize)
        .map(|i| {
            let state = LearnerState::try_from(s.more_axes_iic_state[i - 1]).map_or("?", LearnerState::name);
            let name = Axis::ALL.get(i).map_or("?", |a| a.name());
            format!(" {name}: {state} trial rms {:.2} nm", s.more_axes_trial_rms_nm[i - 1])
        })
        .collect();
    let iic = iic + &more;
    let delay = if s.delay_max > 0 { format!(" N {}–{}", s.delay_min, s.delay_max) } else { String::new() };
    format!(
        "{} cycles {} rms {:.2} nm{delay} overruns {} wake p99 {:.0} µs max {:.0} µs telemetry batches {} dropped {} subscribers {} (lost {} batches){iic}{}",
        State::try_from(s.state).map_or("?", State::name),
        s.cycles,
        s.rms_error_nm,
        s.overruns,
        s.wake_p99_us,
        s.wake_max_us,
        s.telemetry_batches,
        s.telemetry_dropped,
        s.subscribers,
        s.subscriber_lost_batches,
        if fault.is_empty() { String::new() } else { format!(" FAULT: {fault}") }
    )
}
