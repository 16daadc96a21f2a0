//! How a simulation run is shown: text summary, CSV record, plots.

use std::io::{BufWriter, Write};
use std::path::Path;

use control_core::design::welch_psd;

use crate::plot::{BLUE_LINE, GREY_LINE, ORANGE_LINE, Panel, Series};
use crate::simulate::{SimulationReport, Trace};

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

/// Error over time, PSD of the steady-state error, and N(α) over time.
pub fn panels(r: &SimulationReport, t: &Trace, fs_hz: f64) -> Result<Vec<Panel>, String> {
    let from = t.t_s.partition_point(|&s| s < r.settle_s);
    let (f, psd) = welch_psd(&t.e_nm[from..], fs_hz, 1 << 15).map_err(|e| format!("PSD: {e}"))?;
    let psd_points = f
        .iter()
        .zip(&psd)
        .skip(1)
        .filter(|(f, _)| **f <= 200.0)
        .map(|(&f, &p)| (f, 10.0 * p.max(1e-12).log10()))
        .collect();
    let mut out = vec![
        Panel {
            title: format!(
                "Tracking error, {} at {} µm/s (rms {:.2} nm from {} s)",
                r.controller, r.velocity_um_s, r.rms_error_nm, r.settle_s
            ),
            x_label: "time (s)".into(),
            y_label: "e (nm)".into(),
            log_x: false,
            series: vec![Series::new(
                "e = r − y",
                envelope(&t.t_s[from..], t.e_nm[from..].iter().copied(), 2000),
                BLUE_LINE,
            )],
        },
        Panel {
            title: "PSD of the steady-state error".into(),
            x_label: "frequency (Hz)".into(),
            y_label: "PSD (dB nm²/Hz)".into(),
            log_x: true,
            series: vec![Series::new("e", psd_points, BLUE_LINE)],
        },
    ];
    let delays: Vec<(f64, f64)> =
        t.t_s.iter().zip(&t.delay_samples).filter(|(_, n)| **n > 0).map(|(&s, &n)| (s, n as f64)).collect();
    if !delays.is_empty() {
        let (xs, ys): (Vec<f64>, Vec<f64>) = delays.into_iter().unzip();
        let mut series = vec![Series::new("N(α)", envelope(&xs, ys.into_iter(), 2000), ORANGE_LINE)];
        if let (Some(m), Some(big_m)) = (r.designed_delay_min, r.designed_delay_max) {
            let (t0, t1) = (t.t_s[0], *t.t_s.last().unwrap_or(&t.t_s[0]));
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
