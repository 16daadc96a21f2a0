//! The memory a profile needs, computed from its sizes before anything is
//! allocated: a profile beyond [`MEMORY_BUDGET_BYTES`] is refused naming
//! what makes it large, instead of aborting on an allocation at start-up.
//! The figures are upper estimates of the buffers that scale with the
//! profile (fixed costs — code, threads' stacks, iceoryx2's segments — are
//! not in them); `check-config` prints the total. Each allocating
//! constructor of control-core states the bytes it allocates (its `bytes`),
//! and the budget sums those; the plain buffers piezod's stations add are
//! counted here, sized by the constants they are made with.

use protocol::Compact;
use protocol::messages::TelemetrySample;

use control_core::design::{CriterionGrid, CriterionReport};
use control_core::iic::{Identified, IicTrial, IicUpdater, Tuner, prbs_mls_bytes};
use control_core::rt::{DelayEstimator, RepetitiveController, WaveformTable};

use super::iic::trial_samples;
use super::iic_loop::{POOL_BUFFERS, SPARE_BUFFERS};
use super::profile::Config;
use crate::error::Error;
use crate::rt::CycleRecord;
use crate::rt::recording::RecordRow;

/// Largest estimate a profile may need.
pub const MEMORY_BUDGET_BYTES: u64 = 512 << 20;

/// Longest memory-loop delay (samples per repetitive period): 250 s at 4 kHz.
pub const MAX_DELAY_SAMPLES: u64 = 1_000_000;

/// What a profile's buffers need, and the largest of them.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryBudget {
    pub bytes: u64,
    /// The largest contribution, as "what (key): bytes".
    pub largest: String,
}

impl std::fmt::Display for MemoryBudget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "~{:.1} MiB of buffers (budget {} MiB; largest: {})",
            self.bytes as f64 / (1 << 20) as f64,
            MEMORY_BUDGET_BYTES >> 20,
            self.largest
        )
    }
}

const F64: u64 = 8;
const C64: u64 = 16;

impl MemoryBudget {
    /// The estimate for a walking piezo's `cfg`, whose values are already
    /// within their bounds.
    pub(super) fn walking(cfg: &Config) -> Result<Self, Error> {
        let mut parts = shared(cfg);
        walking(cfg, &mut parts)?;
        Self::of(&parts)
    }

    /// The estimate for a nanopositioner's `cfg`, whose values are already
    /// within their bounds.
    pub(super) fn nanopositioner(cfg: &Config) -> Result<Self, Error> {
        let mut parts = shared(cfg);
        nanopositioner(cfg, &mut parts)?;
        Self::of(&parts)
    }

    /// The sum of `parts`, refused beyond the budget.
    fn of(parts: &[(&'static str, u64)]) -> Result<Self, Error> {
        let bytes = parts.iter().map(|(_, b)| b).sum();
        let (what, most) = parts.iter().max_by_key(|(_, b)| *b).copied().unwrap_or(("nothing", 0));
        let largest = format!("{what}: {:.1} MiB", most as f64 / (1 << 20) as f64);
        if bytes > MEMORY_BUDGET_BYTES {
            return Err(Error::Invalid(format!(
                "the profile needs ~{} MiB, more than the {} MiB budget; largest: {largest}",
                Compact((bytes >> 20) as f64),
                MEMORY_BUDGET_BYTES >> 20
            )));
        }
        Ok(Self { bytes, largest })
    }
}

/// What every stage's loop keeps: the telemetry ring, the data recorder's
/// and the flight recorder.
fn shared(cfg: &Config) -> Vec<(&'static str, u64)> {
    let rate = cfg.rate();
    let telemetry = cfg.telemetry_samples() as u64 * size_of::<TelemetrySample>() as u64;
    let rows = cfg.telemetry_samples() as u64 * size_of::<RecordRow>() as u64;
    let b = &cfg.blackbox;
    let records = (b.cycles(rate) + b.ring_cycles(rate)) as u64 * size_of::<CycleRecord>() as u64;
    vec![
        ("telemetry ring (loop.sample_rate_hz)", telemetry),
        ("data recorder ring (loop.sample_rate_hz)", rows),
        ("flight recorder (blackbox.seconds)", records),
    ]
}

fn walking(cfg: &Config, parts: &mut Vec<(&'static str, u64)>) -> Result<(), Error> {
    let params = cfg.dvrc_design_params();
    let v_nm_s = cfg.reference.velocity_um_s * 1e3;
    // N = P_α K0 f_s / |v|, computed in floating point: a slow ramp must
    // not become a huge allocation.
    let nominal = params.nominal_delay(v_nm_s);
    if !(nominal.is_finite() && nominal <= MAX_DELAY_SAMPLES as f64) {
        let slowest = params.travel_per_period_nm() * params.sample_rate_hz / MAX_DELAY_SAMPLES as f64 / 1e3;
        return Err(Error::Invalid(format!(
            "reference.velocity_um_s = {}: one leg period would take {} samples, more than the memory loop's {}; \
             the ramp must be at least {} µm/s",
            Compact(cfg.reference.velocity_um_s),
            Compact(nominal),
            Compact(MAX_DELAY_SAMPLES as f64),
            Compact(slowest)
        )));
    }
    let rep = &cfg.repetitive;
    let delay = (nominal as usize + rep.delay_variation_samples).max(rep.delay_max_samples.unwrap_or(0));
    let order = rep.high_order_weights.len().max(1);
    // As the constructors state them: the memory of `order` periods with Q,
    // and the delay estimator's period of α (L's preview: a few samples).
    let memory = RepetitiveController::bytes(order, delay, cfg.q_filter.taps, 0) + DelayEstimator::bytes(delay);
    parts.push(("memory loop and Q (reference.velocity_um_s, repetitive.*, q_filter.taps)", memory));
    // The design's grid and its two reports (with and without Q).
    let points = cfg.design.criterion_grid_points;
    let grid = CriterionGrid::bytes(points) + 2 * CriterionReport::bytes(points);
    parts.push(("criterion grid (design.criterion_grid_points)", grid));
    parts.push(("leg waveform table (actuator.table_points)", WaveformTable::bytes(cfg.actuator.table_points)));
    Ok(())
}

fn nanopositioner(cfg: &Config, parts: &mut Vec<(&'static str, u64)>) -> Result<(), Error> {
    let c = &cfg.iic;
    let n = trial_samples(cfg.rate(), c.reference_frequency_hz, c.periods_per_trial)
        .map_err(|e| Error::Invalid(format!("iic: {e}")))? as u64;
    if n > c.max_trial_samples as u64 {
        return Err(Error::Invalid(format!(
            "iic: a trial of {n} samples ({} periods of {} Hz at {} Hz) is longer than iic.max_trial_samples = {}",
            c.periods_per_trial,
            Compact(c.reference_frequency_hz),
            Compact(cfg.rate().hz()),
            c.max_trial_samples
        )));
    }
    let (capacity, bins) = (c.max_trial_samples, c.max_trial_samples / 2 + 1);
    let axes = c.axes().len() as u64;
    // Per axis, as the constructors state them where they are control-core's:
    // the RT thread's trial, its reference and the staged one, a spare; the
    // learner's pool and the buffers in circulation, its last error, the
    // learning (updater, tuner, G_m) and its identification.
    let buffer = capacity as u64 * F64;
    let player = IicTrial::bytes(capacity) + 3 * buffer;
    let learner = (POOL_BUFFERS + SPARE_BUFFERS + 1) as u64 * buffer
        + IicUpdater::bytes(capacity)
        + Tuner::bytes(bins)
        + bins as u64 * C64
        + Identified::bytes(capacity);
    parts.push(("trial buffers (iic.max_trial_samples, every axis)", axes * (player + learner)));
    // An acquisition's u and y, there and back, and as much again while
    // they are analysed (a coupling's excitation repeated, Welch's segments);
    // every axis acquires while one identifies.
    let acquired = c.identification_trials as u64 * n;
    parts.push(("identification records (iic.identification_trials × trial, every axis)", axes * acquired * 4 * F64));
    parts.push(("PRBS (iic.prbs_bits)", prbs_mls_bytes(c.prbs_bits.min(16))));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_profiles_fit_with_room() {
        let nano = Config::parse("stage = \"nanopositioner\"\n[loop]\nsample_rate_hz = 20000.0\n").unwrap();
        for (stage, b) in
            [("walking", MemoryBudget::walking(&Config::default())), ("nano", MemoryBudget::nanopositioner(&nano))]
        {
            let b = b.unwrap();
            assert!(b.bytes < MEMORY_BUDGET_BYTES / 10, "{stage:?}: {b}");
        }
    }

    #[test]
    fn sizes_beyond_the_budget_are_refused_before_allocating() {
        let mut cfg = Config::default();
        cfg.reference.velocity_um_s = 1e-9;
        let e = MemoryBudget::walking(&cfg).unwrap_err().to_string();
        assert!(e.contains("reference.velocity_um_s = 1e-9") && e.contains("at least"), "{e}");
        let mut cfg = Config::default();
        cfg.rt_loop.sample_rate_hz = 20_000.0;
        cfg.iic.identification_trials = 200;
        cfg.iic.max_trial_samples = 1_000_000;
        cfg.iic.reference_frequency_hz = 0.2;
        let e = MemoryBudget::nanopositioner(&cfg).unwrap_err().to_string();
        assert!(e.contains("budget") && e.contains("identification"), "{e}");
    }
}
