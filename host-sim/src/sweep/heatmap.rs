//! Heatmaps of a grid sweep over two axes (or one): read back from `sweep.csv`, so a merged
//! sweep draws the same pictures as an unsharded one.
//!
//! - `stability.png`: one panel per controller, each cell green (bounded for the whole run) or
//!   red (diverged, with the time);
//! - `cuts_vs_decentralized.png`, `cuts_vs_integral.png`: coordinated's cut of the rms cart and
//!   angle errors against that baseline, in percent, per cell (blue: coordinated better, red:
//!   worse; grey: one of the two diverged).

use crate::report::plots::ensure_font;
use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One row of `sweep.csv`, as far as the maps need it.
#[derive(Clone, Debug)]
struct Cell {
    values: Vec<f64>,
    controller: String,
    diverged: bool,
    diverged_at_s: Option<f64>,
    rms_x: f64,
    rms_theta: f64,
}

fn parse(csv: &str) -> Result<(Vec<String>, Vec<Cell>)> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines
        .next()
        .context("empty sweep.csv")?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|c| *c == name)
            .with_context(|| format!("sweep.csv has no {name} column"))
    };
    let mode_col = col("controller")?;
    let (div, at, rx, rt) = (
        col("diverged")?,
        col("diverged_at_s")?,
        col("rms_x_err_m")?,
        col("rms_theta_err_rad")?,
    );
    let axes: Vec<String> = header[1..mode_col].iter().map(|s| s.to_string()).collect();
    let mut cells = Vec::new();
    for line in lines {
        let c: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> Result<f64> {
            c.get(i)
                .and_then(|v| v.parse().ok())
                .with_context(|| format!("bad row '{line}'"))
        };
        cells.push(Cell {
            values: (1..mode_col).map(num).collect::<Result<_>>()?,
            controller: c[mode_col].to_string(),
            diverged: c[div] == "true",
            diverged_at_s: c[at].parse().ok(),
            rms_x: num(rx)?,
            rms_theta: num(rt)?,
        });
    }
    Ok((axes, cells))
}

/// The distinct values of axis `i`, sorted.
fn levels(cells: &[Cell], i: usize) -> Vec<f64> {
    let mut v: Vec<f64> = cells.iter().map(|c| c.values[i]).collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

/// A panel's cells: (ix, iy) -> colour and label.
type Cells = BTreeMap<(usize, usize), (RGBColor, String)>;

/// Draws panels of a grid: per panel a title and, per (ix, iy) cell, a colour and a label.
fn draw(
    path: &Path,
    title: &str,
    axes: &[String],
    xs: &[f64],
    ys: &[f64],
    panels: &[(String, Cells)],
) -> Result<()> {
    ensure_font()?;
    let w = 520 * panels.len() as u32;
    let root = BitMapBackend::new(path, (w.max(600), 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((1, panels.len()));
    let (nx, ny) = (xs.len(), ys.len());
    // Four significant digits, trailing zeros dropped (a linspace value like 0.15000000000000002
    // reads 0.15).
    let fmt = |v: f64| {
        let s = format!("{v:.4e}");
        s.parse::<f64>().map_or(s, |r| format!("{r}"))
    };
    // One row: a segmented range needs two cells; the row spans both.
    let y_top = |iy: usize| {
        if ny == 1 {
            SegmentValue::Last
        } else {
            SegmentValue::Exact(iy + 1)
        }
    };
    let y_mid = |iy: usize| {
        if ny == 1 {
            SegmentValue::Exact(1)
        } else {
            SegmentValue::CenterOf(iy)
        }
    };
    for (area, (name, cells)) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(if ny > 1 { 80 } else { 20 })
            // A segmented range a..b has b - a + 1 cells (its last one is `Last`).
            .build_cartesian_2d(
                (0..nx - 1).into_segmented(),
                (0..(ny - 1).max(1)).into_segmented(),
            )
            .map_err(|e| anyhow!("{e}"))?;
        // Tick labels at the cells' centres, with the swept value.
        let label = |levels: &[f64], v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(i) => levels.get(*i).map_or(String::new(), |v| fmt(*v)),
            SegmentValue::Last => levels.last().map_or(String::new(), |v| fmt(*v)),
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(axes[0].as_str())
            .y_desc(axes.get(1).map_or("", |s| s.as_str()))
            .x_labels(nx + 1)
            .y_labels(ny + 1)
            .x_label_formatter(&|v| label(xs, v))
            .y_label_formatter(&|v| if ny > 1 { label(ys, v) } else { String::new() })
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (&(ix, iy), (color, text)) in cells {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [
                        (SegmentValue::Exact(ix), SegmentValue::Exact(iy)),
                        (SegmentValue::Exact(ix + 1), y_top(iy)),
                    ],
                    color.filled(),
                )))
                .map_err(|e| anyhow!("{e}"))?;
            let style = ("sans-serif", 14)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Center, VPos::Center));
            chart
                .draw_series(std::iter::once(Text::new(
                    text.clone(),
                    (SegmentValue::CenterOf(ix), y_mid(iy)),
                    style,
                )))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Blue for a positive cut (better), red for a negative one, saturating at +-100 %.
fn cut_color(pct: f64) -> RGBColor {
    let a = (pct.abs() / 100.0).min(1.0);
    let fade = |c: u8| (255.0 - a * (255.0 - c as f64)) as u8;
    if pct >= 0.0 {
        RGBColor(fade(33), fade(102), fade(172))
    } else {
        RGBColor(fade(178), fade(24), fade(43))
    }
}

/// Writes the maps of the grid sweep in `csv` into `dir`; returns the files written. A sweep
/// over more than two axes (or a Monte Carlo sample) has no grid to draw: nothing is written.
pub fn write_maps(csv: &str, dir: &Path) -> Result<Vec<PathBuf>> {
    let (axes, cells) = parse(csv)?;
    if axes.is_empty() || axes.len() > 2 {
        return Ok(Vec::new());
    }
    let xs = levels(&cells, 0);
    let ys = if axes.len() == 2 {
        levels(&cells, 1)
    } else {
        vec![0.0]
    };
    let at = |c: &Cell| -> (usize, usize) {
        let ix = xs.iter().position(|v| *v == c.values[0]).unwrap_or(0);
        let iy = if axes.len() == 2 {
            ys.iter().position(|v| *v == c.values[1]).unwrap_or(0)
        } else {
            0
        };
        (ix, iy)
    };
    let mut modes: Vec<String> = Vec::new();
    for c in &cells {
        if !modes.contains(&c.controller) {
            modes.push(c.controller.clone());
        }
    }
    let by_mode = |m: &str| -> BTreeMap<(usize, usize), &Cell> {
        cells
            .iter()
            .filter(|c| c.controller == m)
            .map(|c| (at(c), c))
            .collect()
    };
    let mut written = Vec::new();
    let stability: Vec<_> = modes
        .iter()
        .map(|m| {
            let cells = by_mode(m)
                .into_iter()
                .map(|(k, c)| {
                    let v = if c.diverged {
                        let t = c
                            .diverged_at_s
                            .map_or(String::new(), |t| format!(" {t:.1}s"));
                        (RGBColor(214, 96, 77), format!("x{t}"))
                    } else {
                        (RGBColor(127, 191, 123), "ok".to_string())
                    };
                    (k, v)
                })
                .collect();
            (m.clone(), cells)
        })
        .collect();
    let path = dir.join("stability.png");
    draw(
        &path,
        "Bounded (ok) or diverged (x, at time)",
        &axes,
        &xs,
        &ys,
        &stability,
    )?;
    written.push(path);

    let coordinated = by_mode("coordinated");
    for base in ["decentralized", "integral"] {
        let b = by_mode(base);
        if coordinated.is_empty() || b.is_empty() {
            continue;
        }
        let mut panels = Vec::new();
        for (what, get) in [
            (
                "rms x error cut (%)",
                (|c: &Cell| c.rms_x) as fn(&Cell) -> f64,
            ),
            ("rms theta error cut (%)", |c: &Cell| c.rms_theta),
        ] {
            let mut grid = BTreeMap::new();
            for (k, c) in &coordinated {
                let Some(bc) = b.get(k) else { continue };
                let v = if c.diverged || bc.diverged {
                    (RGBColor(200, 200, 200), "div".to_string())
                } else {
                    let pct = 100.0 * (1.0 - get(c) / get(bc));
                    // +0.0 turns a rounded -0 into 0.
                    (cut_color(pct), format!("{}", pct.round() + 0.0))
                };
                grid.insert(*k, v);
            }
            panels.push((what.to_string(), grid));
        }
        let path = dir.join(format!("cuts_vs_{base}.png"));
        draw(
            &path,
            &format!("Coordinated against {base}: error cut (%)"),
            &axes,
            &xs,
            &ys,
            &panels,
        )?;
        written.push(path);
    }
    Ok(written)
}
