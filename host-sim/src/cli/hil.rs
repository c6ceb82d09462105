//! `host-sim hil`: the scenario with the controller in its own process over iceoryx2.
//!
//! Exit codes: 0 done, 1 error before the run, 2 ([`EXIT_LINK_FAULT`]) the link failed during the
//! run (the plant went to the safe output; the reason is printed and in summary.json).

use super::common::{ControllerArg, ScenarioArgs};
use crate::hil::run::{run_link_only, run_scenario, EXIT_LINK_FAULT};
use crate::hil::{
    HilLink, LinkOptions, PlantFault, Wake, DEFAULT_IOX_PREFIX, DEFAULT_SERVICE, DEFAULT_WAKE,
    DEFAULT_WAKE_REALTIME,
};
use clap::ValueEnum;
use fip_shared::{ControllerMode, SAMPLE_PERIOD_S};
use serde_json::json;
use std::process::ExitCode;
use std::time::Duration;

/// How the plant keeps time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum HilMode {
    /// Sample k, wait for command k, integrate: as fast as the link allows, bit-identical.
    Lockstep,
    /// 500 Hz on absolute deadlines; a late command is a miss (the last one is held).
    Realtime,
}

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Controller the node runs.
    #[arg(long, value_enum)]
    pub controller: ControllerArg,
    /// Timing.
    #[arg(long, value_enum, default_value_t = HilMode::Lockstep)]
    pub mode: HilMode,
    /// Scenario options.
    #[command(flatten)]
    pub scenario_args: ScenarioArgs,
    /// Use a controller node that is already running instead of starting one.
    #[arg(long)]
    pub attach: bool,
    /// Rig name (the iceoryx2 services are NAME/sample, NAME/command, ...).
    #[arg(long, default_value = DEFAULT_SERVICE)]
    pub service: String,
    /// How both sides wait for each other (default: busy-poll in lockstep, event in realtime;
    /// the controller node follows the plant).
    #[arg(long, value_enum)]
    pub wake: Option<Wake>,
    /// File prefix of the iceoryx2 resources.
    #[arg(long, default_value = DEFAULT_IOX_PREFIX)]
    pub iox_prefix: String,
    /// Clip |u1| of the started node at this voltage (V).
    #[arg(long = "u1-max-v")]
    pub u1_max_v: Option<f32>,
    /// Lockstep: longest wait for one command (ms).
    #[arg(long, default_value_t = 1000)]
    pub command_timeout_ms: u64,
    /// Longest wait for the controller to attach at the start (s).
    #[arg(long, default_value_t = 10.0)]
    pub connect_timeout_s: f64,
    /// If the controller dies, wait this long for a new one and resynchronise (s); default:
    /// fail at once.
    #[arg(long)]
    pub restart_wait_s: Option<f64>,
    /// Realtime: this many deadline misses in a row end the run (a silent controller).
    #[arg(long, default_value_t = crate::hil::plant_side::MAX_CONSECUTIVE_MISSES)]
    pub max_consecutive_misses: u32,
    /// Run plant and started node under SCHED_FIFO at this priority (1-99, needs
    /// CAP_SYS_NICE; event wake-ups only: a spinning FIFO process would starve a core).
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Do not pin plant and node to two CPUs (busy-polled lockstep pins them by default).
    #[arg(long)]
    pub no_pin: bool,
    /// No plant: feed synthetic samples through the link (soak and fault runs, benchmarks).
    #[arg(long)]
    pub link_only: bool,
    /// Test fault: corrupt sample K.
    #[arg(long, hide = true)]
    pub fault_corrupt_sample_at: Option<u32>,
    /// Test fault: send sample K numbered K + 1.
    #[arg(long, hide = true)]
    pub fault_skip_sample_at: Option<u32>,
}

fn secs(name: &str, s: f64) -> anyhow::Result<Duration> {
    if !(s.is_finite() && s > 0.0 && s < 1e6) {
        anyhow::bail!("--{name} {s} must be a positive number of seconds");
    }
    Ok(Duration::from_secs_f64(s))
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let sa = &args.scenario_args;
    sa.validate()?;
    let mode: ControllerMode = args.controller.into();
    let realtime = args.mode == HilMode::Realtime;
    let wake = args.wake.unwrap_or(if realtime {
        DEFAULT_WAKE_REALTIME
    } else {
        DEFAULT_WAKE
    });
    let samples = (sa.duration / SAMPLE_PERIOD_S).round() as u32;
    let fault = match (args.fault_corrupt_sample_at, args.fault_skip_sample_at) {
        (Some(k), None) => PlantFault::CorruptSampleAt(k),
        (None, Some(k)) => PlantFault::SkipSampleAt(k),
        (None, None) => PlantFault::None,
        _ => anyhow::bail!("one fault at a time"),
    };
    if args.command_timeout_ms == 0 {
        anyhow::bail!("--command-timeout-ms must be positive");
    }
    let opts = LinkOptions {
        service: args.service.clone(),
        iox_prefix: args.iox_prefix.clone(),
        wake,
        realtime,
        command_timeout: Duration::from_millis(args.command_timeout_ms),
        connect_timeout: secs("connect-timeout-s", args.connect_timeout_s)?,
        restart_wait: args
            .restart_wait_s
            .map(|s| secs("restart-wait-s", s))
            .transpose()?,
        max_consecutive_misses: args.max_consecutive_misses,
        expected_samples: samples as usize,
        pin: !args.no_pin,
        fault,
    };
    if let Some(p) = args.rt_priority {
        if wake != Wake::Event {
            anyhow::bail!(
                "--rt-priority needs --wake event (a spinning FIFO process starves a core)"
            );
        }
        crate::hil::affinity::set_fifo(p).map_err(|e| anyhow::anyhow!("--rt-priority {p}: {e}"))?;
    }
    let mut link = if args.attach {
        HilLink::connect(opts, None)?
    } else {
        // The controller's output limit is the rig's amplifier limit unless given.
        let params = crate::params::Params::load_or_nominal(sa.params.as_deref())?;
        let u1_max_v = args.u1_max_v.or(Some(params.limits.u1_max_v as f32));
        HilLink::start(mode, opts, u1_max_v, args.rt_priority)?
    };
    let stats = link.stats();
    let mut extra = move || crate::hil::plant_side::summary_of(&stats.borrow(), realtime, wake);
    if !args.link_only {
        return run_scenario(mode, sa, &mut link, &mut extra);
    }
    let r = run_link_only(&mut link, samples);
    let mut summary = extra();
    summary.insert(
        "scope".into(),
        json!("link-only (synthetic samples, no plant)"),
    );
    summary.insert("controller".into(), json!(mode.name()));
    summary.insert("samples".into(), json!(samples));
    summary.insert("link_realtime_factor".into(), json!(r.realtime_factor()));
    summary.insert("last_command_seq".into(), json!(r.last_command.seq));
    if let Some((k, e)) = &r.error {
        summary.insert("link_error".into(), json!(e.to_string()));
        summary.insert("link_error_at_sample".into(), json!(k));
    }
    std::fs::create_dir_all(&sa.out)?;
    let path = sa.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)?;
    drop(link);
    match r.error {
        None => {
            eprintln!(
                "hil: {} samples over iceoryx2 ({}), {:.0}x real time; {}",
                r.exchanged,
                wake.name(),
                r.realtime_factor(),
                path.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Some((k, e)) => {
            eprintln!(
                "hil: link failed at sample {k}: {e}; plant output set to the safe hold \
                 (u1 = 0 V, u2 = 0 N); {}",
                path.display()
            );
            Ok(ExitCode::from(EXIT_LINK_FAULT))
        }
    }
}
