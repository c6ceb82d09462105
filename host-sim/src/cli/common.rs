//! Options shared by the commands that run a scenario (`run`, `hil`, `pil`), and how they
//! become a [`Scenario`] and its [`RunSetup`] (the parameter file read once and hashed, the
//! seed and the limits given on the command line, the design `--design-for` asks for).

use crate::params::Params;
use crate::plant::{Plant, PlantKind};
use crate::realtime::keeper::Keeping;
pub use crate::sim::scenario::{
    check_scenario_events, check_setpoint_travel, first_period_at, setpoint_limit_m, DesignFor,
    Disturbance, SetpointStep, MAX_IMPULSE_NS,
};
use crate::sim::scenario::{design_for, Events, RunSetup, Scenario};
use crate::telemetry::DEFAULT_EVERY;
use clap::builder::PossibleValue;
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

impl From<PlantArg> for PlantKind {
    fn from(p: PlantArg) -> Self {
        match p {
            PlantArg::Flexible => PlantKind::Flexible,
            PlantArg::Rigid => PlantKind::Rigid,
        }
    }
}

// The help text below states the window.
const _: () = assert!(
    crate::realtime::keeper::WINDOW_LEAD.as_micros() == 400
        && crate::realtime::keeper::WINDOW_HOLD.as_micros() == 600
);

impl ValueEnum for Keeping {
    fn value_variants<'a>() -> &'a [Self] {
        &[Keeping::Always, Keeping::AroundReleases, Keeping::Off]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.name()).help(match self {
            Keeping::Always => "A lowest-priority spinning thread per CPU over the whole run",
            Keeping::AroundReleases => {
                "Such a thread spins only from 400 us before each release to 600 us after it, \
                 and sleeps the rest of the period (HIL only)"
            }
            Keeping::Off => "No keepers: the CPUs idle between periods",
        }))
    }
}

impl ValueEnum for DesignFor {
    fn value_variants<'a>() -> &'a [Self] {
        &[DesignFor::Nominal, DesignFor::Params]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.name()).help(match self {
            DesignFor::Nominal => {
                "The nominal plant: the coefficients compiled into the firmware (`host-sim \
                 design --emit`), whatever `--params` says about the plant run"
            }
            DesignFor::Params => {
                "The `--params` plant: the controller is redesigned for it at run time"
            }
        }))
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
    /// The rig's |u1| limit (V; overrides limits.u1_max_v): the plant saturates its input
    /// there and the controller is configured with it.
    #[arg(long = "u1-max-v")]
    pub u1_max_v: Option<f64>,
    /// The rig's |u2| limit (N; overrides limits.u2_max_n), as --u1-max-v.
    #[arg(long = "u2-max-n")]
    pub u2_max_n: Option<f64>,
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
    pub telemetry: TelemetryArgs,
    /// The command line to record in summary.json (after the executable); `None`: this
    /// process's own (`host-sim rerun` sets the command it repeats).
    #[arg(skip)]
    pub command_line: Option<Vec<String>>,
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
            u1_max_v: None,
            u2_max_n: None,
            disturbance: None,
            setpoint: None,
            out: PathBuf::from("out/run"),
            telemetry: Default::default(),
            command_line: None,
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
        for (name, v) in [("u1-max-v", self.u1_max_v), ("u2-max-n", self.u2_max_n)] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    anyhow::bail!("--{name} {v} must be a positive finite limit");
                }
            }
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

/// The options of `run`, `hil` and `pil` (flattened into their scenario options).
#[derive(clap::Args, Clone, Debug)]
pub struct TelemetryArgs {
    /// Publish a live telemetry stream on this iceoryx2 service (`host-sim watch SERVICE`);
    /// `hil` publishes on NAME/telemetry unless told otherwise.
    #[arg(long, value_name = "SERVICE")]
    pub telemetry: Option<String>,
    /// Publish no telemetry (`hil` publishes by default).
    #[arg(long, conflicts_with = "telemetry")]
    pub no_telemetry: bool,
    /// A telemetry record every N periods (default 10: 50 Hz).
    #[arg(long, value_name = "N", default_value_t = DEFAULT_EVERY)]
    pub telemetry_every: u32,
    /// The iceoryx2 file prefix of the stream (set by `hil` from its `--iox-prefix`).
    #[arg(skip)]
    pub iox_prefix: Option<String>,
    /// The service when none is given (set by `hil`: NAME/telemetry).
    #[arg(skip)]
    pub default_service: Option<String>,
    /// Whether the loop runs in real time (set by `hil` and `pil`; [`crate::telemetry::FLAG_REALTIME`]).
    #[arg(skip)]
    pub realtime: bool,
}

impl Default for TelemetryArgs {
    /// No stream, the default decimation.
    fn default() -> Self {
        Self {
            telemetry: None,
            no_telemetry: false,
            telemetry_every: DEFAULT_EVERY,
            iox_prefix: None,
            default_service: None,
            realtime: false,
        }
    }
}

impl TelemetryArgs {
    /// The service to publish on, if any.
    pub fn service(&self) -> Option<&str> {
        if self.no_telemetry {
            return None;
        }
        self.telemetry
            .as_deref()
            .or(self.default_service.as_deref())
    }
}

impl Scenario {
    /// The scenario the options describe.
    pub fn from_args(mode: ControllerMode, args: &ScenarioArgs) -> anyhow::Result<Self> {
        Ok(Self::with_setup(mode, args)?.0)
    }

    /// The scenario the options describe and how its controller is set up (the design
    /// `--design-for` asks for, the parameter file's hash, the command line): what the runner
    /// runs and records. The parameter file is read once. (The command line's reading of a
    /// scenario, so it lives with the options.)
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
        if let Some(v) = args.u1_max_v {
            params.limits.u1_max_v = v;
        }
        if let Some(v) = args.u2_max_n {
            params.limits.u2_max_n = v;
        }
        params.validate()?;
        check_setpoint_travel(args.setpoint, params.limits.track_half_m)?;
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
            command_line: args
                .command_line
                .clone()
                .unwrap_or_else(|| std::env::args().skip(1).collect()),
        };
        let scn = Scenario {
            mode,
            plant: kind,
            params,
            theta0_rad: args.theta0_deg.to_radians(),
            duration_s: args.duration,
            stop_on_divergence: true,
            events: Events {
                disturbance: args.disturbance,
                setpoint: args.setpoint,
            },
        };
        Ok((scn, setup))
    }
}
