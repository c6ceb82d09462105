//! Options shared by the commands that run a scenario (`run`, `hil`, `pil`).

use clap::{Args, ValueEnum};
use fip_shared::ControllerMode;
use std::path::PathBuf;

/// Which controller closes the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    /// Rigid-model LQG on u1 only.
    Lqg,
    /// LQG plus the filtered acceleration loop.
    Decentralized,
    /// Decentralized plus the centralized SHLNN.
    Coordinated,
    /// Decentralized plus integral action on the training signal.
    Integral,
}

impl From<ControllerArg> for ControllerMode {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Lqg => ControllerMode::Lqg,
            ControllerArg::Decentralized => ControllerMode::Decentralized,
            ControllerArg::Coordinated => ControllerMode::Coordinated,
            ControllerArg::Integral => ControllerMode::Integral,
        }
    }
}

/// Which plant model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum PlantArg {
    /// The flexible beam with its elastic modes.
    #[default]
    Flexible,
    /// The rigid cart-pendulum (no elastic modes).
    Rigid,
}

/// Which plant the controller is designed for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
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

/// Scenario options.
#[derive(Args, Clone, Debug)]
pub struct ScenarioArgs {
    /// Plant model.
    #[arg(long, value_enum, default_value_t = PlantArg::Flexible)]
    pub plant: PlantArg,
    /// Parameter file overriding the nominal plant (a regular TOML file). It changes the plant;
    /// the controller stays designed for the nominal plant unless `--design-for params`.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// The plant the controller is designed for: `nominal` (the firmware's compiled-in
    /// coefficients) or `params` (redesigned for the `--params` plant at run time). Printed and
    /// recorded in summary.json (`designed_for`, `coefficients_sha256`).
    #[arg(long = "design-for", value_enum, default_value_t = DesignFor::Nominal)]
    pub design_for: DesignFor,
    /// Write every Nth period to run.csv (the metrics still cover every period).
    #[arg(long = "csv-every", default_value_t = 1)]
    pub csv_every: u32,
    /// Initial tilt of the pendulum (degrees).
    #[arg(
        long = "theta0-deg",
        default_value_t = 10.0,
        allow_hyphen_values = true
    )]
    pub theta0_deg: f64,
    /// Length of the run (s).
    #[arg(long, default_value_t = 10.0, allow_hyphen_values = true)]
    pub duration: f64,
    /// Seed of the sensor noise generator (overrides sensors.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// A tip impulse `T_S:IMPULSE_NS`: J N s on the tip, normal to the beam (+ toward +x when
    /// upright), at time T (on the sample grid, the first sample at or after T); delivered as a
    /// force pulse J / d over that 2 ms period, on the plant side (every link sees the same).
    #[arg(long, value_name = "T_S:IMPULSE_NS", value_parser = parse_disturbance, allow_hyphen_values = true)]
    pub disturbance: Option<Disturbance>,
    /// A cart set-point step `T_S:X_M`: the cart is to go to X m at time T (0 before). The
    /// plant side writes the set-point into every sample (`cart_setpoint_m`); |X| is limited
    /// to half the track (`limits.track_half_m` / 2: the step response travels beyond X).
    #[arg(long, value_name = "T_S:X_M", value_parser = parse_setpoint, allow_hyphen_values = true)]
    pub setpoint: Option<SetpointStep>,
    /// Output directory for run.csv and summary.json.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// The live telemetry stream (`--telemetry SERVICE`, `--telemetry-every N`).
    #[command(flatten)]
    pub telemetry: crate::telemetry::TelemetryArgs,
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

fn parse_pair(option: &str, what: &str, s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("--{option} {s}: give T_S:{what} (e.g. 2.0:0.1)"))?;
    let num = |v: &str, name: &str| -> Result<f64, String> {
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| format!("--{option} {s}: {name} '{v}' is not a number"))?;
        if !x.is_finite() {
            return Err(format!("--{option} {s}: {name} must be finite"));
        }
        Ok(x)
    };
    Ok((num(a, "T_S")?, num(b, what)?))
}

/// Parses `--disturbance T_S:IMPULSE_NS`.
pub fn parse_disturbance(s: &str) -> Result<Disturbance, String> {
    let (t_s, impulse_ns) = parse_pair("disturbance", "IMPULSE_NS", s)?;
    Ok(Disturbance { t_s, impulse_ns })
}

/// Parses `--setpoint T_S:X_M`.
pub fn parse_setpoint(s: &str) -> Result<SetpointStep, String> {
    let (t_s, x_m) = parse_pair("setpoint", "X_M", s)?;
    Ok(SetpointStep { t_s, x_m })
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

impl Default for ScenarioArgs {
    /// The command line's defaults.
    fn default() -> Self {
        Self {
            plant: PlantArg::Flexible,
            params: None,
            design_for: DesignFor::Nominal,
            csv_every: 1,
            theta0_deg: 10.0,
            duration: 10.0,
            seed: None,
            disturbance: None,
            setpoint: None,
            out: PathBuf::from("out/run"),
            telemetry: Default::default(),
        }
    }
}

impl ScenarioArgs {
    /// Refuses values no run can use, with the option's name, before anything runs: the
    /// duration, a tilt at or past the divergence limit, `--csv-every 0`, a `--params` that is
    /// not a regular file, `--design-for params` without `--params`, and an `--out` that cannot
    /// be created or written.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 3600.0) {
            anyhow::bail!("--duration {} must be in (0, 3600] s", self.duration);
        }
        let limit_deg = crate::sim::metrics::DivergenceRule::new(1.0)
            .max_abs_theta_rad
            .to_degrees();
        if !(self.theta0_deg.is_finite() && self.theta0_deg.abs() < limit_deg) {
            anyhow::bail!(
                "--theta0-deg {} is at or past the divergence limit (|theta| > {limit_deg:.0} \
                 deg counts as fallen): give a tilt strictly within +-{limit_deg:.0}",
                self.theta0_deg
            );
        }
        if self.telemetry.telemetry_every == 0 {
            anyhow::bail!("--telemetry-every 0: give N >= 1 (1 publishes every period)");
        }
        if self.csv_every == 0 {
            anyhow::bail!("--csv-every 0: give N >= 1 (1 writes every period)");
        }
        if let Some(p) = &self.params {
            crate::params::check_regular_file(p)?;
        }
        if self.design_for == DesignFor::Params && self.params.is_none() {
            anyhow::bail!(
                "--design-for params needs --params FILE (without it the plant is the nominal one)"
            );
        }
        check_scenario_events(self.disturbance, self.setpoint, self.duration)?;
        check_out_dir(&self.out)?;
        Ok(())
    }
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

/// Creates `dir` (and its parents) and proves it writable by creating and removing a probe
/// file in it, so a bad `--out` is refused before a run, not after it.
pub fn check_out_dir(dir: &std::path::Path) -> anyhow::Result<()> {
    use anyhow::Context;
    if dir.exists() && !dir.is_dir() {
        anyhow::bail!("--out {} exists and is not a directory", dir.display());
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--out {}: cannot create the directory", dir.display()))?;
    let probe = dir.join(format!(".host-sim-write-probe-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .with_context(|| format!("--out {}: the directory is not writable", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}
