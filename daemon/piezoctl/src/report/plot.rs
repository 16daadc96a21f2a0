//! PNG line plots for reports: stacked panels of named series, linear or
//! logarithmic x axis. The font is embedded so plots need no system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER_FONT: Once = Once::new();

/// One curve of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    /// Draw dashed (bounds, references).
    pub dashed: bool,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self { name: name.into(), points, color, dashed: false }
    }

    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// One panel: axes, labels and its series.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub series: Vec<Series>,
}

pub const BLACK_LINE: RGBColor = RGBColor(0, 0, 0);
pub const BLUE_LINE: RGBColor = RGBColor(31, 119, 180);
pub const ORANGE_LINE: RGBColor = RGBColor(230, 120, 20);
pub const GREY_LINE: RGBColor = RGBColor(120, 120, 120);

/// Renders the panels one above the other into a PNG of `width` pixels.
pub fn render_png(path: &Path, panels: &[Panel], width: u32, panel_height: u32) -> Result<(), String> {
    REGISTER_FONT.call_once(|| {
        // The embedded font is a valid TrueType file; a failure would only
        // lose the text, which the draw calls below then report.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
    let height = panel_height * panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    for (area, panel) in root.split_evenly((panels.len().max(1), 1)).iter().zip(panels) {
        let (x0, x1, y0, y1) = bounds(panel)?;
        if panel.log_x {
            draw_panel(area, panel, (x0.max(f64::MIN_POSITIVE)..x1).log_scale(), y0..y1)?;
        } else {
            draw_panel(area, panel, x0..x1, y0..y1)?;
        }
    }
    root.present().map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn bounds(panel: &Panel) -> Result<(f64, f64, f64, f64), String> {
    let finite = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_x || *x > 0.0));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in finite {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x1 <= x0 {
        return Err(format!("panel '{}' has no finite data to plot", panel.title));
    }
    let pad = if y1 > y0 { 0.05 * (y1 - y0) } else { 1.0 };
    Ok((x0, x1, y0 - pad, y1 + pad))
}

fn draw_panel<X>(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    panel: &Panel,
    x: X,
    y: std::ops::Range<f64>,
) -> Result<(), String>
where
    X: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
{
    let err = |e: &dyn std::fmt::Display| format!("drawing '{}': {e}", panel.title);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc(panel.x_label.as_str()).y_desc(panel.y_label.as_str()).draw().map_err(|e| err(&e))?;
    for s in &panel.series {
        let style = ShapeStyle::from(&s.color).stroke_width(2);
        let points = s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite());
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(points, 8, 6, style))
        } else {
            chart.draw_series(LineSeries::new(points, style))
        };
        let color = s.color;
        drawn
            .map_err(|e| err(&e))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(|e| err(&e))
}
