//! The nanopositioner's RT side of robust IIC: read the capacitive sensor,
//! play the trial (feedback + feed-forward), write the amplifier input.
//! Everything that learns runs on the learner thread; the two exchange
//! whole buffers (see [`super::link`]).

use std::sync::Arc;
use std::sync::atomic::Ordering;

use control_core::iic::{IicTrial, TrialPhase};
use hal::{DAC_CHANNELS, Error as _};
use protocol::messages::{
    FLAG_IIC_IDENTIFYING, FLAG_IIC_LEARNING_OFF, FLAG_IIC_MEASURING, FLAG_OUTPUT_SATURATED, TelemetrySample,
};

use super::link::{FeedbackCoefficients, FromRt, IicLink, ToRt};
use crate::rt::{FaultReason, RtStation};
use crate::stations::{NanopositionerStage, hold_cycle};

#[derive(Debug)]
struct Recording {
    u: Vec<f64>,
    y: Vec<f64>,
    skip_trials: u32,
    started: bool,
    pos: usize,
}

/// The nanopositioner axis and its trial.
#[derive(Debug)]
pub struct IicStation<S> {
    stage: S,
    trial: IicTrial,
    reference: Vec<f64>,
    staged_reference: Option<Vec<f64>>,
    staged_feedback: Option<FeedbackCoefficients>,
    generation: u64,
    staged_generation: u64,
    spare: Option<Vec<f64>>,
    recording: Option<Recording>,
    link: Arc<IicLink>,
    safe_v: [f64; DAC_CHANNELS],
    last_volts: [f64; DAC_CHANNELS],
    /// Largest |r − y| before the loop faults (LinuxCNC's FERROR).
    following_error_nm: f64,
    /// The amplifier input's range (the device's `limits_v`).
    output_v: (f64, f64),
    k: u64,
}

impl<S: NanopositionerStage> IicStation<S> {
    /// Starts on a zero reference with no feed-forward; the learner's first
    /// load (the identification) follows.
    pub fn new(stage: S, trial: IicTrial, link: Arc<IicLink>, safe_v: f64, following_error_nm: f64) -> Self {
        let safe_v = [safe_v; DAC_CHANNELS];
        Self {
            output_v: stage.limits_v(),
            stage,
            reference: vec![0.0; trial.capacity()],
            trial,
            staged_reference: None,
            staged_feedback: None,
            generation: 0,
            staged_generation: 0,
            spare: None,
            recording: None,
            link,
            safe_v,
            last_volts: safe_v,
            following_error_nm,
            k: 0,
        }
    }

    /// Takes what the learner sent: swapped in, what it replaces handed back.
    fn take(&mut self, m: ToRt) {
        match m {
            ToRt::Load { feedforward, reference, feedback, trial_samples, generation } => {
                self.load(feedforward, reference, feedback, trial_samples, generation)
            }
            ToRt::Spare(buf) => {
                if let Some(old) = self.spare.replace(buf) {
                    self.link.hand_back(FromRt::Spent(old));
                }
            }
            ToRt::Record { u, y, skip_trials } => {
                let rec = Recording { u, y, skip_trials, started: false, pos: 0 };
                if let Some(old) = self.recording.replace(rec) {
                    self.link.hand_back(FromRt::Spent(old.u));
                    self.link.hand_back(FromRt::Spent(old.y));
                }
            }
        }
    }

    fn load(
        &mut self,
        mut feedforward: Vec<f64>,
        reference: Option<Vec<f64>>,
        feedback: Option<FeedbackCoefficients>,
        n: usize,
        generation: u64,
    ) {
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
        if let Some(r) = reference
            && let Some(old) = self.staged_reference.replace(r)
        {
            self.link.hand_back(FromRt::Spent(old));
        }
        if feedback.is_some() {
            self.staged_feedback = feedback;
        }
        self.staged_generation = generation;
    }

    /// After a step that ended a trial with a staged load: the reference
    /// and the generation switch with the feed-forward.
    fn loaded(&mut self) {
        if let Some(mut r) = self.staged_reference.take() {
            std::mem::swap(&mut self.reference, &mut r);
            self.link.hand_back(FromRt::Spent(r));
        }
        if let Some(f) = self.staged_feedback.take() {
            // Checked when staged: the section count cannot have changed.
            let _ = self.trial.set_feedback(f.gain, &f.sections);
        }
        self.generation = self.staged_generation;
    }

    fn record(&mut self, u: f64, y: f64, trial_ended: bool) {
        let Some(rec) = self.recording.as_mut() else { return };
        if rec.started {
            rec.u[rec.pos] = u;
            rec.y[rec.pos] = y;
            rec.pos += 1;
            if rec.pos >= rec.u.len().min(rec.y.len())
                && let Some(rec) = self.recording.take()
            {
                self.link.hand_back(FromRt::Recorded { u: rec.u, y: rec.y });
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
}

impl<S: NanopositionerStage> RtStation for IicStation<S> {
    type Change = ToRt;
    const LOG_CHANGES: bool = false;

    #[inline]
    fn run_cycle(&mut self, wake_ns: i64) -> Result<TelemetrySample, FaultReason> {
        let k = self.k;
        self.k += 1;
        self.stage.begin_cycle().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))?;
        let y = self.stage.displacement_nm().map_err(|e| FaultReason::CapacitiveError(e.kind()))?;
        if !y.is_finite() {
            return Err(FaultReason::NonFiniteReading { what: "capacitive sensor" });
        }
        let j = self.trial.sample_in_trial();
        let r = self.reference[j];
        if (r - y).abs() > self.following_error_nm {
            return Err(FaultReason::FollowingError { error_nm: r - y, limit_nm: self.following_error_nm });
        }
        let (feedforward_v, trial) = (self.trial.feedforward_now(), self.trial.trials_completed());
        let measuring = self.trial.phase() == TrialPhase::Measuring;
        let had_staged = self.trial.has_staged();
        let unlimited = self.trial.step(r - y);
        // The device's range, not an error: a DAC refuses what lies beyond it.
        let u = unlimited.clamp(self.output_v.0, self.output_v.1);
        let volts = [u, 0.0, 0.0, 0.0];
        self.stage.write_volts(&volts).map_err(|e| FaultReason::DacError(e.kind()))?;
        self.last_volts = volts;
        self.stage.end_cycle().map_err(|e| FaultReason::CycleError(e.kind(), e.site()))?;
        let trial_ended = self.trial.sample_in_trial() == 0;
        if had_staged && !self.trial.has_staged() {
            self.loaded();
        }
        self.record(u, y, trial_ended);
        if self.trial.capture_ready()
            && let Some(mut buf) = self.spare.take()
        {
            self.trial.take_capture(&mut buf);
            let n = self.trial.trial_samples();
            self.link.hand_back(FromRt::Captured { error: buf, trial_samples: n, generation: self.generation });
        }
        Ok(TelemetrySample {
            k,
            t_ns: wake_ns,
            r_nm: r,
            y_nm: y,
            e_nm: r - y,
            capacitive_nm: y,
            volts,
            flags: self.flags(measuring) | if u == unlimited { 0 } else { FLAG_OUTPUT_SATURATED },
            feedforward_v,
            trial,
            ..TelemetrySample::default()
        })
    }

    fn hold(&mut self, volts: [f64; DAC_CHANNELS]) -> Result<(), FaultReason> {
        self.k += 1;
        hold_cycle(&mut self.stage, volts, &mut self.last_volts)
    }

    /// Never refuses: a load that does not fit goes back to the learner
    /// as `FromRt::Refused` (dropping it here would free on this thread).
    fn apply(&mut self, change: ToRt) -> Result<(), &'static str> {
        self.take(change);
        Ok(())
    }

    fn change_name(change: &ToRt) -> &'static str {
        change.name()
    }

    /// The trial starts over; an identification recording in progress
    /// starts over too (the held outputs broke its periodic steady state).
    fn restart(&mut self) {
        self.trial.restart();
        if let Some(rec) = self.recording.as_mut() {
            (rec.started, rec.pos, rec.skip_trials) = (false, 0, 1);
        }
    }

    fn last_volts(&self) -> [f64; DAC_CHANNELS] {
        self.last_volts
    }

    fn safe_volts(&self) -> [f64; DAC_CHANNELS] {
        self.safe_v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use control_core::rt::{Biquad, Sos};
    use sim_hal::{NanopositionerSim, NanopositionerSimParams};

    fn station(n: usize, capacity: usize) -> (IicStation<NanopositionerSim>, Arc<IicLink>) {
        let zero = Sos::new(0.0, vec![Biquad { b0: 1.0, b1: 0.0, b2: 0.0, a1: 0.0, a2: 0.0 }]).unwrap();
        let trial = IicTrial::with_capacity(zero, n, capacity).unwrap();
        let stage = NanopositionerSim::new(&NanopositionerSimParams::default(), 20_000.0).unwrap();
        let link = IicLink::new();
        (IicStation::new(stage, trial, Arc::clone(&link), 0.0, 1e9), link)
    }

    fn returned(link: &IicLink) -> Vec<FromRt> {
        std::iter::from_fn(|| link.from_rt.pop()).collect()
    }

    #[test]
    fn loads_switch_reference_and_feedforward_together_at_the_boundary() {
        let (mut s, link) = station(4, 8);
        s.run_cycle(0).unwrap();
        let mut ff = vec![0.0; 8];
        ff[..4].copy_from_slice(&[0.1, 0.2, 0.3, 0.4]);
        let reference = Some(vec![7.0; 8]);
        s.apply(ToRt::Load { feedforward: ff, reference, feedback: None, trial_samples: 4, generation: 1 }).unwrap();
        // A later load without a reference keeps the staged one.
        let mut ff2 = vec![0.0; 8];
        ff2[..4].copy_from_slice(&[0.5; 4]);
        s.apply(ToRt::Load { feedforward: ff2, reference: None, feedback: None, trial_samples: 4, generation: 2 })
            .unwrap();
        let mid: Vec<_> = (0..3).map(|_| s.run_cycle(0).unwrap()).collect();
        assert!(mid.iter().all(|t| t.r_nm == 0.0 && t.feedforward_v == 0.0), "nothing changes inside a trial");
        let next = s.run_cycle(0).unwrap();
        assert_eq!((next.r_nm, next.feedforward_v), (7.0, 0.5));
        assert_eq!(s.generation, 2);
        let spent = returned(&link).iter().filter(|m| matches!(m, FromRt::Spent(_))).count();
        assert_eq!(spent, 3, "the zero feed-forward staged before, the first load's, and the old reference");
    }

    #[test]
    fn a_load_that_does_not_fit_comes_back_refused_and_changes_nothing() {
        let (mut s, link) = station(4, 8);
        s.apply(ToRt::Load {
            feedforward: vec![0.0; 3],
            reference: None,
            feedback: None,
            trial_samples: 4,
            generation: 1,
        })
        .unwrap();
        s.apply(ToRt::Load {
            feedforward: vec![0.0; 8],
            reference: None,
            feedback: None,
            trial_samples: 6,
            generation: 2,
        })
        .unwrap();
        s.run_cycle(0).unwrap();
        let back = returned(&link);
        assert_eq!(back.len(), 2);
        assert!(back.iter().all(|m| matches!(m, FromRt::Refused { .. })), "{back:?}");
        assert!(!s.trial.has_staged());
    }

    #[test]
    fn a_measured_trial_comes_back_in_a_spare_with_its_generation() {
        let (mut s, link) = station(4, 8);
        s.apply(ToRt::Spare(vec![0.0; 8])).unwrap();
        for _ in 0..8 {
            s.run_cycle(0).unwrap(); // settle, then measure
        }
        match returned(&link).as_slice() {
            [FromRt::Captured { trial_samples: 4, generation: 0, error }] => assert_eq!(error.len(), 8),
            other => panic!("{other:?}"),
        }
    }
}
