//! A wave table played by the learners: every axis's reference becomes
//! one period of the wave (an axis the wave leaves out holds still where
//! it is centred), the trial becomes whole periods of it — as many as
//! the profile's trial holds, so that a short wave's trial is as long as
//! the profile's and the loop settles between two (the 850 Hz mode rings
//! for tens of ms) — and the IIC learns it, on the wave's harmonics,
//! like any other reference — after identifying G_m on the new trial's
//! bins when the period is another length (the axes in turn, as at start).
//! Stopping holds every axis where the wave starts, from the end of the
//! running trial (the end of a period).

use std::sync::Arc;

use protocol::{Axis, Reject, Rejection};
use wave::Compiled;

use super::Learner;
use super::axes::Learners;
use super::reference::{Reference, Shape};
use crate::config::trial_samples;

impl Learner {
    /// The trial for a wave of `period` cycles: the most whole periods
    /// within the profile's trial (at least one), no more than the buffers hold.
    fn wave_trial(&self, period: usize) -> (usize, usize) {
        let t = &self.p.trial;
        let base = trial_samples(self.p.rate, t.reference_frequency_hz, t.periods_per_trial).unwrap_or(period);
        let periods = (base / period).clamp(1, (self.p.capacity / period).max(1));
        (periods * period, periods)
    }

    /// The reference this axis plays with `wave` over a trial of `periods`
    /// periods: its table, or still where it is centred.
    fn wave_reference(&self, wave: &Compiled, periods: usize) -> Reference {
        let n = wave.period_samples() * periods;
        let samples: Arc<[f64]> = match wave.samples(self.p.axis.index()) {
            Some(s) => s.iter().copied().cycle().take(n).collect(),
            None => vec![self.reference.held_nm(); n].into(),
        };
        let frequency_hz = self.p.rate.hz() / wave.period_samples() as f64;
        // x alone drives the clocks: the axes' loads may take effect a trial apart.
        let clocks = wave.clocks.filter(|_| self.p.axis == Axis::X);
        Reference { periods, frequency_hz, shape: Shape::Wave { samples, clocks }, ..self.reference.clone() }
    }

    /// Holding still where the wave starts, over the same trial (no new identification).
    fn after_wave(&self) -> Option<Reference> {
        self.reference.is_wave().then(|| {
            let still = self.reference.still();
            Reference { amplitude_nm: 0.0, shape: Shape::Triangle, ..still }
        })
    }
}

impl Learners {
    /// Every axis's reference for `wave`, and the trial's length.
    fn wave_references(&self, wave: &Compiled) -> (Vec<Reference>, usize) {
        let (n, periods) = self.axes()[0].wave_trial(wave.period_samples());
        (self.axes().iter().map(|l| l.wave_reference(wave, periods)).collect(), n)
    }

    /// Plays `wave` (compiled and checked: `IicLoop::wave`) from the next trial boundary.
    pub fn play_wave(&mut self, wave: &Compiled) -> Result<String, Rejection> {
        let (next, n) = self.wave_references(wave);
        let identify = n != self.axes()[0].n;
        self.switch(next, n)?;
        let seconds = wave.period_samples() as f64 / wave.rate_hz;
        let mut text =
            format!("accepted: a wave of {seconds:.4} s a period, {n} cycles a trial, from the next boundary");
        if identify {
            text.push_str("; G_m is identified on its bins first");
        }
        Ok(text)
    }

    /// Stops a wave at the end of the running period: every axis holds where the wave starts.
    pub fn stop_wave(&mut self) -> Result<String, Rejection> {
        let next: Option<Vec<Reference>> = self.axes().iter().map(Learner::after_wave).collect();
        let next = next.ok_or_else(|| Rejection::new(Reject::NotApplicable, "no wave plays"))?;
        let n = self.axes()[0].n;
        self.switch(next, n)?;
        Ok("accepted: the wave stops at the end of its period; the stage holds where it starts".into())
    }

    /// Every axis to its `next` reference over a trial of `n`: learning on
    /// at once if the trial keeps its length, else after identifying again.
    fn switch(&mut self, next: Vec<Reference>, n: usize) -> Result<(), Rejection> {
        if self.identifying().is_some() {
            return Err(Rejection::new(Reject::Busy, "the axes identify in turn: retry when they learn"));
        }
        if self.axes().len() == 1 || n == self.axes()[0].n {
            self.check_all(&next, n)?;
            for (l, r) in self.axes_mut().iter_mut().zip(next) {
                l.redefine(r)?;
            }
            return Ok(());
        }
        self.assign(next, n)?;
        self.identify_all();
        Ok(())
    }

    fn check_all(&self, next: &[Reference], n: usize) -> Result<(), Rejection> {
        self.axes().iter().zip(next).try_for_each(|(l, r)| l.check_reference(r, n))
    }

    /// Every axis's reference and trial, checked, nothing sent.
    fn assign(&mut self, next: Vec<Reference>, n: usize) -> Result<(), Rejection> {
        self.check_all(&next, n)?;
        for (l, r) in self.axes_mut().iter_mut().zip(next) {
            (l.reference, l.n) = (r, n);
        }
        Ok(())
    }

    /// Before [`start`](Self::start): every axis plays `wave` from its
    /// first trial (identified on the wave's bins), nothing sent yet. What
    /// `piezoctl simulate --wave` runs.
    pub fn preload_wave(&mut self, wave: &Compiled) -> Result<(), Rejection> {
        let (next, n) = self.wave_references(wave);
        self.assign(next, n)
    }

    /// The trial a wave of `period` cycles is learned over (cycles).
    pub fn wave_trial_samples(&self, period: usize) -> usize {
        self.axes()[0].wave_trial(period).0
    }
}
