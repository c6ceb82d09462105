//! `host-sim hil`: the scenario with the controller in its own process over iceoryx2.
//!
//! Exit codes: 0 done, 1 error before the run (e.g. no controller of this run answered the
//! hello), 2 ([`EXIT_LINK_FAULT`]) the link failed during the run (the plant went to the safe
//! output; the reason is printed and in summary.json), 3 ([`EXIT_CHECK_FAILED`]) the realtime
//! deadline verdict failed (`--max-miss-rate`), 130/143 stopped by SIGINT/SIGTERM (rows so far
//! and summary.json written, `"interrupted": true`).

use super::common::{ControllerArg, ScenarioArgs};
use super::runner::{run_with_link, EXIT_CHECK_FAILED, EXIT_LINK_FAULT};
use crate::hil::plant_side::{DEFAULT_MAX_MISS_RATE, PLANT_SLACK};
use crate::hil::run::run_link_only;
use crate::hil::{
    HilLink, LinkOptions, Wake, DEFAULT_IOX_PREFIX, DEFAULT_SERVICE, DEFAULT_WAKE,
    DEFAULT_WAKE_REALTIME,
};
use crate::sim::closed_loop::Scenario;
use crate::sim::interrupt;
use crate::sim::link::{ControllerLink, CHECK_FAILED_KEY};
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
    /// Use a controller node that is already running instead of starting one (it must answer
    /// the hello with this run's mode, limits and coefficients).
    #[arg(long)]
    pub attach: bool,
    /// With --attach: accept an external controller (not the firmware's: e.g. the Python ones
    /// of examples/python), and only such a one. It must still answer with this run's session,
    /// mode and limits, and with this design's coefficient hash or 0 (its own law); who
    /// answered is recorded in summary.json (`controller_origin`, `controller_pid`,
    /// `controller_node`). See docs/protocol.md.
    #[arg(long, requires = "attach")]
    pub external: bool,
    /// The run's session token (16 hex digits; default: a fresh random one). A node started
    /// with `controller --session TOKEN` serves only the plant with that token.
    #[arg(long)]
    pub session: Option<String>,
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
    /// Realtime: the largest share of periods with a controller miss (and, apart, with a plant
    /// overrun) that passes; above it the run exits 3. Default 0.001 in realtime.
    #[arg(long)]
    pub max_miss_rate: Option<f64>,
    /// Realtime: a release later than this (us) is a plant overrun, not a controller miss.
    #[arg(long, default_value_t = PLANT_SLACK.as_micros() as u64)]
    pub plant_slack_us: u64,
    /// Run plant and started node under SCHED_FIFO at this priority (1-99, needs
    /// CAP_SYS_NICE; event wake-ups only: a spinning FIFO process would starve a core), with
    /// their memory locked (mlockall) and each on its own CPU.
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Do not pin plant and node to two CPUs (busy-polled lockstep pins them by default).
    #[arg(long)]
    pub no_pin: bool,
    /// Realtime: how the CPUs are kept from halting between periods, by a spinning thread per
    /// CPU at the lowest priority (SCHED_IDLE), so that no vCPU halts and comes back late; see
    /// docs/hil.md.
    #[arg(long, value_enum, default_value_t = crate::realtime::keeper::DEFAULT_KEEPING)]
    pub keep_cpus: crate::realtime::keeper::Keeping,
    /// No plant: feed synthetic samples through the link (soak and fault runs, benchmarks).
    #[arg(long)]
    pub link_only: bool,
}

fn secs(name: &str, s: f64) -> anyhow::Result<Duration> {
    if !(s.is_finite() && s > 0.0 && s < 1e6) {
        anyhow::bail!("--{name} {s} must be a positive number of seconds");
    }
    Ok(Duration::from_secs_f64(s))
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    interrupt::install()?;
    // The live telemetry: on NAME/telemetry unless told otherwise, in this run's domain.
    let mut scenario_args = args.scenario_args.clone();
    scenario_args.telemetry.default_service =
        Some(format!("{}/{}", args.service, crate::telemetry::HIL_LEAF));
    scenario_args.telemetry.iox_prefix = Some(args.iox_prefix.clone());
    scenario_args.telemetry.realtime = args.mode == HilMode::Realtime;
    let sa = &scenario_args;
    sa.validate()?;
    let mode: ControllerMode = args.controller.into();
    let realtime = args.mode == HilMode::Realtime;
    let wake = args.wake.unwrap_or(if realtime {
        DEFAULT_WAKE_REALTIME
    } else {
        DEFAULT_WAKE
    });
    let samples = (sa.duration / SAMPLE_PERIOD_S).round() as u32;
    if args.command_timeout_ms == 0 {
        anyhow::bail!("--command-timeout-ms must be positive");
    }
    let max_miss_rate = match (args.max_miss_rate, realtime) {
        (Some(r), _) if !(r.is_finite() && (0.0..=1.0).contains(&r)) => {
            anyhow::bail!("--max-miss-rate {r} must be in [0, 1]")
        }
        (Some(_), false) => anyhow::bail!("--max-miss-rate applies to --mode realtime"),
        (Some(r), true) => Some(r),
        (None, true) => Some(DEFAULT_MAX_MISS_RATE),
        (None, false) => None,
    };
    let session = args
        .session
        .as_deref()
        .map(crate::hil::handshake::parse_session)
        .transpose()?;
    if session.is_some() && !args.attach {
        anyhow::bail!("--session is for --attach (a started node gets a fresh token)");
    }
    // The controller of this run: the scenario's (the limits of the params or of --u1-max-v
    // and --u2-max-n, the design `--design-for` asks for), as `run` has it; the runner
    // configures the link with the same spec again (the hello is said once).
    let (scn, setup) = Scenario::with_setup(mode, sa)?;
    let spec = setup.spec(&scn);
    let opts = LinkOptions {
        service: args.service.clone(),
        iox_prefix: args.iox_prefix.clone(),
        wake,
        realtime,
        session,
        command_timeout: Duration::from_millis(args.command_timeout_ms),
        connect_timeout: secs("connect-timeout-s", args.connect_timeout_s)?,
        restart_wait: args
            .restart_wait_s
            .map(|s| secs("restart-wait-s", s))
            .transpose()?,
        max_consecutive_misses: args.max_consecutive_misses,
        plant_slack: Duration::from_micros(args.plant_slack_us),
        max_miss_rate,
        expected_samples: samples as usize + 1,
        pin: !args.no_pin,
        rt_priority: args.rt_priority,
        keep_cpus: args.keep_cpus,
        external: args.external,
    };
    if let Some(p) = args.rt_priority {
        if wake != Wake::Event {
            anyhow::bail!(
                "--rt-priority needs --wake event (a spinning FIFO process starves a core)"
            );
        }
        crate::realtime::affinity::set_fifo(p)
            .map_err(|e| anyhow::anyhow!("--rt-priority {p}: {e}"))?;
        crate::realtime::affinity::lock_memory().map_err(|e| anyhow::anyhow!("mlockall: {e}"))?;
    }
    let link = if args.attach {
        HilLink::connect(opts, None).and_then(|mut l| {
            l.configure(&spec).map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok(l)
        })
    } else {
        // A node designed for the --params plant designs the same coefficients from the same
        // file; the handshake's coefficient hash proves it.
        let design_params = (sa.design_for == super::common::DesignFor::Params)
            .then(|| sa.params.clone())
            .flatten();
        HilLink::start_designed(&spec, opts, design_params)
    };
    let mut link = match link {
        Ok(l) => l,
        Err(e) => {
            if let Some(sig) = interrupt::requested() {
                eprintln!(
                    "hil: {} before the run started: {e:#}",
                    interrupt::name(sig)
                );
                return Ok(ExitCode::from(interrupt::exit_code(sig)));
            }
            return Err(e);
        }
    };
    if !args.link_only {
        return run_with_link(mode, sa, &mut link);
    }
    let r = run_link_only(&mut link, samples);
    let mut summary = link.finish();
    let interrupted = interrupt::requested();
    summary.insert(
        "scope".into(),
        json!("link-only (synthetic samples, no plant)"),
    );
    summary.insert("controller".into(), json!(mode.name()));
    summary.insert("samples".into(), json!(samples));
    summary.insert("link_realtime_factor".into(), json!(r.realtime_factor()));
    summary.insert("last_command_seq".into(), json!(r.last_command.seq));
    summary.insert("interrupted".into(), json!(interrupted.is_some()));
    summary.insert("wall_s".into(), json!(r.wall.as_secs_f64()));
    let link_error = r
        .error
        .as_ref()
        .filter(|_| interrupted.is_none())
        .map(|(k, e)| (*k, e.to_string()));
    if let Some((k, e)) = &link_error {
        summary.insert("link_error".into(), json!(e));
        summary.insert("link_error_at_sample".into(), json!(k));
    }
    std::fs::create_dir_all(&sa.out)?;
    let path = sa.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)?;
    drop(link);
    if let Some(sig) = interrupted {
        eprintln!(
            "hil: {} after {} samples; {}",
            interrupt::name(sig),
            r.exchanged,
            path.display()
        );
        return Ok(ExitCode::from(interrupt::exit_code(sig)));
    }
    match link_error {
        None => {
            eprintln!(
                "hil: {} samples over iceoryx2 ({}), {:.0}x real time{}; {}",
                r.exchanged,
                wake.name(),
                r.realtime_factor(),
                match (
                    summary.get("controller_misses"),
                    summary.get("plant_overruns")
                ) {
                    (Some(m), Some(o)) => format!(
                        ", {m} controller misses, {o} plant overruns; steal {:.3} s in the run",
                        summary["machine"]["steal_s"].as_f64().unwrap_or(f64::NAN)
                    ),
                    _ => String::new(),
                },
                path.display()
            );
            if let Some(why) = summary.get(CHECK_FAILED_KEY).and_then(|v| v.as_str()) {
                eprintln!("hil: {why}");
                return Ok(ExitCode::from(EXIT_CHECK_FAILED));
            }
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
