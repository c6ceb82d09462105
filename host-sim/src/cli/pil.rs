//! `host-sim pil --controller MODE [scenario options]`: the scenario with the controller running
//! in the Cortex-M4F image under QEMU (`-icount shift=0`), in lockstep over the emulated UART.
//! Writes `run.csv` and `summary.json` like `run`, plus the target's figures, and prints the
//! firmware's decoded defmt log.

use super::common::{ControllerArg, ScenarioArgs};
use crate::firmware_image::{self, Sizes};
use crate::pil::{PilReport, PilSession};
use crate::sim::closed_loop::Scenario;
use crate::sim::link::{ControllerLink, LinkError};
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use serde_json::{json, Map, Value};
use std::cell::RefCell;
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
    /// Bridge mode: serve the HIL rig's iceoryx2 services with the firmware (in the seat of
    /// `host-sim controller`) for one plant session, driven by `host-sim hil --attach`.
    #[arg(long)]
    pub bridge: bool,
    /// Bridge mode: rig name (the services are NAME/sample, NAME/command, ...).
    #[arg(long, default_value = crate::hil::DEFAULT_SERVICE)]
    pub service: String,
    /// Bridge mode: iceoryx2 file prefix (must match the plant's).
    #[arg(long, default_value = crate::hil::DEFAULT_IOX_PREFIX)]
    pub iox_prefix: String,
    /// Bridge mode: give up when no sample arrives for this long (s).
    #[arg(long = "idle-exit-s", default_value_t = 60.0)]
    pub idle_exit_s: f64,
}

/// Runs a scenario behind a link and writes its files, merging the keys that the closure
/// returns after the last period into summary.json: `sim::closed_loop::run_with_link`.
pub type Runner = fn(
    ControllerMode,
    &ScenarioArgs,
    &mut dyn ControllerLink,
    &mut dyn FnMut() -> Map<String, Value>,
) -> anyhow::Result<ExitCode>;

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.bridge {
        return run_bridge(args);
    }
    run_with(args, crate::sim::closed_loop::run_with_link)
}

/// `--bridge`: the firmware behind the HIL services for one plant session.
fn run_bridge(args: Args) -> anyhow::Result<ExitCode> {
    args.scenario.validate()?;
    if !(args.idle_exit_s.is_finite() && args.idle_exit_s > 0.0) {
        anyhow::bail!("--idle-exit-s {} must be positive", args.idle_exit_s);
    }
    let mode = ControllerMode::from(args.controller);
    let elf = firmware_image::locate(args.firmware.as_deref())?;
    println!("firmware {}: {}", elf.display(), Sizes::of(&elf)?);
    let config = Scenario::from_args(mode, &args.scenario)?.controller_config();
    let opts = crate::pil::bridge::BridgeOptions {
        service: args.service.clone(),
        iox_prefix: args.iox_prefix.clone(),
        mode,
        settings: crate::pil::settings_of(&config),
        idle_exit: std::time::Duration::from_secs_f64(args.idle_exit_s),
    };
    let steps = (args.scenario.duration / fip_shared::SAMPLE_PERIOD_S).ceil() as usize + 1;
    let files = args.scenario.out.join("pil-bridge");
    let mut pil = PilSession::start(&elf, &files, mode, opts.settings, steps)?;
    println!(
        "PIL bridge: serving {:?} with the firmware ({})",
        opts.service,
        mode.name()
    );
    let stats = crate::pil::bridge::serve(&opts, &mut pil.link)?;
    let report = pil.finish()?;
    for line in &report.log {
        println!("firmware: {line}");
    }
    let (mean, max) = report.instructions_mean_max();
    println!(
        "PIL bridge: {} samples forwarded, {} refused, {} session(s); {mean:.1} mean, {max} max \
         instructions per step",
        stats.forwarded, stats.refused, stats.sessions
    );
    Ok(ExitCode::SUCCESS)
}

/// The session's link, shared with the closure that ends the session after the last period.
struct SharedLink<'a>(&'a RefCell<Option<PilSession>>);

impl ControllerLink for SharedLink<'_> {
    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        match self.0.borrow_mut().as_mut() {
            Some(pil) => pil.link.exchange(sample),
            None => Err(LinkError::Disconnected("the PIL session has ended".into())),
        }
    }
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

/// The command with the scenario runner given (tests pass their own).
pub fn run_with(args: Args, runner: Runner) -> anyhow::Result<ExitCode> {
    args.scenario.validate()?;
    let mode = ControllerMode::from(args.controller);
    let elf = firmware_image::locate(args.firmware.as_deref())?;
    let sizes = Sizes::of(&elf)?;
    println!("firmware {}: {sizes}", elf.display());

    let steps = (args.scenario.duration / fip_shared::SAMPLE_PERIOD_S).ceil() as usize + 1;
    let files = args.scenario.out.join("pil");
    // The target's controller is configured like the in-process one of this scenario.
    let config = Scenario::from_args(mode, &args.scenario)?.controller_config();
    let session = RefCell::new(Some(PilSession::start(
        &elf,
        &files,
        mode,
        crate::pil::settings_of(&config),
        steps,
    )?));
    let outcome: RefCell<Option<anyhow::Result<PilReport>>> = RefCell::new(None);
    // After the last period: stats, stop, QEMU's exit, the log; their figures go to the summary.
    let mut end_session = || {
        let report = match session.borrow_mut().take() {
            Some(pil) => pil.finish(),
            None => Err(anyhow::anyhow!("the PIL session had already ended")),
        };
        let extra = match &report {
            Ok(r) => extras(mode, &elf, &sizes, r),
            Err(e) => {
                let mut m = Map::new();
                m.insert("firmware_elf".into(), json!(elf.display().to_string()));
                m.insert("pil_error".into(), json!(format!("{e:#}")));
                m
            }
        };
        *outcome.borrow_mut() = Some(report);
        extra
    };
    let code = runner(
        mode,
        &args.scenario,
        &mut SharedLink(&session),
        &mut end_session,
    )?;
    let report = match outcome.into_inner() {
        Some(r) => r?,
        None => anyhow::bail!("the scenario runner did not end the PIL session"),
    };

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
    Ok(code)
}
