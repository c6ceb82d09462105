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

/// Narrowest legend column right of every panel (px): the legend never covers data, and the
/// last time label stays inside the frame.
const LEGEND_MIN_W: u32 = 250;
/// Where a legend's text starts in its column (px), after the line sample.
const LEGEND_TEXT_X: i32 = 38;
/// Room kept right of the widest legend text (px).
const LEGEND_PAD: u32 = 12;
/// Width of the plots, left of the legend column (px).
const PLOT_W: u32 = 1000;
/// Height of one panel (px).
const PANEL_H: u32 = 260;
/// Height of the title band (px).
const TITLE_H: u32 = 60;
/// Font size of the title (px).
const TITLE_PX: u32 = 24;
/// Font size of a legend (px).
const LEGEND_PX: u32 = 15;
/// Font size of a legend's note (px).
const NOTE_PX: u32 = 14;
/// Blank border round the canvas (px).
const MARGIN: u32 = 8;

/// Width of `text` at `px` in the plots' font (px).
fn text_width(text: &str, px: u32) -> Result<u32> {
    let (w, _) = ("sans-serif", px)
        .into_font()
        .box_size(text)
        .map_err(|e| anyhow!("measuring {text:?}: {e:?}"))?;
    Ok(w)
}

/// The canvas of `time_panels`: (width, height, legend column width) in px. The legend column
/// is as wide as the widest legend or note needs, and the canvas as wide as the title needs:
/// no text leaves the canvas.
pub fn layout(title: &str, panels: &[Panel]) -> Result<(u32, u32, u32)> {
    ensure_font()?;
    let mut legend_w = LEGEND_MIN_W;
    for s in panels.iter().flat_map(|p| &p.series) {
        let mut need = text_width(&s.label, LEGEND_PX)?;
        if let Some(note) = &s.end_note {
            need = need.max(text_width(note, NOTE_PX)?);
        }
        legend_w = legend_w.max(LEGEND_TEXT_X as u32 + need + LEGEND_PAD);
    }
    let width = (PLOT_W + legend_w).max(text_width(title, TITLE_PX)? + 2 * LEGEND_PAD);
    let height = TITLE_H + PANEL_H * panels.len() as u32;
    Ok((width + 2 * MARGIN, height + 2 * MARGIN, legend_w))
}

/// Draws `panels` stacked, over time `t_max_s`, into a PNG at `path`. Every line is clipped to
/// its own panel; a series stopped early ends in a cross.
pub fn time_panels(path: &Path, title: &str, t_max_s: f64, panels: &[Panel]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let (width, height, legend_w) = layout(title, panels)?;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    draw_time_panels(&root, title, t_max_s, panels, legend_w)?;
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// [`time_panels`] onto any drawing area of the size [`layout`] gave, with its legend width.
pub fn draw_time_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    t_max_s: f64,
    panels: &[Panel],
    legend_w: u32,
) -> Result<()> {
    ensure_font()?;
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .margin(MARGIN, MARGIN, MARGIN, MARGIN)
        .titled(title, ("sans-serif", TITLE_PX))
        .map_err(|e| anyhow!("{e}"))?;
    let width = root.dim_in_pixel().0;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let (plot_area, legend_area) = area.split_horizontally(width - legend_w);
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
                    (LEGEND_TEXT_X, y - 8),
                    ("sans-serif", LEGEND_PX).into_font(),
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
                        (LEGEND_TEXT_X, y - 8),
                        ("sans-serif", NOTE_PX).into_font(),
                    ))
                    .map_err(|e| anyhow!("{e}"))?;
                y += 22;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Draws `panels` into a buffer of the size [`layout`] gives and returns it with its size.
    fn render(title: &str, panels: &[Panel]) -> (Vec<u8>, u32, u32) {
        let (w, h, legend_w) = layout(title, panels).unwrap();
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw_time_panels(&root, title, 1.0, panels, legend_w).unwrap();
            root.present().unwrap();
        }
        (buf, w, h)
    }

    /// Whether every pixel of the outermost `n` columns and rows is white.
    fn border_is_white(buf: &[u8], w: u32, h: u32, n: u32) -> Result<(), String> {
        let px = |x: u32, y: u32| &buf[((y * w + x) * 3) as usize..((y * w + x) * 3 + 3) as usize];
        for y in 0..h {
            for x in (0..n).chain(w - n..w) {
                if px(x, y) != [255, 255, 255] {
                    return Err(format!("pixel ({x}, {y}) of {w} x {h} is drawn"));
                }
            }
        }
        for x in 0..w {
            for y in (0..n).chain(h - n..h) {
                if px(x, y) != [255, 255, 255] {
                    return Err(format!("pixel ({x}, {y}) of {w} x {h} is drawn"));
                }
            }
        }
        Ok(())
    }

    fn series(label: &str, note: Option<&str>) -> Series {
        Series {
            label: label.into(),
            color: FIRST,
            points: (0..=100)
                .map(|i| (i as f64 / 100.0, (i as f64).sin()))
                .collect(),
            end_note: note.map(Into::into),
        }
    }

    /// No legend, note or title leaves the canvas, however long: the canvas's outermost pixels
    /// stay white. With the legend column at its old fixed 250 px, Fig. 4's "integral baseline
    /// (under the NN line)" ran past the right edge; so would the long label here.
    #[test]
    fn no_text_leaves_the_canvas() {
        let long = "integral baseline (under the NN line), a legend far longer than any other";
        let panels = [
            Panel {
                y_label: "cart x (m)".into(),
                series: vec![series("reference model", None), series(long, None)],
            },
            Panel {
                y_label: "theta (deg)".into(),
                series: vec![series(
                    "LQG, flexible plant",
                    Some("stopped: LimitCycle at 1.50 s, and a note longer than its legend"),
                )],
            },
        ];
        let (buf, w, h) = render("Fig. 4: with and without the network", &panels);
        border_is_white(&buf, w, h, 3).unwrap();
        let (_, _, legend_w) = layout("t", &panels).unwrap();
        assert!(
            legend_w > LEGEND_MIN_W,
            "the long legend widened its column: {legend_w}"
        );
        // A title wider than the plots widens the canvas.
        let title = "A title much longer than the figure is wide, ".repeat(4);
        let (buf, w, h) = render(&title, &panels[..1]);
        assert!(w > PLOT_W + legend_w);
        border_is_white(&buf, w, h, 3).unwrap();
    }
}
