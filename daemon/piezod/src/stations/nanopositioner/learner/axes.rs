//! The learners of a station's axes, run together: one [`Learner`] per
//! axis, the requests routed by axis, and the identification taken one
//! axis at a time. An axis's PRBS experiment is valid only while the
//! others hold still — their motion would reach its sensor through the
//! coupling and bias G_m on exactly the bins that learn — so x identifies
//! first while y and z rest, then y, then z; meanwhile every resting axis
//! records what the exciting one does to it (a [`super::Coupling`]). When the
//! last axis has its model, all start learning at the same trial boundary.
//! With one axis this is the single learner as before.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::time::Duration;

use protocol::{Axis, LearnerState, NanopositionerRequest, Reject, Rejection};

use super::{IicRequest, Learner, LearnerOrder};

/// Every axis's learner (x first).
#[derive(Debug)]
pub struct Learners {
    axes: Vec<Learner>,
    /// The axis whose identification runs, while the sequence runs.
    identifying: Option<usize>,
}

const POLL: Duration = Duration::from_millis(1);

impl Learners {
    /// `axes` in the station's order, x first.
    pub fn new(mut axes: Vec<Learner>) -> Self {
        let several = axes.len() > 1;
        axes.iter_mut().for_each(|l| l.hold = several);
        Self { axes, identifying: None }
    }

    pub fn axes(&self) -> &[Learner] {
        &self.axes
    }

    pub fn axes_mut(&mut self) -> &mut [Learner] {
        &mut self.axes
    }

    /// Hands the RT thread every axis's capture buffers and starts the
    /// identification of the first.
    pub fn start(&mut self) {
        self.axes.iter_mut().for_each(Learner::hand_spares);
        self.identify_from(0);
    }

    /// One pass: what the RT thread handed back to every axis, the next
    /// step of the identification sequence, then the waiting requests.
    /// Never blocks.
    pub fn poll(&mut self, requests: &Receiver<IicRequest>) {
        self.axes.iter_mut().for_each(Learner::poll_link);
        self.advance();
        while let Ok(r) = requests.try_recv() {
            let answer = match &r.order {
                LearnerOrder::Request(request) => self.request(r.axis, request),
                LearnerOrder::PlayWave(wave) => self.play_wave(wave),
                LearnerOrder::StopWave => self.stop_wave(),
            };
            let _ = r.reply.send(answer);
        }
    }

    /// The learner thread: [`start`](Self::start), then [`poll`](Self::poll)
    /// every millisecond until `stop`.
    pub fn run(mut self, requests: Receiver<IicRequest>, stop: Arc<AtomicBool>) {
        self.start();
        while !stop.load(Ordering::Acquire) {
            self.poll(&requests);
            std::thread::sleep(POLL);
        }
    }

    /// |this axis / `from`'s motion| in dB at the bin nearest `f_hz`: the
    /// measured path divided by `from`'s own response to its feed-forward
    /// (its G_m). `None` before both were measured, or on a bin `from`'s
    /// identification left out.
    pub fn coupling_db(&self, to: Axis, from: Axis, f_hz: f64) -> Option<f64> {
        let find = |a: Axis| self.axes.iter().find(|l| l.axis() == a);
        let c = find(to)?.couplings().iter().rev().find(|c| c.from == from)?;
        let g_m = &find(from)?.identification()?.g_m;
        let bin_hz = c.freqs_hz.get(1)?;
        let k = (f_hz / bin_hz).round() as usize;
        let (t, g) = (c.nm_per_v.get(k)?, g_m.get(k)?);
        (g.norm() > 0.0).then(|| 20.0 * (t.norm() / g.norm()).log10())
    }

    /// The axis whose identification runs, while the sequence runs.
    pub(super) fn identifying(&self) -> Option<usize> {
        self.identifying
    }

    /// Every axis identifies again, in turn, from x.
    pub(super) fn identify_all(&mut self) {
        self.identify_from(0);
    }

    /// Axis `i` identifies; every other axis rests and records what it does.
    fn identify_from(&mut self, i: usize) {
        let Some(exciting) = self.axes.get(i) else { return };
        let (from, excitation) = (exciting.axis(), exciting.excitation());
        for (j, l) in self.axes.iter_mut().enumerate() {
            if j == i {
                l.identify();
            } else {
                l.rest();
                if let Some(x) = &excitation {
                    l.record_coupling(from, x.clone());
                }
            }
        }
        self.identifying = Some(i);
    }

    /// Once every acquisition of the running turn is back: the next axis's
    /// turn, or, after the last, learning on every axis. A failed
    /// identification ends the sequence (its learner is halted; a reset
    /// starts it over).
    fn advance(&mut self) {
        let Some(i) = self.identifying else { return };
        if self.axes.iter().any(Learner::acquiring) {
            return;
        }
        let failed = self.axes[i].identification().is_none() || self.axes[i].state() == LearnerState::Halted;
        if failed {
            self.identifying = None;
        } else if i + 1 < self.axes.len() {
            self.identify_from(i + 1);
        } else {
            self.identifying = None;
            if self.axes.len() > 1 {
                self.report_couplings();
                self.axes.iter_mut().for_each(Learner::begin_learning);
            }
        }
    }

    fn report_couplings(&self) {
        let x = &self.axes[0];
        let mode_hz = x.p.trial.reference_frequency_hz * (850.0 / x.p.trial.reference_frequency_hz).round();
        for to in self.axes.iter().skip(1).map(Learner::axis) {
            let at_mode = self.coupling_db(to, Axis::X, mode_hz);
            tracing::info!(to = %to, at_hz = mode_hz, db = ?at_mode, "IIC: coupling from x measured");
        }
    }

    /// Routes a request to its axis; what a station of several axes cannot
    /// take (another trial: the raster's lines are one x period each) or
    /// cannot take yet (while the axes identify in turn) is refused here.
    fn request(&mut self, axis: Axis, r: &NanopositionerRequest) -> Result<String, Rejection> {
        let names: Vec<&str> = self.axes.iter().map(|l| l.axis().name()).collect();
        let Some(i) = self.axes.iter().position(|l| l.axis() == axis) else {
            return Err(Rejection::new(
                Reject::NotApplicable,
                format!("this stage has no {axis} axis (it controls {})", names.join(", ")),
            ));
        };
        if self.axes.len() > 1 {
            let l = &self.axes[i];
            let na = |why: String| Err(Rejection::new(Reject::NotApplicable, why));
            match *r {
                NanopositionerRequest::Trial { .. } => {
                    return na(
                        "a raster keeps its trial: two images of iic.y.raster.lines lines, one per x period".into()
                    );
                }
                NanopositionerRequest::Triangle { frequency_hz: Some(f), .. } if f != l.reference.frequency_hz => {
                    return na("a raster keeps x's period: its lines are one x period each".into());
                }
                NanopositionerRequest::Triangle { .. } if axis != Axis::X => {
                    return na(format!(
                        "{axis} follows the raster (its lines and pitch are the profile's), not a triangle"
                    ));
                }
                NanopositionerRequest::Reset if l.identification().is_none() => {
                    self.identify_from(0);
                    return Ok("accepted: identifying every axis in turn, the others held still".into());
                }
                NanopositionerRequest::Learning { .. } => {}
                _ if self.identifying.is_some() => {
                    return Err(Rejection::new(
                        Reject::Busy,
                        format!(
                            "the axes identify in turn (now {}): retry when they learn",
                            names[self.identifying.unwrap_or(0)]
                        ),
                    ));
                }
                _ => {}
            }
        }
        self.axes[i].request(r)
    }
}
