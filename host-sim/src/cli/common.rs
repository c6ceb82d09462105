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
    /// Output directory for run.csv and summary.json.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// The live telemetry stream (`--telemetry SERVICE`, `--telemetry-every N`).
    #[command(flatten)]
    pub telemetry: crate::telemetry::TelemetryArgs,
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
