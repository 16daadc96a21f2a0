//! `piezoctl plot` of a data-recorder file (MCAP, or its CSV): a panel per
//! signal group (each axis, the loop), each signal against the time from
//! the first row, NaN cycles (a fault's) left as gaps.

use std::path::Path;

use super::plot::{BLACK_LINE, BLUE_LINE, GREY_LINE, ORANGE_LINE, Panel, Series};
use crate::client::recording::read::{Group, Recorded, read, read_csv};

const COLORS: [plotters::style::RGBColor; 4] = [BLUE_LINE, ORANGE_LINE, BLACK_LINE, GREY_LINE];

/// Whether `path` is a data-recorder file (an MCAP, or a CSV with its header).
pub fn is_recording(path: &Path) -> bool {
    use std::io::BufRead;
    let mut header = String::new();
    let first_line = std::fs::File::open(path).map(|f| std::io::BufReader::new(f).read_line(&mut header));
    path.extension().is_some_and(|e| e == "mcap") || (first_line.is_ok() && header.starts_with("k,t_realtime_ns,"))
}

/// One panel per group of the recording at `path`.
pub fn panels(path: &Path) -> Result<Vec<Panel>, String> {
    let r: Recorded = if path.extension().is_some_and(|e| e == "mcap") { read(path) } else { read_csv(path) }
        .map_err(|e| e.to_string())?;
    let t0 = r.groups.values().filter_map(|g| g.t_ns.first()).min().copied().unwrap_or(0);
    Ok(r.groups.iter().filter(|(_, g)| !g.k.is_empty()).map(|(topic, g)| panel(topic, g, t0)).collect())
}

fn panel(topic: &str, g: &Group, t0: u64) -> Panel {
    let t: Vec<f64> = g.t_ns.iter().map(|&t| t.saturating_sub(t0) as f64 * 1e-9).collect();
    let series = g
        .values
        .iter()
        .enumerate()
        .map(|(i, (name, v))| {
            let points = t.iter().zip(v).filter(|(_, y)| y.is_finite()).map(|(&x, &y)| (x, y)).collect();
            Series::new(name.clone(), points, COLORS[i % COLORS.len()])
        })
        .collect();
    Panel {
        title: format!("{topic}: k {} … {} ({} rows)", g.k[0], g.k[g.k.len() - 1], g.k.len()),
        x_label: "t (s)".into(),
        y_label: String::new(),
        log_x: false,
        series,
    }
}
