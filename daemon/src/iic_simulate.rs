//! Robust IIC on the simulated nanopositioner, in virtual time: identify the
//! stage with a PRBS, then learn the feed-forward trial by trial (one trial
//! settles, the next is measured), with the tuner watching every bin.

use std::time::Instant;

use control_core::design::{DiscreteTf, Margins, log_grid, margins};
use control_core::iic::{Identified, IicTrial, IicUpdater, Tuner, TuningEvent, UpdateOutcome, identify, triangle_nm};
use control_core::{C64, rms};
use hal::{CapacitiveSensor, CycleIo, PiezoDac};
use serde::Serialize;
use sim_hal::NanopositionerSim;

use crate::config::{Config, IicLoop};

/// The two readings of the paper's Fig. 6 experiment (NOTES.md).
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
    pub max_error_fraction: f64,
    pub max_error_nm: f64,
    pub tuning_events: Vec<TuningEvent>,
    /// |E(ω*)| per iteration (amplitude, nm) when a mismatch bin is studied.
    pub mismatch_bin_hz: Option<f64>,
    pub mismatch_bin_error_nm: Vec<f64>,
    pub rolled_back_at: Option<usize>,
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

/// The closed loop of the axis: sensor → IicTrial → DAC, one trial at a time.
struct Axis {
    stage: NanopositionerSim,
    trial: IicTrial,
    reference: Vec<f64>,
}

impl Axis {
    /// Runs one trial; with `record`, returns the plant input and output.
    fn run_trial(&mut self, record: Option<(&mut Vec<f64>, &mut Vec<f64>)>) -> Result<(), String> {
        let mut record = record;
        for k in 0..self.reference.len() {
            self.stage.begin_cycle().map_err(|e| e.to_string())?;
            let y = self.stage.displacement_nm().map_err(|e| e.to_string())?;
            let u = self.trial.step(self.reference[k] - y);
            self.stage.write_volts(&[u, 0.0, 0.0, 0.0]).map_err(|e| format!("DAC: {e} (u = {u:.3} V)"))?;
            self.stage.end_cycle().map_err(|e| e.to_string())?;
            if let Some((us, ys)) = record.as_mut() {
                us.push(u);
                ys.push(y);
            }
        }
        Ok(())
    }

    /// Settles one trial and measures the next; returns the measured error.
    fn measure(&mut self) -> Result<Vec<f64>, String> {
        while !self.trial.capture_ready() {
            self.run_trial(None)?;
        }
        let e = self.trial.capture().to_vec();
        self.trial.release_capture();
        Ok(e)
    }
}

pub fn simulate_iic(cfg: &Config, spec: &IicSpec) -> Result<(IicReport, IicTraces), String> {
    let c = &cfg.iic;
    let fs = cfg.rt_loop.sample_rate_hz;
    let IicLoop { trial_samples: n, cfb, axis: true_h } = cfg.iic_loop()?;
    let feedback_margins = margins(
        &true_h.series(&cfb).map_err(|e| e.to_string())?,
        &log_grid(1.0, fs / 2.0, 20_000).map_err(|e| e.to_string())?,
    );

    let stage = NanopositionerSim::new(&cfg.nanopositioner, fs).map_err(|e| format!("simulator: {e}"))?;
    let trial = IicTrial::new(cfb.to_sos().map_err(|e| e.to_string())?, n).map_err(|e| e.to_string())?;
    let wall = Instant::now();

    // Identification: the PRBS is played as a feed-forward with r = 0.
    let mut axis = Axis { stage, trial, reference: vec![0.0; n] };
    let excitation = c.excitation_v(n)?;
    axis.trial.load_feedforward(&excitation).map_err(|e| e.to_string())?;
    axis.run_trial(None)?; // the old (zero) buffer plays out; the PRBS starts next trial
    axis.run_trial(None)?; // settle on the PRBS
    let (mut u_rec, mut y_rec) = (Vec::new(), Vec::new());
    for _ in 0..c.identification_trials {
        axis.run_trial(Some((&mut u_rec, &mut y_rec)))?;
    }
    let ident = identify(&u_rec, &y_rec, &cfb, n, c.min_coherence).map_err(|e| format!("identification: {e}"))?;
    let identification_median_error = median_error(&ident, &true_h, c.learning_cutoff_hz);

    // Learning gains.
    let bin_hz = fs / n as f64;
    let mut g_m = ident.g_m.clone();
    let (mut rho, mut phi) = c.initial_gains(&g_m, bin_hz);
    let mismatch_bin = spec.mismatch.map(|(f, kind, phi_star)| {
        let k = (f / bin_hz).round() as usize;
        match kind {
            Mismatch::ModelSign => g_m[k] = -g_m[k],
            Mismatch::RhoMinusOne => rho[k] = -1.0,
        }
        phi[k] = phi_star;
        k
    });
    let mut updater = IicUpdater::new(n, &g_m, &rho, &phi, c.divergence_factor).map_err(|e| e.to_string())?;
    let mut tuner = Tuner::new(&rho, &phi, bin_hz);

    // Iterations on the triangle.
    axis.reference = triangle_nm(n, fs, c.reference_frequency_hz, c.amplitude_nm);
    axis.trial.load_feedforward(&vec![0.0; n]).map_err(|e| e.to_string())?;
    axis.trial.release_capture(); // the identification's, not ours
    let mut errors = vec![axis.measure()?];
    let mut rolled_back_at = None;
    let mut bin_error = Vec::new();
    for i in 1..=spec.iterations {
        let e_prev = errors.last().map(Vec::as_slice).unwrap_or_default();
        match updater.update(e_prev).map_err(|e| format!("update {i}: {e}"))? {
            UpdateOutcome::Updated { .. } => {}
            UpdateOutcome::RolledBack { .. } => {
                rolled_back_at = Some(i);
            }
        }
        if let Some(k) = mismatch_bin {
            bin_error.push(2.0 * updater.error_spectrum()[k].norm() / n as f64);
        }
        if spec.auto_tune && rolled_back_at.is_none() && tuner.observe(updater.error_spectrum()) {
            updater.set_gains(tuner.rho(), tuner.phi()).map_err(|e| format!("tuner: {e}"))?;
        }
        axis.trial.load_feedforward(updater.feedforward()).map_err(|e| e.to_string())?;
        errors.push(axis.measure()?);
        if rolled_back_at.is_some() {
            break;
        }
    }
    let speed = (axis.trial.trials_completed() as f64 * n as f64 / fs) / wall.elapsed().as_secs_f64().max(1e-9);
    let last = errors.last().cloned().unwrap_or_default();
    let max_error_nm = last.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
    let report = IicReport {
        trial_samples: n,
        feedback_margins,
        identified_bins: n / 2 + 1 - ident.unusable.len(),
        unusable_bins: ident.unusable.clone(),
        identification_median_error,
        rms_per_iteration_nm: errors.iter().map(|e| rms(e)).collect(),
        max_error_fraction: max_error_nm / c.amplitude_nm,
        max_error_nm,
        tuning_events: tuner.log().to_vec(),
        mismatch_bin_hz: mismatch_bin.map(|k| k as f64 * bin_hz),
        mismatch_bin_error_nm: bin_error,
        rolled_back_at,
        speed_x_realtime: speed,
    };
    let traces = IicTraces {
        reference_nm: axis.reference.clone(),
        first_error_nm: errors[0].clone(),
        last_error_nm: last,
        fs_hz: fs,
    };
    Ok((report, traces))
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
