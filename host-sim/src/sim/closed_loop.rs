//! The closed-loop scenario: the plant sampled every d, the controller behind a link, the
//! command held over the next period (ZOH); metrics against the controller's reference model.

use super::link::{ControllerLink, InProcess};
use super::metrics::{DivergenceRule, Metrics, PeriodValues, Report};
use crate::cli::common::{PlantArg, ScenarioArgs};
use crate::params::Params;
use crate::plant::{Plant, PlantKind};
use crate::report::csv::{ControllerColumns, Row};
use anyhow::Context;
use fip_shared::{ControllerMode, FaultCounters, SAMPLE_PERIOD_S};
use serde::Serialize;
use std::path::Path;
use std::process::ExitCode;

/// Everything that defines one closed-loop run.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Controller mode.
    pub mode: ControllerMode,
    /// Plant model.
    pub plant: PlantKind,
    /// Plant parameters (the actuator limits in `limits` bind in the plant).
    pub params: Params,
    /// Initial tilt (rad).
    pub theta0_rad: f64,
    /// Length (s).
    pub duration_s: f64,
    /// Stop at the first divergence (true), or run the full duration.
    pub stop_on_divergence: bool,
}

impl Scenario {
    /// The scenario the CLI options describe.
    pub fn from_args(mode: ControllerMode, args: &ScenarioArgs) -> anyhow::Result<Self> {
        args.validate()?;
        let mut params = Params::load_or_nominal(args.params.as_deref())?;
        if let Some(seed) = args.seed {
            params.sensors.seed = seed;
        }
        Ok(Self {
            mode,
            plant: match args.plant {
                PlantArg::Flexible => PlantKind::Flexible,
                PlantArg::Rigid => PlantKind::Rigid,
            },
            params,
            theta0_rad: args.theta0_deg.to_radians(),
            duration_s: args.duration,
            stop_on_divergence: true,
        })
    }

    /// Number of control periods.
    pub fn periods(&self) -> u32 {
        (self.duration_s / SAMPLE_PERIOD_S).round() as u32
    }

    /// The controller's runtime configuration: its output limits are the rig's actuator limits.
    pub fn controller_config(&self) -> fip_firmware::Config {
        fip_firmware::Config {
            u1_max_v: self.params.limits.u1_max_v as f32,
            u2_max_n: self.params.limits.u2_max_n as f32,
            ..Default::default()
        }
    }

    /// The in-process link for this scenario: the firmware controller, configured like it.
    pub fn in_process_link(&self) -> InProcess {
        self.in_process_link_with(fip_firmware::coefficients::COEFFICIENTS)
    }

    /// The same with other coefficients (a design made at run time,
    /// [`crate::design::codegen::coefficients`]).
    pub fn in_process_link_with(&self, coeffs: fip_firmware::Coefficients) -> InProcess {
        InProcess::with_coefficients(self.mode, self.controller_config(), coeffs)
    }
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// One row per period.
    pub rows: Vec<Row>,
    /// The metrics.
    pub report: Report,
    /// The controller's fault counters at the end.
    pub faults: FaultCounters,
    /// Why the link failed, if it did (the plant then held a safe zero input).
    pub link_error: Option<String>,
}

/// Runs `scn` with the controller behind `link`.
///
/// Per period k: the plant is sampled (y3 sees the input held since k-1), the link returns the
/// command for sample k, the plant holds it over [t_k, t_k + d]. A link failure ends the run with
/// the actuators at zero (the rig's safe output) and is reported, never hidden.
pub fn run(scn: &Scenario, link: &mut dyn ControllerLink) -> anyhow::Result<RunResult> {
    let mut plant = Plant::new(&scn.params, scn.plant)?;
    plant.reset(scn.theta0_rad);
    let periods = scn.periods();
    let mut metrics = Metrics::new(
        DivergenceRule::new(scn.params.limits.track_half_m),
        SAMPLE_PERIOD_S,
    );
    let mut rows = Vec::with_capacity(periods as usize + 1);
    let mut faults = FaultCounters::default();
    let mut link_error = None;
    for k in 0..=periods {
        let sample = plant.sample(k);
        let cmd = match link.exchange(&sample) {
            Ok(cmd) => cmd,
            Err(e) => {
                plant.apply(0.0, 0.0);
                link_error = Some(format!("at sample {k} (t = {:.3} s): {e}", plant.t_s()));
                break;
            }
        };
        faults = cmd.telemetry.faults;
        let tel = cmd.telemetry;
        let o = plant.observe();
        // What the plant applies over the coming period (after its own saturation).
        plant.apply(cmd.u1_v as f64, cmd.u2_n as f64);
        let applied = plant.observe();
        let ctrl = ControllerColumns {
            x_ref_m: tel.x_ref_m as f64,
            theta_ref_rad: tel.theta_ref_rad as f64,
            y3_ref_m_s2: tel.y3_ref_m_s2 as f64,
            u_ad1: tel.u_ad1 as f64,
            u_ad2: tel.u_ad2 as f64,
            norm_m: tel.norm_m as f64,
            norm_n: tel.norm_n as f64,
        };
        let row = Row::of_period(&o, &sample, (applied.u1_v, applied.u2_n), Some(ctrl));
        rows.push(row);
        let diverged = metrics.add(&PeriodValues {
            t_s: o.t_s,
            x_m: o.x_m,
            theta_rad: o.theta_rad,
            x_ref_m: ctrl.x_ref_m,
            theta_ref_rad: ctrl.theta_ref_rad,
            y3_m_s2: o.y3_true_m_s2,
            u1_v: applied.u1_v,
            u2_n: applied.u2_n,
        });
        if diverged.is_some() && scn.stop_on_divergence {
            break;
        }
        if k < periods {
            plant.advance();
        }
    }
    Ok(RunResult {
        rows,
        report: metrics.report(),
        faults,
        link_error,
    })
}

/// `summary.json` of one run.
#[derive(Clone, Debug, Serialize)]
pub struct Summary<'a> {
    /// Controller mode.
    pub controller: &'static str,
    /// Plant model.
    pub plant: &'static str,
    /// Initial tilt (deg).
    pub theta0_deg: f64,
    /// Requested length (s).
    pub duration_s: f64,
    /// Actuator limits in force (V, N).
    pub u1_max_v: f64,
    /// Thruster limit (N).
    pub u2_max_n: f64,
    /// The metrics.
    #[serde(flatten)]
    pub report: &'a Report,
    /// The controller's fault counters.
    pub faults: FaultsJson,
    /// Link failure, or null.
    pub link_error: Option<&'a str>,
}

/// Fault counters as JSON.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FaultsJson {
    /// Non-finite samples.
    pub non_finite: u32,
    /// Out-of-range samples.
    pub out_of_range: u32,
    /// Time jumps.
    pub time_jump: u32,
    /// Repeated or backward times.
    pub time_repeat: u32,
}

impl From<FaultCounters> for FaultsJson {
    fn from(f: FaultCounters) -> Self {
        Self {
            non_finite: f.non_finite,
            out_of_range: f.out_of_range,
            time_jump: f.time_jump,
            time_repeat: f.time_repeat,
        }
    }
}

impl RunResult {
    /// The summary of this run of `scn`, with `extra` keys merged in (HIL/PIL figures).
    pub fn summary_json(
        &self,
        scn: &Scenario,
        extra: &serde_json::Map<String, serde_json::Value>,
    ) -> serde_json::Value {
        let s = Summary {
            controller: scn.mode.name(),
            plant: match scn.plant {
                PlantKind::Flexible => "flexible",
                PlantKind::Rigid => "rigid",
            },
            theta0_deg: scn.theta0_rad.to_degrees(),
            duration_s: scn.duration_s,
            u1_max_v: scn.params.limits.u1_max_v,
            u2_max_n: scn.params.limits.u2_max_n,
            report: &self.report,
            faults: self.faults.into(),
            link_error: self.link_error.as_deref(),
        };
        let mut v = serde_json::to_value(s).expect("plain data serialises");
        if let serde_json::Value::Object(m) = &mut v {
            for (k, x) in extra {
                m.insert(k.clone(), x.clone());
            }
        }
        v
    }

    /// Writes `dir/run.csv` and `dir/summary.json`.
    pub fn write(
        &self,
        dir: &Path,
        scn: &Scenario,
        extra: &serde_json::Map<String, serde_json::Value>,
    ) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        crate::report::csv::write_file(&dir.join("run.csv"), &self.rows)?;
        let json = serde_json::to_string_pretty(&self.summary_json(scn, extra))?;
        std::fs::write(dir.join("summary.json"), json + "\n")?;
        Ok(())
    }

    /// One line for the terminal.
    pub fn one_line(&self) -> String {
        let r = &self.report;
        let state = match (r.diverged, r.divergence, r.diverged_at_s) {
            (true, Some(d), Some(t)) => format!("DIVERGED ({d:?} at {t:.3} s)"),
            _ => "bounded".to_string(),
        };
        format!(
            "{state}; rms x err {:.4} m, rms theta err {:.4} rad, rms y3 {:.3} m/s^2, max |u1| {:.1} V, max |u2| {:.2} N",
            r.rms_x_err_m, r.rms_theta_err_rad, r.rms_y3_m_s2, r.max_abs_u1_v, r.max_abs_u2_n
        )
    }
}

/// Exit code of a run whose link failed (controller died, protocol violation, timeout).
pub const EXIT_LINK_FAULT: u8 = 2;

/// Runs the scenario of `args` behind `link`, writes its files, and prints one line. The entry
/// point of `run`, `hil` and `pil`: `extra_summary` is called once after the last period (also
/// after a link failure) and its keys (HIL/PIL figures) are merged into summary.json. The exit
/// code is [`EXIT_LINK_FAULT`] when the link failed (the files are still written).
pub fn run_with_link(
    mode: ControllerMode,
    args: &ScenarioArgs,
    link: &mut dyn ControllerLink,
    extra_summary: &mut dyn FnMut() -> serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<ExitCode> {
    let scn = Scenario::from_args(mode, args)?;
    let result = run(&scn, link)?;
    let extra = extra_summary();
    result.write(&args.out, &scn, &extra)?;
    println!(
        "{} on the {:?} plant: {}",
        mode.name(),
        scn.plant,
        result.one_line()
    );
    println!("wrote {}", args.out.display());
    match &result.link_error {
        Some(e) => {
            eprintln!("host-sim: link failed {e}; the plant held a safe zero input");
            Ok(ExitCode::from(EXIT_LINK_FAULT))
        }
        None => Ok(ExitCode::SUCCESS),
    }
}

/// `host-sim run --controller MODE`.
pub fn run_cli(mode: ControllerMode, args: &ScenarioArgs) -> anyhow::Result<ExitCode> {
    let scn = Scenario::from_args(mode, args)?;
    let mut link = scn.in_process_link();
    run_with_link(mode, args, &mut link, &mut serde_json::Map::new)
}
