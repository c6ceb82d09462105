//! The `host-sim` command line. Each subcommand lives in its own module with its arguments.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

pub mod bench;
pub mod common;
pub mod controller;
pub mod design;
pub mod hil;
pub mod paper;
pub mod pil;
pub mod plant_info;
pub mod rerun;
pub mod rig;
pub mod run;
pub mod runner;
pub mod sweep;
mod values;
pub mod watch;

/// Flexible inverted pendulum rig: plant simulator, controller design, loop runners.
#[derive(Parser, Debug)]
#[command(name = "host-sim", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Plant parameters, modal frequencies and the linearisation about upright.
    PlantInfo(plant_info::Args),
    /// Design the controller from the plant parameters (and emit the firmware's coefficients).
    Design(design::Args),
    /// Run a scenario in-process (open loop, or closed loop with a controller).
    ///
    /// The controller is designed for the NOMINAL plant (the coefficients compiled into the
    /// firmware) unless `--design-for params` redesigns it for the `--params` plant; every run
    /// prints which, and records it in summary.json (`designed_for`, `coefficients_sha256`,
    /// with the parameters, their file's SHA-256, the seed, the build and the link), so that
    /// `host-sim rerun DIR --check` can repeat it to the byte.
    Run(run::Args),
    /// The paper's cases: the main job.
    Paper(paper::Args),
    /// Hardware-in-the-loop: the controller in its own process over iceoryx2.
    ///
    /// Exit codes: 0 done, 1 an error before the run, 2 the link failed during the run, 3 the
    /// realtime deadline verdict failed (`--max-miss-rate`), 130 / 143 stopped by SIGINT /
    /// SIGTERM.
    Hil(hil::Args),
    /// The controller node of the HIL rig (started by `hil`, or by hand).
    Controller(controller::Args),
    /// Processor-in-the-loop: the Cortex-M4F image under QEMU.
    ///
    /// Exit codes: 0 done, 1 an error before the run, 2 the link failed during the run, 3 the
    /// run failed its link checks, 5 a realtime run refused to start: its calibration showed
    /// that this host's emulator cannot meet the loop's latency budget (1.4 ms at the 99th
    /// percentile; the figures are printed and in summary.json, nothing else is written),
    /// 130 / 143 stopped by SIGINT / SIGTERM.
    Pil(pil::Args),
    /// A board that reads its own sensors (the STM32F405's `rig` build): configure it and log
    /// its readings and commands (under QEMU, or over `--connect HOST:PORT`).
    ///
    /// Exit codes: 0 done, 1 an error, 3 a reading or command lost or a frame refused on
    /// either side, 130 / 143 stopped by SIGINT / SIGTERM.
    Rig(rig::Args),
    /// Benchmarks, printed as figures.
    Bench(bench::Args),
    /// Robustness maps: a grid or Monte Carlo sweep over plant parameters and the tilt.
    Sweep(sweep::Args),
    /// Repeats a run from its DIR/summary.json (`--check`: and compares run.csv byte for byte).
    Rerun(rerun::Args),
    /// Joins the shards of a sweep (`sweep --shard K/N`) into one sweep.csv and its maps.
    SweepMerge(sweep::MergeArgs),
    /// Shows a run's live telemetry (`hil` publishes on NAME/telemetry; `run`, `pil` with
    /// --telemetry SERVICE).
    Watch(watch::Args),
}

/// Parses the command line, runs the command, and turns an error into a message and exit code 1.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("host-sim: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one parsed command.
pub fn dispatch(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::PlantInfo(a) => plant_info::run(a),
        Command::Design(a) => design::run(a),
        Command::Run(a) => run::run(a),
        Command::Paper(a) => paper::run(a),
        Command::Hil(a) => hil::run(a),
        Command::Controller(a) => controller::run(a),
        Command::Pil(a) => pil::run(a),
        Command::Rig(a) => rig::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::SweepMerge(a) => sweep::run_merge(a),
        Command::Rerun(a) => rerun::run(a),
        Command::Watch(a) => watch::run(a),
    }
}
