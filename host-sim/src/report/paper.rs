//! The paper study's report: the metrics table, summary.json, and Figs. 3 and 4.

use super::csv::{ControllerColumns, Row};
use super::plots::{self, Panel, Series};
use crate::design::{codegen, Design, DesignConfig, ProcessNoise};
use crate::params::Params;
use crate::plant::PlantKind;
use crate::sim::closed_loop::{self, RunResult, Scenario};
use crate::sim::linear_loop;
use crate::sim::paper::{cut_pct, Case, Variant};
use fip_firmware::Coefficients;
use fip_shared::ControllerMode;
use plotters::style::RGBColor;
use serde_json::{json, Map, Value};
use std::fmt::Write as _;
use std::path::Path;

/// The modes run on every sweep variant.
pub const SWEEP_MODES: [ControllerMode; 3] = [
    ControllerMode::Decentralized,
    ControllerMode::Coordinated,
    ControllerMode::Integral,
];

/// Damping ratios at which the LQG-only loop's linear stability is evaluated.
const DAMPING_GRID: [f64; 8] = [0.0, 0.0005, 0.001, 0.002, 0.003, 0.005, 0.01, 0.02];

/// Everything the study found, ready to print and write.
pub struct Study {
    summary: Map<String, Value>,
    table: String,
}

fn find<'a>(results: &'a [(Case, RunResult)], name: &str) -> Option<&'a RunResult> {
    results.iter().find(|(c, _)| c.name == name).map(|(_, r)| r)
}

/// Cuts of `new` against `base` for x, theta and y3 (percent; y3 as a change).
fn comparison(base: &RunResult, new: &RunResult) -> Value {
    let (b, n) = (&base.report, &new.report);
    json!({
        "x_err_cut_pct": cut_pct(b.rms_x_err_m, n.rms_x_err_m),
        "theta_err_cut_pct": cut_pct(b.rms_theta_err_rad, n.rms_theta_err_rad),
        "y3_change_pct": -cut_pct(b.rms_y3_m_s2, n.rms_y3_m_s2),
    })
}

/// A percentage of a [`comparison`] (NaN when missing).
fn pct(cmp: &Value, key: &str) -> f64 {
    cmp[key].as_f64().unwrap_or(f64::NAN)
}

impl Study {
    /// Computes the linear figures, the comparisons and the sensitivity studies.
    pub fn build(
        params: &Params,
        results: &[(Case, RunResult)],
        sweep: &[(Variant, Vec<(Case, RunResult)>)],
        sensitivity: bool,
    ) -> anyhow::Result<Self> {
        let mut summary = Map::new();
        summary.insert("provenance".into(), crate::provenance::json());
        let mut table = String::new();
        writeln!(
            table,
            "| case | diverged | rms x err (m) | rms theta err (rad) | rms y3 (m/s^2) | max abs u1 (V) | max abs u2 (N) | linear max Re (1/s) |"
        )?;
        writeln!(table, "|---|---|---|---|---|---|---|---|")?;
        for (case, r) in results {
            let scn = &case.scenario;
            let mut extra = Map::new();
            let mut lin = String::from("-");
            if case.linear {
                let re = linear_loop::max_real_part(&scn.params, scn.plant, scn.mode)?;
                extra.insert("linear_max_real_1_s".into(), json!(re));
                lin = format!("{re:+.3}");
            }
            summary.insert(case.name.clone(), r.summary_json(scn, &extra));
            let rep = &r.report;
            let div = match (rep.diverged_at_s, rep.divergence) {
                (Some(t), Some(d)) => format!("yes, {d:?} at {t:.2} s"),
                _ => "no".into(),
            };
            writeln!(
                table,
                "| {} | {div} | {:.4} | {:.4} | {:.3} | {:.1} | {:.2} | {lin} |",
                case.name,
                rep.rms_x_err_m,
                rep.rms_theta_err_rad,
                rep.rms_y3_m_s2,
                rep.max_abs_u1_v,
                rep.max_abs_u2_n
            )?;
        }

        let mut cmp = Map::new();
        for (base, new) in [
            ("decentralized", "coordinated"),
            ("decentralized", "integral"),
            ("integral", "coordinated"),
            ("decentralized-10v", "coordinated-10v"),
            ("decentralized-10v", "integral-10v"),
        ] {
            if let (Some(b), Some(n)) = (find(results, base), find(results, new)) {
                cmp.insert(format!("{new}_vs_{base}"), comparison(b, n));
            }
        }
        summary.insert("comparisons".into(), Value::Object(cmp.clone()));
        writeln!(
            table,
            "\n| comparison | x err cut (%) | theta err cut (%) | y3 change (%) |"
        )?;
        writeln!(table, "|---|---|---|---|")?;
        for (name, v) in &cmp {
            writeln!(
                table,
                "| {name} | {:.1} | {:.1} | {:+.1} |",
                pct(v, "x_err_cut_pct"),
                pct(v, "theta_err_cut_pct"),
                pct(v, "y3_change_pct")
            )?;
        }

        if !sweep.is_empty() {
            let mut rows = Vec::new();
            writeln!(
                table,
                "\n| variant | decentralized diverged | coordinated diverged | x err cut (%) | theta err cut (%) | y3 change (%) | integral: x cut (%) | integral: theta cut (%) |"
            )?;
            writeln!(table, "|---|---|---|---|---|---|---|---|")?;
            for (v, runs) in sweep {
                let get = |m: ControllerMode| {
                    runs.iter()
                        .find(|(c, _)| c.scenario.mode == m)
                        .map(|(_, r)| r)
                };
                let (Some(d), Some(c), Some(i)) = (
                    get(ControllerMode::Decentralized),
                    get(ControllerMode::Coordinated),
                    get(ControllerMode::Integral),
                ) else {
                    continue;
                };
                let cc = comparison(d, c);
                let ci = comparison(d, i);
                writeln!(
                    table,
                    "| {} | {} | {} | {:.1} | {:.1} | {:+.1} | {:.1} | {:.1} |",
                    v.name,
                    d.report.diverged,
                    c.report.diverged,
                    pct(&cc, "x_err_cut_pct"),
                    pct(&cc, "theta_err_cut_pct"),
                    pct(&cc, "y3_change_pct"),
                    pct(&ci, "x_err_cut_pct"),
                    pct(&ci, "theta_err_cut_pct"),
                )?;
                let runs_json: Map<String, Value> = runs
                    .iter()
                    .map(|(case, r)| {
                        (
                            case.scenario.mode.name().to_string(),
                            r.summary_json(&case.scenario, &Map::new()),
                        )
                    })
                    .collect();
                rows.push(json!({
                    "variant": v.name,
                    "theta0_deg": v.theta0_deg,
                    "ei_nm2": v.params.beam.ei_nm2,
                    "tip_mass_kg": v.params.tip.mass_kg,
                    "runs": runs_json,
                    "coordinated_vs_decentralized": cc,
                    "integral_vs_decentralized": ci,
                }));
            }
            summary.insert("sweep".into(), Value::Array(rows));
            let variants: Vec<Variant> = sweep.iter().map(|(v, _)| v.clone()).collect();
            let (lin_table, lin_json) = adaptive_linear_loops(params, &variants)?;
            table.push_str(&lin_table);
            summary.insert("linear_adaptive_loop".into(), lin_json);
        }

        if sensitivity {
            let mut damping = Vec::new();
            writeln!(
                table,
                "\n| modal damping ratio | LQG-only linear max Re (1/s) |"
            )?;
            writeln!(table, "|---|---|")?;
            for zeta in DAMPING_GRID {
                let mut p = params.clone();
                p.beam.damping_ratio = zeta;
                let re = linear_loop::max_real_part(&p, PlantKind::Flexible, ControllerMode::Lqg)?;
                writeln!(table, "| {zeta} | {re:+.3} |")?;
                damping.push(json!({"damping_ratio": zeta, "lqg_only_linear_max_real_1_s": re}));
            }
            let largest_unstable = largest_unstable_damping(params)?;
            let shown =
                largest_unstable.map_or("none (stable undamped)".into(), |z| format!("{z:.2e}"));
            writeln!(
                table,
                "\nlargest modal damping ratio with the LQG-only loop unstable: {shown}"
            )?;
            summary.insert(
                "damping_sensitivity".into(),
                json!({"grid": damping, "largest_unstable_damping_ratio": largest_unstable}),
            );
            summary.insert(
                "covariance_sensitivity".into(),
                covariance_sensitivity(params, &mut table)?,
            );
        }
        Ok(Self { summary, table })
    }

    /// The metrics tables (Markdown).
    pub fn table(&self) -> &str {
        &self.table
    }

    /// Writes each run's directory, summary.json and the figures under `dir`.
    pub fn write(&self, dir: &Path, results: &[(Case, RunResult)]) -> anyhow::Result<()> {
        for (case, r) in results {
            r.write(&dir.join(&case.name), &case.scenario, &Map::new())?;
        }
        std::fs::write(
            dir.join("summary.json"),
            serde_json::to_string_pretty(&Value::Object(self.summary.clone()))? + "\n",
        )?;
        std::fs::write(dir.join("table.md"), &self.table)?;
        draw_figures(dir, results)
    }
}

/// Process/measurement covariance ratios W/V of the Kalman filter (V = I2).
const COVARIANCE_RATIOS: [f64; 8] = [1e2, 3e2, 1e3, 3e3, 1e4, 1e5, 1e6, 1e7];

/// Beam stiffness factor of the robustness column of the covariance table (the softest plant
/// of the sweep).
const SOFT_BEAM: f64 = 0.7;

/// The decentralized and coordinated runs (10 degrees, 10 s) on the plant of `params`, with a
/// controller of coefficients `coeffs` (a design made at run time).
fn dec_and_coord(params: &Params, coeffs: Coefficients) -> anyhow::Result<(RunResult, RunResult)> {
    let run = |mode| -> anyhow::Result<RunResult> {
        let scn = Scenario {
            mode,
            plant: PlantKind::Flexible,
            params: params.clone(),
            theta0_rad: 10f64.to_radians(),
            duration_s: 10.0,
            stop_on_divergence: true,
            events: Default::default(),
        };
        closed_loop::run(&scn, &mut scn.in_process_link_with(coeffs))
    };
    Ok((
        run(ControllerMode::Decentralized)?,
        run(ControllerMode::Coordinated)?,
    ))
}

/// The estimator's influence, for both process-noise structures over the W/V grid (the rest of
/// the design as the firmware's): the linear loops' largest real parts on the plant of
/// `params`, the 10 degree comparison of Fig. 4 on it, and whether the loops survive a beam
/// 30 % softer.
fn covariance_sensitivity(params: &Params, table: &mut String) -> anyhow::Result<Value> {
    writeln!(
        table,
        "\n| Kalman W | W/V | LQG, rigid plant: max Re (1/s) | LQG, flexible: max Re (1/s) | decentralized: max Re (1/s) | 10 deg: decentralized / coordinated diverged | x err cut (%) | theta err cut (%) | y3 change (%) | EI x{SOFT_BEAM}: decentralized / coordinated diverged |"
    )?;
    writeln!(table, "|---|---|---|---|---|---|---|---|---|---|")?;
    let mut soft = params.clone();
    soft.beam.ei_nm2 *= SOFT_BEAM;
    let mut rows = Vec::new();
    for structure in [ProcessNoise::InputChannel, ProcessNoise::States] {
        for ratio in COVARIANCE_RATIOS {
            let config = DesignConfig {
                process_noise: structure,
                w: ratio,
                v: 1.0,
                ..DesignConfig::default()
            };
            let design = Design::new(&Params::nominal(), &config)?;
            let re = |kind, mode| linear_loop::max_real_part_with(params, kind, mode, &design);
            let rigid = re(PlantKind::Rigid, ControllerMode::Lqg)?;
            let lqg = re(PlantKind::Flexible, ControllerMode::Lqg)?;
            let dec_re = re(PlantKind::Flexible, ControllerMode::Decentralized)?;
            let coeffs = codegen::coefficients(&design);
            let (dec, coord) = dec_and_coord(params, coeffs)?;
            let cmp = comparison(&dec, &coord);
            let (soft_dec, soft_coord) = dec_and_coord(&soft, coeffs)?;
            let diverged = |r: &RunResult| if r.report.diverged { "yes" } else { "no" };
            writeln!(
                table,
                "| {} | {ratio:.0e} | {rigid:+.3} | {lqg:+.3} | {dec_re:+.3} | {} / {} | {:.1} | {:.1} | {:+.1} | {} / {} |",
                structure.name(),
                diverged(&dec),
                diverged(&coord),
                pct(&cmp, "x_err_cut_pct"),
                pct(&cmp, "theta_err_cut_pct"),
                pct(&cmp, "y3_change_pct"),
                diverged(&soft_dec),
                diverged(&soft_coord),
            )?;
            rows.push(json!({
                "process_noise": structure.name(),
                "w_over_v": ratio,
                "lqg_rigid_plant_max_real_1_s": rigid,
                "lqg_only_max_real_1_s": lqg,
                "decentralized_max_real_1_s": dec_re,
                "decentralized_diverged": dec.report.diverged,
                "coordinated_diverged": coord.report.diverged,
                "coordinated_vs_decentralized": cmp,
                "soft_beam_ei_factor": SOFT_BEAM,
                "soft_beam_decentralized_diverged": soft_dec.report.diverged,
                "soft_beam_coordinated_diverged": soft_coord.report.diverged,
            }));
        }
    }
    Ok(Value::Array(rows))
}

/// Bisection for the largest modal damping ratio at which the LQG-only loop is still linearly
/// unstable, in [0, 0.05]; None when it is stable even undamped, 0.05 when still unstable there.
fn largest_unstable_damping(params: &Params) -> anyhow::Result<Option<f64>> {
    let unstable = |zeta: f64| -> anyhow::Result<bool> {
        let mut p = params.clone();
        p.beam.damping_ratio = zeta;
        Ok(linear_loop::max_real_part(&p, PlantKind::Flexible, ControllerMode::Lqg)? > 0.0)
    };
    if !unstable(0.0)? {
        return Ok(None);
    }
    let (mut lo, mut hi) = (0.0, 0.05);
    if unstable(hi)? {
        return Ok(Some(hi));
    }
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if unstable(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some(lo))
}

fn column(r: &RunResult, f: impl Fn(&Row) -> f64) -> Vec<(f64, f64)> {
    r.rows.iter().map(|row| (row.t_s, f(row))).collect()
}

fn ctrl(
    r: &RunResult,
    f: impl Fn(&crate::report::csv::ControllerColumns) -> f64,
) -> Vec<(f64, f64)> {
    r.rows
        .iter()
        .filter_map(|row| row.ctrl.as_ref().map(|c| (row.t_s, f(c))))
        .collect()
}

fn series(label: &str, color: plotters::style::RGBColor, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.into(),
        color,
        points,
        end_note: None,
    }
}

/// The series of run `r`: its points, and where it was stopped if it diverged.
fn run_series(label: &str, color: RGBColor, r: &RunResult, points: Vec<(f64, f64)>) -> Series {
    let end_note = match (r.report.divergence, r.report.diverged_at_s) {
        (Some(d), Some(t)) => Some(format!("stopped: {d:?} at {t:.2} s")),
        _ => None,
    };
    Series {
        end_note,
        ..series(label, color, points)
    }
}

/// One compared run in a figure: its legend, colour and rows.
type Shown<'a> = (&'a str, RGBColor, &'a RunResult);

/// The cart position and angle panels: the reference model (from `reference`'s telemetry) and
/// each run of `runs`.
fn rigid_body_panels(reference: &RunResult, runs: &[Shown]) -> Vec<Panel> {
    let panel = |y_label: &str, truth: fn(&Row) -> f64, refm: fn(&ControllerColumns) -> f64| {
        let mut series = vec![series(
            "reference model",
            plots::REFERENCE,
            ctrl(reference, refm),
        )];
        series.extend(
            runs.iter()
                .map(|&(label, color, r)| run_series(label, color, r, column(r, truth))),
        );
        Panel {
            y_label: y_label.into(),
            series,
        }
    };
    vec![
        panel("cart x (m)", |r| r.x_m, |c| c.x_ref_m),
        panel(
            "theta (deg)",
            |r| r.theta_rad.to_degrees(),
            |c| c.theta_ref_rad.to_degrees(),
        ),
    ]
}

/// The tip acceleration panel of each run of `runs`.
fn y3_panel(runs: &[Shown]) -> Panel {
    Panel {
        y_label: "tip acceleration y3 (m/s^2)".into(),
        series: runs
            .iter()
            .map(|&(label, color, r)| run_series(label, color, r, column(r, |row| row.y3_m_s2)))
            .collect(),
    }
}

fn draw_figures(dir: &Path, results: &[(Case, RunResult)]) -> anyhow::Result<()> {
    let t_max = |r: &RunResult| r.rows.last().map_or(1.0, |row| row.t_s).max(0.1);
    if let (Some(lqg), Some(rigid)) = (find(results, "lqg-only"), find(results, "lqg-rigid-plant"))
    {
        let runs = [
            ("LQG, rigid plant", plots::SECOND, rigid),
            ("LQG, flexible plant", plots::FIRST, lqg),
        ];
        let mut panels = rigid_body_panels(rigid, &runs);
        panels.push(y3_panel(&runs[1..]));
        plots::time_panels(
            &dir.join("fig3.png"),
            "Fig. 3: reference model vs the rigid-model LQG on the flexible plant",
            t_max(rigid).max(t_max(lqg)),
            &panels,
        )?;
    }
    if let (Some(dec), Some(coord)) = (find(results, "decentralized"), find(results, "coordinated"))
    {
        let mut runs = vec![
            ("without NN (decentralized)", plots::FIRST, dec),
            ("with NN (coordinated)", plots::SECOND, coord),
        ];
        let y3 = y3_panel(&runs);
        let theta_err = Panel {
            y_label: "theta - theta_ref (deg)".into(),
            series: runs
                .iter()
                .map(|&(label, color, r)| {
                    let err = |row: &Row| {
                        row.ctrl
                            .map_or(f64::NAN, |c| (row.theta_rad - c.theta_ref_rad).to_degrees())
                    };
                    run_series(label, color, r, column(r, err))
                })
                .collect(),
        };
        if let Some(int) = find(results, "integral") {
            // Drawn before the network's line, which it follows so closely that it hides it.
            runs.insert(
                1,
                ("integral baseline (under the NN line)", plots::THIRD, int),
            );
        }
        let mut panels = rigid_body_panels(coord, &runs);
        panels.push(theta_err);
        panels.push(y3);
        let t = t_max(dec).max(t_max(coord));
        plots::time_panels(
            &dir.join("fig4.png"),
            "Fig. 4: with and without the network",
            t,
            &panels,
        )?;
        plots::time_panels(
            &dir.join("weights.png"),
            "Network weight norms (coordinated run)",
            t_max(coord),
            &[
                Panel {
                    y_label: "||M-hat||_F".into(),
                    series: vec![series(
                        "output weights M-hat",
                        plots::SECOND,
                        ctrl(coord, |c| c.norm_m),
                    )],
                },
                Panel {
                    y_label: "||N-hat||_F".into(),
                    series: vec![series(
                        "hidden-layer weights N-hat",
                        plots::FIRST,
                        ctrl(coord, |c| c.norm_n),
                    )],
                },
                Panel {
                    y_label: "u_ad".into(),
                    series: vec![
                        series("u_ad1 (V)", plots::SECOND, ctrl(coord, |c| c.u_ad1)),
                        series("u_ad2 (N)", plots::FIRST, ctrl(coord, |c| c.u_ad2)),
                    ],
                },
            ],
        )?;
    }
    Ok(())
}

/// The evidence for the fixed error observer, which the paper's Lyapunov argument (24)-(26)
/// does not cover: the largest real part of the linearised sampled closed loop with the
/// adaptation in it (the network linearised about M = 0, N = 0, see
/// [`linear_loop::max_real_part_observer`]), with the fixed and with the printed observer, on
/// the nominal plant and on every plant of the robustness sweep.
pub fn adaptive_linear_loops(
    params: &Params,
    sweep: &[Variant],
) -> anyhow::Result<(String, Value)> {
    let design = Design::new(&Params::nominal(), &DesignConfig::default())?;
    let mut plants = vec![("nominal".to_string(), params.clone())];
    for v in sweep {
        if v.params != *params {
            plants.push((v.name.clone(), v.params.clone()));
        }
    }
    let mut table = String::from(
        "\n| plant | decentralized | coordinated, fixed observer | coordinated, printed observer | coordinated, fixed, rigid plant | coordinated, printed, rigid plant |\n|---|---|---|---|---|---|\n",
    );
    let mut rows = Vec::new();
    for (name, p) in &plants {
        let re = |kind, mode, printed| {
            linear_loop::max_real_part_observer(p, kind, mode, &design, printed)
        };
        let dec = re(PlantKind::Flexible, ControllerMode::Decentralized, false)?;
        let fixed = re(PlantKind::Flexible, ControllerMode::Coordinated, false)?;
        let printed = re(PlantKind::Flexible, ControllerMode::Coordinated, true)?;
        let rigid_fixed = re(PlantKind::Rigid, ControllerMode::Coordinated, false)?;
        let rigid_printed = re(PlantKind::Rigid, ControllerMode::Coordinated, true)?;
        writeln!(
            table,
            "| {name} | {dec:+.3} | {fixed:+.3} | {printed:+.3} | {rigid_fixed:+.3} | {rigid_printed:+.3} |"
        )?;
        rows.push(json!({
            "plant": name,
            "decentralized_max_real_1_s": dec,
            "coordinated_fixed_observer_max_real_1_s": fixed,
            "coordinated_printed_observer_max_real_1_s": printed,
            "rigid_plant_coordinated_fixed_observer_max_real_1_s": rigid_fixed,
            "rigid_plant_coordinated_printed_observer_max_real_1_s": rigid_printed,
        }));
    }
    Ok((table, Value::Array(rows)))
}
