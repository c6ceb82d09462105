//! `host-sim run`: one scenario in-process, open loop or closed by a controller.

use super::common::{ControllerArg, ScenarioArgs};
use clap::ValueEnum;
use std::process::ExitCode;

/// Which scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Scenario {
    /// Zero input from a tilted start (the plant alone).
    OpenLoop,
    /// The loop closed by `--controller` from a tilted start.
    ClosedLoop,
}

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario; `closed-loop` is implied by `--controller`.
    #[arg(long, value_enum)]
    pub scenario: Option<Scenario>,
    /// Controller closing the loop.
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Scenario options.
    #[command(flatten)]
    pub scenario_args: ScenarioArgs,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    args.scenario_args.validate()?;
    match (args.scenario, args.controller) {
        (Some(Scenario::OpenLoop), Some(_)) => {
            anyhow::bail!("--scenario open-loop takes no --controller")
        }
        (Some(Scenario::OpenLoop), None) => {
            let sa = &args.scenario_args;
            if sa.design_for != super::common::DesignFor::Nominal {
                anyhow::bail!("--scenario open-loop has no controller to design (--design-for)");
            }
            if sa.csv_every != 1 {
                anyhow::bail!(
                    "--csv-every applies to closed-loop runs (open loop writes every period)"
                );
            }
            if sa.telemetry.service().is_some() {
                anyhow::bail!("--telemetry applies to closed-loop runs");
            }
            crate::sim::open_loop::run_cli(sa)
        }
        (_, Some(c)) => crate::sim::closed_loop::run_cli(c.into(), &args.scenario_args),
        (Some(Scenario::ClosedLoop), None) => anyhow::bail!("closed-loop needs --controller"),
        (None, None) => anyhow::bail!("give --scenario open-loop or --controller MODE"),
    }
}
