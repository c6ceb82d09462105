//! The README's scenario figures and numbers: a cart set-point step and a tip impulse on the
//! nominal flexible plant, upright at rest (no tilt), 20 s, with decentralized, coordinated and
//! integral in-process (the same runs as `host-sim run --controller MODE --theta0-deg 0
//! --duration 20 --setpoint 1:0.2` and `... --disturbance 1:0.01`: HIL and PIL give the same
//! run.csv, `tests/scenarios.rs`).
//!
//! `cargo run -p fip-host-sim --example scenario_figures -- [OUT_DIR]` writes
//! `setpoint.png` and `disturbance.png` (default `out/scenarios`) and prints the figures.

use anyhow::Result;
use fip_host_sim::cli::common::{Disturbance, ScenarioArgs, SetpointStep};
use fip_host_sim::report::csv::Row;
use fip_host_sim::report::plots::{self, Panel, Series};
use fip_host_sim::sim::closed_loop::{self, RunResult, Scenario};
use fip_shared::ControllerMode;
use plotters::style::RGBColor;
use std::path::PathBuf;

const MODES: [(ControllerMode, &str, RGBColor); 3] = [
    (ControllerMode::Decentralized, "decentralized", plots::FIRST),
    (
        ControllerMode::Coordinated,
        "coordinated (NN)",
        plots::SECOND,
    ),
    (ControllerMode::Integral, "integral", plots::THIRD),
];

fn run(mode: ControllerMode, args: &ScenarioArgs) -> Result<RunResult> {
    let scn = Scenario::from_args(mode, args)?;
    closed_loop::run(&scn, &mut scn.in_process_link())
}

fn series(label: &str, color: RGBColor, r: &RunResult, f: fn(&Row) -> f64) -> Series {
    Series {
        label: label.into(),
        color,
        points: r.rows.iter().map(|row| (row.t_s, f(row))).collect(),
        end_note: None,
    }
}

fn panels(runs: &[(&str, RGBColor, RunResult)], setpoint: bool) -> Vec<Panel> {
    let mut x = Vec::new();
    if setpoint {
        x.push(series("set-point r", plots::REFERENCE, &runs[0].2, |row| {
            row.setpoint_m.unwrap_or(0.0)
        }));
    }
    let mut theta = Vec::new();
    let mut u1 = Vec::new();
    for (label, color, r) in runs {
        x.push(series(label, *color, r, |row| row.x_m));
        theta.push(series(label, *color, r, |row| row.theta_rad.to_degrees()));
        u1.push(series(label, *color, r, |row| row.u1_v));
    }
    vec![
        Panel {
            y_label: "cart x (m)".into(),
            series: x,
        },
        Panel {
            y_label: "theta (deg)".into(),
            series: theta,
        },
        Panel {
            y_label: "u1 (V)".into(),
            series: u1,
        },
    ]
}

fn main() -> Result<()> {
    let out: PathBuf = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("out/scenarios"), PathBuf::from);
    std::fs::create_dir_all(&out)?;
    let base = ScenarioArgs {
        theta0_deg: 0.0,
        duration: 20.0,
        out: out.clone(),
        ..Default::default()
    };
    let step = ScenarioArgs {
        setpoint: Some(SetpointStep { t_s: 1.0, x_m: 0.2 }),
        ..base.clone()
    };
    let kick = ScenarioArgs {
        disturbance: Some(Disturbance {
            t_s: 1.0,
            impulse_ns: 0.01,
        }),
        ..base
    };
    let mut step_runs = Vec::new();
    let mut kick_runs = Vec::new();
    for (mode, label, color) in MODES {
        let r = run(mode, &step)?;
        let sp = r
            .events
            .as_ref()
            .and_then(|e| e.setpoint.clone())
            .expect("a set-point run");
        println!(
            "set-point 0.2 m at 1 s, {label}: {}; overshoot {:.1} %, undershoot {:.1} mm, \
             settling (5 %) {} s, rms x - r {:.4} m, final x - r {:+.2} mm, peak |theta| {:.2} deg",
            if r.report.diverged {
                "DIVERGED"
            } else {
                "bounded"
            },
            sp.overshoot_pct,
            sp.undershoot_m * 1e3,
            sp.settling_after_s
                .map_or("-".into(), |t| format!("{t:.2}")),
            sp.rms_x_setpoint_err_m,
            sp.final_x_err_m * 1e3,
            sp.peak_abs_theta_rad.to_degrees()
        );
        step_runs.push((label, color, r));
        let r = run(mode, &kick)?;
        let dr = r
            .events
            .as_ref()
            .and_then(|e| e.disturbance.clone())
            .expect("a disturbance run");
        println!(
            "impulse 0.01 N s at 1 s, {label}: {}; peak |theta| {:.2} deg, cart excursion {:.0} mm, \
             back within 10 % of the peak after {} s, final |theta| {:.3} deg",
            if r.report.diverged { "DIVERGED" } else { "bounded" },
            dr.peak_abs_theta_rad.to_degrees(),
            dr.peak_abs_x_dev_m * 1e3,
            dr.theta_decay_after_s.map_or("- (not within 20)".into(), |t| format!("{t:.2}")),
            dr.final_abs_theta_rad.to_degrees()
        );
        kick_runs.push((label, color, r));
    }
    plots::time_panels(
        &out.join("setpoint.png"),
        "Cart set-point step to 0.2 m at 1 s (flexible plant, upright start)",
        20.0,
        &panels(&step_runs, true),
    )?;
    plots::time_panels(
        &out.join("disturbance.png"),
        "Tip impulse 0.01 N s at 1 s (flexible plant, upright start)",
        20.0,
        &panels(&kick_runs, false),
    )?;
    println!("wrote {}/setpoint.png, disturbance.png", out.display());
    Ok(())
}
