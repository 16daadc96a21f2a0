//! The learner of one nanopositioner axis: everything of robust IIC that
//! is not per-sample. It identifies G_m from a PRBS acquisition, then
//! turns each measured trial's error into the next feed-forward
//! (`U ← φ(U + ρ G_m⁻¹ E)`, with the tuner watching every bin), and it
//! validates and carries out the IIC requests ([`requests`]). It talks to
//! the RT thread only through the loop's change queue and its axis's
//! [`IicLink`]: whole buffers, swapped, never shared (`exchange`: the
//! buffer pool and the sends). Where it is — identifying, waiting,
//! learning, halted — is one `Phase` (module `phase`) that holds the
//! learning it runs; its answers to requests go back to the server as they
//! are, an acceptance's text or a `Rejection`. The axes' learners run
//! together in `Learners` (module `axes`), whose one `poll` is one pass of
//! their work: piezod calls it every millisecond on its own thread,
//! `piezoctl simulate` between station cycles in virtual time.

pub mod axes;
mod exchange;
mod phase;
mod reference;
mod requests;
mod waves;

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::SyncSender;

use control_core::C64;
use control_core::design::DiscreteTf;
use control_core::design::welch_spectra;
use control_core::iic::{FeedbackControllerParams, Identified, IicError, IicUpdater, Tuner, UpdateOutcome, identify};
use protocol::{Axis, LearnerState, NanopositionerRequest, Reject, Rejection};

use self::phase::{Learning, Phase, Progress};
use self::reference::{Reference, Shape};
use super::link::{FromRt, IicLink, ToAxis, ToRt};
use crate::config::{AxisSettings, Rate, TrialSettings};
use crate::rt::RtShared;

/// An order for the learners, its axis, and where its answer goes: the
/// text of an acceptance or the rejection, as the server answers it.
#[derive(Debug)]
pub struct IicRequest {
    pub axis: Axis,
    pub order: LearnerOrder,
    pub reply: SyncSender<Result<String, Rejection>>,
}

/// What the learners are asked to do.
#[derive(Debug)]
pub enum LearnerOrder {
    /// A decoded request of the stage (not the wave table's, which the server keeps).
    Request(NanopositionerRequest),
    /// Play a wave, compiled and checked against the profile (`IicLoop::wave`).
    PlayWave(Arc<wave::Compiled>),
    /// Stop it at the end of its period.
    StopWave,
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

    pub fn state(&self) -> LearnerState {
        LearnerState::try_from(self.state.load(Ordering::Relaxed)).unwrap_or(LearnerState::Halted)
    }
}

/// Everything fixed at start.
#[derive(Debug, Clone)]
pub struct LearnerParams {
    /// The axis this learner learns for.
    pub axis: Axis,
    /// What the station's axes share, and what this one has of its own.
    pub trial: TrialSettings,
    pub own: AxisSettings,
    pub rate: Rate,
    pub cfb: DiscreteTf,
    /// Length of every buffer exchanged with the RT thread.
    pub capacity: usize,
}

/// The path from another axis's feed-forward into this axis's sensor,
/// with this axis's loop closed, on the trial's bins.
#[derive(Debug, Clone)]
pub struct Coupling {
    pub from: Axis,
    pub freqs_hz: Vec<f64>,
    pub nm_per_v: Vec<C64>,
}

/// What the running acquisition (the PRBS experiment's u and y, captured by the RT thread) is for.
#[derive(Debug)]
enum Acquisition {
    None,
    /// This axis's PRBS experiment.
    Identification,
    /// Another axis's PRBS experiment, seen here: `excitation` is one trial of it.
    Coupling {
        from: Axis,
        excitation: Vec<f64>,
    },
}

/// Changes the model and the initial gains of every learning start:
/// `(G_m, ρ, φ)` per bin. For studies of a mismatched model (the paper's
/// Fig. 6) under `piezoctl simulate`; piezod never sets one.
pub struct ModelHook(pub Box<ModelEdit>);

/// Edits `(G_m, ρ, φ)` in place.
pub type ModelEdit = dyn FnMut(&mut [C64], &mut [f64], &mut [f64]) + Send;

impl std::fmt::Debug for ModelHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ModelHook")
    }
}

#[derive(Debug)]
pub struct Learner {
    p: LearnerParams,
    link: Arc<IicLink>,
    rt: Arc<RtShared<ToAxis>>,
    stats: Arc<IicStats>,
    pool: Vec<Vec<f64>>,
    generation: u64,
    reference: Reference,
    n: usize,
    /// Where the learner is: its own, published in `stats` and on the
    /// link, never read back from them.
    phase: Phase,
    /// Whether measured trials are learned from (`iic-learning on|off`).
    enabled: bool,
    /// C_fb as the RT thread runs it (or will from the next boundary).
    feedback: FeedbackControllerParams,
    cfb: DiscreteTf,
    /// The last successful identification; `learning` is always on its model.
    identified: Option<Identified>,
    hook: Option<ModelHook>,
    /// Buffers the RT thread leaked, as last reported.
    leaked: u64,
    /// Measured trials taken while learning, and the last one's error.
    learned: (u64, Vec<f64>),
    /// After an identification, wait (holding still) for `Learners` to
    /// start the learning, instead of learning at once.
    hold: bool,
    acquisition: Acquisition,
    /// The paths from other axes measured during their identification.
    couplings: Vec<Coupling>,
}

/// Trials a coupling acquisition waits after its load: one more than an
/// identification's, so that it ends before the exciting axis's (their
/// loads may reach the RT thread a trial boundary apart).
const COUPLING_SKIP: u32 = 2;

impl Learner {
    pub fn new(
        p: LearnerParams,
        link: Arc<IicLink>,
        rt: Arc<RtShared<ToAxis>>,
        stats: Arc<IicStats>,
    ) -> Result<Self, Rejection> {
        let reference = Reference {
            frequency_hz: p.trial.reference_frequency_hz,
            periods: p.trial.periods_per_trial,
            amplitude_nm: p.own.amplitude_nm,
            offset_nm: p.own.offset_nm,
            shape: p.own.raster.map_or(Shape::Triangle, Shape::Raster),
        };
        let n = reference.trial_samples(p.rate).map_err(|e| Rejection::new(Reject::OutOfRange, e.to_string()))?;
        let (feedback, cfb) = (p.own.feedback.clone(), p.cfb.clone());
        let me = Self {
            p,
            link,
            rt,
            stats,
            pool: Vec::new(),
            generation: 0,
            reference: reference.clone(),
            n,
            // What a fresh `IicStats` reads: the identification comes first.
            phase: Phase::Identifying,
            enabled: true,
            feedback,
            cfb,
            identified: None,
            hook: None,
            leaked: 0,
            learned: (0, Vec::new()),
            hold: false,
            acquisition: Acquisition::None,
            couplings: Vec::new(),
        };
        me.check_reference(&reference, n)?;
        Ok(me)
    }

    /// Every learning start's model and gains pass through `hook` first.
    pub fn set_model_hook(&mut self, hook: ModelHook) {
        self.hook = Some(hook);
    }

    /// Where the learner is (what its stats publish).
    pub fn state(&self) -> LearnerState {
        self.phase.state(self.enabled)
    }

    /// The last identification, if one succeeded.
    pub fn identification(&self) -> Option<&Identified> {
        self.identified.as_ref()
    }

    /// How many measured trials the learning took (an update each, unless
    /// halted), and the last one's error.
    pub fn learned(&self) -> (u64, &[f64]) {
        (self.learned.0, &self.learned.1)
    }

    /// The tuner of the running learning, if there is one.
    pub fn tuner(&self) -> Option<&Tuner> {
        self.phase.learning().map(|l| &l.tuner)
    }

    pub fn axis(&self) -> Axis {
        self.p.axis
    }

    pub fn stats(&self) -> &IicStats {
        &self.stats
    }

    /// The paths from other axes into this one, as measured.
    pub fn couplings(&self) -> &[Coupling] {
        &self.couplings
    }

    /// Waiting for its turn: zero feed-forward on the still reference.
    fn rest(&mut self) {
        self.set_phase(Phase::Waiting);
        let ff = self.buffer_from(&vec![0.0; self.n]);
        let r = self.buffer_from(&self.reference.still().samples(self.n, self.p.rate));
        self.send_load(ff, Some((r, None)), None, self.n);
    }

    /// Records this axis while `from` plays `excitation` (one trial of its
    /// PRBS), from the same boundary on as `from`'s own acquisition, and
    /// ending before it: the path from `from` into this axis.
    fn record_coupling(&mut self, from: Axis, excitation: Vec<f64>) {
        let trials = self.p.trial.identification_trials.saturating_sub(COUPLING_SKIP as usize);
        if trials < 2 {
            return;
        }
        self.acquisition = Acquisition::Coupling { from, excitation };
        let samples = trials * self.n;
        let skip_trials = COUPLING_SKIP;
        self.send(ToRt::Acquire { u: vec![0.0; samples], y: vec![0.0; samples], skip_trials });
    }

    /// Whether an acquisition is still out.
    fn acquiring(&self) -> bool {
        !matches!(self.acquisition, Acquisition::None)
    }

    /// Learning from a zero feed-forward on the model identified while holding.
    fn begin_learning(&mut self) {
        let Some(g_m) = self.identified.as_ref().map(|i| i.g_m.clone()) else { return };
        if let Err(e) = self.relearn(g_m) {
            self.halt(&format!("learning gains: {}", e.reason));
        }
    }

    fn set_phase(&mut self, phase: Phase) {
        self.phase = phase;
        self.publish();
    }

    /// The state made from the phase, published in the stats and on the link.
    fn publish(&self) {
        let s = self.state();
        self.stats.state.store(s as u32, Ordering::Relaxed);
        self.link.identifying.store(s == LearnerState::Identifying, Ordering::Relaxed);
        self.link.learning_off.store(s == LearnerState::Off, Ordering::Relaxed);
    }

    /// Plays `feedforward` (of `self.n` samples) from the next trial boundary.
    fn load(&mut self, feedforward: &[f64], with_reference: bool) {
        let ff = self.buffer_from(feedforward);
        let reference = with_reference.then(|| {
            let r = self.reference.samples(self.n, self.p.rate);
            (self.buffer_from(&r), self.reference.clocks())
        });
        self.send_load(ff, reference, None, self.n);
    }

    /// Starts an identification: the PRBS around the centre, recorded after
    /// one settling trial.
    fn identify(&mut self) {
        self.set_phase(Phase::Identifying);
        let n = self.n;
        let excitation = match self.p.trial.excitation_v(self.p.own.prbs_amplitude_v, n) {
            Ok(x) => x,
            Err(e) => return self.halt(&e.to_string()),
        };
        let ff = self.buffer_from(&excitation);
        let r = self.buffer_from(&self.reference.still().samples(n, self.p.rate));
        self.send_load(ff, Some((r, None)), None, n);
        let samples = self.p.trial.identification_trials * n;
        self.acquisition = Acquisition::Identification;
        self.send(ToRt::Acquire { u: vec![0.0; samples], y: vec![0.0; samples], skip_trials: 1 });
    }

    /// One trial of this axis's PRBS, as `identify` plays it.
    fn excitation(&self) -> Option<Vec<f64>> {
        self.p.trial.excitation_v(self.p.own.prbs_amplitude_v, self.n).ok()
    }

    fn halt(&mut self, why: &str) {
        tracing::warn!(axis = %self.p.axis, learner = LearnerState::Halted.name(), reason = why, "IIC halted");
        let learning = self.phase.take_learning();
        self.set_phase(Phase::Halted(learning));
    }

    fn receive(&mut self, m: FromRt) {
        match m {
            FromRt::Acquired { u, y } => match std::mem::replace(&mut self.acquisition, Acquisition::None) {
                Acquisition::Coupling { from, excitation } => self.coupled(from, &excitation, &y),
                _ => self.identified(&u, &y),
            },
            FromRt::Captured { error, trial_samples, generation } => {
                if generation == self.generation && trial_samples == self.n {
                    self.learn(&error[..trial_samples]);
                }
                self.send(ToRt::Spare(error));
            }
            FromRt::Spent(b) => self.recycle(b),
            FromRt::Refused { feedforward, reference, reason } => {
                tracing::error!(reason, "the RT thread refused an IIC load");
                self.recycle(feedforward);
                if let Some(r) = reference {
                    self.recycle(r);
                }
            }
        }
    }

    fn identified(&mut self, u: &[f64], y: &[f64]) {
        let ident = match identify(u, y, &self.cfb, self.n, self.p.trial.min_coherence) {
            Ok(i) => i,
            Err(e) => return self.halt(&format!("identification failed: {e}; `piezoctl set iic-reset` retries")),
        };
        let (bins, unusable) = (ident.g_m.len(), ident.unusable.len());
        let g_m = ident.g_m.clone();
        self.identified = Some(ident);
        if self.hold {
            tracing::info!(axis = %self.p.axis, bins, unusable, "IIC identified G_m; waiting for the other axes");
            return self.rest();
        }
        match self.relearn(g_m) {
            Ok(()) => tracing::info!(axis = %self.p.axis, bins, unusable, "IIC identified G_m; learning"),
            Err(e) => self.halt(&format!("learning gains: {}", e.reason)),
        }
    }

    /// The path from `from`'s feed-forward into this axis's sensor (H1 of
    /// the recorded position against `from`'s excitation; both periodic in
    /// the trial, so any whole trial of one lines up with the other's).
    fn coupled(&mut self, from: Axis, excitation: &[f64], y: &[f64]) {
        let u: Vec<f64> = (0..y.len()).map(|k| excitation[k % excitation.len()]).collect();
        match welch_spectra(&u, y, self.p.rate.hz(), self.n) {
            Ok(s) => {
                let t = s.sxy.iter().zip(&s.sxx).map(|(c, a)| if *a > 0.0 { c / a } else { C64::new(0.0, 0.0) });
                self.couplings.push(Coupling { from, freqs_hz: s.freqs_hz.clone(), nm_per_v: t.collect() });
            }
            Err(e) => tracing::warn!(axis = %self.p.axis, from = %from, "coupling not measured: {e}"),
        }
    }

    fn learn(&mut self, error: &[f64]) {
        let rms = control_core::rms(error);
        self.stats.trial_rms_bits.store(rms.to_bits(), Ordering::Relaxed);
        let (auto_tune, stall_iterations) = (self.p.trial.auto_tune, self.p.trial.stall_iterations);
        let Some(l) = self.phase.learning_mut().filter(|_| self.enabled) else { return };
        self.learned.0 += 1;
        self.learned.1.clear();
        self.learned.1.extend_from_slice(error);
        if l.updater.halted() {
            return;
        }
        let stalled = l.progress.observe(rms, stall_iterations);
        if let Phase::Learning(l) = &mut self.phase
            && l.stalled != stalled
        {
            if stalled {
                tracing::warn!(rms_nm = rms, iterations = stall_iterations, "IIC stalled: no progress");
            }
            l.stalled = stalled;
            self.publish();
        }
        let Some(l) = self.phase.learning_mut() else { return };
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
                self.p.trial.divergence_factor
            )),
            Err(e) => return self.halt(&format!("update: {e}")),
        }
        self.load(&ff, false);
    }

    /// Learning from a zero feed-forward on an identified model.
    fn relearn(&mut self, g_m: Vec<C64>) -> Result<(), Rejection> {
        let bin_hz = self.p.rate.hz() / self.n as f64;
        let (mut rho, mut phi) = self.p.own.initial_gains(&g_m, bin_hz, self.reference.periods);
        let mut model = g_m.clone();
        if let Some(ModelHook(hook)) = self.hook.as_mut() {
            hook(&mut model, &mut rho, &mut phi);
        }
        let updater = IicUpdater::new(self.n, &model, &rho, &phi, self.p.trial.divergence_factor).map_err(rejection)?;
        let tuner = Tuner::new(&rho, &phi, bin_hz);
        let learning = Learning { updater, tuner, g_m, progress: Progress::NONE, stalled: false };
        self.stats.iteration.store(0, Ordering::Relaxed);
        self.set_phase(Phase::Learning(Box::new(learning)));
        self.load(&vec![0.0; self.n], true);
        Ok(())
    }
}

/// An updater's refusal as a request's.
fn rejection(e: IicError) -> Rejection {
    let code = match e {
        IicError::WrongLength { .. } => Reject::Length,
        IicError::NonFinite { .. } => Reject::NotFinite,
        IicError::Halted => Reject::Busy,
        IicError::OutOfRange { .. } | IicError::LearningOnZeroModel { .. } => Reject::OutOfRange,
    };
    Rejection::new(code, e.to_string())
}
