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

/// Scenario options.
#[derive(Args, Clone, Debug)]
pub struct ScenarioArgs {
    /// Plant model.
    #[arg(long, value_enum, default_value_t = PlantArg::Flexible)]
    pub plant: PlantArg,
    /// Parameter file overriding the nominal plant.
    #[arg(long)]
    pub params: Option<PathBuf>,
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
}

impl ScenarioArgs {
    /// Refuses values no run can use, with the option's name.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 3600.0) {
            anyhow::bail!("--duration {} must be in (0, 3600] s", self.duration);
        }
        if !(self.theta0_deg.is_finite() && self.theta0_deg.abs() < 90.0) {
            anyhow::bail!(
                "--theta0-deg {} must be finite and within +-90",
                self.theta0_deg
            );
        }
        Ok(())
    }
}
