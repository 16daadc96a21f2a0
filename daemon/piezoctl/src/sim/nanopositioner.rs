//! Robust IIC on the simulated nanopositioner, in virtual time, through
//! exactly what piezod runs: its `IicStation` cycles the simulated stage
//! and its `Learners` identify each axis's G_m with a PRBS (one axis at a
//! time), then learn the feed-forward trial by trial (one trial settles,
//! the next is measured) with the tuner watching every bin. piezod polls
//! the learners every millisecond on their own thread; here they are
//! polled at every trial boundary, between two station cycles, so a run is
//! deterministic. With several axes the same run follows with x still:
//! each axis's floor.

use std::collections::BTreeMap;
use std::sync::mpsc::sync_channel;
use std::time::Instant;

use control_core::design::{DiscreteTf, Margins, log_grid, margins};
use control_core::iic::{Identified, TuningEvent};
use control_core::{C64, rms};
use piezod::assemble::{self, NanopositionerParts, OpensNanopositioner, Simulator};
use piezod::config::{IicLoop, NanopositionerProfile};
use piezod::rt::{LoopCommand, RtStation};
use piezod::stations::nanopositioner::{Learner, Learners, ModelHook};
use protocol::messages::{LINE_FRAME_CLOCK, LINE_LINE_CLOCK, LINE_PIXEL_CLOCK};
use protocol::{Axis, LearnerState};
use serde::Serialize;
use wave::Compiled;

use crate::error::Error;

/// The two readings of the paper's Fig. 6 experiment (sim-hal/MODELLING.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mismatch {
    /// ρ(ω*) = −1 with the model as identified (the paper's literal text).
    RhoMinusOne,
    /// G_m's sign flipped at ω* (Δ ≈ −1) with the configured ρ.
    ModelSign,
}

impl std::str::FromStr for Mismatch {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rho-minus-one" => Ok(Mismatch::RhoMinusOne),
            "model-sign" => Ok(Mismatch::ModelSign),
            _ => Err(format!("unknown mismatch '{s}': expected rho-minus-one or model-sign")),
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct IicSpec {
    pub iterations: usize,
    /// `(ω* in Hz, reading, φ at ω*)`.
    pub mismatch: Option<(f64, Mismatch, f64)>,
    pub auto_tune: bool,
}

/// The figures of a run (`--json`): x's, and with several axes every
/// axis's under `axes`.
#[derive(Debug, Clone, Serialize)]
pub struct IicReport {
    pub trial_samples: usize,
    pub feedback_margins: Margins,
    pub identified_bins: usize,
    pub unusable_bins: Vec<(usize, &'static str)>,
    /// Median |Ĥ − H|/|H| over the bins up to the learning cut-off.
    pub identification_median_error: f64,
    /// Iteration 0: no feed-forward.
    pub rms_per_iteration_nm: Vec<f64>,
    /// Bins that learn at the end (ρ ≠ 0: `iic.learning_bins`, the cut-off
    /// and the identification's trust), and the highest of them.
    pub learning_bins: usize,
    pub highest_learning_bin_hz: f64,
    pub max_error_fraction: f64,
    pub max_error_nm: f64,
    pub tuning_events: Vec<TuningEvent>,
    /// |E(ω*)| per iteration (amplitude, nm) when a mismatch bin is studied.
    pub mismatch_bin_hz: Option<f64>,
    pub mismatch_bin_error_nm: Vec<f64>,
    pub rolled_back_at: Option<usize>,
    /// The learner's state at the end ("learning", "stalled", …).
    pub final_state: &'static str,
    pub speed_x_realtime: f64,
    /// A stage of several axes: each axis's figures, x's too.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub axes: Option<BTreeMap<&'static str, AxisReport>>,
}

/// One axis of a stage of several.
#[derive(Debug, Clone, Serialize)]
pub struct AxisReport {
    pub rms_per_iteration_nm: Vec<f64>,
    pub max_error_nm: f64,
    /// Converged max |e| over the axis's amplitude (x: the triangle's, y:
    /// half the image); none for an axis that holds (z).
    pub max_error_fraction: Option<f64>,
    /// This axis's converged rms in the same run with x still: no coupling to learn.
    pub noise_floor_nm: f64,
    /// The error on x's harmonics (every P-th bin of the trial, DC left
    /// out), as an rms in the first and the last iteration, and how far it
    /// fell: the coupled error (on y, with its raster's part on those bins).
    pub x_harmonics_first_nm: f64,
    pub x_harmonics_last_nm: f64,
    pub x_harmonics_reduction_db: f64,
    /// |this axis / x| measured while x identified, at x's harmonic
    /// nearest its 850 Hz mode (with this axis's loop closed); none for x.
    pub coupling_from_x_db: Option<f64>,
    pub coupling_at_hz: f64,
    pub learning_bins: usize,
    pub final_state: &'static str,
}

/// What a run leaves for plots: x's traces, then every further axis's.
#[derive(Debug, Clone)]
pub struct IicTraces {
    pub reference_nm: Vec<f64>,
    pub first_error_nm: Vec<f64>,
    pub last_error_nm: Vec<f64>,
    pub fs_hz: f64,
    pub more_axes: Vec<AxisTraces>,
}

#[derive(Debug, Clone)]
pub struct AxisTraces {
    pub name: &'static str,
    pub reference_nm: Vec<f64>,
    pub first_error_nm: Vec<f64>,
    pub last_error_nm: Vec<f64>,
    /// The converged error of the run with x still.
    pub still_x_error_nm: Vec<f64>,
}

/// Trials a run may take beyond identification and the iterations before
/// it counts as stuck (the learner never needs more than two per iteration).
const SPARE_TRIALS: usize = 20;

/// One run in virtual time: per axis the measured trials' errors and one
/// trial of its reference, the learners as they ended, and how fast.
pub(crate) struct Run {
    pub errors: Vec<Vec<Vec<f64>>>,
    pub references: Vec<Vec<f64>>,
    pub rolled_back_at: Option<usize>,
    pub learners: Box<Learners>,
    pub speed_x_realtime: f64,
    pub trial_samples: usize,
    /// What the station drove on its digital lines.
    pub lines: LineCounts,
}

/// The station's digital lines as a counter on each would see them: the
/// rising edges of the pixel, line and frame clocks, the pulses of each
/// whole frame, and where in the trial the last trial's pixel pulses were.
#[derive(Debug, Clone, Default)]
pub struct LineCounts {
    before: u32,
    pub pixels: u64,
    pub lines: u64,
    pub frames: u64,
    /// (pixel, line) pulses of each frame followed by another.
    pub per_frame: Vec<(u64, u64)>,
    in_frame: (u64, u64),
    /// The trial sample of each pixel pulse in the last trial.
    pub pixel_at: Vec<usize>,
}

impl LineCounts {
    fn observe(&mut self, bits: u32, j: usize) {
        let rising = bits & !self.before;
        self.before = bits;
        if j == 0 {
            self.pixel_at.clear();
        }
        if rising & LINE_FRAME_CLOCK != 0 {
            if self.frames > 0 {
                self.per_frame.push(self.in_frame);
            }
            (self.frames, self.in_frame) = (self.frames + 1, (0, 0));
        }
        if rising & LINE_PIXEL_CLOCK != 0 {
            (self.pixels, self.in_frame.0) = (self.pixels + 1, self.in_frame.0 + 1);
            self.pixel_at.push(j);
        }
        if rising & LINE_LINE_CLOCK != 0 {
            (self.lines, self.in_frame.1) = (self.lines + 1, self.in_frame.1 + 1);
        }
    }
}

pub fn simulate_iic(p: &NanopositionerProfile, spec: &IicSpec) -> Result<(IicReport, IicTraces), Error> {
    let fs = p.common.rate.hz();
    let IicLoop { trial_samples: n, axes, .. } = &p.iic;
    let n = *n;
    let x = &axes[0];
    let feedback_margins = margins(
        &x.plant.series(&x.cfb).map_err(|e| piezod::error::Error::design("C_fb with the simulated axis", e))?,
        &log_grid(1.0, fs / 2.0, 20_000).map_err(|e| piezod::error::Error::design("frequency grid", e))?,
    );
    let run = run(p, spec, n, None)?;
    // With several axes, the same run with x still: each axis's floor.
    let still = match axes.len() {
        1 => None,
        _ => {
            let mut still = p.clone();
            still.iic.axes[0].own.amplitude_nm = 0.0;
            Some(self::run(&still, &IicSpec { mismatch: None, ..*spec }, n, None)?)
        }
    };
    let xl = &run.learners.axes()[0];
    let errors = &run.errors[0];
    let ident = xl.identification().ok_or_else(|| Error::Invalid("no identification".into()))?;
    let identification_median_error = median_error(ident, &x.plant, x.own.learning_cutoff_hz);
    let bin_hz = fs / n as f64;
    let mismatch_bin = spec.mismatch.map(|(f, ..)| (f / bin_hz).round() as usize);
    let updates = errors.len() - 1;
    let mismatch_bin_error_nm = mismatch_bin
        .map_or(Vec::new(), |b| errors[..updates].iter().map(|e| 2.0 * dft_bin(e, b).norm() / n as f64).collect());
    let last = errors.last().cloned().unwrap_or_default();
    let max_error_nm = max_abs(&last);
    let (learning_bins, highest) = learning(xl);
    let more = still.as_ref().map(|still| {
        let periods = p.iic.trial.periods_per_trial;
        let mode_hz = bin_hz * periods as f64 * (850.0 / (bin_hz * periods as f64)).round();
        axes.iter()
            .enumerate()
            .map(|(i, a)| {
                let (l, e) = (&run.learners.axes()[i], &run.errors[i]);
                let (first, last) = (&e[0], &e[e.len() - 1]);
                let (h0, h1) = (harmonics_rms(first, periods), harmonics_rms(last, periods));
                let amplitude = a.own.amplitude_nm;
                let report = AxisReport {
                    rms_per_iteration_nm: e.iter().map(|e| rms(e)).collect(),
                    max_error_nm: max_abs(last),
                    max_error_fraction: (amplitude > 0.0).then(|| max_abs(last) / amplitude),
                    noise_floor_nm: still.errors[i].last().map_or(f64::NAN, |e| rms(e)),
                    x_harmonics_first_nm: h0,
                    x_harmonics_last_nm: h1,
                    x_harmonics_reduction_db: 20.0 * (h0 / h1).log10(),
                    coupling_from_x_db: (i > 0).then(|| run.learners.coupling_db(a.axis, Axis::X, mode_hz)).flatten(),
                    coupling_at_hz: mode_hz,
                    learning_bins: learning(l).0,
                    final_state: l.stats().state().name(),
                };
                (a.axis.name(), report)
            })
            .collect::<BTreeMap<_, _>>()
    });
    let report = IicReport {
        learning_bins,
        highest_learning_bin_hz: highest as f64 * bin_hz,
        trial_samples: n,
        feedback_margins,
        identified_bins: n / 2 + 1 - ident.unusable.len(),
        unusable_bins: ident.unusable.clone(),
        identification_median_error,
        rms_per_iteration_nm: errors.iter().map(|e| rms(e)).collect(),
        max_error_fraction: max_error_nm / x.own.amplitude_nm,
        max_error_nm,
        tuning_events: xl.tuner().map_or(Vec::new(), |t| t.log().to_vec()),
        mismatch_bin_hz: mismatch_bin.map(|b| b as f64 * bin_hz),
        mismatch_bin_error_nm,
        rolled_back_at: run.rolled_back_at,
        final_state: xl.stats().state().name(),
        speed_x_realtime: run.speed_x_realtime,
        axes: more,
    };
    let more_axes = (1..axes.len())
        .map(|i| AxisTraces {
            name: axes[i].axis.name(),
            reference_nm: run.references[i].clone(),
            first_error_nm: run.errors[i][0].clone(),
            last_error_nm: run.errors[i].last().cloned().unwrap_or_default(),
            still_x_error_nm: still.as_ref().and_then(|s| s.errors[i].last().cloned()).unwrap_or_default(),
        })
        .collect();
    let traces = IicTraces {
        reference_nm: run.references[0].clone(),
        first_error_nm: errors[0].clone(),
        last_error_nm: last,
        fs_hz: fs,
        more_axes,
    };
    Ok((report, traces))
}

/// Runs the station and its learners in virtual time until every axis
/// learned `spec.iterations` trials (or x rolled back and measured once more),
/// playing `wave` from the start when there is one (then the trial is the
/// learners' for it, not `n`).
pub(crate) fn run(p: &NanopositionerProfile, spec: &IicSpec, n: usize, wave: Option<&Compiled>) -> Result<Run, Error> {
    let fs = p.common.rate.hz();
    let mut p = p.clone();
    p.iic.trial.auto_tune = spec.auto_tune;
    let stage = Simulator.nanopositioner(&p)?;
    let NanopositionerParts { mut station, shared, mut learners, stats } =
        assemble::nanopositioner(&p, stage, Simulator.nanopositioner_limits())?;
    let bin_hz = fs / n as f64;
    if let Some((f, kind, phi_star)) = spec.mismatch {
        let k = (f / bin_hz).round() as usize;
        learners.axes_mut()[0].set_model_hook(ModelHook(Box::new(move |g_m, rho, phi| {
            match kind {
                Mismatch::ModelSign => g_m[k] = -g_m[k],
                Mismatch::RhoMinusOne => rho[k] = -1.0,
            }
            phi[k] = phi_star;
        })));
    }
    let axes = stats.len();
    let (_requests, inbox) = sync_channel(1);
    let mut n = n;
    if let Some(w) = wave {
        learners.preload_wave(w).map_err(|e| Error::Invalid(format!("wave: {}", e.reason)))?;
        n = learners.wave_trial_samples(w.period_samples());
    }
    let wall = Instant::now();
    learners.start();
    let mut lines = LineCounts::default();

    let max_trials = 2 * (axes * p.iic.trial.identification_trials + spec.iterations) + SPARE_TRIALS;
    let period_ns = p.common.rate.period_ns();
    let (mut errors, mut seen) = (vec![Vec::<Vec<f64>>::new(); axes], vec![0; axes]);
    let mut rolled_back_at = None;
    let mut references = vec![vec![0.0; n]; axes];
    let mut k = 0u64;
    let axis_done = |i: usize, e: &Vec<Vec<f64>>, rolled: Option<usize>, l: &Learners| match (i, rolled) {
        (0, Some(at)) => e.len() > at,
        _ => {
            e.len() > spec.iterations
                || (i > 0 && stats[i].state() == LearnerState::Halted && l.axes()[i].identification().is_some())
        }
    };
    while !(0..axes).all(|i| axis_done(i, &errors[i], rolled_back_at, &learners)) {
        if k as usize >= max_trials * n {
            return Err(Error::Invalid(format!(
                "IIC made no progress in {max_trials} trials (x's learner {}, {} trials learned)",
                stats[0].state().name(),
                errors[0].len()
            )));
        }
        // The RT loop's safe point, then one cycle.
        while let Some(LoopCommand::Station(change)) = shared.changes.pop() {
            let _ = station.apply(change);
        }
        let s = station.run_cycle(k as i64 * period_ns).map_err(|f| Error::Invalid(format!("fault: {f}")))?;
        let j = (k % n as u64) as usize;
        lines.observe(s.lines, j);
        let r = std::iter::once(s.r_nm).chain(s.more_axes.iter().map(|a| a.r_nm));
        references.iter_mut().zip(r).for_each(|(trial, r)| trial[j] = r);
        k += 1;
        if !k.is_multiple_of(n as u64) {
            continue;
        }
        learners.poll(&inbox);
        for (i, l) in learners.axes().iter().enumerate() {
            let (count, last) = l.learned();
            if count > seen[i] {
                seen[i] = count;
                errors[i].push(last.to_vec());
            }
        }
        let x = &learners.axes()[0];
        match stats[0].state() {
            LearnerState::Halted if rolled_back_at.is_none() && x.identification().is_some() => {
                rolled_back_at = Some(errors[0].len());
            }
            LearnerState::Halted if x.identification().is_none() => {
                return Err(Error::Invalid("IIC halted: the identification failed".into()));
            }
            _ => {}
        }
    }
    let speed_x_realtime = (k as f64 / fs) / wall.elapsed().as_secs_f64().max(1e-9);
    Ok(Run { errors, references, rolled_back_at, learners, speed_x_realtime, trial_samples: n, lines })
}

/// The bins that learn at the end (ρ ≠ 0) and the highest of them.
fn learning(l: &Learner) -> (usize, usize) {
    let rho = l.tuner().map_or(&[][..], |t| t.rho());
    let learning = rho.iter().enumerate().filter(|(_, r)| **r != 0.0).map(|(k, _)| k);
    (learning.clone().count(), learning.max().unwrap_or(0))
}

fn max_abs(e: &[f64]) -> f64 {
    e.iter().fold(0.0_f64, |m, v| m.max(v.abs()))
}

/// The rms of the part of `e` on every `periods`-th bin but DC: what
/// repeats with x's period.
fn harmonics_rms(e: &[f64], periods: usize) -> f64 {
    let n = e.len();
    let power: f64 = (1..)
        .map(|h| h * periods)
        .take_while(|&b| b <= n / 2)
        .map(|b| {
            let weight = if 2 * b == n { 1.0 } else { 2.0 };
            weight * dft_bin(e, b).norm_sqr()
        })
        .sum();
    (power / (n as f64 * n as f64)).sqrt()
}

/// Bin `k` of the (unnormalised) DFT of `x`, as the updater's spectrum.
fn dft_bin(x: &[f64], k: usize) -> C64 {
    let w = -2.0 * std::f64::consts::PI * k as f64 / x.len() as f64;
    x.iter().enumerate().map(|(j, &v)| C64::from_polar(v, w * j as f64)).sum()
}

/// Median relative error of Ĥ against the true H on (0, cutoff].
fn median_error(ident: &Identified, truth: &DiscreteTf, cutoff_hz: f64) -> f64 {
    let mut errs: Vec<f64> = ident
        .freqs_hz
        .iter()
        .zip(&ident.h)
        .skip(1)
        .filter(|(f, _)| **f <= cutoff_hz)
        .map(|(&f, h)| {
            let t: C64 = truth.eval_hz(f);
            (h - t).norm() / t.norm()
        })
        .collect();
    errs.sort_by(f64::total_cmp);
    errs.get(errs.len() / 2).copied().unwrap_or(f64::NAN)
}
