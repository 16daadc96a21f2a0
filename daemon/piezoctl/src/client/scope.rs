//! `piezoctl scope`: once a second, the daemon's status line and a
//! terminal trace of the tracking error over that second — a sparkline of
//! the rms per slice, scaled to the second's largest — from the telemetry;
//! one trace per axis for a stage with several.

use std::time::{Duration, Instant};

use protocol::iox::{self, TransportError, node};
use protocol::messages::{Status, TelemetryBatch};

use super::deadline::Deadline;
use super::{Feed, Link, status_line, subscribe};
use crate::error::Error;

const NS_PER_S: i64 = 1_000_000_000;
const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];

/// One second of the error in `width` slices.
#[derive(Debug, Clone)]
pub struct Trace {
    sum_e2: Vec<f64>,
    count: Vec<u64>,
    max_abs_nm: f64,
}

impl Trace {
    fn new(width: usize) -> Self {
        Self { sum_e2: vec![0.0; width], count: vec![0; width], max_abs_nm: 0.0 }
    }

    /// `phase` ∈ [0, 1): where in the second the sample was taken.
    fn add(&mut self, phase: f64, e_nm: f64) {
        let i = ((phase * self.sum_e2.len() as f64) as usize).min(self.sum_e2.len() - 1);
        self.sum_e2[i] += e_nm * e_nm;
        self.count[i] += 1;
        self.max_abs_nm = self.max_abs_nm.max(e_nm.abs());
    }

    /// The sparkline, labelled; a slice without samples (lost or not yet sent) is blank.
    pub fn line(&self, label: &str) -> String {
        let rms: Vec<Option<f64>> =
            self.sum_e2.iter().zip(&self.count).map(|(s, &n)| (n > 0).then(|| (s / n as f64).sqrt())).collect();
        let top = rms.iter().flatten().fold(0.0_f64, |m, &v| m.max(v));
        let bars: String = rms
            .iter()
            .map(|r| match r {
                None => ' ',
                Some(_) if top <= 0.0 => BARS[0],
                Some(v) => BARS[((v / top) * (BARS.len() - 1) as f64).round() as usize],
            })
            .collect();
        format!("{label} |{bars}| slice rms up to {top:.2} nm, max |e| {:.2} nm", self.max_abs_nm)
    }
}

/// Longest the connection may take.
const CONNECT_DEADLINE: Duration = Duration::from_secs(10);

/// The daemon's status as it comes, from either side of a [`Link`].
enum Statuses {
    Local(iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, Status, ()>),
    /// A thread that asks for the next status (one a second) over and over.
    Remote(std::sync::mpsc::Receiver<Status>),
}

impl Statuses {
    fn latest(&mut self) -> Result<Option<Status>, TransportError> {
        let mut latest = None;
        match self {
            Statuses::Local(sub) => {
                while let Some(s) = sub.receive().map_err(|e| TransportError::new("status", e))? {
                    latest = Some(*s);
                }
            }
            Statuses::Remote(rx) => latest = rx.try_iter().last(),
        }
        Ok(latest)
    }
}

/// Prints status and trace each second for `duration` (`None`: until killed).
pub fn run(link: Link, instance: &str, duration: Option<Duration>, width: usize) -> Result<(), Error> {
    let connecting = Deadline::arm(CONNECT_DEADLINE, instance, matches!(link, Link::Remote(_)));
    let mut feed = Feed::<TelemetryBatch>::open(&link, instance, iox::TELEMETRY)?;
    let mut statuses = match link {
        Link::Local => {
            let node = node(instance)?;
            Statuses::Local(subscribe::<Status>(&node, instance, iox::STATUS)?)
        }
        Link::Remote(r) => {
            let (tx, rx) = std::sync::mpsc::channel();
            let name = instance.to_owned();
            std::thread::spawn(move || {
                while let Ok(s) = r.status(&name, Duration::from_secs(3)) {
                    if tx.send(s).is_err() {
                        break;
                    }
                }
            });
            Statuses::Remote(rx)
        }
    };
    drop(connecting);
    let start = Instant::now();
    let new = || [(); 3].map(|()| Trace::new(width.max(1)));
    let (mut latest, mut second_start_ns, mut traces) = (None::<Status>, None::<i64>, new());
    while duration.is_none_or(|d| start.elapsed() < d) {
        if let Some(s) = statuses.latest()? {
            latest = Some(s);
        }
        while let Some(b) = feed.next()? {
            for s in &b.samples[..(b.count as usize).min(b.samples.len())] {
                // Seconds of the loop's own clock (the samples' wake-up stamps).
                let t0 = *second_start_ns.get_or_insert(s.t_ns);
                if s.t_ns - t0 >= NS_PER_S {
                    let axes = latest.map_or(1, |st| st.axes.clamp(1, 3) as usize);
                    if let Some(st) = &latest {
                        crate::say!("{}", status_line(st));
                    }
                    for (trace, label) in
                        traces.iter().zip(if axes > 1 { ["x", "y", "z"] } else { ["e"; 3] }).take(axes)
                    {
                        crate::say!("{}", trace.line(label));
                    }
                    traces = new();
                    second_start_ns = Some(s.t_ns);
                }
                let t0 = second_start_ns.unwrap_or(s.t_ns);
                let phase = ((s.t_ns - t0) as f64 / NS_PER_S as f64).clamp(0.0, 1.0 - 1e-9);
                let errors = [s.e_nm, s.more_axes[0].e_nm, s.more_axes[1].e_nm];
                traces.iter_mut().zip(errors).for_each(|(t, e)| t.add(phase, e));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sparkline_scales_to_the_largest_slice_and_leaves_empty_ones_blank() {
        let mut t = Trace::new(4);
        t.add(0.1, 1.0);
        t.add(0.6, 4.0);
        t.add(0.9, -2.0);
        let line = t.line("e");
        assert!(line.starts_with("e |▃ █▅|"), "1/4 and 1/2 of the top, rounded to eighths: {line}");
        assert!(line.contains("max |e| 4.00 nm"), "{line}");
    }
}
