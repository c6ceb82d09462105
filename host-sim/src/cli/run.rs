//! `host-sim run`: one scenario in-process, open loop or closed by a controller.

use super::common::{ControllerArg, ScenarioArgs};
use crate::plant::{Plant, PlantKind};
use crate::report::csv;
use crate::sim::open_loop::{periods, simulate};
use crate::Params;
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
            run_open_loop(sa)
        }
        (_, Some(c)) => super::runner::run_cli(c.into(), &args.scenario_args),
        (Some(Scenario::ClosedLoop), None) => anyhow::bail!("closed-loop needs --controller"),
        (None, None) => anyhow::bail!("give --scenario open-loop or --controller MODE"),
    }
}

/// `host-sim run --scenario open-loop`: writes `OUT/run.csv`.
pub fn run_open_loop(args: &ScenarioArgs) -> anyhow::Result<ExitCode> {
    let params = Params::load_or_nominal(args.params.as_deref())?;
    let kind: PlantKind = args.plant.into();
    let mut plant = Plant::new(&params, kind)?;
    if let Some(seed) = args.seed {
        plant.set_seed(seed);
    }
    let rows = simulate(
        &mut plant,
        args.theta0_deg.to_radians(),
        periods(args.duration),
    );
    let path = args.out.join("run.csv");
    csv::write_file(&path, &rows)?;
    let last = rows.last().copied().unwrap_or_default();
    eprintln!(
        "open-loop: {} periods ({} {:?} sub-steps each), theta {:.3} rad and x {:.3} m at t = {:.3} s; wrote {}",
        rows.len(),
        plant.substeps(),
        plant.method(),
        last.theta_rad,
        last.x_m,
        last.t_s,
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}
