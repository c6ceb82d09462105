//! The closed-loop scenario (to be written).

use crate::cli::common::ScenarioArgs;
use fip_shared::ControllerMode;
use std::process::ExitCode;

/// `host-sim run --controller MODE`.
pub fn run_cli(_mode: ControllerMode, _args: &ScenarioArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("not implemented yet")
}
