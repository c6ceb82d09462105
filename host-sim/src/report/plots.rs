//! PNG figures: stacked time-series panels sharing the time axis.
//!
//! Text is drawn with DejaVu Sans loaded from the system (Debian: fonts-dejavu-core) through
//! plotters' ab_glyph backend, so no fontconfig is needed and a missing font is a clear error.

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// Where the font is looked for, in order.
const FONT_PATHS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// One line on a panel.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// (t, y) points.
    pub points: Vec<(f64, f64)>,
    /// Where the run was stopped early (diverged): drawn as a marker at the last point, and
    /// said in the legend.
    pub end_note: Option<String>,
}

/// One panel: a y axis with its label (with units) and its lines.
pub struct Panel {
    /// Y axis label, with units.
    pub y_label: String,
    /// Lines.
    pub series: Vec<Series>,
}

/// Line colours used across figures: reference, first and second compared run.
pub const REFERENCE: RGBColor = RGBColor(0, 0, 0);
/// First compared run.
pub const FIRST: RGBColor = RGBColor(214, 39, 40);
/// Second compared run.
pub const SECOND: RGBColor = RGBColor(31, 119, 180);
/// A third run.
pub const THIRD: RGBColor = RGBColor(44, 160, 44);

/// Registers the plots' font once (DejaVu Sans, see the module doc).
pub(crate) fn ensure_font() -> Result<()> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let path = FONT_PATHS
            .iter()
            .find(|p| Path::new(p).exists())
            .ok_or_else(|| {
                format!("no DejaVuSans.ttf in {FONT_PATHS:?}: install Debian's fonts-dejavu-core")
            })?;
        let bytes: &'static [u8] = Box::leak(
            std::fs::read(path)
                .map_err(|e| format!("{path}: {e}"))?
                .into_boxed_slice(),
        );
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{path} is not a usable font"))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// Width of the legend column right of every panel (px): the legend never covers data, and the
/// last time label stays inside the frame.
const LEGEND_W: u32 = 250;

/// Draws `panels` stacked, over time `t_max_s`, into a PNG at `path`. Every line is clipped to
/// its own panel; a series stopped early ends in a cross.
pub fn time_panels(path: &Path, title: &str, t_max_s: f64, panels: &[Panel]) -> Result<()> {
    ensure_font()?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let height = 60 + 260 * panels.len() as u32;
    let width = 1000 + LEGEND_W;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .titled(title, ("sans-serif", 24))
        .map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let (plot_area, legend_area) = area.split_horizontally(width - LEGEND_W);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for s in &panel.series {
            for &(_, y) in &s.points {
                if y.is_finite() {
                    lo = lo.min(y);
                    hi = hi.max(y);
                }
            }
        }
        if !lo.is_finite() {
            (lo, hi) = (-1.0, 1.0);
        }
        let pad = ((hi - lo) * 0.05).max(1e-9);
        let (lo, hi) = (lo - pad, hi + pad);
        let mut chart = ChartBuilder::on(&plot_area)
            .margin(10)
            .margin_right(30)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..t_max_s, lo..hi)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(panel.y_label.as_str())
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        // Clipped to the panel: a point outside the axes is drawn on its edge.
        let clip = |(t, y): (f64, f64)| (t.clamp(0.0, t_max_s), y.clamp(lo, hi));
        for s in &panel.series {
            let color = s.color;
            // Segment by segment: a wide polyline's miter joins spike far out of the panel at
            // the sharp turns of a fast oscillation (y3 in a limit cycle).
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.1.is_finite())
                .map(clip)
                .collect();
            chart
                .draw_series(
                    pts.windows(2)
                        .map(|w| PathElement::new(vec![w[0], w[1]], color.stroke_width(2))),
                )
                .map_err(|e| anyhow!("{e}"))?;
            if let (Some(_), Some(&last)) = (&s.end_note, s.points.last()) {
                chart
                    .draw_series(std::iter::once(Cross::new(
                        clip(last),
                        9,
                        BLACK.stroke_width(3),
                    )))
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
        // The legend, in its own column.
        let mut y = 30;
        for s in &panel.series {
            let color = s.color;
            legend_area
                .draw(&PathElement::new(
                    vec![(5, y), (30, y)],
                    color.stroke_width(3),
                ))
                .map_err(|e| anyhow!("{e}"))?;
            legend_area
                .draw(&Text::new(
                    s.label.clone(),
                    (38, y - 8),
                    ("sans-serif", 15).into_font(),
                ))
                .map_err(|e| anyhow!("{e}"))?;
            y += 22;
            if let Some(note) = &s.end_note {
                legend_area
                    .draw(&Cross::new((17, y), 6, BLACK.stroke_width(2)))
                    .map_err(|e| anyhow!("{e}"))?;
                legend_area
                    .draw(&Text::new(
                        note.clone(),
                        (38, y - 8),
                        ("sans-serif", 14).into_font(),
                    ))
                    .map_err(|e| anyhow!("{e}"))?;
                y += 22;
            }
        }
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
