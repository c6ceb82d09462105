//! The open-loop scenario (to be written with the plant).

use crate::cli::common::ScenarioArgs;
use std::process::ExitCode;

/// `host-sim run --scenario open-loop`.
pub fn run_cli(_args: &ScenarioArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("not implemented yet")
}
