//! The command line's scenario runner: the one place that drives a link's lifecycle for `run`,
//! `hil` and `pil`. SIGINT/SIGTERM handlers, the scenario and its controller from the options,
//! [`ControllerLink::configure`], the run with a progress bar and the live telemetry stream,
//! [`ControllerLink::finish`], run.csv and summary.json, the terminal lines, and the exit code.

use super::common::ScenarioArgs;
use super::common::TelemetryArgs;
use crate::sim::closed_loop::{run_observed, Scenario};
use crate::sim::events::EventsReport;
use crate::sim::interrupt;
use crate::sim::link::{ControllerLink, InProcess, LinkError, CHECK_FAILED_KEY};
use crate::telemetry::TelemetryPublisher;
use anyhow::Context;
use fip_shared::ControllerMode;
use std::process::ExitCode;

/// Exit code of a run whose link failed (controller died, protocol violation, timeout).
pub const EXIT_LINK_FAULT: u8 = 2;
/// Exit code of a run that failed a check: of its link (e.g. the realtime deadline verdict), or
/// the plant's of the controller's commands (non-finite ones, `controller_bad_commands`).
pub const EXIT_CHECK_FAILED: u8 = 3;

/// Runs the scenario of `args` behind `link`, writes its files, and prints one line. The entry
/// point of `run`, `hil` and `pil`, and the one place that drives a link's lifecycle:
/// SIGINT/SIGTERM handlers ([`interrupt`]), [`ControllerLink::configure`] with the scenario's
/// [`Scenario::controller_spec`], the run, [`ControllerLink::finish`] (also after a link
/// failure), whose keys go into summary.json. Exit
/// code: 128 + signal when interrupted (130 SIGINT, 143 SIGTERM), [`EXIT_LINK_FAULT`] when the
/// link failed, [`EXIT_CHECK_FAILED`] when the link's checks failed or the controller sent
/// commands the plant could not apply (the files are written in every case).
pub fn run_with_link(
    mode: ControllerMode,
    args: &ScenarioArgs,
    link: &mut dyn ControllerLink,
) -> anyhow::Result<ExitCode> {
    interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
    let (scn, setup) = Scenario::with_setup(mode, args)?;
    println!("{}", setup.design_line());
    if let Err(e) = link.configure(&setup.spec(&scn)) {
        let _ = link.finish();
        if let LinkError::Interrupted(sig) = e {
            eprintln!("host-sim: {} before the run started", interrupt::name(sig));
            return Ok(ExitCode::from(interrupt::exit_code(sig)));
        }
        anyhow::bail!("{e}");
    }
    let mut telemetry = open_telemetry(&args.telemetry);
    if let Some(t) = telemetry.as_mut() {
        t.reserve(scn.periods() + 1);
    }
    let bar = progress_bar(u64::from(scn.periods()) + 1);
    let result = run_observed(&scn, link, setup.csv_every, &mut |v| {
        if let Some(t) = telemetry.as_mut() {
            t.period(v);
        }
        if v.k % 50 == 0 {
            bar.set_position(u64::from(v.k));
        }
    });
    bar.finish_and_clear();
    let result = result?;
    let name = link.name();
    let mut extra = link.finish();
    if let Some(t) = telemetry.as_mut() {
        use crate::telemetry::{FLAG_ABORTED, FLAG_DIVERGED, FLAG_INTERRUPTED};
        let flags = [
            (result.report.diverged, FLAG_DIVERGED),
            (result.aborted(), FLAG_ABORTED),
            (result.interrupted.is_some(), FLAG_INTERRUPTED),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .fold(0, |acc, (_, f)| acc | f);
        t.finish(link.live_counters(), flags);
        extra.insert("telemetry".into(), t.summary());
    }
    // The reproducibility keys are this runner's: they win over a link's of the same name.
    extra.extend(setup.summary_keys(&scn, &name));
    result.write(&args.out, &scn, &extra)?;
    println!(
        "{} on the {:?} plant: {}",
        mode.name(),
        scn.plant,
        result.one_line()
    );
    for line in result.events.iter().flat_map(EventsReport::lines) {
        println!("{line}");
    }
    if let Some(line) = deadline_line(&extra) {
        println!("{line}");
    }
    println!("wrote {}", args.out.display());
    if let Some(sig) = result.interrupted {
        eprintln!(
            "host-sim: {} at t = {:.3} s; rows so far written",
            interrupt::name(sig),
            result.t_reached_s
        );
        return Ok(ExitCode::from(interrupt::exit_code(sig)));
    }
    if let Some(e) = &result.link_error {
        eprintln!("host-sim: link failed {e}; the plant held a safe zero input");
        return Ok(ExitCode::from(EXIT_LINK_FAULT));
    }
    if let Some(why) = extra.get(CHECK_FAILED_KEY).and_then(|v| v.as_str()) {
        eprintln!("host-sim: {why}");
        return Ok(ExitCode::from(EXIT_CHECK_FAILED));
    }
    if let Some(why) = result.controller_fault() {
        eprintln!("host-sim: {why}");
        return Ok(ExitCode::from(EXIT_CHECK_FAILED));
    }
    Ok(ExitCode::SUCCESS)
}

/// The telemetry publisher `args` asks for; a stream that cannot be opened is reported and the
/// run goes on without it (a live view must not stop a run).
fn open_telemetry(args: &TelemetryArgs) -> Option<TelemetryPublisher> {
    let name = args.service()?;
    let prefix = args
        .iox_prefix
        .as_deref()
        .unwrap_or(crate::hil::DEFAULT_IOX_PREFIX);
    match TelemetryPublisher::open(name, prefix, args.telemetry_every, args.realtime) {
        Ok(t) => {
            println!(
                "telemetry on {name:?} every {} periods (`host-sim watch {name}`)",
                args.telemetry_every
            );
            Some(t)
        }
        Err(e) => {
            eprintln!("host-sim: no live telemetry: {e:#}");
            None
        }
    }
}

/// A progress bar over the run's periods on stderr when it is a terminal (hidden otherwise).
/// Shown for every run, not only long ones: a short run with a large sub-step count can take
/// minutes (100000 sub-steps: about 42 s per simulated second); it is cleared at the end.
fn progress_bar(periods: u64) -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    use std::io::IsTerminal;
    let target = if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(periods), target);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} periods, {elapsed} elapsed, eta {eta}")
            .expect("a valid template"),
    );
    bar
}

/// The terminal line of a realtime link's deadline counters, if the summary has them.
fn deadline_line(extra: &serde_json::Map<String, serde_json::Value>) -> Option<String> {
    let n = |k: &str| extra.get(k).and_then(|v| v.as_u64());
    let misses = n("controller_misses")?;
    Some(format!(
        "deadlines: {} controller misses, {} plant overruns ({} misses on them), {} periods \
         without a controller, of {} periods; round trip p50 {:.1} us, p99.9 {:.1} us (misses \
         at their time-out); verdict {}; the machine: steal {:.3} s in the run",
        misses,
        n("plant_overruns").unwrap_or(0),
        n("misses_on_overrun").unwrap_or(0),
        n("absent_periods").unwrap_or(0),
        n("link_samples").unwrap_or(0),
        extra["round_trip_us"]["p50"].as_f64().unwrap_or(f64::NAN),
        extra["round_trip_us"]["p999"].as_f64().unwrap_or(f64::NAN),
        extra
            .get("deadline_verdict")
            .and_then(|v| v.as_str())
            .unwrap_or("-"),
        extra
            .get("machine")
            .and_then(|m| m["steal_s"].as_f64())
            .unwrap_or(f64::NAN)
    ))
}

/// `host-sim run --controller MODE`.
pub fn run_cli(mode: ControllerMode, args: &ScenarioArgs) -> anyhow::Result<ExitCode> {
    // Configured by `run_with_link` with the scenario's design (`--design-for`).
    let mut link = InProcess::new(mode);
    run_with_link(mode, args, &mut link)
}
