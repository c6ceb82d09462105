//! The closed-loop scenario: the plant sampled every d, the controller behind a link, the
//! command held over the next period (ZOH); metrics against the controller's reference model.

use super::interrupt;
use super::link::{ControllerLink, ControllerSpec, InProcess, LinkError, CHECK_FAILED_KEY};
use super::metrics::{DivergenceRule, Metrics, PeriodValues, Report};
use crate::cli::common::{
    first_period_at, DesignFor, Disturbance, PlantArg, ScenarioArgs, SetpointStep,
};
use crate::params::Params;
use crate::plant::{Plant, PlantKind};
use crate::report::csv::{ControllerColumns, Row};
use crate::telemetry::{PeriodView, TelemetryPublisher};
use anyhow::Context;
use fip_shared::{ControllerMode, FaultCounters, SAMPLE_PERIOD_S};
use serde::Serialize;
use std::path::{Path, PathBuf};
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
    /// A tip impulse and a cart set-point step, if any (`--disturbance`, `--setpoint`).
    pub events: Events,
}

/// What happens in a run besides the initial tilt: a tip impulse and a cart set-point step,
/// both on the sample grid (the first period at or after their time). Plant side: the impulse
/// is pushed into the plant ([`Plant::push_tip`]), the set-point written into every sample
/// (`cart_setpoint_m`), so every link (in-process, HIL, PIL) runs the same scenario.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Events {
    /// `--disturbance T_S:IMPULSE_NS`.
    pub disturbance: Option<Disturbance>,
    /// `--setpoint T_S:X_M`.
    pub setpoint: Option<SetpointStep>,
}

impl Events {
    /// None.
    pub const NONE: Events = Events {
        disturbance: None,
        setpoint: None,
    };

    /// Whether there is any.
    pub fn any(&self) -> bool {
        self.disturbance.is_some() || self.setpoint.is_some()
    }

    /// The cart set-point of sample k (m): 0 before the step.
    pub fn setpoint_at(&self, k: u32) -> f64 {
        match self.setpoint {
            Some(r) if k >= first_period_at(r.t_s) => r.x_m,
            _ => 0.0,
        }
    }

    /// The impulse (N s) delivered over period k (from t_k to t_k + d), if any.
    pub fn impulse_at(&self, k: u32) -> Option<f64> {
        self.disturbance
            .filter(|q| k == first_period_at(q.t_s))
            .map(|q| q.impulse_ns)
    }
}

impl Scenario {
    /// The scenario the CLI options describe.
    pub fn from_args(mode: ControllerMode, args: &ScenarioArgs) -> anyhow::Result<Self> {
        Ok(Self::with_setup(mode, args)?.0)
    }

    /// The scenario the CLI options describe and how its controller is set up (the design
    /// `--design-for` asks for, the parameter file's hash): what [`run_with_link`] runs and
    /// records. The parameter file is read once.
    pub fn with_setup(
        mode: ControllerMode,
        args: &ScenarioArgs,
    ) -> anyhow::Result<(Self, RunSetup)> {
        args.validate()?;
        let (mut params, params_sha256) = match args.params.as_deref() {
            Some(p) => {
                let (params, sha) = Params::load_with_sha256(p)?;
                (params, Some(sha))
            }
            None => (Params::nominal(), None),
        };
        if let Some(seed) = args.seed {
            params.sensors.seed = seed;
        }
        crate::cli::common::check_setpoint_travel(args.setpoint, params.limits.track_half_m)?;
        let kind: PlantKind = args.plant.into();
        // The plant is built once here so that what it refuses (e.g. a sub-step count past the
        // limit) is refused before a link is started.
        Plant::new(&params, kind)?;
        let coefficients = match args.design_for {
            DesignFor::Nominal => fip_firmware::coefficients::COEFFICIENTS,
            DesignFor::Params => design_for(&params)?,
        };
        let setup = RunSetup {
            params_file: args.params.clone(),
            params_sha256,
            designed_for: args.design_for,
            coefficients,
            csv_every: args.csv_every,
        };
        let scn = Self::from_params(mode, args, params);
        Ok((scn, setup))
    }

    fn from_params(mode: ControllerMode, args: &ScenarioArgs, params: Params) -> Self {
        Self {
            mode,
            plant: match args.plant {
                PlantArg::Flexible => PlantKind::Flexible,
                PlantArg::Rigid => PlantKind::Rigid,
            },
            params,
            theta0_rad: args.theta0_deg.to_radians(),
            duration_s: args.duration,
            stop_on_divergence: true,
            events: Events {
                disturbance: args.disturbance,
                setpoint: args.setpoint,
            },
        }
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

    /// The controller of this scenario: its mode, [`Self::controller_config`], the nominal
    /// coefficients (what every link is configured with by [`run_with_link`]).
    pub fn controller_spec(&self) -> ControllerSpec {
        ControllerSpec::new(self.mode, self.controller_config())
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

/// The controller designed for `params` at run time (the same design `host-sim design
/// --params FILE --emit` bakes into a firmware build), rounded to its f32 coefficients.
pub fn design_for(params: &Params) -> anyhow::Result<fip_firmware::Coefficients> {
    let design = crate::design::Design::new(params, &crate::design::DesignConfig::default())
        .context("designing the controller for the --params plant")?;
    Ok(crate::design::codegen::coefficients(&design))
}

/// How a run's controller is set up and what else reproduces the run: the keys
/// [`run_with_link`] adds to summary.json besides the scenario's.
#[derive(Clone, Debug)]
pub struct RunSetup {
    /// The `--params` file, if one was given.
    pub params_file: Option<PathBuf>,
    /// SHA-256 of its bytes (hex).
    pub params_sha256: Option<String>,
    /// The plant the controller was designed for.
    pub designed_for: DesignFor,
    /// The coefficients the controller runs with.
    pub coefficients: fip_firmware::Coefficients,
    /// Every how many periods a row goes to run.csv.
    pub csv_every: u32,
}

impl RunSetup {
    /// The controller of `scn` with these coefficients.
    pub fn spec(&self, scn: &Scenario) -> ControllerSpec {
        ControllerSpec {
            coefficients: self.coefficients,
            ..scn.controller_spec()
        }
    }

    /// One line for the terminal: which plant the controller was designed for.
    pub fn design_line(&self) -> String {
        let sha = super::link::coefficients_sha256_hex(&self.coefficients);
        match (self.designed_for, &self.params_file) {
            (DesignFor::Params, Some(p)) => format!(
                "controller designed for the --params plant ({}), coefficients {}",
                p.display(),
                &sha[..16]
            ),
            (_, Some(p)) => format!(
                "controller designed for the NOMINAL plant, not for {} (the plant run); \
                 --design-for params redesigns it; coefficients {}",
                p.display(),
                &sha[..16]
            ),
            (_, None) => format!(
                "controller designed for the nominal plant, coefficients {}",
                &sha[..16]
            ),
        }
    }

    /// The reproducibility keys of summary.json (see the README): `params`, `params_file`,
    /// `params_sha256`, `seed`, `version`, `git_commit`, `link`, `designed_for`,
    /// `coefficients_sha256`, `csv_every`, `command_line` and `cwd`.
    pub fn summary_keys(
        &self,
        scn: &Scenario,
        link: &str,
    ) -> serde_json::Map<String, serde_json::Value> {
        use serde_json::{json, Value};
        let mut m = serde_json::Map::new();
        m.insert(
            "params".into(),
            serde_json::to_value(&scn.params).expect("plain data serialises"),
        );
        m.insert(
            "params_file".into(),
            self.params_file
                .as_ref()
                .map_or(Value::Null, |p| json!(p.display().to_string())),
        );
        m.insert(
            "params_sha256".into(),
            self.params_sha256
                .as_ref()
                .map_or(Value::Null, |s| json!(s)),
        );
        m.insert("seed".into(), json!(scn.params.sensors.seed));
        m.insert("version".into(), json!(crate::provenance::VERSION));
        m.insert("git_commit".into(), json!(crate::provenance::GIT_COMMIT));
        m.insert("link".into(), json!(link));
        m.insert("designed_for".into(), json!(self.designed_for.name()));
        m.insert(
            "coefficients_sha256".into(),
            json!(super::link::coefficients_sha256_hex(&self.coefficients)),
        );
        m.insert("csv_every".into(), json!(self.csv_every));
        m.insert("command_line".into(), json!(command_line()));
        m.insert(
            "cwd".into(),
            std::env::current_dir().map_or(Value::Null, |d| json!(d.display().to_string())),
        );
        m
    }
}

static COMMAND_LINE: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();

/// Records `argv` (after the executable) as the command line of the runs of this process in
/// their summary.json, instead of the process's own (`host-sim rerun` records the command it
/// repeats, so a repeat can be repeated). Only the first call counts.
pub fn set_command_line(argv: Vec<String>) {
    let _ = COMMAND_LINE.set(argv);
}

/// The command line summary.json records: [`set_command_line`]'s, else this process's.
pub fn command_line() -> Vec<String> {
    COMMAND_LINE
        .get()
        .cloned()
        .unwrap_or_else(|| std::env::args().skip(1).collect())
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
    /// The termination signal that stopped the run early, if one did.
    pub interrupted: Option<i32>,
    /// Simulated time of the last period run (s).
    pub t_reached_s: f64,
    /// The response to the scenario's events (null without any).
    pub events: Option<EventsReport>,
}

/// Runs `scn` with the controller behind `link`.
///
/// Per period k: the plant is sampled (y3 sees the input held since k-1), the link returns the
/// command for sample k, the plant holds it over [t_k, t_k + d]. A link failure ends the run with
/// the actuators at zero (the rig's safe output) and is reported, never hidden. A termination
/// request ([`interrupt`], when its handlers are installed) ends the run at the next period, with
/// the rows so far. The link is used as it is (configured by the caller, see
/// [`run_with_link`]).
pub fn run(scn: &Scenario, link: &mut dyn ControllerLink) -> anyhow::Result<RunResult> {
    run_observed(scn, link, 1, &mut |_| {})
}

/// [`run`], keeping the row of every `keep_every`-th period only (k = 0, N, 2N, ...; the
/// metrics still see every period) and showing each period to `on_period` (progress, the live
/// telemetry).
pub fn run_observed(
    scn: &Scenario,
    link: &mut dyn ControllerLink,
    keep_every: u32,
    on_period: &mut dyn FnMut(&PeriodView<'_>),
) -> anyhow::Result<RunResult> {
    let keep_every = keep_every.max(1);
    let link_name = crate::telemetry::link_bytes(&link.name());
    let mut plant = Plant::new(&scn.params, scn.plant)?;
    plant.reset(scn.theta0_rad);
    let periods = scn.periods();
    let mut metrics = Metrics::new(
        DivergenceRule::new(scn.params.limits.track_half_m),
        SAMPLE_PERIOD_S,
    );
    let mut rows = Vec::with_capacity((periods / keep_every) as usize + 1);
    let mut faults = FaultCounters::default();
    let mut link_error = None;
    let mut interrupted = None;
    let mut t_reached_s = 0.0;
    // (t, x, theta) of every period, for the events' response figures (only with events).
    let mut trace: Vec<[f64; 3]> = Vec::new();
    for k in 0..=periods {
        if let Some(sig) = interrupt::requested() {
            interrupted = Some(sig);
            break;
        }
        let mut sample = plant.sample(k);
        let setpoint_m = scn.events.setpoint_at(k);
        sample.cart_setpoint_m = setpoint_m as f32;
        let cmd = match link.exchange(&sample) {
            Ok(cmd) => cmd,
            Err(e) => {
                plant.apply(0.0, 0.0);
                // A signal that cut a wait short (or took the controller first) is an
                // interruption, not a link fault.
                match (&e, interrupt::requested()) {
                    (LinkError::Interrupted(sig), _) => interrupted = Some(*sig),
                    (_, Some(sig)) => interrupted = Some(sig),
                    _ => {
                        link_error = Some(format!("at sample {k} (t = {:.3} s): {e}", plant.t_s()))
                    }
                }
                break;
            }
        };
        t_reached_s = plant.t_s();
        faults = cmd.telemetry.faults;
        let tel = cmd.telemetry;
        let o = plant.observe();
        // When the command reaches the plant: at the sample (0, every lockstep link) or, on a
        // real-time link, at its measured arrival, in sub-steps of the integrator.
        let switch_at = arrival_substep(link.command_arrival_s(), plant.substeps());
        // What the plant applies over the coming period (after its own saturation).
        let applied = if switch_at == 0 {
            plant.apply(cmd.u1_v as f64, cmd.u2_n as f64);
            plant.held_input()
        } else {
            plant.saturated(cmd.u1_v as f64, cmd.u2_n as f64)
        };
        let ctrl = ControllerColumns {
            x_ref_m: tel.x_ref_m as f64,
            theta_ref_rad: tel.theta_ref_rad as f64,
            y3_ref_m_s2: tel.y3_ref_m_s2 as f64,
            u_ad1: tel.u_ad1 as f64,
            u_ad2: tel.u_ad2 as f64,
            norm_m: tel.norm_m as f64,
            norm_n: tel.norm_n as f64,
        };
        let mut row = Row::of_period(&o, &sample, (applied.u1_v, applied.u2_n), Some(ctrl));
        if scn.events.setpoint.is_some() {
            row.setpoint_m = Some(setpoint_m);
        }
        if scn.events.any() {
            trace.push([o.t_s, o.x_m, o.theta_rad]);
        }
        if k % keep_every == 0 {
            rows.push(row);
        }
        on_period(&PeriodView {
            k,
            periods,
            row: &row,
            plant: &plant,
            cmd: &cmd,
            link: &*link,
            link_name,
            mode: scn.mode,
        });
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
            if let Some(j) = scn.events.impulse_at(k) {
                plant.push_tip(j);
            }
            if switch_at == 0 {
                plant.advance();
            } else {
                plant.advance_switching(switch_at, applied.u1_v, applied.u2_n);
            }
        }
    }
    let events = scn
        .events
        .any()
        .then(|| EventsReport::of(&scn.events, &trace));
    Ok(RunResult {
        rows,
        report: metrics.report(),
        faults,
        link_error,
        interrupted,
        t_reached_s,
        events,
    })
}

/// The response to a run's events, as summary.json's `events` holds it (times in s from the
/// start of the run, unless named `_after_`: from the event). Each response is measured from
/// its event to the other event when that comes later, else to the end of the run ("final":
/// at the end of that window).
#[derive(Clone, Debug, Serialize)]
pub struct EventsReport {
    /// The tip impulse and its response, or null.
    pub disturbance: Option<DisturbanceReport>,
    /// The set-point step and its response, or null.
    pub setpoint: Option<SetpointReport>,
}

/// A tip impulse and the response to it.
#[derive(Clone, Debug, Serialize)]
pub struct DisturbanceReport {
    /// As given.
    #[serde(flatten)]
    pub spec: Disturbance,
    /// Start of the pulse: the first sample time at or after `t_s` (s).
    pub t_applied_s: f64,
    /// The pulse's width (s): one period.
    pub pulse_width_s: f64,
    /// Peak |theta| from the impulse on (rad).
    pub peak_abs_theta_rad: f64,
    /// Peak |x - x(t_applied)| from the impulse on (m).
    pub peak_abs_x_dev_m: f64,
    /// Time from the impulse until |theta| stays within 10 % of that peak (s), or null when
    /// its window ends outside it.
    pub theta_decay_after_s: Option<f64>,
    /// |theta| at the end of its window (rad).
    pub final_abs_theta_rad: f64,
}

/// A cart set-point step and the response to it.
#[derive(Clone, Debug, Serialize)]
pub struct SetpointReport {
    /// As given.
    #[serde(flatten)]
    pub spec: SetpointStep,
    /// The first sample time at or after `t_s`: from there the samples carry X (s).
    pub t_applied_s: f64,
    /// rms of x - r(t) over the run (m), r(t) the set-point in force (0 before the step):
    /// the cart error of a tracking run.
    pub rms_x_setpoint_err_m: f64,
    /// max |x - r(t)| over the run (m).
    pub max_abs_x_setpoint_err_m: f64,
    /// Overshoot past X after the step, in % of the step X - x(t_applied) (0 if none).
    pub overshoot_pct: f64,
    /// The largest move opposite to the step after it (m; the cart first swings the
    /// pendulum over), 0 if none.
    pub undershoot_m: f64,
    /// Time from the step until |x - X| stays within [`SETTLING_BAND`] (5 %) of the step (s),
    /// or null when its window ends outside it.
    pub settling_after_s: Option<f64>,
    /// x - X at the end of its window (m).
    pub final_x_err_m: f64,
    /// Peak |theta| from the step on (rad).
    pub peak_abs_theta_rad: f64,
}

impl EventsReport {
    /// From the (t, x, theta) of every period run.
    pub fn of(events: &Events, trace: &[[f64; 3]]) -> Self {
        let d = SAMPLE_PERIOD_S;
        let at = |t_s: f64| first_period_at(t_s) as usize;
        // Each event's response is measured from it to the other event, when that comes later,
        // else to the end of the run: a later impulse is not the step's overshoot.
        let (k_dist, k_step) = (
            events.disturbance.map(|q| at(q.t_s)),
            events.setpoint.map(|r| at(r.t_s)),
        );
        let window = |k0: usize, other: Option<usize>| -> &[[f64; 3]] {
            let end = other
                .filter(|&k| k > k0)
                .unwrap_or(usize::MAX)
                .min(trace.len());
            trace.get(k0..end).unwrap_or(&[])
        };
        let disturbance = events.disturbance.map(|q| {
            let k0 = at(q.t_s);
            let after = window(k0, k_step);
            let x0 = after.first().map_or(0.0, |p| p[1]);
            let peak = after.iter().fold(0.0f64, |m, p| m.max(p[2].abs()));
            let dev = after.iter().fold(0.0f64, |m, p| m.max((p[1] - x0).abs()));
            let decay = settled_after(after, |p| p[2].abs() <= 0.1 * peak);
            DisturbanceReport {
                spec: q,
                t_applied_s: k0 as f64 * d,
                pulse_width_s: d,
                peak_abs_theta_rad: peak,
                peak_abs_x_dev_m: dev,
                theta_decay_after_s: decay,
                final_abs_theta_rad: after.last().map_or(f64::NAN, |p| p[2].abs()),
            }
        });
        let setpoint = events.setpoint.map(|r| {
            let k0 = at(r.t_s);
            let n = trace.len().max(1) as f64;
            let err = |k: usize, p: &[f64; 3]| p[1] - events.setpoint_at(k as u32);
            let rms = (trace
                .iter()
                .enumerate()
                .map(|(k, p)| err(k, p).powi(2))
                .sum::<f64>()
                / n)
                .sqrt();
            let max = trace
                .iter()
                .enumerate()
                .fold(0.0f64, |m, (k, p)| m.max(err(k, p).abs()));
            let after = window(k0, k_dist);
            let x0 = after.first().map_or(0.0, |p| p[1]);
            let step = r.x_m - x0;
            let dir = if step < 0.0 { -1.0 } else { 1.0 };
            let past = after
                .iter()
                .fold(0.0f64, |m, p| m.max(dir * (p[1] - r.x_m)));
            let back = after.iter().fold(0.0f64, |m, p| m.max(-dir * (p[1] - x0)));
            let band = SETTLING_BAND * step.abs();
            SetpointReport {
                spec: r,
                t_applied_s: k0 as f64 * d,
                rms_x_setpoint_err_m: rms,
                max_abs_x_setpoint_err_m: max,
                overshoot_pct: if step != 0.0 {
                    100.0 * past / step.abs()
                } else {
                    0.0
                },
                undershoot_m: back,
                settling_after_s: settled_after(after, |p| (p[1] - r.x_m).abs() <= band),
                final_x_err_m: after.last().map_or(f64::NAN, |p| p[1] - r.x_m),
                peak_abs_theta_rad: after.iter().fold(0.0f64, |m, p| m.max(p[2].abs())),
            }
        });
        Self {
            disturbance,
            setpoint,
        }
    }
}

/// The settling band of a set-point step, as a fraction of the step: 5 %. Not 2 %: the
/// encoders' quantisation (1.5 mrad of theta a count) keeps a settled loop in a slow limit
/// cycle of the cart of +-1 to +-5 mm (4 s period; measured after a 0.1 m step, larger with the
/// adaptation), which a 2 mm band would call unsettled forever.
pub const SETTLING_BAND: f64 = 0.05;

impl EventsReport {
    /// Lines for the terminal, one per event.
    pub fn lines(&self) -> Vec<String> {
        let secs =
            |t: Option<f64>| t.map_or("- (not by the end)".to_string(), |t| format!("{t:.2} s"));
        let mut out = Vec::new();
        if let Some(r) = &self.setpoint {
            out.push(format!(
                "set-point {} m at {:.3} s: overshoot {:.1} %, undershoot {:.1} mm, settled \
                 (5 %) after {}, rms x - r {:.4} m, final x - r {:+.2} mm",
                r.spec.x_m,
                r.t_applied_s,
                r.overshoot_pct,
                r.undershoot_m * 1e3,
                secs(r.settling_after_s),
                r.rms_x_setpoint_err_m,
                r.final_x_err_m * 1e3
            ));
        }
        if let Some(q) = &self.disturbance {
            out.push(format!(
                "tip impulse {} N s at {:.3} s: peak |theta| {:.2} deg, cart excursion {:.1} mm, \
                 |theta| within 10 % of its peak after {}",
                q.spec.impulse_ns,
                q.t_applied_s,
                q.peak_abs_theta_rad.to_degrees(),
                q.peak_abs_x_dev_m * 1e3,
                secs(q.theta_decay_after_s)
            ));
        }
        out
    }
}

/// Time from the first entry of `after` until `inside` holds for every entry to the end, or
/// None if the last entry is outside.
fn settled_after(after: &[[f64; 3]], inside: impl Fn(&[f64; 3]) -> bool) -> Option<f64> {
    let t0 = after.first()?[0];
    match after.iter().rposition(|p| !inside(p)) {
        None => Some(0.0),
        Some(i) if i + 1 < after.len() => Some(after[i + 1][0] - t0),
        Some(_) => None,
    }
}

/// The sub-step of the period at which a command that reaches the plant `arrival_s` after the
/// sample takes effect: rounded up (a command cannot act before it arrives; 1e-9 of a sub-step
/// absorbs the rounding of `arrival_s` itself), 0 for 0 or less, at most `substeps` (the next
/// period boundary).
pub fn arrival_substep(arrival_s: f64, substeps: usize) -> usize {
    if arrival_s.is_nan() || arrival_s <= 0.0 {
        return 0;
    }
    let h = SAMPLE_PERIOD_S / substeps as f64;
    let n = (arrival_s / h - 1e-9).ceil();
    if n >= substeps as f64 {
        substeps
    } else {
        n.max(0.0) as usize
    }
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
            let cut_short = self.aborted() || self.interrupted.is_some();
            m.insert("completed".into(), (!cut_short).into());
            m.insert("aborted".into(), self.aborted().into());
            m.insert("interrupted".into(), self.interrupted.is_some().into());
            m.insert(
                "signal".into(),
                self.interrupted
                    .map_or(serde_json::Value::Null, |s| interrupt::name(s).into()),
            );
            m.insert("t_reached_s".into(), self.t_reached_s.into());
            if let Some(ev) = &self.events {
                m.insert(
                    "events".into(),
                    serde_json::to_value(ev).expect("plain data serialises"),
                );
            }
            m.insert("verdict".into(), self.verdict().into());
            if cut_short && !self.report.diverged {
                // Nothing is known about the part not run.
                m.insert("diverged".into(), serde_json::Value::Null);
            }
            for (k, x) in extra {
                m.insert(k.clone(), x.clone());
            }
        }
        v
    }

    /// Whether the link failed before the end (the plant went to the safe output).
    pub fn aborted(&self) -> bool {
        self.link_error.is_some()
    }

    /// "diverged", "aborted", "interrupted" or "completed".
    pub fn verdict(&self) -> &'static str {
        if self.report.diverged {
            "diverged"
        } else if self.aborted() {
            "aborted"
        } else if self.interrupted.is_some() {
            "interrupted"
        } else {
            "completed"
        }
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
            _ if self.aborted() => format!(
                "ABORTED at {:.3} s (link failed; bounded until then)",
                self.t_reached_s
            ),
            _ if self.interrupted.is_some() => format!(
                "INTERRUPTED by {} at {:.3} s (bounded until then)",
                interrupt::name(self.interrupted.unwrap_or(0)),
                self.t_reached_s
            ),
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
/// Exit code of a run that failed a check of its link (e.g. the realtime deadline verdict).
pub const EXIT_CHECK_FAILED: u8 = 3;

/// Runs the scenario of `args` behind `link`, writes its files, and prints one line. The entry
/// point of `run`, `hil` and `pil`, and the one place that drives a link's lifecycle:
/// SIGINT/SIGTERM handlers ([`interrupt`]), [`ControllerLink::configure`] with the scenario's
/// [`Scenario::controller_spec`], the run, [`ControllerLink::finish`]; then `extra_summary` is
/// called (also after a link failure) and the keys of both are merged into summary.json. Exit
/// code: 128 + signal when interrupted (130 SIGINT, 143 SIGTERM), [`EXIT_LINK_FAULT`] when the
/// link failed, [`EXIT_CHECK_FAILED`] when the link's checks failed (the files are written in
/// every case).
pub fn run_with_link(
    mode: ControllerMode,
    args: &ScenarioArgs,
    link: &mut dyn ControllerLink,
    extra_summary: &mut dyn FnMut() -> serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<ExitCode> {
    interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
    let (scn, setup) = Scenario::with_setup(mode, args)?;
    println!("{}", setup.design_line());
    if let Err(e) = link.configure(&setup.spec(&scn)) {
        let _ = link.finish();
        let _ = extra_summary();
        if let LinkError::Interrupted(sig) = e {
            eprintln!("host-sim: {} before the run started", interrupt::name(sig));
            return Ok(ExitCode::from(interrupt::exit_code(sig)));
        }
        anyhow::bail!("{e}");
    }
    let mut telemetry = open_telemetry(&args.telemetry);
    if let Some(t) = telemetry.as_mut() {
        t.reserve(scn.periods() + 1);
    }
    let bar = progress_bar(u64::from(scn.periods()) + 1);
    let result = run_observed(&scn, link, setup.csv_every, &mut |v| {
        if let Some(t) = telemetry.as_mut() {
            t.period(v);
        }
        if v.k % 50 == 0 {
            bar.set_position(u64::from(v.k));
        }
    });
    bar.finish_and_clear();
    let result = result?;
    let name = link.name();
    let mut extra = link.finish();
    extra.extend(extra_summary());
    if let Some(t) = telemetry.as_mut() {
        use crate::telemetry::{FLAG_ABORTED, FLAG_DIVERGED, FLAG_INTERRUPTED};
        let flags = [
            (result.report.diverged, FLAG_DIVERGED),
            (result.aborted(), FLAG_ABORTED),
            (result.interrupted.is_some(), FLAG_INTERRUPTED),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .fold(0, |acc, (_, f)| acc | f);
        t.finish(link.live_counters(), flags);
        extra.insert("telemetry".into(), t.summary());
    }
    // The reproducibility keys are this runner's: they win over a link's of the same name.
    extra.extend(setup.summary_keys(&scn, &name));
    result.write(&args.out, &scn, &extra)?;
    println!(
        "{} on the {:?} plant: {}",
        mode.name(),
        scn.plant,
        result.one_line()
    );
    for line in result.events.iter().flat_map(EventsReport::lines) {
        println!("{line}");
    }
    if let Some(line) = deadline_line(&extra) {
        println!("{line}");
    }
    println!("wrote {}", args.out.display());
    if let Some(sig) = result.interrupted {
        eprintln!(
            "host-sim: {} at t = {:.3} s; rows so far written",
            interrupt::name(sig),
            result.t_reached_s
        );
        return Ok(ExitCode::from(interrupt::exit_code(sig)));
    }
    if let Some(e) = &result.link_error {
        eprintln!("host-sim: link failed {e}; the plant held a safe zero input");
        return Ok(ExitCode::from(EXIT_LINK_FAULT));
    }
    if let Some(why) = extra.get(CHECK_FAILED_KEY).and_then(|v| v.as_str()) {
        eprintln!("host-sim: {why}");
        return Ok(ExitCode::from(EXIT_CHECK_FAILED));
    }
    Ok(ExitCode::SUCCESS)
}

/// The telemetry publisher `args` asks for; a stream that cannot be opened is reported and the
/// run goes on without it (a live view must not stop a run).
fn open_telemetry(args: &crate::telemetry::TelemetryArgs) -> Option<TelemetryPublisher> {
    let name = args.service()?;
    let prefix = args
        .iox_prefix
        .as_deref()
        .unwrap_or(crate::hil::DEFAULT_IOX_PREFIX);
    match TelemetryPublisher::open(name, prefix, args.telemetry_every, args.realtime) {
        Ok(t) => {
            println!(
                "telemetry on {name:?} every {} periods (`host-sim watch {name}`)",
                args.telemetry_every
            );
            Some(t)
        }
        Err(e) => {
            eprintln!("host-sim: no live telemetry: {e:#}");
            None
        }
    }
}

/// A progress bar over the run's periods on stderr when it is a terminal (hidden otherwise).
/// Shown for every run, not only long ones: a short run with a large sub-step count can take
/// minutes (100000 sub-steps: about 42 s per simulated second); it is cleared at the end.
fn progress_bar(periods: u64) -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    use std::io::IsTerminal;
    let target = if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(periods), target);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} periods, {elapsed} elapsed, eta {eta}")
            .expect("a valid template"),
    );
    bar
}

/// The terminal line of a realtime link's deadline counters, if the summary has them.
fn deadline_line(extra: &serde_json::Map<String, serde_json::Value>) -> Option<String> {
    let n = |k: &str| extra.get(k).and_then(|v| v.as_u64());
    let misses = n("controller_misses")?;
    Some(format!(
        "deadlines: {} controller misses, {} plant overruns ({} misses on them), {} periods \
         without a controller, of {} periods; round trip p50 {:.1} us, p99.9 {:.1} us (misses \
         at their time-out); verdict {}; the machine: steal {:.3} s in the run",
        misses,
        n("plant_overruns").unwrap_or(0),
        n("misses_on_overrun").unwrap_or(0),
        n("absent_periods").unwrap_or(0),
        n("link_samples").unwrap_or(0),
        extra["round_trip_us"]["p50"].as_f64().unwrap_or(f64::NAN),
        extra["round_trip_us"]["p999"].as_f64().unwrap_or(f64::NAN),
        extra
            .get("deadline_verdict")
            .and_then(|v| v.as_str())
            .unwrap_or("-"),
        extra
            .get("machine")
            .and_then(|m| m["steal_s"].as_f64())
            .unwrap_or(f64::NAN)
    ))
}

/// `host-sim run --controller MODE`.
pub fn run_cli(mode: ControllerMode, args: &ScenarioArgs) -> anyhow::Result<ExitCode> {
    // Configured by `run_with_link` with the scenario's design (`--design-for`).
    let mut link = InProcess::new(mode);
    run_with_link(mode, args, &mut link, &mut serde_json::Map::new)
}

#[cfg(test)]
mod tests {
    use super::arrival_substep;

    #[test]
    fn an_arrival_takes_effect_at_the_next_sub_step_boundary() {
        // 10 sub-steps of 0.2 ms.
        for (arrival_s, at) in [
            (0.0, 0),
            (-1.0, 0),
            (f64::NAN, 0),
            (1e-6, 1),
            (0.0002, 1),
            (0.00020001, 2),
            (0.0006, 3),
            (0.0019, 10),
            (0.002, 10),
            (0.005, 10),
        ] {
            assert_eq!(arrival_substep(arrival_s, 10), at, "{arrival_s}");
        }
    }
}
