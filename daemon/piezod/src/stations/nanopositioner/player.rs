//! One axis's trial on the RT thread: what its learner loaded (feed-forward,
//! reference, C_fb), played sample by sample, and what it measures for the
//! learner (a trial's error, an identification acquisition). Every buffer is
//! swapped in and handed back through the axis's [`IicLink`], never freed here.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use control_core::iic::{IicTrial, TrialPhase};
use protocol::messages::{FLAG_IIC_IDENTIFYING, FLAG_IIC_LEARNING_OFF, FLAG_IIC_MEASURING};

use wave::ScanClocks;

use super::line_trigger::LineTrigger;
use super::link::{FeedbackCoefficients, FromRt, IicLink, ToRt};

/// Trigger outputs one axis may run: one per line beyond the scan clocks'.
pub const MAX_LINE_TRIGGERS: usize = 5;

#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Acquisition {
    u: Vec<f64>,
    y: Vec<f64>,
    skip_trials: u32,
    started: bool,
    pos: usize,
}

/// How a switch of reference or feed-forward is smoothed: the played
/// reference approaches a new one at `reference_nm` a sample; a jump of
/// the feed-forward at a trial boundary (a wave that stops at a turn, a
/// new shape learned from zero) is faded out linearly over
/// `feedforward_fade_cycles`, so the stage's lightly damped mode (850 Hz
/// in the paper's) never sees a step of volts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramps {
    pub reference_nm: f64,
    pub feedforward_fade_cycles: u32,
}

/// How long a feed-forward jump takes to fade: 20 ms puts its spectrum
/// below ~50 Hz, far under the modes, and is one tenth of the paper's trial.
pub const FEEDFORWARD_FADE_S: f64 = 0.02;

/// What one sample of an axis's trial gives the station.
#[derive(Debug, Clone, Copy)]
pub(super) struct Played {
    pub r_nm: f64,
    /// C_fb + feed-forward, before the device's range.
    pub unlimited_v: f64,
    pub feedforward_v: f64,
    pub flags: u32,
    /// The digital lines its scan clocks drive this sample (`LINE_*`).
    pub lines: u32,
    /// A staged load was waiting when the sample started.
    had_staged: bool,
}

/// An axis's trial and everything exchanged with its learner.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub(super) struct AxisPlayer {
    trial: IicTrial,
    reference: Vec<f64>,
    staged_reference: Option<Vec<f64>>,
    /// The staged reference's scan clocks.
    staged_clocks: Option<ScanClocks>,
    staged_feedback: Option<FeedbackCoefficients>,
    /// The current reference's scan clocks and the sample they are at,
    /// counted from the trial boundary the reference took effect at.
    clocks: Option<ScanClocks>,
    clock_s: u64,
    /// Trigger outputs on this axis's position, one per line, and the
    /// cycles played (the on-target trigger's clock).
    triggers: heapless::Vec<LineTrigger, MAX_LINE_TRIGGERS>,
    cycles: u64,
    generation: u64,
    staged_generation: u64,
    spare: Option<Vec<f64>>,
    acquisition: Option<Acquisition>,
    /// A new reference never jumps: at the switch the played reference keeps
    /// its value (`shift_nm` = old − new at the trial's first sample), then
    /// the shift runs out at the axis's speed limit, `ramp_nm` a sample.
    shift_nm: f64,
    ramp_nm: f64,
    /// Likewise the feed-forward: the old one's last value less the new
    /// one's first, run out by `ff_fade_v` a sample.
    ff_shift_v: f64,
    ff_fade_v: f64,
    fade_cycles: u32,
    /// The shift was non-zero in the trial running / in the last one: a
    /// capture of that trial holds the ramp, not the periodic error, and is
    /// not handed to the learner.
    shifted_now: bool,
    shifted_last: bool,
    /// Not in a checkpoint: a restored player hands back to a link of its own.
    #[serde(skip)]
    link: Arc<IicLink>,
}

impl AxisPlayer {
    /// Starts on a zero reference with no feed-forward; the learner's first
    /// load follows. A later switch is smoothed by `ramps`.
    pub fn new(trial: IicTrial, link: Arc<IicLink>, ramps: Ramps) -> Self {
        Self {
            reference: vec![0.0; trial.capacity()],
            trial,
            staged_reference: None,
            staged_clocks: None,
            staged_feedback: None,
            clocks: None,
            clock_s: 0,
            triggers: heapless::Vec::new(),
            cycles: 0,
            generation: 0,
            staged_generation: 0,
            spare: None,
            acquisition: None,
            shift_nm: 0.0,
            ramp_nm: ramps.reference_nm,
            ff_shift_v: 0.0,
            ff_fade_v: 0.0,
            fade_cycles: ramps.feedforward_fade_cycles.max(1),
            shifted_now: false,
            shifted_last: false,
            link,
        }
    }

    pub fn trial(&self) -> &IicTrial {
        &self.trial
    }

    /// Hands a buffer back that belongs to no axis's message (see `IicStation::apply`).
    pub fn hand_back(&self, m: FromRt) {
        self.link.hand_back(m);
    }

    /// Takes what the learner sent: swapped in, what it replaces handed back.
    pub fn take(&mut self, m: ToRt) {
        match m {
            ToRt::Load { feedforward, reference, clocks, feedback, trial_samples, generation } => {
                self.load(feedforward, reference.map(|r| (r, clocks)), feedback, trial_samples, generation)
            }
            ToRt::Spare(buf) => {
                if let Some(old) = self.spare.replace(buf) {
                    self.link.hand_back(FromRt::Spent(old));
                }
            }
            ToRt::Trigger { line, trigger } => {
                self.triggers.retain(|t| t.line != line);
                if let Some(spec) = trigger {
                    // Room for every line the server lets through (it checks the line).
                    let _ = self.triggers.push(LineTrigger::new(line, spec));
                }
            }
            ToRt::Acquire { u, y, skip_trials } => {
                let rec = Acquisition { u, y, skip_trials, started: false, pos: 0 };
                if let Some(old) = self.acquisition.replace(rec) {
                    self.link.hand_back(FromRt::Spent(old.u));
                    self.link.hand_back(FromRt::Spent(old.y));
                }
            }
        }
    }

    fn load(
        &mut self,
        mut feedforward: Vec<f64>,
        reference: Option<(Vec<f64>, Option<ScanClocks>)>,
        feedback: Option<FeedbackCoefficients>,
        n: usize,
        generation: u64,
    ) {
        let (reference, clocks) = reference.map_or((None, None), |(r, c)| (Some(r), c));
        let refuse = |link: &IicLink, feedforward, reference, reason| {
            link.hand_back(FromRt::Refused { feedforward, reference, reason })
        };
        let fits = |r: &Vec<f64>| r.len() == self.trial.capacity() && r[..n.min(r.len())].iter().all(|v| v.is_finite());
        match &reference {
            None if n != self.trial.next_trial_samples() => {
                return refuse(&self.link, feedforward, reference, "a new trial length needs its reference");
            }
            Some(r) if !fits(r) => return refuse(&self.link, feedforward, reference, "reference does not fit"),
            _ => {}
        }
        if let Some(f) = &feedback
            && let Err(reason) = self.trial.feedback().check_replacement(f.gain, &f.sections)
        {
            return refuse(&self.link, feedforward, reference, reason);
        }
        if let Err(reason) = self.trial.stage_buffer(&mut feedforward, n) {
            return refuse(&self.link, feedforward, reference, reason);
        }
        // `feedforward` now holds the buffer staged before, if any.
        self.link.hand_back(FromRt::Spent(feedforward));
        // No reference: the one that will be current stays (a staged one too).
        if let Some(r) = reference {
            self.staged_clocks = clocks;
            if let Some(old) = self.staged_reference.replace(r) {
                self.link.hand_back(FromRt::Spent(old));
            }
        }
        if feedback.is_some() {
            self.staged_feedback = feedback;
        }
        self.staged_generation = generation;
    }

    /// The reference of the coming sample, with what is left of a ramp.
    pub fn reference_now(&self) -> f64 {
        self.reference[self.trial.sample_in_trial()] + self.shift_nm
    }

    /// One sample of the trial: `r − y` in, the output before the device's range out.
    #[inline]
    pub fn play(&mut self, y_nm: f64) -> Played {
        let r_nm = self.reference_now();
        if self.shift_nm != 0.0 {
            self.shifted_now = true;
            self.shift_nm -= self.shift_nm.clamp(-self.ramp_nm, self.ramp_nm);
        }
        let feedforward_v = self.trial.feedforward_now() + self.ff_shift_v;
        let measuring = self.trial.phase() == TrialPhase::Measuring;
        let had_staged = self.trial.has_staged();
        let unlimited_v = self.trial.step(r_nm - y_nm) + self.ff_shift_v;
        let mut lines = self.clocks.map_or(0, |c| u32::from(c.at(self.clock_s)));
        self.clock_s += 1;
        for t in &mut self.triggers {
            if t.step(self.cycles, r_nm, y_nm) {
                lines |= 1 << t.line;
            }
        }
        self.cycles += 1;
        if self.ff_shift_v != 0.0 {
            self.shifted_now = true;
            self.ff_shift_v -= self.ff_shift_v.clamp(-self.ff_fade_v, self.ff_fade_v);
        }
        Played { r_nm, unlimited_v, feedforward_v, flags: self.flags(measuring), lines, had_staged }
    }

    /// After the cycle's outputs went out: a load that took effect brings
    /// its reference and C_fb; `u` (as written) and `y` feed an acquisition; a
    /// measured trial's error goes back in a spare.
    pub fn after(&mut self, played: &Played, u_v: f64, y_nm: f64) {
        let trial_ended = self.trial.sample_in_trial() == 0;
        if trial_ended {
            self.shifted_last = std::mem::take(&mut self.shifted_now);
        }
        if played.had_staged && !self.trial.has_staged() {
            self.loaded();
        }
        self.record(u_v, y_nm, trial_ended);
        if self.trial.capture_ready() && self.shifted_last {
            // The ramp's trial: the next one is measured instead.
            self.trial.release_capture();
        }
        if self.trial.capture_ready()
            && let Some(mut buf) = self.spare.take()
        {
            self.trial.take_capture(&mut buf);
            let n = self.trial.trial_samples();
            self.link.hand_back(FromRt::Captured { error: buf, trial_samples: n, generation: self.generation });
        }
    }

    /// After a step that ended a trial with a staged load: the reference
    /// and the generation switch with the feed-forward, which continues as
    /// the replaced one would have (its sample at this point of the trial,
    /// with what was left of an earlier fade) and fades to the new one. Not
    /// from the sample just played: a learned feed-forward changes fast
    /// between samples (at a triangle's or a raster's turn, volts in a
    /// cycle), and fading that step out put a 2 µm excursion into every
    /// loaded trial of a raster.
    fn loaded(&mut self) {
        self.ff_shift_v += self.trial.replaced_feedforward_now() - self.trial.feedforward_now();
        self.ff_fade_v = self.ff_shift_v.abs() / f64::from(self.fade_cycles);
        if let Some(mut r) = self.staged_reference.take() {
            // The first load starts the axis from rest; every later one
            // keeps the played reference continuous.
            if self.generation > 0 {
                self.shift_nm += self.reference[0] - r[0];
            }
            std::mem::swap(&mut self.reference, &mut r);
            self.link.hand_back(FromRt::Spent(r));
            (self.clocks, self.clock_s) = (self.staged_clocks.take(), 0);
        }
        if let Some(f) = self.staged_feedback.take() {
            // Checked when staged: the section count cannot have changed.
            let _ = self.trial.set_feedback(f.gain, &f.sections);
        }
        self.generation = self.staged_generation;
    }

    fn record(&mut self, u: f64, y: f64, trial_ended: bool) {
        let Some(rec) = self.acquisition.as_mut() else { return };
        if rec.started {
            rec.u[rec.pos] = u;
            rec.y[rec.pos] = y;
            rec.pos += 1;
            if rec.pos >= rec.u.len().min(rec.y.len())
                && let Some(rec) = self.acquisition.take()
            {
                self.link.hand_back(FromRt::Acquired { u: rec.u, y: rec.y });
            }
        } else if trial_ended && !self.trial.has_staged() {
            if rec.skip_trials == 0 {
                rec.started = true;
            } else {
                rec.skip_trials -= 1;
            }
        }
    }

    fn flags(&self, measuring: bool) -> u32 {
        let mut flags = 0;
        if self.link.identifying.load(Ordering::Relaxed) {
            flags |= FLAG_IIC_IDENTIFYING;
        }
        if measuring {
            flags |= FLAG_IIC_MEASURING;
        }
        if self.link.learning_off.load(Ordering::Relaxed) {
            flags |= FLAG_IIC_LEARNING_OFF;
        }
        flags
    }

    /// The trial starts over; an identification acquisition in progress
    /// starts over too (the held outputs broke its periodic steady state).
    pub fn restart(&mut self) {
        self.trial.restart();
        self.clock_s = 0;
        self.triggers.iter_mut().for_each(LineTrigger::rearm);
        if let Some(rec) = self.acquisition.as_mut() {
            (rec.started, rec.pos, rec.skip_trials) = (false, 0, 1);
        }
    }

    #[cfg(test)]
    pub fn generation(&self) -> u64 {
        self.generation
    }
}
