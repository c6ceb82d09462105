//! `host-sim pil --controller MODE [--board mps2-an386|stm32f405] [--mode lockstep|realtime]
//! [scenario options]`: the scenario with the controller running in the Cortex-M4F image under
//! QEMU, over the emulated UART. Lockstep (default): `-icount shift=0,sleep=off`, the target
//! computes command k only after sample k, run.csv bit-identical to `run`. Realtime (STM32
//! only): QEMU without icount, the target on its own 500 Hz timer; by default its tick asks for
//! each sample (`--pace target`), the plant applies each command at a fixed 1 ms after the sample
//! or at its arrival if later (`--actuation-us`), host-sim and QEMU under SCHED_FIFO on one CPU
//! (`--rt-priority`, `--rt-cpu`); `--pace host` keeps the host's 500 Hz pacer. A target-paced
//! run first calibrates the byte path ([`crate::pil::calibrate`]) and refuses to run, exit
//! [`EXIT_CANNOT_MEET_BUDGET`] (5), when this host cannot meet the latency budget; a host-paced
//! run refuses when its warm-up shows the target not keeping up with the 500 Hz pace. Writes
//! `run.csv` and `summary.json` like `run`, plus the target's figures, and prints the
//! firmware's decoded defmt log.

use super::common::{ControllerArg, ScenarioArgs};
use crate::firmware_image::{self, Sizes};
use crate::pil::qemu::{Clock, Machine};
use crate::pil::run::{
    hello_line, schedule_realtime, warm_up, ImageSize, PilRun, Progress, RealtimeRun, WarmUp,
};
use crate::pil::{LimitPolicy, PilOptions, PilSession};
use crate::realtime::EXIT_CANNOT_MEET_BUDGET;
use crate::sim::closed_loop::Scenario;
use crate::sim::link::ControllerLink;
use fip_shared::frame::LinkMode;
use fip_shared::ControllerMode;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::ExitCode;

/// The pace of a PIL run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PilMode {
    /// The target computes command k only after sample k (QEMU icount: deterministic).
    Lockstep,
    /// The target on its own timer, the plant paced at 500 Hz on the host (no icount).
    Realtime,
}

/// Who paces a real-time PIL run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Pace {
    /// The target's TIM2 tick: it asks for the sample of that instant, steps when it arrives
    /// and answers at once; the plant applies each command when it arrives (a board that reads
    /// its sensors at the tick; `LinkMode::TargetPaced`).
    Target,
    /// The host's 500 Hz pacer sends the samples, the target steps on the newest at its own
    /// unsynchronised tick (`LinkMode::FreeRunning`); the plant applies each command when it
    /// arrives.
    Host,
}

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Controller configuration run on the target.
    #[arg(long, value_enum)]
    pub controller: ControllerArg,
    /// Scenario options, as for `run`.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// A prebuilt image to run instead of building one (default: $FIP_FIRMWARE_ELF for
    /// mps2-an386, $FIP_STM32_ELF for stm32f405, else a `cargo build` for
    /// thumbv7em-none-eabihf).
    #[arg(long)]
    pub firmware: Option<PathBuf>,
    /// The emulated board.
    #[arg(long, value_enum, default_value = "mps2-an386")]
    pub board: Machine,
    /// Who sets the pace: the host, one sample per command (lockstep, deterministic), or the
    /// target's own 500 Hz timer against a plant paced at 500 Hz on the host (realtime;
    /// stm32f405 only).
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: PilMode,
    /// Realtime: who sets the sampling instant, the target's tick (default) or the host's
    /// pacer.
    #[arg(long, value_enum, default_value = "target")]
    pub pace: Pace,
    /// Realtime: every thread of QEMU and this process's under SCHED_FIFO at this priority, all
    /// on one CPU (`--rt-cpu`), memory locked; a guard thread one priority higher returns QEMU
    /// to normal scheduling if the run stalls 2 s (a runaway guest would starve the host
    /// side). 0: normal scheduling. Needs CAP_SYS_NICE; without it the run warns and goes on
    /// unscheduled. All the threads block between bytes (the guest idles in WFI).
    #[arg(long, default_value_t = RT_PRIORITY)]
    pub rt_priority: i32,
    /// Realtime: the plant applies each command at this fixed time after its sample (us), or at
    /// its arrival if later: a board that latches its outputs at a timer compare event. A
    /// latency that jitters by a sub-step from period to period moves the cart error by more
    /// than 10 % (`tests/delay_margin.rs`); a fixed one inside the 1.4 ms budget does not.
    /// 0: at arrival.
    #[arg(long = "actuation-us", default_value_t = ACTUATION_US)]
    pub actuation_us: u32,
    /// Realtime: the CPU of `--rt-priority` (default: the last this process may use). On one
    /// CPU every byte's hand-over between QEMU's threads and this one is a local wake-up, not a
    /// cross-CPU one.
    #[arg(long)]
    pub rt_cpu: Option<usize>,
    /// Realtime: how the CPUs are kept from halting between bytes and periods, by a spinning
    /// thread per CPU at the lowest priority (SCHED_IDLE) over the calibration and the run, as
    /// in HIL (QEMU's threads and this one preempt it at once). `around-releases` is refused:
    /// the board's QEMU runs between the host's releases too.
    #[arg(long, value_enum, default_value_t = crate::realtime::keeper::Keeping::Always)]
    pub keep_cpus: crate::realtime::keeper::Keeping,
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

/// Runs a scenario behind a link and writes its files; the keys of the link's `finish()` go into
/// summary.json ([`super::runner::run_with_link`]).
pub type Runner =
    fn(ControllerMode, &ScenarioArgs, &mut dyn ControllerLink) -> anyhow::Result<ExitCode>;

/// Why PIL refuses `--design-for params`: the target runs the coefficients compiled into its
/// image, and the PIL link carries only the runtime settings (limits, variants), not a design.
pub const PIL_DESIGN_FOR_PARAMS: &str = "--design-for params is not available over PIL: the \
    Cortex-M4F image runs the coefficients compiled into it (the nominal design), and the PIL \
    link carries only the runtime settings, not coefficients. To run a controller designed for \
    your plant on the target, bake it into the image: `host-sim design --params FILE --emit \
    firmware/src/coefficients.rs`, rebuild the firmware, and pass it with --firmware ELF (or \
    use `run`/`hil --design-for params`)";

/// The default `--actuation-us`: above the measured p99 of the target-paced latency (0.8 ms),
/// inside the 1.4 ms budget (`pil::COMMAND_LATENCY_BUDGET_S`).
pub const ACTUATION_US: u32 = 1000;

/// The default `--rt-priority` (the HIL rig's, `host-sim hil --rt-priority`).
pub const RT_PRIORITY: i32 = 20;

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.scenario.design_for == super::common::DesignFor::Params {
        anyhow::bail!("{PIL_DESIGN_FOR_PARAMS}");
    }
    if args.bridge {
        return run_bridge(args);
    }
    run_with(args, super::runner::run_with_link)
}

/// `--bridge`: the firmware behind the HIL services for one plant session.
fn run_bridge(args: Args) -> anyhow::Result<ExitCode> {
    args.scenario.validate()?;
    if !(args.idle_exit_s.is_finite() && args.idle_exit_s > 0.0) {
        anyhow::bail!("--idle-exit-s {} must be positive", args.idle_exit_s);
    }
    let mode = ControllerMode::from(args.controller);
    if args.mode == PilMode::Realtime {
        anyhow::bail!("--bridge runs in lockstep (the HIL plant side sets the pace)");
    }
    let elf = firmware_image::locate_for(args.board, args.firmware.as_deref())?;
    println!(
        "firmware {} ({}): {}",
        elf.display(),
        args.board.name(),
        Sizes::of(&elf)?
    );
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
    let mut pil = PilSession::start_with(
        &PilOptions::lockstep(args.board),
        &elf,
        &files,
        mode,
        opts.settings,
        steps,
    )?;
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

/// The command with the scenario runner given (tests pass their own).
pub fn run_with(args: Args, runner: Runner) -> anyhow::Result<ExitCode> {
    if args.scenario.design_for == super::common::DesignFor::Params {
        anyhow::bail!("{PIL_DESIGN_FOR_PARAMS}");
    }
    args.scenario.validate()?;
    let mode = ControllerMode::from(args.controller);
    let realtime = args.mode == PilMode::Realtime;
    let paced = realtime && args.pace == Pace::Target;
    if realtime && args.board != Machine::Stm32f405 {
        anyhow::bail!("--mode realtime needs a board with a control timer: --board stm32f405");
    }
    if args.keep_cpus == crate::realtime::keeper::Keeping::AroundReleases {
        anyhow::bail!(
            "--keep-cpus around-releases is HIL's: the board's QEMU runs between the host's \
             releases too (use always or off)"
        );
    }
    let elf = firmware_image::locate_for(args.board, args.firmware.as_deref())?;
    let sizes = Sizes::of(&elf)?;
    println!(
        "firmware {} ({}): {sizes}",
        elf.display(),
        args.board.name()
    );
    let opts = PilOptions {
        link_mode: if paced {
            LinkMode::TargetPaced
        } else if realtime {
            LinkMode::FreeRunning
        } else {
            LinkMode::Lockstep
        },
        clock: if realtime {
            Clock::Host
        } else {
            PilOptions::lockstep(args.board).clock
        },
        // Limits asked for explicitly are sent as they are (one above the board's full scale
        // fails before the run); the params' defaults are lowered to the full scale.
        limits: if args.scenario.u1_max_v.is_some() || args.scenario.u2_max_n.is_some() {
            LimitPolicy::Exactly
        } else {
            LimitPolicy::AtMostFullScale
        },
        ..PilOptions::lockstep(args.board)
    };

    let steps = (args.scenario.duration / fip_shared::SAMPLE_PERIOD_S).ceil() as usize + 1;
    let files = args.scenario.out.join("pil");
    // The target's controller is configured like the in-process one of this scenario.
    let scenario = Scenario::from_args(mode, &args.scenario)?;
    // (--u1-max-v and --u2-max-n are the scenario's: the plant's limits and the target's.)
    let config = scenario.controller_config();
    let asked = crate::pil::settings_of(&config);
    let pil = PilSession::start_with(&opts, &elf, &files, mode, asked, steps)?;
    let fs = pil.hello.full_scale;
    let settings = pil.settings;
    println!(
        "board: {}; controller limits on the target: u1 {} V, u2 {} N{}",
        hello_line(&pil.hello),
        settings.u1_max_v,
        settings.u2_max_n,
        if settings != asked {
            format!(
                " (the params' {} V / {} N lowered to the board's full scale {} V / {} N)",
                asked.u1_max_v, asked.u2_max_n, fs.u1_v, fs.u2_n
            )
        } else {
            String::new()
        }
    );
    let progress = Progress::default();
    // Realtime, as in HIL: every CPU of this process kept busy and the machine's wake-up
    // lateness probed over the calibration and the run (the CPUs taken before the pinning
    // narrows the mask; a refused run drops them on return).
    let mut pil = pil;
    let realtime_run = if realtime {
        let keep = crate::realtime::RunMachine::start(
            args.keep_cpus,
            None,
            &crate::realtime::affinity::allowed_cpus(),
            (args.rt_priority > 0).then_some(args.rt_priority),
            crate::hil::plant_side::PLANT_SLACK,
        );
        let scheduling = schedule_realtime(&pil, args.rt_priority, args.rt_cpu, &progress);
        let theta0 = scenario.theta0_rad as f32;
        let warm = warm_up(&mut pil, mode, settings, paced, theta0, &progress)?;
        println!("{}", warm.line());
        if let Some(why) = warm.refusal() {
            return refuse(pil, &args, mode, &warm, scheduling, &why);
        }
        Some(RealtimeRun {
            target_paced: paced,
            actuation_us: args.actuation_us,
            warm_up: warm,
            scheduling,
            machine: Some(keep),
            machine_before: crate::realtime::machine::Snapshot::take(),
        })
    } else {
        None
    };
    let mut link = PilRun::new(
        pil,
        mode,
        ImageSize {
            flash_bytes: sizes.flash_bytes(),
            static_ram_bytes: sizes.static_ram_bytes(),
        },
        steps,
        realtime_run,
        progress,
    );
    let code = runner(mode, &args.scenario, &mut link)?;
    let report = match link.take_report() {
        Some(r) => r?,
        None => anyhow::bail!("the scenario runner did not end the PIL session"),
    };

    let log: Vec<String> = report.log.iter().map(|l| l.to_string()).collect();
    for line in &log {
        println!("firmware: {line}");
    }
    std::fs::write(files.join("defmt.log"), log.join("\n") + "\n")?;
    let (mean, max) = report.instructions_mean_max();
    let (_, bytes) = report.period_bytes_mean_max();
    println!(
        "PIL {} on {}: {mean:.1} mean, {max} max instructions per step (budget {} at 168 MHz, \
         {} overruns, {} stale samples, {} ticks); stack peak {} B; {} B per period at {} baud; \
         refused frames: target {}, host {}",
        mode.name(),
        report.machine.name(),
        report.budget_instructions,
        report.firmware.overruns,
        report.firmware.stale,
        report.firmware.ticks,
        report.firmware.stack_peak_bytes,
        bytes,
        report.uart_baud,
        report.firmware.bad_frames,
        report.counters.host_bad_frames
    );
    Ok(code)
}

/// A real-time run refused by its calibration: QEMU ended, summary.json says why with the
/// figures, exit [`EXIT_CANNOT_MEET_BUDGET`].
fn refuse(
    pil: PilSession,
    args: &Args,
    mode: ControllerMode,
    warm: &WarmUp,
    scheduling: Value,
    why: &str,
) -> anyhow::Result<ExitCode> {
    let _ = pil.finish();
    let out = &args.scenario.out;
    std::fs::create_dir_all(out)?;
    let (key, warm_up) = warm.json();
    let mut summary = json!({
        "verdict": "refused",
        "refused": why,
        "controller": mode.name(),
        "link": format!("pil:{}", args.board.name()),
        "pil_mode": "realtime",
        "realtime_scheduling": scheduling,
        "command_line": std::env::args().collect::<Vec<_>>().join(" "),
    });
    summary[key] = warm_up;
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    eprintln!("host-sim: {why}");
    eprintln!("wrote {}", out.join("summary.json").display());
    Ok(ExitCode::from(EXIT_CANNOT_MEET_BUDGET))
}
