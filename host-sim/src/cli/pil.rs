//! `host-sim pil --controller MODE [scenario options]`: the scenario with the controller running
//! in the Cortex-M4F image under QEMU (`-icount shift=0`), in lockstep over the emulated UART.
//! Writes `run.csv` and `summary.json` like `run`, plus the target's figures, and prints the
//! firmware's decoded defmt log.

use super::common::{ControllerArg, ScenarioArgs};
use crate::firmware_image::{self, Sizes};
use crate::pil::{PilReport, PilSession};
use crate::sim::link::ControllerLink;
use anyhow::Context;
use fip_shared::ControllerMode;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Controller configuration run on the target.
    #[arg(long, value_enum)]
    pub controller: ControllerArg,
    /// Scenario options, as for `run`.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// A prebuilt image to run instead of building one (default: $FIP_FIRMWARE_ELF, else
    /// `cargo build` of fip-firmware for thumbv7em-none-eabihf).
    #[arg(long)]
    pub firmware: Option<PathBuf>,
}

/// Runs a scenario behind a link and writes its files: `sim::closed_loop::run_with_link`.
pub type Runner = fn(
    ControllerMode,
    &ScenarioArgs,
    &mut dyn ControllerLink,
    Map<String, Value>,
) -> anyhow::Result<ExitCode>;

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // TEMPORARY until `sim::closed_loop::run_with_link` lands on main (then it is the runner).
    run_with(args, |_, _, _, _| {
        anyhow::bail!(
            "the closed-loop scenario (sim::closed_loop::run_with_link) is not merged yet"
        )
    })
}

/// The figures of the image and of the run that go into `summary.json`.
pub fn extras(
    mode: ControllerMode,
    elf: &Path,
    sizes: &Sizes,
    report: &PilReport,
) -> Map<String, Value> {
    let (mean, max) = report.instructions_mean_max();
    let min = report.instructions.iter().copied().min().unwrap_or(0);
    let mut per_mode = Map::new();
    per_mode.insert(
        mode.name().into(),
        json!({
            "mean": mean,
            "max": max,
            "min": min,
            "steps": report.instructions.len(),
            "budget": report.budget_instructions,
            "overruns": report.firmware.overruns,
        }),
    );
    let mut m = Map::new();
    m.insert("instructions_per_step".into(), Value::Object(per_mode));
    m.insert("firmware_elf".into(), json!(elf.display().to_string()));
    m.insert("flash_bytes".into(), json!(sizes.flash_bytes()));
    m.insert("static_ram_bytes".into(), json!(sizes.static_ram_bytes()));
    m.insert(
        "stack_peak_bytes".into(),
        json!(report.firmware.stack_peak_bytes),
    );
    m.insert(
        "pil_link".into(),
        json!({
            "target_refused_frames": report.firmware.bad_frames,
            "target_repeated_answers": report.firmware.repeats,
            "host_refused_frames": report.counters.host_bad_frames,
            "nacks": report.counters.nacks,
            "resends": report.counters.resends,
            "defmt_lines": report.log.len(),
            "defmt_malformed": report.log_malformed,
        }),
    );
    m
}

/// Adds `extra` to the `summary.json` in `dir`.
fn merge_into_summary(dir: &Path, extra: Map<String, Value>) -> anyhow::Result<()> {
    let path = dir.join("summary.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut summary: Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let obj = summary
        .as_object_mut()
        .with_context(|| format!("{} is not a JSON object", path.display()))?;
    obj.extend(extra);
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))
}

/// The command with the scenario runner given (tests pass their own).
pub fn run_with(args: Args, runner: Runner) -> anyhow::Result<ExitCode> {
    args.scenario.validate()?;
    let mode = ControllerMode::from(args.controller);
    let elf = firmware_image::locate(args.firmware.as_deref())?;
    let sizes = Sizes::of(&elf)?;
    println!("firmware {}: {sizes}", elf.display());

    let steps = (args.scenario.duration / fip_shared::SAMPLE_PERIOD_S).ceil() as usize + 1;
    let files = args.scenario.out.join("pil");
    let mut pil = PilSession::start(&elf, &files, mode, crate::pil::default_settings(), steps)?;
    let mut before = Map::new();
    before.insert("firmware_elf".into(), json!(elf.display().to_string()));
    let code = runner(mode, &args.scenario, &mut pil.link, before)?;
    let report = pil.finish()?;

    let log: Vec<String> = report.log.iter().map(|l| l.to_string()).collect();
    for line in &log {
        println!("firmware: {line}");
    }
    std::fs::write(files.join("defmt.log"), log.join("\n") + "\n")?;

    let (mean, max) = report.instructions_mean_max();
    println!(
        "PIL {}: {mean:.1} mean, {max} max instructions per step (budget {} at 168 MHz, {} \
         overruns); stack peak {} B; refused frames: target {}, host {}",
        mode.name(),
        report.budget_instructions,
        report.firmware.overruns,
        report.firmware.stack_peak_bytes,
        report.firmware.bad_frames,
        report.counters.host_bad_frames
    );
    merge_into_summary(&args.scenario.out, extras(mode, &elf, &sizes, &report))?;
    Ok(code)
}
