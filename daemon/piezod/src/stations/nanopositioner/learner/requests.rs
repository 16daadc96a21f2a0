//! The IIC requests, validated and carried out by the learner: a new
//! reference (amplitude, frequency, trial length, centre), learning gains,
//! and C_fb's gain, checked for gain margin on the identified plant.

use control_core::C64;
use control_core::design::DiscreteTf;
use control_core::iic::{FeedbackControllerParams, Tuner};
use protocol::{Compact, NanopositionerRequest, Reject, Rejection};

use super::{Learner, Phase, Reference, rejection};
use crate::stations::nanopositioner::link::{FeedbackCoefficients, MAX_FEEDBACK_SECTIONS};

impl Learner {
    /// Validates and carries out one request; the text of an acceptance.
    pub(super) fn request(&mut self, r: &NanopositionerRequest) -> Result<String, Rejection> {
        if 2 * self.rt.changes.len() > self.rt.changes.capacity() {
            return Err(Rejection::new(Reject::Busy, "the loop is not taking changes: retry"));
        }
        let applied = "accepted: takes effect at the next trial boundary".to_string();
        match *r {
            NanopositionerRequest::Learning { enabled } => {
                self.enabled = enabled;
                // A halted or stalled learning is taken up again, as learning or off.
                match self.phase.take_learning() {
                    Some(mut l) => {
                        l.stalled = false;
                        self.set_phase(Phase::Learning(l));
                    }
                    None => self.publish(),
                }
                Ok(format!("accepted: learning {}", if self.enabled { "on" } else { "off" }))
            }
            NanopositionerRequest::Reset => {
                match self.phase.learning().map(|l| l.g_m.clone()) {
                    Some(g_m) => self.relearn(g_m)?,
                    None => self.identify(),
                }
                Ok(applied)
            }
            NanopositionerRequest::Rho { ref rho } => {
                let l = self.phase.learning().ok_or_else(identifying)?;
                let phi = l.updater.phi().to_vec();
                self.set_gains(rho.clone(), phi)
            }
            NanopositionerRequest::Phi { ref phi } => {
                let l = self.phase.learning().ok_or_else(identifying)?;
                let rho = l.updater.rho().to_vec();
                self.set_gains(rho, phi.clone())
            }
            NanopositionerRequest::Triangle { .. }
            | NanopositionerRequest::Trial { .. }
            | NanopositionerRequest::Centre { .. }
                if self.reference.is_wave() =>
            {
                Err(Rejection::new(
                    Reject::NotApplicable,
                    "a wave plays: it sets the reference until `piezoctl wave stop`",
                ))
            }
            NanopositionerRequest::Triangle { amplitude_nm, frequency_hz } => {
                let frequency_hz = frequency_hz.unwrap_or(self.reference.frequency_hz);
                self.redefine(Reference { amplitude_nm, frequency_hz, ..self.reference.clone() })?;
                Ok(applied)
            }
            NanopositionerRequest::Trial { periods } => {
                self.redefine(Reference { periods, ..self.reference.clone() })?;
                Ok(applied)
            }
            NanopositionerRequest::Centre { nm } => {
                self.redefine(Reference { offset_nm: nm, ..self.reference.clone() })?;
                Ok(applied)
            }
            NanopositionerRequest::FeedbackGain { k } => {
                self.feedback_gain(k)?;
                Ok(applied)
            }
            NanopositionerRequest::WaveLoad { .. }
            | NanopositionerRequest::WaveStart
            | NanopositionerRequest::WaveStop
            | NanopositionerRequest::WaveShow
            | NanopositionerRequest::TriggerDistance { .. }
            | NanopositionerRequest::TriggerBand { .. }
            | NanopositionerRequest::TriggerOnTarget { .. } => Err(Rejection::new(
                Reject::NotApplicable,
                "wave tables and trigger outputs are checked by the IPC thread, not by an axis's learner",
            )),
        }
    }

    /// New learning gains ρ and φ, one per bin, used from the next update.
    fn set_gains(&mut self, rho: Vec<f64>, phi: Vec<f64>) -> Result<String, Rejection> {
        let bin_hz = self.p.rate.hz() / self.n as f64;
        let l = self.phase.learning_mut().ok_or_else(identifying)?;
        l.updater.set_gains(&rho, &phi).map_err(rejection)?;
        l.tuner = Tuner::new(&rho, &phi, bin_hz);
        // Learning on: new gains resume a halted or stalled learning.
        if self.enabled
            && let Some(mut l) = self.phase.take_learning()
        {
            l.stalled = false;
            self.set_phase(Phase::Learning(l));
        }
        Ok("accepted: used from the next update".into())
    }

    /// A new gain of C_fb (its zeros and poles stay). Checked on the
    /// identified plant: the loop Ĥ·C_new must keep `iic.min_gain_margin_db`
    /// at every crossing of the negative real axis. G_m becomes
    /// Ĥ/(1 + Ĥ C_new) on the usable bins; the learned feed-forward stays
    /// as the starting point, and C_fb switches with it at a trial boundary.
    fn feedback_gain(&mut self, gain: f64) -> Result<(), Rejection> {
        if gain <= 0.0 {
            return Err(Rejection::new(Reject::OutOfRange, format!("C_fb gain {} must be > 0", Compact(gain))));
        }
        let l = self.phase.learning().ok_or_else(identifying)?;
        let h = &self.identified.as_ref().ok_or_else(identifying)?.h;
        let fs = self.p.rate.hz();
        let params = FeedbackControllerParams { gain, ..self.feedback.clone() };
        let cfb = params.discrete(fs).map_err(|e| Rejection::new(Reject::OutOfRange, e.to_string()))?;
        let freqs: Vec<f64> = (0..h.len()).map(|k| k as f64 * fs / self.n as f64).collect();
        let margin_db = gain_margin_db(h, &self.cfb, &freqs, gain / self.feedback.gain);
        let want_db = self.p.trial.min_gain_margin_db;
        if margin_db < want_db {
            return Err(Rejection::new(
                Reject::Unstable,
                format!(
                    "with C_fb gain {} the identified loop keeps {margin_db:.2} dB gain margin, below {want_db} dB",
                    Compact(gain)
                ),
            ));
        }
        let sos = cfb.to_sos().map_err(|e| Rejection::new(Reject::OutOfRange, e.to_string()))?;
        let sections = heapless::Vec::from_slice(sos.sections()).map_err(|_| {
            Rejection::new(Reject::Length, format!("C_fb has more than {MAX_FEEDBACK_SECTIONS} sections"))
        })?;
        let coefficients = FeedbackCoefficients { gain: sos.gain(), sections };
        let one = C64::new(1.0, 0.0);
        let g_m: Vec<C64> = (0..h.len())
            .map(|k| if l.g_m[k].norm() == 0.0 { l.g_m[k] } else { h[k] / (one + h[k] * cfb.eval_hz(freqs[k])) })
            .collect();
        let l = self.phase.learning_mut().ok_or_else(identifying)?;
        l.updater.set_model(&g_m).map_err(rejection)?;
        l.g_m = g_m;
        let ff = l.updater.feedforward().to_vec();
        let ff = self.buffer_from(&ff);
        if !self.send_load(ff, None, Some(coefficients), self.n) {
            return Err(Rejection::new(Reject::Busy, "the loop is not taking changes"));
        }
        (self.feedback, self.cfb) = (params, cfb);
        Ok(())
    }

    pub(super) fn check_reference(&self, r: &Reference, n: usize) -> Result<(), Rejection> {
        let travel = self.p.own.travel_nm;
        // A wave's travel, speed and acceleration were checked when it was compiled.
        let within = r.amplitude_nm >= 0.0 && r.offset_nm.abs() + r.amplitude_nm <= travel;
        if !(within || r.is_wave()) {
            return Err(Rejection::new(
                Reject::OutOfRange,
                format!(
                    "centre {} nm ± amplitude {} nm must stay within ±{} nm (iic.travel_nm)",
                    Compact(r.offset_nm),
                    Compact(r.amplitude_nm),
                    Compact(travel)
                ),
            ));
        }
        if n > self.p.capacity {
            return Err(Rejection::new(
                Reject::OutOfRange,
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
    pub(super) fn redefine(&mut self, next: Reference) -> Result<(), Rejection> {
        let n = next.trial_samples(self.p.rate).map_err(|e| Rejection::new(Reject::OutOfRange, e.to_string()))?;
        self.check_reference(&next, n)?;
        let before = std::mem::replace(&mut self.reference, next.clone());
        if n != self.n {
            self.n = n;
            self.identify();
            return Ok(());
        }
        // A motion from a still reference has no feed-forward to scale, and
        // a still trial's error is no yardstick for a moving one's: learning restarts.
        let from_still = before.amplitude_nm == 0.0 && next.amplitude_nm != 0.0;
        let restart = from_still
            || next.frequency_hz != before.frequency_hz
            || next.periods != before.periods
            || next.shape != before.shape;
        match self.phase.learning_mut() {
            None => self.identify(),
            Some(l) if restart => {
                let g_m = l.g_m.clone();
                self.relearn(g_m)?
            }
            Some(l) => {
                // Only the centre moved (a held axis's new height, too): the feed-forward stays.
                let factor = match before.amplitude_nm {
                    a if a == next.amplitude_nm => 1.0,
                    a if a > 0.0 => next.amplitude_nm / a,
                    _ => 0.0,
                };
                l.updater.scale_feedforward(factor);
                let ff = l.updater.feedforward().to_vec();
                self.load(&ff, true);
            }
        }
        Ok(())
    }
}

fn identifying() -> Rejection {
    Rejection::new(Reject::Busy, "no model yet: the identification is running (or failed; iic-reset retries)")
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
