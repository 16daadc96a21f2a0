//! How a simulation run is shown: text summary, CSV record, plots.

use std::io::{BufWriter, Write};
use std::path::Path;

use control_core::design::welch_psd;

use super::plot::{BLUE_LINE, GREY_LINE, ORANGE_LINE, Panel, Series};
use crate::sim::nanopositioner::{AxisReport, IicReport, IicTraces};
use crate::sim::walking::{SimulationReport, Trace};
use crate::sim::wave::WaveReport;

fn range(min: Option<usize>, max: Option<usize>) -> String {
    match (min, max) {
        (Some(a), Some(b)) => format!("[{a}, {b}]"),
        _ => "—".into(),
    }
}

pub fn text(r: &SimulationReport) -> String {
    let mut s = format!(
        "controller {} at {} µm/s for {} s (steady state from {} s), {:.0}× real time\n",
        r.controller, r.velocity_um_s, r.duration_s, r.settle_s, r.speed_x_realtime
    );
    s += &format!("  rms tracking error   {:.2} nm (max |e| {:.1} nm)\n", r.rms_error_nm, r.max_abs_error_nm);
    if let (Some(floor), Some(ratio)) = (r.noise_floor_nm, r.noise_floor_ratio) {
        s += &format!("  noise floor          {floor:.2} nm (disturbance off): error {ratio:.3}× the floor\n");
    }
    if !r.delay_estimate.is_empty() {
        s += &format!("  memory loop          L {}, N {}\n", r.learning_filter_position, r.delay_estimate);
    }
    s += &format!(
        "  memory-loop delay    nominal N = {}, designed {}, observed {}",
        r.nominal_delay,
        range(r.designed_delay_min, r.designed_delay_max),
        range(r.delay_min, r.delay_max)
    );
    if let (Some(a), Some(b)) = (r.delay_min, r.delay_max) {
        s += &format!(" (width {} = {:.2} % of N)", b - a, 100.0 * (b - a) as f64 / r.nominal_delay as f64);
    }
    s += "\n";
    if let Some(m) = r.criterion_margin_db {
        s += &format!("  stability gate       margin {m:.2} dB\n");
    }
    if r.alpha_not_increasing + r.delay_clamped > 0 {
        s += &format!(
            "  α anomalies          {} samples not increasing, {} delays clamped to [m, M]\n",
            r.alpha_not_increasing, r.delay_clamped
        );
    }
    if r.events.is_empty() {
        s += "  supervisor           no events\n";
    }
    for e in &r.events {
        s += &format!("  event at {:>8.3} s  {}\n", e.t_s, e.message);
    }
    s += &format!("  stable               {}\n", if r.stable { "yes" } else { "NO" });
    s
}

/// Every sample as CSV, full float precision.
pub fn write_csv(path: &Path, t: &Trace) -> std::io::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "t_s,r_nm,y_nm,e_nm,w_nm,u_hz,alpha_rad,delay_samples,capacitive_nm,v1_v,v2_v,v3_v,v4_v")?;
    for i in 0..t.t_s.len() {
        let v = t.volts[i];
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            t.t_s[i],
            t.r_nm[i],
            t.y_nm[i],
            t.e_nm[i],
            t.w_nm[i],
            t.u_hz[i],
            t.alpha_rad[i],
            t.delay_samples[i],
            t.capacitive_nm[i],
            v[0],
            v[1],
            v[2],
            v[3]
        )?;
    }
    w.flush()
}

/// Min/max envelope of `(x, y)` in `buckets` buckets, so a plot of 10⁶
/// samples keeps its peaks.
fn envelope(x: &[f64], y: impl Iterator<Item = f64>, buckets: usize) -> Vec<(f64, f64)> {
    let ys: Vec<f64> = y.collect();
    let per = ys.len().div_ceil(buckets.max(1)).max(1);
    let mut out = Vec::with_capacity(2 * buckets);
    for (xs, chunk) in x.chunks(per).zip(ys.chunks(per)) {
        let lo = chunk.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = chunk.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        out.push((xs[0], lo));
        out.push((xs[0], hi));
    }
    out
}

/// What the error, PSD and N(α) panels show.
#[derive(Debug)]
pub struct ErrorView<'a> {
    pub title: String,
    /// The error and its time axis (the window the PSD is taken over).
    pub t_s: &'a [f64],
    pub e_nm: &'a [f64],
    /// The memory-loop delay (0: none) on its own time axis.
    pub delay_t_s: &'a [f64],
    pub delays: &'a [u32],
    pub designed: Option<(usize, usize)>,
    /// Upper end of the PSD panel.
    pub psd_max_hz: f64,
}

/// The band of the paper's DVRC PSD figures: the disturbance harmonics of a
/// walking piezo lie well below it.
const DVRC_PSD_MAX_HZ: f64 = 200.0;

/// Error over time, its PSD, and N(α) over time (the paper's Figs. 5 and 7).
pub fn error_panels(v: &ErrorView, fs_hz: f64) -> Result<Vec<Panel>, String> {
    let (f, psd) = welch_psd(v.e_nm, fs_hz, 1 << 15).map_err(|e| format!("PSD: {e}"))?;
    let psd_points = f
        .iter()
        .zip(&psd)
        .skip(1)
        .filter(|(f, _)| **f <= v.psd_max_hz)
        .map(|(&f, &p)| (f, 10.0 * p.max(1e-12).log10()))
        .collect();
    let mut out = vec![
        Panel {
            title: v.title.clone(),
            x_label: "time (s)".into(),
            y_label: "e (nm)".into(),
            log_x: false,
            series: vec![Series::new("e = r − y", envelope(v.t_s, v.e_nm.iter().copied(), 2000), BLUE_LINE)],
        },
        Panel {
            title: "PSD of the error".into(),
            x_label: "frequency (Hz)".into(),
            y_label: "PSD (dB nm²/Hz)".into(),
            log_x: true,
            series: vec![Series::new("e", psd_points, BLUE_LINE)],
        },
    ];
    let delays: Vec<(f64, f64)> =
        v.delay_t_s.iter().zip(v.delays).filter(|(_, n)| **n > 0).map(|(&s, &n)| (s, n as f64)).collect();
    if let (Some(&(t0, _)), Some(&(t1, _))) = (delays.first(), delays.last()) {
        let (xs, ys): (Vec<f64>, Vec<f64>) = delays.into_iter().unzip();
        let mut series = vec![Series::new("N(α)", envelope(&xs, ys.into_iter(), 2000), ORANGE_LINE)];
        if let Some((m, big_m)) = v.designed {
            series.push(Series::new("designed m", vec![(t0, m as f64), (t1, m as f64)], GREY_LINE).dashed());
            series.push(Series::new("designed M", vec![(t0, big_m as f64), (t1, big_m as f64)], GREY_LINE).dashed());
        }
        out.push(Panel {
            title: "Memory-loop delay N(α)".into(),
            x_label: "time (s)".into(),
            y_label: "N (samples)".into(),
            log_x: false,
            series,
        });
    }
    Ok(out)
}

/// A simulation's panels: the error over the steady-state window, N(α) over the run.
pub fn panels(r: &SimulationReport, t: &Trace, fs_hz: f64) -> Result<Vec<Panel>, String> {
    let from = t.t_s.partition_point(|&s| s < r.settle_s);
    let view = ErrorView {
        title: format!(
            "Steady-state tracking error, {} at {} µm/s (rms {:.2} nm from {} s)",
            r.controller, r.velocity_um_s, r.rms_error_nm, r.settle_s
        ),
        t_s: &t.t_s[from..],
        e_nm: &t.e_nm[from..],
        delay_t_s: &t.t_s,
        delays: &t.delay_samples,
        psd_max_hz: DVRC_PSD_MAX_HZ,
        designed: r.designed_delay_min.zip(r.designed_delay_max),
    };
    error_panels(&view, fs_hz)
}

/// The panels of a `piezoctl record` CSV: time from `t_ns`, the sample rate
/// from the time stamps.
pub fn record_panels(csv: &Path) -> Result<Vec<Panel>, String> {
    let text = std::fs::read_to_string(csv).map_err(|e| format!("{}: {e}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or(format!("{}: no column {name}", csv.display()));
    let (ct, ce, cn) = (col("t_ns")?, col("e_nm")?, col("delay_samples")?);
    let (mut t, mut e, mut n) = (Vec::new(), Vec::new(), Vec::new());
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || format!("{}: line {} is malformed", csv.display(), i + 2);
        let get = |c: usize| f.get(c).ok_or_else(bad);
        t.push(get(ct)?.parse::<i64>().map_err(|_| bad())?);
        e.push(get(ce)?.parse::<f64>().map_err(|_| bad())?);
        n.push(get(cn)?.parse::<u32>().map_err(|_| bad())?);
    }
    if t.len() < 2 {
        return Err(format!("{}: fewer than two samples", csv.display()));
    }
    let t_s: Vec<f64> = t.iter().map(|&v| (v - t[0]) as f64 * 1e-9).collect();
    let fs_hz = (t_s.len() - 1) as f64 / t_s[t_s.len() - 1].max(1e-9);
    let rms = control_core::rms(&e);
    let view = ErrorView {
        title: format!("Recorded tracking error (rms {rms:.2} nm, {} samples)", e.len()),
        t_s: &t_s,
        e_nm: &e,
        delay_t_s: &t_s,
        delays: &n,
        designed: None,
        // A recording without a memory-loop delay is a nanopositioner's: its
        // error lives up to the Nyquist frequency.
        psd_max_hz: if n.iter().any(|&d| d > 0) { DVRC_PSD_MAX_HZ } else { fs_hz / 2.0 },
    };
    error_panels(&view, fs_hz)
}

pub fn iic_text(r: &IicReport) -> String {
    let m = &r.feedback_margins;
    let mut s = format!(
        "robust IIC, trial {} samples; feedback loop: crossover {}, phase margin {}, gain margin {}\n",
        r.trial_samples,
        m.crossover_hz.map_or("—".into(), |f| format!("{f:.1} Hz")),
        m.phase_margin_deg.map_or("—".into(), |p| format!("{p:.1}°")),
        m.gain_margin_db.map_or("—".into(), |g| format!("{g:.1} dB")),
    );
    s += &format!(
        "  identification       {} bins usable, {} left out; median |Ĥ − H|/|H| = {:.2} %\n",
        r.identified_bins,
        r.unusable_bins.len(),
        100.0 * r.identification_median_error
    );
    s +=
        &format!("  learning             {} bins up to {:.0} Hz (ρ ≠ 0)\n", r.learning_bins, r.highest_learning_bin_hz);
    s += "  rms error per iteration (nm):";
    for (i, v) in r.rms_per_iteration_nm.iter().enumerate() {
        if i % 10 == 0 {
            s += "\n   ";
        }
        s += &format!(" {v:9.3}");
    }
    s += &format!(
        "\n  converged max |e|     {:.2} nm = {:.3} % of the amplitude\n",
        r.max_error_nm,
        100.0 * r.max_error_fraction
    );
    if let Some(f) = r.mismatch_bin_hz {
        s += &format!(
            "  |E| at {f:.0} Hz (nm): {:?}\n",
            r.mismatch_bin_error_nm.iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>()
        );
    }
    if let Some(i) = r.rolled_back_at {
        s += &format!("  DIVERGED at iteration {i}: feed-forward rolled back to the best one, learning stopped\n");
    }
    s += &format!("  learner              {}\n", r.final_state);
    if r.tuning_events.is_empty() {
        s += "  tuner                no changes\n";
    }
    for e in &r.tuning_events {
        s += &format!(
            "  tuner, iteration {:>2}: bin {} ({:.0} Hz) {} → ρ = {}, φ = {}\n",
            e.iteration, e.bin, e.f_hz, e.action, e.rho, e.phi
        );
    }
    for (name, a) in r.axes.iter().flatten() {
        s += &axis_text(name, a);
    }
    s
}

/// One axis of a stage of several: its rms per iteration against its floor
/// (the run with x still), and what it kept of x's harmonics.
fn axis_text(name: &str, a: &AxisReport) -> String {
    let mut s = format!("  axis {name}: rms error per iteration (nm):");
    for (i, v) in a.rms_per_iteration_nm.iter().enumerate() {
        if i % 10 == 0 {
            s += "\n   ";
        }
        s += &format!(" {v:9.3}");
    }
    let last = a.rms_per_iteration_nm.last().copied().unwrap_or(f64::NAN);
    s += &format!(
        "\n    converged {last:.3} nm = {:.2} × its floor {:.3} nm (x still); max |e| {:.2} nm{}; learner {}, {} bins\n",
        last / a.noise_floor_nm,
        a.noise_floor_nm,
        a.max_error_nm,
        a.max_error_fraction.map_or(String::new(), |f| format!(" = {:.3} % of its amplitude", 100.0 * f)),
        a.final_state,
        a.learning_bins,
    );
    s += &format!(
        "    on x's harmonics {:.3} → {:.3} nm rms ({:.1} dB less){}\n",
        a.x_harmonics_first_nm,
        a.x_harmonics_last_nm,
        a.x_harmonics_reduction_db,
        a.coupling_from_x_db
            .map_or(String::new(), |db| format!("; coupling from x measured {db:.1} dB at {:.0} Hz", a.coupling_at_hz)),
    );
    s
}

/// The paper's Fig. 5: reference and errors, rms per iteration, PSD before/after.
pub fn iic_panels(r: &IicReport, t: &IicTraces) -> Result<Vec<Panel>, String> {
    let time: Vec<f64> = (0..t.reference_nm.len()).map(|k| k as f64 / t.fs_hz).collect();
    let series = |y: &[f64], scale: f64| time.iter().zip(y).map(|(&x, &v)| (x, v * scale)).collect::<Vec<_>>();
    let psd = |e: &[f64]| -> Result<Vec<(f64, f64)>, String> {
        let (f, p) = welch_psd(e, t.fs_hz, e.len()).map_err(|e| format!("PSD: {e}"))?;
        Ok(f.into_iter().zip(p).skip(1).map(|(f, p)| (f, 10.0 * p.max(1e-12).log10())).collect())
    };
    let mut panels = vec![
        Panel {
            title: "Reference, initial error, converged error × 100".into(),
            x_label: "time (s)".into(),
            y_label: "nm".into(),
            log_x: false,
            series: vec![
                Series::new("r", series(&t.reference_nm, 1.0), GREY_LINE),
                Series::new("e_0", series(&t.first_error_nm, 1.0), ORANGE_LINE),
                Series::new("100 · e_last", series(&t.last_error_nm, 100.0), BLUE_LINE),
            ],
        },
        Panel {
            title: "RMS error per iteration".into(),
            x_label: "iteration".into(),
            y_label: "log10 rms (nm)".into(),
            log_x: false,
            series: vec![Series::new(
                "rms",
                r.rms_per_iteration_nm.iter().enumerate().map(|(i, v)| (i as f64, v.log10())).collect(),
                BLUE_LINE,
            )],
        },
        Panel {
            title: "PSD of the initial and the converged error".into(),
            x_label: "frequency (Hz)".into(),
            y_label: "PSD (dB nm²/Hz)".into(),
            log_x: true,
            series: vec![
                Series::new("e_0", psd(&t.first_error_nm)?, ORANGE_LINE),
                Series::new("e_last", psd(&t.last_error_nm)?, BLUE_LINE),
            ],
        },
    ];
    for a in &t.more_axes {
        panels.push(Panel {
            title: format!("{}: reference − its centre, initial error, converged error × 100", a.name),
            x_label: "time (s)".into(),
            y_label: "nm".into(),
            log_x: false,
            series: vec![
                Series::new("r", series(&centred(&a.reference_nm), 1.0), GREY_LINE),
                Series::new("e_0", series(&a.first_error_nm, 1.0), ORANGE_LINE),
                Series::new("100 · e_last", series(&a.last_error_nm, 100.0), BLUE_LINE),
            ],
        });
        panels.push(Panel {
            title: format!("{}: the coupling from x before and after learning (PSD)", a.name),
            x_label: "frequency (Hz)".into(),
            y_label: "PSD (dB nm²/Hz)".into(),
            log_x: true,
            series: vec![
                Series::new("e_0", psd(&a.first_error_nm)?, ORANGE_LINE),
                Series::new("e_last", psd(&a.last_error_nm)?, BLUE_LINE),
                Series::new("e_last, x still", psd(&a.still_x_error_nm)?, GREY_LINE),
            ],
        });
    }
    Ok(panels)
}

/// `r` less its mean: a held axis's height and an image's centre drop out.
fn centred(r: &[f64]) -> Vec<f64> {
    let mean = r.iter().sum::<f64>() / r.len().max(1) as f64;
    r.iter().map(|v| v - mean).collect()
}

/// `simulate --wave`'s text.
pub fn wave_text(r: &WaveReport) -> String {
    let mut s = format!(
        "robust IIC on a wave: period {} cycles ({:.4} s), trial {} cycles, x {}\n",
        r.period_samples, r.period_s, r.trial_samples, r.final_state
    );
    for n in &r.notes {
        s += &format!("  note: {n}\n");
    }
    let series = |v: &[f64]| v.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" ");
    s += &format!("  x rms per iteration (nm): {}\n", series(&r.rms_per_iteration_nm));
    for (axis, v) in &r.more_axes_rms_per_iteration_nm {
        s += &format!("  {axis} rms per iteration (nm): {}\n", series(v));
    }
    s += &format!("  converged max |e| on x  {:.2} nm\n", r.max_error_nm);
    if let Some(c) = &r.raster {
        s += &format!(
            "  clocks                  {} pixel, {} line pulses, {} whole frames ({} pixel and {} line pulses each)\n",
            c.pixel_pulses,
            c.line_pulses,
            c.frames,
            c.pixel_pulses_per_frame.map_or("—".into(), |v| v.to_string()),
            c.line_pulses_per_frame.map_or("—".into(), |v| v.to_string())
        );
        s += &format!(
            "  error at pixel pulses   {:.3} nm rms (max {:.2}), without learning {:.2} nm rms\n",
            c.pixel_error_rms_nm, c.pixel_error_max_nm, c.pixel_error_rms_unlearned_nm
        );
    }
    s + &format!("  speed                   {:.0}× real time\n", r.speed_x_realtime)
}
