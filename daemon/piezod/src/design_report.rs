//! The DVRC design report of `piezoctl design`: the figures an engineer
//! checks before letting the repetitive controller run.

use std::fmt;

use control_core::design::{DvrcDesign, DvrcDesignParams};
use serde::Serialize;

/// Everything the report prints, also as one JSON object.
#[derive(Debug, Clone, Serialize)]
pub struct DesignSummary {
    pub sample_rate_hz: f64,
    pub t_bandwidth_hz: Option<f64>,
    pub t_peak_db: f64,
    pub t_peak_hz: f64,
    /// Preview of the ZPETC learning filter, samples.
    pub ld: usize,
    /// Group delay of the Q filter, samples.
    pub qd: usize,
    pub q_taps: usize,
    pub q_cutoff_hz: f64,
    pub cancelled_zeros: Vec<[f64; 2]>,
    pub uncancelled_zeros: Vec<[f64; 2]>,
    pub delay_variation_samples: usize,
    /// Points of the grid criterion (8) was checked on: the profile's, or
    /// more where the filters need a finer one.
    pub grid_points: usize,
    pub bound_db: f64,
    pub no_q_first_violation_hz: Option<f64>,
    pub no_q_peak_db: f64,
    pub with_q_peak_db: f64,
    pub with_q_peak_hz: f64,
    pub with_q_margin_db: f64,
    pub criterion_holds: bool,
}

impl DesignSummary {
    pub fn new(params: &DvrcDesignParams, d: &DvrcDesign) -> Self {
        let pairs = |zs: &[control_core::C64]| zs.iter().map(|z| [z.re, z.im]).collect();
        Self {
            sample_rate_hz: params.sample_rate_hz,
            t_bandwidth_hz: d.t_bandwidth_hz,
            t_peak_db: d.t_peak.db(),
            t_peak_hz: d.t_peak.f_hz,
            ld: d.learning.preview_samples,
            qd: d.q_delay_samples,
            q_taps: d.q_taps.len(),
            q_cutoff_hz: params.q_filter.cutoff_hz,
            cancelled_zeros: pairs(&d.learning.cancelled_zeros),
            uncancelled_zeros: pairs(&d.learning.uncancelled_zeros),
            delay_variation_samples: params.repetitive.delay_variation_samples,
            grid_points: d.criterion.freqs_hz().len(),
            bound_db: d.with_q.bound_db,
            no_q_first_violation_hz: d.without_q.first_violation_hz,
            no_q_peak_db: d.without_q.peak_db,
            with_q_peak_db: d.with_q.peak_db,
            with_q_peak_hz: d.with_q.peak_hz,
            with_q_margin_db: d.with_q.margin_db,
            criterion_holds: d.with_q.holds,
        }
    }
}

fn hz(f: Option<f64>) -> String {
    f.map_or_else(|| "never on the grid".to_owned(), |f| format!("{f:.1} Hz"))
}

impl fmt::Display for DesignSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "DVRC design at {} Hz", self.sample_rate_hz)?;
        writeln!(
            f,
            "  closed loop T      bandwidth (−3 dB) {}, peak {:.2} dB at {:.1} Hz",
            hz(self.t_bandwidth_hz),
            self.t_peak_db,
            self.t_peak_hz
        )?;
        writeln!(
            f,
            "  learning filter L  ZPETC, preview l_d = {} samples, {} zeros cancelled, {} kept {:?}",
            self.ld,
            self.cancelled_zeros.len(),
            self.uncancelled_zeros.len(),
            self.uncancelled_zeros
        )?;
        writeln!(
            f,
            "  Q filter           {} taps, cut-off {} Hz, q_d = {} samples",
            self.q_taps, self.q_cutoff_hz, self.qd
        )?;
        writeln!(
            f,
            "  criterion (8)      bound 1/√(M−m+1) = {:.2} dB for M − m = {}, on {} points DC to Nyquist",
            self.bound_db, self.delay_variation_samples, self.grid_points
        )?;
        writeln!(
            f,
            "    without Q        exceeds the bound from {} (peak {:.2} dB)",
            hz(self.no_q_first_violation_hz),
            self.no_q_peak_db
        )?;
        writeln!(
            f,
            "    with Q           peak {:.2} dB at {:.1} Hz, margin {:.2} dB: {}",
            self.with_q_peak_db,
            self.with_q_peak_hz,
            self.with_q_margin_db,
            if self.criterion_holds { "HOLDS" } else { "FAILS — DVRC is not guaranteed stable" }
        )
    }
}
