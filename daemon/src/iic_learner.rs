//! The learner thread of a nanopositioner profile: everything of robust IIC
//! that is not per-sample. It identifies G_m from a PRBS trial recording,
//! then turns each measured trial's error into the next feed-forward
//! (`U ← φ(U + ρ G_m⁻¹ E)`, with the tuner watching every bin), and it
//! validates and carries out the IIC commands. It talks to the RT thread
//! only through the [`IicLink`]: whole buffers, swapped, never shared.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::time::Duration;

use control_core::C64;
use control_core::design::DiscreteTf;
use control_core::iic::{FeedbackControllerParams, IicError, IicUpdater, Tuner, UpdateOutcome, identify, triangle_nm};

use crate::config::{IicConfig, trial_samples};
use crate::ipc::messages::*;
use crate::runtime::{FeedbackCoefficients, FromRt, IicLink, MAX_FEEDBACK_SECTIONS, ToRt};

/// A command for the learner and where its answer goes.
#[derive(Debug)]
pub struct IicRequest {
    pub command: Box<Command>,
    pub reply: SyncSender<CommandReply>,
}

/// What the learner is doing, as `IicStats::state` holds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum LearnerState {
    Identifying = 0,
    Learning = 1,
    /// Learning switched off by command: the feed-forward stays as it is.
    Off = 2,
    /// A diverging iteration was rolled back, or identification failed:
    /// new gains (or a reset) resume.
    Halted = 3,
}

impl LearnerState {
    pub fn name(v: u32) -> &'static str {
        ["identifying", "learning", "off", "halted"].get(v as usize).copied().unwrap_or("?")
    }
}

/// The learner's figures for the status message and the live summary.
#[derive(Debug, Default)]
pub struct IicStats {
    pub state: AtomicU32,
    pub iteration: AtomicU64,
    /// rms of the last measured trial's error (f64 bits).
    pub trial_rms_bits: AtomicU64,
    pub trial_samples: AtomicU64,
}

impl IicStats {
    pub fn trial_rms_nm(&self) -> f64 {
        f64::from_bits(self.trial_rms_bits.load(Ordering::Relaxed))
    }
}

/// Everything fixed at start.
#[derive(Debug, Clone)]
pub struct LearnerParams {
    pub iic: IicConfig,
    pub sample_rate_hz: f64,
    pub cfb: DiscreteTf,
    /// Length of every buffer exchanged with the RT thread.
    pub capacity: usize,
}

/// The reference as the user defined it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reference {
    frequency_hz: f64,
    periods: usize,
    amplitude_nm: f64,
    offset_nm: f64,
}

#[derive(Debug)]
struct Learning {
    updater: IicUpdater,
    tuner: Tuner,
    g_m: Vec<C64>,
    /// The identified plant Ĥ, for a new G_m when C_fb changes.
    h: Vec<C64>,
}

type Rejection = (u32, String);

#[derive(Debug)]
pub struct Learner {
    p: LearnerParams,
    link: Arc<IicLink>,
    stats: Arc<IicStats>,
    pool: Vec<Vec<f64>>,
    generation: u64,
    reference: Reference,
    n: usize,
    learning: Option<Learning>,
    enabled: bool,
    /// C_fb as the RT thread runs it (or will from the next boundary).
    feedback: FeedbackControllerParams,
    cfb: DiscreteTf,
}

/// Capture buffers in circulation between the two threads.
const SPARES: usize = 2;
/// Buffers the learner keeps for reuse.
const POOL_LIMIT: usize = 16;
const POLL: Duration = Duration::from_millis(1);

impl Learner {
    pub fn new(p: LearnerParams, link: Arc<IicLink>, stats: Arc<IicStats>) -> Result<Self, String> {
        let c = &p.iic;
        let reference = Reference {
            frequency_hz: c.reference_frequency_hz,
            periods: c.periods_per_trial,
            amplitude_nm: c.amplitude_nm,
            offset_nm: c.offset_nm,
        };
        let n = trial_samples(p.sample_rate_hz, reference.frequency_hz, reference.periods)?;
        let (feedback, cfb) = (p.iic.feedback.clone(), p.cfb.clone());
        let me = Self {
            p,
            link,
            stats,
            pool: Vec::new(),
            generation: 0,
            reference,
            n,
            learning: None,
            enabled: true,
            feedback,
            cfb,
        };
        me.check_reference(&reference, n).map_err(|(_, why)| why)?;
        Ok(me)
    }

    /// Runs until `stop`, answering `requests` between buffers.
    pub fn run(mut self, requests: Receiver<IicRequest>, stop: Arc<AtomicBool>) {
        for _ in 0..SPARES {
            let spare = self.buffer();
            self.send(ToRt::Spare(spare));
        }
        self.identify();
        let mut leaked = 0;
        while !stop.load(Ordering::Acquire) {
            let now_leaked = self.link.leaked.load(Ordering::Relaxed);
            if now_leaked > leaked {
                eprintln!("piezod: the RT thread leaked {now_leaked} IIC buffers: its return queue was full");
                leaked = now_leaked;
            }
            while let Some(m) = self.link.from_rt.pop() {
                self.receive(m);
            }
            while let Ok(r) = requests.try_recv() {
                let reply = match self.command(&r.command) {
                    Ok(text) => CommandReply::new(true, 0, &text),
                    Err((code, why)) => CommandReply::new(false, code, &why),
                };
                let _ = r.reply.send(reply);
            }
            std::thread::sleep(POLL);
        }
    }

    fn buffer(&mut self) -> Vec<f64> {
        self.pool.pop().unwrap_or_else(|| vec![0.0; self.p.capacity])
    }

    fn buffer_from(&mut self, data: &[f64]) -> Vec<f64> {
        let mut b = self.buffer();
        b[..data.len()].copy_from_slice(data);
        b[data.len()..].fill(0.0);
        b
    }

    fn recycle(&mut self, b: Vec<f64>) {
        if b.len() == self.p.capacity && self.pool.len() < POOL_LIMIT {
            self.pool.push(b);
        }
    }

    /// Spares and recordings: the RT thread takes every message at its next
    /// cycle, so the queue fills only while it holds a fault, and commands
    /// are refused before that (`command`).
    fn send(&self, m: ToRt) {
        let _ = self.link.to_rt.push(m);
    }

    /// A load of the next generation; the generation advances only if the
    /// RT thread will see it, so its captures keep matching.
    fn send_load(
        &mut self,
        feedforward: Vec<f64>,
        reference: Option<Vec<f64>>,
        feedback: Option<FeedbackCoefficients>,
        trial_samples: usize,
    ) -> bool {
        let generation = self.generation + 1;
        match self.link.to_rt.push(ToRt::Load { feedforward, reference, feedback, trial_samples, generation }) {
            Ok(()) => {
                self.generation = generation;
                self.stats.trial_samples.store(trial_samples as u64, Ordering::Relaxed);
                true
            }
            Err(ToRt::Load { feedforward, reference, .. }) => {
                eprintln!("piezod: the RT thread takes no IIC buffers (in Fault?): load dropped");
                self.recycle(feedforward);
                reference.into_iter().for_each(|r| self.recycle(r));
                false
            }
            Err(_) => false,
        }
    }

    fn set_state(&self, s: LearnerState) {
        self.stats.state.store(s as u32, Ordering::Relaxed);
        self.link.identifying.store(s == LearnerState::Identifying, Ordering::Relaxed);
        self.link.learning_off.store(s == LearnerState::Off, Ordering::Relaxed);
    }

    /// Plays `feedforward` (of `self.n` samples) from the next trial boundary.
    fn load(&mut self, feedforward: &[f64], with_reference: bool) {
        let ff = self.buffer_from(feedforward);
        let reference = with_reference.then(|| {
            let r = reference_nm(&self.reference, self.n, self.p.sample_rate_hz);
            self.buffer_from(&r)
        });
        self.send_load(ff, reference, None, self.n);
    }

    /// Starts an identification: the PRBS around the centre, recorded after
    /// one settling trial.
    fn identify(&mut self) {
        self.learning = None;
        self.set_state(LearnerState::Identifying);
        let n = self.n;
        let excitation = match self.p.iic.excitation_v(n) {
            Ok(x) => x,
            Err(e) => return self.halt(&e),
        };
        let still = Reference { amplitude_nm: 0.0, ..self.reference };
        let ff = self.buffer_from(&excitation);
        let r = self.buffer_from(&reference_nm(&still, n, self.p.sample_rate_hz));
        self.send_load(ff, Some(r), None, n);
        let samples = self.p.iic.identification_trials * n;
        self.send(ToRt::Record { u: vec![0.0; samples], y: vec![0.0; samples], skip_trials: 1 });
    }

    fn halt(&self, why: &str) {
        eprintln!("piezod: IIC halted: {why}");
        self.set_state(LearnerState::Halted);
    }

    fn receive(&mut self, m: FromRt) {
        match m {
            FromRt::Recorded { u, y } => self.identified(&u, &y),
            FromRt::Captured { error, trial_samples, generation } => {
                if generation == self.generation && trial_samples == self.n {
                    self.learn(&error[..trial_samples]);
                }
                self.send(ToRt::Spare(error));
            }
            FromRt::Spent(b) => self.recycle(b),
            FromRt::Refused { feedforward, reference, reason } => {
                eprintln!("piezod: the RT thread refused an IIC load: {reason}");
                self.recycle(feedforward);
                if let Some(r) = reference {
                    self.recycle(r);
                }
            }
        }
    }

    fn identified(&mut self, u: &[f64], y: &[f64]) {
        let ident = match identify(u, y, &self.cfb, self.n, self.p.iic.min_coherence) {
            Ok(i) => i,
            Err(e) => return self.halt(&format!("identification failed: {e}; `piezoctl set iic-reset` retries")),
        };
        let (bins, unusable) = (ident.g_m.len(), ident.unusable.len());
        match self.relearn(ident.g_m, ident.h) {
            Ok(()) => {
                eprintln!("piezod: IIC identified G_m on {bins} bins ({unusable} unusable); learning on the triangle")
            }
            Err((_, why)) => self.halt(&format!("learning gains: {why}")),
        }
    }

    fn learn(&mut self, error: &[f64]) {
        let rms = control_core::rms(error);
        self.stats.trial_rms_bits.store(rms.to_bits(), Ordering::Relaxed);
        let auto_tune = self.p.iic.auto_tune;
        let Some(l) = self.learning.as_mut().filter(|_| self.enabled) else { return };
        if l.updater.halted() {
            return;
        }
        let outcome = l.updater.update(error);
        if let Ok(UpdateOutcome::Updated { .. }) = outcome {
            if auto_tune && l.tuner.observe(l.updater.error_spectrum()) {
                // The tuner's gains are valid by construction; a refusal keeps the old ones.
                let _ = l.updater.set_gains(l.tuner.rho(), l.tuner.phi());
            }
            self.stats.iteration.fetch_add(1, Ordering::Relaxed);
        }
        let ff = l.updater.feedforward().to_vec();
        match outcome {
            Ok(UpdateOutcome::Updated { .. }) => {}
            Ok(UpdateOutcome::RolledBack { error_rms_nm, best_rms_nm }) => self.halt(&format!(
                "error {error_rms_nm:.2} nm rms grew beyond {}× the best {best_rms_nm:.2} nm: rolled back to the best feed-forward; set new ρ/φ to resume",
                self.p.iic.divergence_factor
            )),
            Err(e) => return self.halt(&format!("update: {e}")),
        }
        self.load(&ff, false);
    }

    /// Validates and carries out one command; the text of an acceptance.
    fn command(&mut self, c: &Command) -> Result<String, Rejection> {
        c.check()?;
        if 2 * self.link.to_rt.len() > self.link.to_rt.capacity() {
            return Err((REJECT_BUSY, "the loop is not taking changes (in Fault?): clear the fault first".into()));
        }
        let applied = "accepted: takes effect at the next trial boundary".to_string();
        match c.kind {
            CMD_IIC_LEARNING => {
                self.enabled = c.args[0] != 0.0;
                if self.learning.is_some() {
                    self.set_state(if self.enabled { LearnerState::Learning } else { LearnerState::Off });
                }
                Ok(format!("accepted: learning {}", if self.enabled { "on" } else { "off" }))
            }
            CMD_IIC_RESET => {
                match self.learning.take() {
                    Some(l) => self.relearn(l.g_m, l.h)?,
                    None => self.identify(),
                }
                Ok(applied)
            }
            CMD_IIC_RHO | CMD_IIC_PHI => {
                let l = self.learning.as_mut().ok_or_else(identifying)?;
                let (rho, phi) = match c.kind {
                    CMD_IIC_RHO => (c.data().to_vec(), l.updater.phi().to_vec()),
                    _ => (l.updater.rho().to_vec(), c.data().to_vec()),
                };
                l.updater.set_gains(&rho, &phi).map_err(rejection)?;
                l.tuner = Tuner::new(&rho, &phi, self.p.sample_rate_hz / self.n as f64);
                if self.enabled {
                    self.set_state(LearnerState::Learning);
                }
                Ok("accepted: used from the next update".into())
            }
            CMD_TRIANGLE => {
                let (amplitude_nm, f_hz) = (c.args[0], c.args[1]);
                let frequency_hz = if f_hz == 0.0 { self.reference.frequency_hz } else { f_hz };
                self.redefine(Reference { amplitude_nm, frequency_hz, ..self.reference })?;
                Ok(applied)
            }
            CMD_TRIAL => {
                let periods = c.args[0];
                if periods.fract() != 0.0 || periods < 1.0 {
                    return Err((REJECT_OUT_OF_RANGE, format!("{periods} periods per trial must be a whole ≥ 1")));
                }
                self.redefine(Reference { periods: periods as usize, ..self.reference })?;
                Ok(applied)
            }
            CMD_SETPOINT => {
                self.redefine(Reference { offset_nm: c.args[0], ..self.reference })?;
                Ok(applied)
            }
            CMD_FEEDBACK_GAIN => {
                self.feedback_gain(c.args[0])?;
                Ok(applied)
            }
            k => Err((REJECT_NOT_APPLICABLE, format!("command kind {k} does not apply to a nanopositioner"))),
        }
    }

    /// A new gain of C_fb (its zeros and poles stay). Checked on the
    /// identified plant: the loop Ĥ·C_new must keep `iic.min_gain_margin_db`
    /// at every crossing of the negative real axis. G_m becomes
    /// Ĥ/(1 + Ĥ C_new) on the usable bins; the learned feed-forward stays
    /// as the starting point, and C_fb switches with it at a trial boundary.
    fn feedback_gain(&mut self, gain: f64) -> Result<(), Rejection> {
        if gain <= 0.0 {
            return Err((REJECT_OUT_OF_RANGE, format!("C_fb gain {gain} must be > 0")));
        }
        let l = self.learning.as_ref().ok_or_else(identifying)?;
        let fs = self.p.sample_rate_hz;
        let params = FeedbackControllerParams { gain, ..self.feedback.clone() };
        let cfb = params.discrete(fs).map_err(|e| (REJECT_OUT_OF_RANGE, e.to_string()))?;
        let freqs: Vec<f64> = (0..l.h.len()).map(|k| k as f64 * fs / self.n as f64).collect();
        let margin_db = gain_margin_db(&l.h, &self.cfb, &freqs, gain / self.feedback.gain);
        let want_db = self.p.iic.min_gain_margin_db;
        if margin_db < want_db {
            return Err((
                REJECT_UNSTABLE,
                format!(
                    "with C_fb gain {gain} the identified loop keeps {margin_db:.2} dB gain margin, below {want_db} dB"
                ),
            ));
        }
        let sos = cfb.to_sos().map_err(|e| (REJECT_OUT_OF_RANGE, e.to_string()))?;
        let sections = heapless::Vec::from_slice(sos.sections())
            .map_err(|_| (REJECT_LENGTH, format!("C_fb has more than {MAX_FEEDBACK_SECTIONS} sections")))?;
        let coefficients = FeedbackCoefficients { gain: sos.gain(), sections };
        let one = C64::new(1.0, 0.0);
        let g_m: Vec<C64> = (0..l.h.len())
            .map(|k| if l.g_m[k].norm() == 0.0 { l.g_m[k] } else { l.h[k] / (one + l.h[k] * cfb.eval_hz(freqs[k])) })
            .collect();
        let l = self.learning.as_mut().ok_or_else(identifying)?;
        l.updater.set_model(&g_m).map_err(rejection)?;
        l.g_m = g_m;
        let ff = l.updater.feedforward().to_vec();
        let ff = self.buffer_from(&ff);
        if !self.send_load(ff, None, Some(coefficients), self.n) {
            return Err((REJECT_BUSY, "the loop is not taking changes".into()));
        }
        (self.feedback, self.cfb) = (params, cfb);
        Ok(())
    }

    fn check_reference(&self, r: &Reference, n: usize) -> Result<(), Rejection> {
        let travel = self.p.iic.travel_nm;
        if !(r.amplitude_nm >= 0.0 && r.offset_nm.abs() + r.amplitude_nm <= travel) {
            return Err((
                REJECT_OUT_OF_RANGE,
                format!(
                    "centre {} nm ± amplitude {} nm must stay within ±{travel} nm (iic.travel_nm)",
                    r.offset_nm, r.amplitude_nm
                ),
            ));
        }
        if n > self.p.capacity {
            return Err((
                REJECT_OUT_OF_RANGE,
                format!("a trial of {n} samples exceeds iic.max_trial_samples = {}", self.p.capacity),
            ));
        }
        Ok(())
    }

    /// A new reference. Only the amplitude or the centre changed: the
    /// learned feed-forward scales with the amplitude (the plant is linear)
    /// and the centre is the feedback's. The same trial length with another
    /// frequency: learning restarts on the same model. Another trial length:
    /// G_m must be identified on its bins first.
    fn redefine(&mut self, next: Reference) -> Result<(), Rejection> {
        let n = trial_samples(self.p.sample_rate_hz, next.frequency_hz, next.periods)
            .map_err(|e| (REJECT_OUT_OF_RANGE, e))?;
        self.check_reference(&next, n)?;
        let before = std::mem::replace(&mut self.reference, next);
        if n != self.n {
            self.n = n;
            self.identify();
            return Ok(());
        }
        match self.learning.take() {
            None => self.identify(),
            Some(l) if next.frequency_hz != before.frequency_hz || next.periods != before.periods => {
                self.relearn(l.g_m, l.h)?
            }
            Some(mut l) => {
                let factor = if before.amplitude_nm > 0.0 { next.amplitude_nm / before.amplitude_nm } else { 0.0 };
                l.updater.scale_feedforward(factor);
                let ff = l.updater.feedforward().to_vec();
                self.learning = Some(l);
                self.load(&ff, true);
            }
        }
        Ok(())
    }

    /// Learning from a zero feed-forward on an identified model.
    fn relearn(&mut self, g_m: Vec<C64>, h: Vec<C64>) -> Result<(), Rejection> {
        let bin_hz = self.p.sample_rate_hz / self.n as f64;
        let (rho, phi) = self.p.iic.initial_gains(&g_m, bin_hz);
        let updater = IicUpdater::new(self.n, &g_m, &rho, &phi, self.p.iic.divergence_factor).map_err(rejection)?;
        self.learning = Some(Learning { updater, tuner: Tuner::new(&rho, &phi, bin_hz), g_m, h });
        self.stats.iteration.store(0, Ordering::Relaxed);
        self.set_state(if self.enabled { LearnerState::Learning } else { LearnerState::Off });
        self.load(&vec![0.0; self.n], true);
        Ok(())
    }
}

fn identifying() -> Rejection {
    (REJECT_BUSY, "no model yet: the identification is running (or failed; iic-reset retries)".into())
}

fn rejection(e: IicError) -> Rejection {
    let code = match e {
        IicError::WrongLength { .. } => REJECT_LENGTH,
        IicError::NonFinite { .. } => REJECT_NOT_FINITE,
        IicError::Halted => REJECT_BUSY,
        IicError::OutOfRange { .. } | IicError::LearningOnZeroModel { .. } => REJECT_OUT_OF_RANGE,
    };
    (code, e.to_string())
}

/// The gain margin, in dB, the running loop `h·c` (stable: it runs) keeps
/// when its gain is scaled by `factor`. A pure gain keeps the phase, so the
/// crossings of the negative real axis (interpolated between bins; DC left
/// out for C_fb's integrator) stay where they are and move to `factor·x`:
/// one that passes −1 on the way means a closed-loop pole crossed the unit
/// circle (−∞); else the margin is the least distance of `factor·x` from
/// −1 in dB. ∞ without crossings.
fn gain_margin_db(h: &[C64], c: &DiscreteTf, freqs_hz: &[f64], factor: f64) -> f64 {
    let l: Vec<C64> = h.iter().zip(freqs_hz).skip(1).map(|(h, &f)| h * c.eval_hz(f)).collect();
    l.windows(2)
        .filter(|w| (w[0].im < 0.0) != (w[1].im < 0.0))
        .map(|w| {
            let t = w[0].im / (w[0].im - w[1].im);
            w[0].re + t * (w[1].re - w[0].re)
        })
        .filter(|&x| x < 0.0)
        .map(|x| {
            let (now, then) = (x.abs(), factor * x.abs());
            if (now < 1.0) == (then < 1.0) { (20.0 * then.log10()).abs() } else { f64::NEG_INFINITY }
        })
        .fold(f64::INFINITY, f64::min)
}

/// One trial of the reference: the triangle around its centre.
fn reference_nm(r: &Reference, n: usize, sample_rate_hz: f64) -> Vec<f64> {
    triangle_nm(n, sample_rate_hz, r.frequency_hz, r.amplitude_nm).into_iter().map(|x| x + r.offset_nm).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gain_margin_refuses_a_scaling_that_carries_a_crossing_past_minus_one() {
        // A loop that crosses the negative real axis at −0.5 (between bins
        // 1 and 2): 6 dB of margin; doubling it lands on −1.
        let c = DiscreteTf::gain(1.0, 1e-3).unwrap();
        let h = [C64::new(1.0, 0.0), C64::new(-0.5, 0.1), C64::new(-0.5, -0.1)];
        let f = [0.0, 1.0, 2.0];
        assert!((gain_margin_db(&h, &c, &f, 1.0) - 6.02).abs() < 0.01);
        assert!((gain_margin_db(&h, &c, &f, 1.5) - 2.50).abs() < 0.01);
        assert_eq!(gain_margin_db(&h, &c, &f, 4.0), f64::NEG_INFINITY, "passed −1: unstable");
        assert!((gain_margin_db(&h, &c, &f, 0.5) - 12.04).abs() < 0.01);
    }
}
