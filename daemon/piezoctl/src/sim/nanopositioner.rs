//! Robust IIC on the simulated nanopositioner, in virtual time, through
//! exactly what piezod runs: its `IicStation` cycles the simulated stage
//! and its `Learner` identifies G_m with a PRBS, then learns the
//! feed-forward trial by trial (one trial settles, the next is measured)
//! with the tuner watching every bin. piezod polls the learner every
//! millisecond on its own thread; here it is polled at every trial
//! boundary, between two station cycles, so a run is deterministic.

use std::sync::mpsc::sync_channel;
use std::time::Instant;

use control_core::design::{DiscreteTf, Margins, log_grid, margins};
use control_core::iic::{Identified, TuningEvent};
use control_core::{C64, rms};
use piezod::assemble::{self, Backend, NanopositionerParts, Simulator};
use piezod::config::{Config, IicLoop};
use piezod::rt::{LoopCommand, RtStation};
use piezod::stations::nanopositioner::ModelHook;
use protocol::LearnerState;
use serde::Serialize;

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

/// The figures of a run (`--json`).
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
}

/// What a run leaves for plots.
#[derive(Debug, Clone)]
pub struct IicTraces {
    pub reference_nm: Vec<f64>,
    pub first_error_nm: Vec<f64>,
    pub last_error_nm: Vec<f64>,
    pub fs_hz: f64,
}

/// Trials a run may take beyond identification and the iterations before
/// it counts as stuck (the learner never needs more than two per iteration).
const SPARE_TRIALS: usize = 20;

pub fn simulate_iic(cfg: &Config, spec: &IicSpec) -> Result<(IicReport, IicTraces), Error> {
    let fs = cfg.rt_loop.sample_rate_hz;
    let IicLoop { trial_samples: n, cfb, axis: true_h } = cfg.iic_loop()?;
    let feedback_margins = margins(
        &true_h.series(&cfb).map_err(|e| piezod::error::Error::design("C_fb with the simulated axis", e))?,
        &log_grid(1.0, fs / 2.0, 20_000).map_err(|e| piezod::error::Error::design("frequency grid", e))?,
    );
    let mut cfg = cfg.clone();
    cfg.iic.auto_tune = spec.auto_tune;
    let stage = Simulator.nanopositioner(&cfg)?;
    let NanopositionerParts { mut station, shared, learner, stats } =
        assemble::nanopositioner(&cfg, stage, Simulator.limits_source(cfg.stage))?;
    let bin_hz = fs / n as f64;
    let mismatch_bin = spec.mismatch.map(|(f, ..)| (f / bin_hz).round() as usize);
    let mut learner = match spec.mismatch.zip(mismatch_bin) {
        Some(((_, kind, phi_star), k)) => learner.with_model_hook(ModelHook(Box::new(move |g_m, rho, phi| {
            match kind {
                Mismatch::ModelSign => g_m[k] = -g_m[k],
                Mismatch::RhoMinusOne => rho[k] = -1.0,
            }
            phi[k] = phi_star;
        }))),
        None => *learner,
    };
    let (_requests, inbox) = sync_channel(1);
    let wall = Instant::now();
    learner.start();

    let max_trials = 2 * (cfg.iic.identification_trials + spec.iterations) + SPARE_TRIALS;
    let period_ns = (1e9 / fs).round() as i64;
    let (mut errors, mut seen, mut rolled_back_at) = (Vec::<Vec<f64>>::new(), 0, None);
    let mut reference = vec![0.0; n];
    let mut k = 0u64;
    let done = |errors: &Vec<Vec<f64>>, rolled: Option<usize>| match rolled {
        Some(i) => errors.len() > i,
        None => errors.len() > spec.iterations,
    };
    while !done(&errors, rolled_back_at) {
        if k as usize >= max_trials * n {
            return Err(Error::Invalid(format!(
                "IIC made no progress in {max_trials} trials (learner {}, {} trials learned)",
                stats.state().name(),
                errors.len()
            )));
        }
        // The RT loop's safe point, then one cycle.
        while let Some(LoopCommand::Station(change)) = shared.changes.pop() {
            let _ = station.apply(change);
        }
        let s = station.run_cycle(k as i64 * period_ns).map_err(|f| Error::Invalid(format!("fault: {f}")))?;
        reference[(k % n as u64) as usize] = s.r_nm;
        k += 1;
        if !k.is_multiple_of(n as u64) {
            continue;
        }
        learner.poll(&inbox);
        let (count, last) = learner.learned();
        if count > seen {
            seen = count;
            errors.push(last.to_vec());
        }
        match stats.state() {
            LearnerState::Halted if rolled_back_at.is_none() && learner.identification().is_some() => {
                rolled_back_at = Some(errors.len());
            }
            LearnerState::Halted if learner.identification().is_none() => {
                return Err(Error::Invalid("IIC halted: the identification failed".into()));
            }
            _ => {}
        }
    }
    let ident = learner.identification().ok_or_else(|| Error::Invalid("no identification".into()))?;
    let identification_median_error = median_error(ident, &true_h, cfg.iic.learning_cutoff_hz);
    let speed = (k as f64 / fs) / wall.elapsed().as_secs_f64().max(1e-9);
    let updates = errors.len() - 1;
    let mismatch_bin_error_nm = mismatch_bin
        .map_or(Vec::new(), |b| errors[..updates].iter().map(|e| 2.0 * dft_bin(e, b).norm() / n as f64).collect());
    let last = errors.last().cloned().unwrap_or_default();
    let max_error_nm = last.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
    let rho = learner.tuner().map_or(&[][..], |t| t.rho());
    let learning = rho.iter().enumerate().filter(|(_, r)| **r != 0.0).map(|(k, _)| k);
    let report = IicReport {
        learning_bins: learning.clone().count(),
        highest_learning_bin_hz: learning.max().unwrap_or(0) as f64 * bin_hz,
        trial_samples: n,
        feedback_margins,
        identified_bins: n / 2 + 1 - ident.unusable.len(),
        unusable_bins: ident.unusable.clone(),
        identification_median_error,
        rms_per_iteration_nm: errors.iter().map(|e| rms(e)).collect(),
        max_error_fraction: max_error_nm / cfg.iic.amplitude_nm,
        max_error_nm,
        tuning_events: learner.tuner().map_or(Vec::new(), |t| t.log().to_vec()),
        mismatch_bin_hz: mismatch_bin.map(|b| b as f64 * bin_hz),
        mismatch_bin_error_nm,
        rolled_back_at,
        final_state: stats.state().name(),
        speed_x_realtime: speed,
    };
    let traces =
        IicTraces { reference_nm: reference, first_error_nm: errors[0].clone(), last_error_nm: last, fs_hz: fs };
    Ok((report, traces))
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
