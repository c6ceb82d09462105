//! What one closed-loop run is: the plant and its parameters, the controller's mode and design,
//! the initial tilt, the length and the scenario's events (a tip impulse, a cart set-point
//! step), and what else reproduces it ([`RunSetup`]: the parameter file and its hash, the
//! design, the command line). The checks of the events' values live here too, so that every
//! caller (the command line, a sweep, a library user) is refused the same way.

use super::link::{ControllerSpec, InProcess};
use crate::params::Params;
use crate::plant::PlantKind;
use anyhow::Context;
use fip_shared::{ControllerMode, SAMPLE_PERIOD_S};
use std::path::PathBuf;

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
    /// coefficients (what the runner configures every link with).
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

/// How a run's controller is set up and what else reproduces the run: the keys a run's
/// summary.json has besides the scenario's ([`RunSetup::summary_keys`]).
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
    /// The command line that repeats the run (after the executable): the process's own, or
    /// the command `host-sim rerun` repeats (so that a repeat can be repeated).
    pub command_line: Vec<String>,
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
        let sha = crate::design::fingerprint::coefficients_sha256_hex(&self.coefficients);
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
            json!(crate::design::fingerprint::coefficients_sha256_hex(
                &self.coefficients
            )),
        );
        m.insert("csv_every".into(), json!(self.csv_every));
        m.insert("command_line".into(), json!(self.command_line));
        m.insert(
            "cwd".into(),
            std::env::current_dir().map_or(Value::Null, |d| json!(d.display().to_string())),
        );
        m
    }
}

/// Which plant the controller is designed for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DesignFor {
    /// The nominal plant: the coefficients compiled into the firmware (`host-sim design
    /// --emit`), whatever `--params` says about the plant run.
    #[default]
    Nominal,
    /// The `--params` plant: the controller is redesigned for it at run time
    /// (`design::codegen::coefficients`).
    Params,
}

impl DesignFor {
    /// "nominal" or "params", as in summary.json's `designed_for`.
    pub fn name(self) -> &'static str {
        match self {
            DesignFor::Nominal => "nominal",
            DesignFor::Params => "params",
        }
    }
}

/// A tip impulse of `impulse_ns` (N s) at `t_s` (`--disturbance T_S:IMPULSE_NS`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Disturbance {
    /// Time (s).
    pub t_s: f64,
    /// Impulse (N s), along the tip normal b2 (+x when upright).
    pub impulse_ns: f64,
}

/// A cart set-point step to `x_m` (m) at `t_s` (`--setpoint T_S:X_M`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SetpointStep {
    /// Time (s).
    pub t_s: f64,
    /// The set-point from then on (m).
    pub x_m: f64,
}

/// The largest |impulse| `--disturbance` takes (N s): 0.5 N s is 5 m/s of tip speed on the
/// 0.1 kg tip mass, far past anything the loop recovers from (0.01 N s already swings the
/// nominal loop by about 1 degree and runs the cart 9 to 22 cm out, `tests/scenarios.rs`);
/// beyond it a value is more likely a unit slip.
pub const MAX_IMPULSE_NS: f64 = 0.5;

/// The set-point limit: half the track's half-length. The cart's step response goes beyond
/// the set-point (it swings the pendulum first, opposite to the step), and the divergence
/// rule ends the run at the track end.
pub fn setpoint_limit_m(track_half_m: f64) -> f64 {
    0.5 * track_half_m
}

/// The first period k with t_k = k d at or after `t_s` (to 1 ns).
pub fn first_period_at(t_s: f64) -> u32 {
    ((t_s - 1e-9) / fip_shared::SAMPLE_PERIOD_S).ceil().max(0.0) as u32
}

/// Refuses a `--disturbance` or `--setpoint` no run of `duration_s` can use, naming the option:
/// a time outside the run (the impulse needs its whole period before the end), an impulse past
/// [`MAX_IMPULSE_NS`]. The set-point's bound depends on the track ([`setpoint_limit_m`],
/// [`check_setpoint_travel`]).
pub fn check_scenario_events(
    disturbance: Option<Disturbance>,
    setpoint: Option<SetpointStep>,
    duration_s: f64,
) -> anyhow::Result<()> {
    let d = fip_shared::SAMPLE_PERIOD_S;
    if let Some(q) = disturbance {
        let last = duration_s - d;
        if !(q.t_s.is_finite() && q.t_s >= 0.0 && q.t_s <= last + 1e-9) {
            anyhow::bail!(
                "--disturbance {}:{}: the time must lie in the run, 0 to {last:.3} s (the                  impulse is a {:.0} ms pulse that must end by --duration {duration_s})",
                q.t_s,
                q.impulse_ns,
                d * 1e3
            );
        }
        if !(q.impulse_ns.is_finite() && q.impulse_ns.abs() <= MAX_IMPULSE_NS) {
            anyhow::bail!(
                "--disturbance {}:{}: the impulse must be finite and within +-{MAX_IMPULSE_NS} N s",
                q.t_s,
                q.impulse_ns
            );
        }
    }
    if let Some(r) = setpoint {
        if !(r.t_s.is_finite() && r.t_s >= 0.0 && r.t_s < duration_s) {
            anyhow::bail!(
                "--setpoint {}:{}: the time must lie in the run, [0, {duration_s}) s",
                r.t_s,
                r.x_m
            );
        }
        if !r.x_m.is_finite() {
            anyhow::bail!(
                "--setpoint {}:{}: the set-point must be finite",
                r.t_s,
                r.x_m
            );
        }
    }
    Ok(())
}

/// Refuses a `--setpoint` beyond the travel limit of a track of half-length `track_half_m`
/// ([`setpoint_limit_m`]).
pub fn check_setpoint_travel(
    setpoint: Option<SetpointStep>,
    track_half_m: f64,
) -> anyhow::Result<()> {
    if let Some(r) = setpoint {
        let max = setpoint_limit_m(track_half_m);
        if r.x_m.is_nan() || r.x_m.abs() > max {
            anyhow::bail!(
                "--setpoint {}:{}: |X| must be at most {max:.4} m, half the track's half-length                  (limits.track_half_m = {track_half_m} m): the cart travels beyond the set-point                  on its way there",
                r.t_s,
                r.x_m
            );
        }
    }
    Ok(())
}
