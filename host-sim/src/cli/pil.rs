//! `host-sim pil --controller MODE [--board mps2-an386|stm32f405] [--mode lockstep|realtime]
//! [scenario options]`: the scenario with the controller running in the Cortex-M4F image under
//! QEMU, over the emulated UART. Lockstep (default): `-icount shift=0,sleep=off`, the target
//! computes command k only after sample k, run.csv bit-identical to `run`. Realtime (STM32
//! only): QEMU without icount, the target on its own 500 Hz timer; by default its tick asks for
//! each sample (`--pace target`), the plant applies each command at a fixed 1 ms after the sample
//! or at its arrival if later (`--actuation-us`), host-sim and QEMU under SCHED_FIFO on one CPU
//! (`--rt-priority`, `--rt-cpu`); `--pace host` keeps the host's 500 Hz pacer. A target-paced
//! run first calibrates the byte path ([`crate::pil::calibrate`]) and refuses to run, exit
//! [`EXIT_CANNOT_MEET_BUDGET`] (5), when this host cannot meet the latency budget. Writes `run.csv` and `summary.json` like `run`, plus the target's figures, and prints
//! the firmware's decoded defmt log.

use super::common::{ControllerArg, ScenarioArgs};
use crate::firmware_image::{self, Sizes};
use crate::pil::calibrate::Calibration;
use crate::pil::qemu::{Clock, Machine};
use crate::pil::{LimitPolicy, PilOptions, PilReport, PilSession};
use crate::realtime::EXIT_CANNOT_MEET_BUDGET;
use crate::sim::closed_loop::Scenario;
use crate::sim::link::{ControllerLink, LinkError};
use fip_shared::frame::LinkMode;
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use serde_json::{json, Map, Value};
use std::cell::RefCell;
use std::path::{Path, PathBuf};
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
    /// Realtime: let the CPUs idle between bytes and periods (by default a spinning thread at
    /// the lowest priority, SCHED_IDLE, keeps each CPU busy over the calibration and the run,
    /// as in HIL; QEMU's threads and this one preempt it at once). For comparison runs.
    #[arg(long)]
    pub no_keep_cpus: bool,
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
/// returns after the last period into summary.json: [`super::runner::run_with_link`].
pub type Runner = fn(
    ControllerMode,
    &ScenarioArgs,
    &mut dyn ControllerLink,
    &mut dyn FnMut() -> Map<String, Value>,
) -> anyhow::Result<ExitCode>;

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

/// How a real-time run is scheduled (summary.json `realtime_scheduling`).
fn schedule_realtime(
    session: &RefCell<Option<PilSession>>,
    priority: i32,
    cpu: Option<usize>,
) -> Value {
    if priority == 0 {
        return json!({ "fifo_priority": null, "cpu": null });
    }
    let cpu = cpu.or_else(|| crate::realtime::affinity::allowed_cpus().last().copied());
    let result = (|| -> anyhow::Result<usize> {
        if !(1..=98).contains(&priority) {
            anyhow::bail!("--rt-priority {priority} not in 1..=98");
        }
        if let Some(c) = cpu {
            crate::realtime::affinity::pin_forever(c)?;
        }
        crate::realtime::affinity::set_fifo(priority)?;
        crate::realtime::affinity::lock_memory()?;
        let guard = session.borrow();
        let Some(pil) = guard.as_ref() else {
            anyhow::bail!("no PIL session");
        };
        let n = pil.qemu.set_fifo(priority, cpu)?;
        if let Some(pid) = pil.qemu.pid() {
            spawn_stall_guard(pid, priority + 1, cpu);
        }
        Ok(n)
    })();
    match result {
        Ok(n) => {
            println!("realtime: this thread and QEMU's {n} threads SCHED_FIFO {priority}, on CPU {cpu:?}");
            json!({ "fifo_priority": priority, "cpu": cpu, "qemu_threads": n })
        }
        Err(e) => {
            eprintln!(
                "host-sim: warning: realtime scheduling not set ({e:#}); the run goes on with \
                 normal scheduling (latencies longer and spread, see the README)"
            );
            json!({ "fifo_priority": null, "cpu": null, "error": format!("{e:#}") })
        }
    }
}

/// Exchanges so far (the stall guard's sign of progress).
static PROGRESS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A thread at `priority` (above the run's) that wakes every 100 ms and, when no exchange
/// progressed for 2 s (a guest spinning under SCHED_FIFO starves the host side on the shared
/// CPU), puts QEMU's threads back to normal scheduling, once; then it ends.
fn spawn_stall_guard(qemu_pid: u32, priority: i32, cpu: Option<usize>) {
    use std::sync::atomic::Ordering;
    std::thread::spawn(move || {
        if let Some(c) = cpu {
            let _ = crate::realtime::affinity::pin_forever(c);
        }
        let _ = crate::realtime::affinity::set_fifo(priority);
        let (mut last, mut since) = (PROGRESS.load(Ordering::Relaxed), std::time::Instant::now());
        loop {
            std::thread::sleep(std::time::Duration::from_millis(100));
            let now = PROGRESS.load(Ordering::Relaxed);
            if now != last {
                (last, since) = (now, std::time::Instant::now());
            } else if since.elapsed() > std::time::Duration::from_secs(2) {
                let Ok(dir) = std::fs::read_dir(format!("/proc/{qemu_pid}/task")) else {
                    return;
                };
                for tid in dir.flatten() {
                    if let Ok(tid) = tid.file_name().to_string_lossy().parse::<libc::pid_t>() {
                        let param = libc::sched_param { sched_priority: 0 };
                        // SAFETY: valid pointer; tid names a thread of our child.
                        unsafe { libc::sched_setscheduler(tid, libc::SCHED_OTHER, &param) };
                    }
                }
                return;
            }
        }
    });
}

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

/// The session's link, shared with the closure that ends the session after the last period;
/// in real time it paces the plant at 500 Hz on the host's clock.
struct SharedLink<'a> {
    session: &'a RefCell<Option<PilSession>>,
    realtime: Option<Realtime>,
    paced: Option<crate::pil::link::Paced>,
    /// When the last command reached the plant after its sample (s).
    arrival_s: f64,
    /// The fixed actuation instant after the sample (s; 0: at arrival).
    actuation_s: f64,
    /// Commands that arrived after the actuation instant (applied at their arrival).
    after_actuation: u32,
}

/// The host's side of a real-time run.
struct Realtime {
    pacer: crate::hil::pacer::Pacer,
    counters: crate::pil::link::RealtimeCounters,
    newest: Option<ActuatorCommand>,
    sent: std::collections::VecDeque<(u32, u64, std::time::Instant)>,
}

impl ControllerLink for SharedLink<'_> {
    fn configure(&mut self, spec: &crate::sim::link::ControllerSpec) -> Result<(), LinkError> {
        match self.session.borrow_mut().as_mut() {
            Some(pil) => ControllerLink::configure(&mut pil.link, spec),
            None => Err(LinkError::Disconnected("the PIL session has ended".into())),
        }
    }

    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        let mut guard = self.session.borrow_mut();
        let Some(pil) = guard.as_mut() else {
            return Err(LinkError::Disconnected("the PIL session has ended".into()));
        };
        PROGRESS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if let Some(p) = self.paced.as_mut() {
            let (cmd, arrival_s) = pil.link.exchange_paced(sample, p)?;
            if arrival_s > self.actuation_s && self.actuation_s > 0.0 {
                self.after_actuation += 1;
            }
            self.arrival_s = arrival_s.max(self.actuation_s);
            return Ok(cmd);
        }
        match self.realtime.as_mut() {
            None => pil.link.exchange(sample),
            Some(rt) => {
                let (due, late_ns) = rt.pacer.wait_release(sample.seq);
                if late_ns > 500_000.0 {
                    rt.counters.late_releases += 1;
                }
                // The command must be in 0.1 ms before the next release (the plant's own step is
                // microseconds): the target's tick falls somewhere in the period.
                let deadline =
                    due + std::time::Duration::from_micros(fip_shared::SAMPLE_PERIOD_US - 100);
                let r = pil.link.exchange_until(
                    sample,
                    deadline,
                    &mut rt.counters,
                    &mut rt.newest,
                    &mut rt.sent,
                );
                if pil.link.arrival_s > self.actuation_s && self.actuation_s > 0.0 {
                    self.after_actuation += 1;
                }
                self.arrival_s = pil.link.arrival_s.max(self.actuation_s);
                r
            }
        }
    }

    fn command_arrival_s(&self) -> f64 {
        self.arrival_s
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
    // The keys: instructions per step of this run's mode, flat.
    m.insert(
        "instructions_per_step".into(),
        json!({ "mean": mean, "max": max, "min": min }),
    );
    m.insert(
        "instructions_per_step_by_mode".into(),
        Value::Object(per_mode),
    );
    m.insert("board".into(), json!(report.machine.name()));
    let h = &report.hello;
    m.insert(
        "board_hello".into(),
        json!({
            "u1_full_scale_v": h.full_scale.u1_v,
            "u2_full_scale_n": h.full_scale.u2_n,
            "reset_cause_bits": h.reset_cause,
            "clock_source": h.clock,
            "text": hello_line(h),
        }),
    );
    m.insert(
        "target_limits".into(),
        json!({ "u1_max_v": report.settings.u1_max_v, "u2_max_n": report.settings.u2_max_n }),
    );
    m.insert("host_lost".into(), json!(report.firmware.host_lost));
    m.insert(
        "config_refused".into(),
        json!(report.firmware.config_refused),
    );
    m.insert("target_ticks".into(), json!(report.firmware.ticks));
    m.insert(
        "target_tick_span_s".into(),
        json!(report.firmware.tick_span_ns as f64 * 1e-9),
    );
    m.insert("target_steps".into(), json!(report.firmware.steps));
    m.insert("overruns".into(), json!(report.firmware.overruns));
    m.insert("stale_samples".into(), json!(report.firmware.stale));
    let (bytes_mean, bytes_max) = report.period_bytes_mean_max();
    m.insert("uart_bytes_per_period".into(), json!(bytes_max));
    m.insert("uart_bytes_per_period_mean".into(), json!(bytes_mean));
    m.insert("uart_baud".into(), json!(report.uart_baud));
    let time = |bytes: f64| {
        if report.uart_baud == 0 {
            Value::Null
        } else {
            json!(bytes * 10.0 / report.uart_baud as f64)
        }
    };
    m.insert("uart_time_per_period_s".into(), time(bytes_max as f64));
    m.insert("uart_time_per_period_mean_s".into(), time(bytes_mean));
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
    let session = RefCell::new(Some(pil));
    // Realtime, as in HIL: every CPU of this process kept busy and the machine's wake-up
    // lateness probed over the calibration and the run (the CPUs taken before the pinning
    // narrows the mask; a refused run drops them on return).
    let mut rt_machine = realtime.then(|| {
        crate::realtime::RunMachine::start(
            !args.no_keep_cpus,
            &crate::realtime::affinity::allowed_cpus(),
            (args.rt_priority > 0).then_some(args.rt_priority),
            crate::hil::plant_side::PLANT_SLACK,
        )
    });
    let scheduling = realtime.then(|| schedule_realtime(&session, args.rt_priority, args.rt_cpu));
    let calibration = if realtime {
        warm_up(&session, mode, settings, paced, scenario.theta0_rad as f32)?
    } else {
        None
    };
    let budget_s = crate::pil::COMMAND_LATENCY_BUDGET_S;
    if let Some(c) = &calibration {
        println!("{}", c.line(budget_s));
        if let Some(why) = c.refusal(budget_s) {
            return refuse(&session, &args, mode, c, &scheduling, &why);
        }
    }
    let machine_before = crate::realtime::machine::Snapshot::take();
    let mut shared = SharedLink {
        session: &session,
        paced: paced.then(|| crate::pil::link::Paced::new(steps)),
        arrival_s: 0.0,
        actuation_s: if realtime {
            f64::from(args.actuation_us) * 1e-6
        } else {
            0.0
        },
        after_actuation: 0,
        realtime: (realtime && !paced).then(|| Realtime {
            pacer: crate::hil::pacer::Pacer::new(std::time::Duration::from_micros(
                fip_shared::SAMPLE_PERIOD_US,
            )),
            counters: Default::default(),
            newest: None,
            sent: Default::default(),
        }),
    };
    let rt_counters = std::cell::Cell::new(None);
    let paced_stats: RefCell<Option<crate::pil::link::Paced>> = RefCell::new(None);
    let after_actuation = std::cell::Cell::new(0u32);
    let outcome: RefCell<Option<anyhow::Result<PilReport>>> = RefCell::new(None);
    // After the last period: stats, stop, QEMU's exit, the log; their figures go to the summary.
    let end_session = || {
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
    let code = {
        let mut end = || {
            let mut m = end_session();
            let actuation = json!({
                "actuation_us": if realtime { json!(args.actuation_us) } else { Value::Null },
                "commands_after_actuation": after_actuation.get(),
            });
            if let Some(c) = &calibration {
                m.insert("realtime_calibration".into(), c.json(budget_s));
            }
            if realtime {
                // The run's machine; the probe's figures and the keepers over the calibration
                // and the run.
                let mut machine =
                    crate::realtime::machine::MachineReport::since(&machine_before).json();
                if let Some(rt) = rt_machine.take() {
                    let (all, keepers) = rt.finish();
                    machine["wakeup_probe"] = all["wakeup_probe"].clone();
                    m.insert("cpu_keepers".into(), keepers);
                }
                m.insert("machine".into(), machine);
            }
            if let Some(p) = paced_stats.borrow().as_ref() {
                m.insert("pil_mode".into(), json!("realtime"));
                m.insert("realtime_pace".into(), json!("target"));
                m.insert("realtime_target_paced".into(), paced_json(p));
                m.insert("realtime_actuation".into(), actuation.clone());
                m.insert("realtime_scheduling".into(), json!(scheduling));
            } else if let Some(rt) = rt_counters.get() {
                let rt: crate::pil::link::RealtimeCounters = rt;
                m.insert("pil_mode".into(), json!("realtime"));
                m.insert("realtime_pace".into(), json!("host"));
                m.insert("realtime_actuation".into(), actuation);
                m.insert("realtime_scheduling".into(), json!(scheduling));
                m.insert(
                    "realtime_host".into(),
                    json!({
                        "commands_on_time": rt.on_time,
                        "commands_held": rt.held,
                        "late_releases": rt.late_releases,
                        "answers": rt.answers,
                        "answer_us_mean": rt.answer_us_sum as f64 / f64::from(rt.answers.max(1)),
                        "answer_us_max": rt.answer_us_max,
                    }),
                );
            } else {
                m.insert("pil_mode".into(), json!("lockstep"));
            }
            m
        };
        let mut link = RtLink {
            inner: &mut shared,
            counters: &rt_counters,
            paced: &paced_stats,
            after_actuation: &after_actuation,
            name: format!("pil:{}", args.board.name()),
        };
        runner(mode, &args.scenario, &mut link, &mut end)?
    };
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
    session: &RefCell<Option<PilSession>>,
    args: &Args,
    mode: ControllerMode,
    calibration: &Calibration,
    scheduling: &Option<Value>,
    why: &str,
) -> anyhow::Result<ExitCode> {
    if let Some(pil) = session.borrow_mut().take() {
        let _ = pil.finish();
    }
    let out = &args.scenario.out;
    std::fs::create_dir_all(out)?;
    let summary = json!({
        "verdict": "refused",
        "refused": why,
        "controller": mode.name(),
        "link": format!("pil:{}", args.board.name()),
        "pil_mode": "realtime",
        "realtime_calibration": calibration.json(crate::pil::COMMAND_LATENCY_BUDGET_S),
        "realtime_scheduling": scheduling,
        "command_line": std::env::args().collect::<Vec<_>>().join(" "),
    });
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    eprintln!("host-sim: {why}");
    eprintln!("wrote {}", out.join("summary.json").display());
    Ok(ExitCode::from(EXIT_CANNOT_MEET_BUDGET))
}

/// The board's `Hello` in words: its full scale, why it started, its clock.
pub fn hello_line(h: &fip_shared::frame::Hello) -> String {
    use fip_shared::frame::{clock_source, reset_cause};
    let causes: Vec<&str> = reset_cause::NAMES
        .iter()
        .filter(|(bit, _)| h.reset_cause & bit != 0)
        .map(|(_, name)| *name)
        .collect();
    let fs = &h.full_scale;
    format!(
        "{}; reset cause {}; clock {}",
        if fs.u1_v.is_finite() && fs.u2_n.is_finite() {
            format!("full scale u1 {} V, u2 {} N", fs.u1_v, fs.u2_n)
        } else {
            "no output stage (nothing clips)".to_string()
        },
        if causes.is_empty() {
            "not known (no reset flags: QEMU)".to_string()
        } else {
            causes.join(" + ")
        },
        match h.clock {
            clock_source::HSE_PLL => "HSE through the PLL",
            clock_source::HSI_PLL_FALLBACK => "HSI through the PLL (the crystal did not start)",
            _ => "the reset clock (QEMU does not model RCC)",
        }
    )
}

/// Passes exchanges through and publishes the real-time counters for the end-of-run closure.
struct RtLink<'a, 'b> {
    inner: &'a mut SharedLink<'b>,
    counters: &'a std::cell::Cell<Option<crate::pil::link::RealtimeCounters>>,
    paced: &'a RefCell<Option<crate::pil::link::Paced>>,
    after_actuation: &'a std::cell::Cell<u32>,
    name: String,
}

impl ControllerLink for RtLink<'_, '_> {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn configure(&mut self, spec: &crate::sim::link::ControllerSpec) -> Result<(), LinkError> {
        self.inner.configure(spec)
    }

    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        let r = self.inner.exchange(sample);
        if let Some(rt) = &self.inner.realtime {
            self.counters.set(Some(rt.counters));
        }
        r
    }

    fn command_arrival_s(&self) -> f64 {
        self.inner.command_arrival_s()
    }

    fn finish(&mut self) -> Map<String, Value> {
        // The target-paced figures, for the end-of-run closure.
        *self.paced.borrow_mut() = self.inner.paced.take();
        self.after_actuation.set(self.inner.after_actuation);
        Map::new()
    }
}

/// Percentiles (p50, p90, p99, max) of `v` in us, and how many exceed `budget_us`.
fn percentiles_json(v: &[u32], budget_us: u32) -> Value {
    let mut s = v.to_vec();
    s.sort_unstable();
    let at = |q: f64| json!(crate::sim::stats::nearest_rank(&s, q));
    json!({
        "n": s.len(),
        "min": s.first(),
        "p50": at(0.5),
        "p90": at(0.9),
        "p99": at(0.99),
        "max": s.last(),
        "over_budget": s.iter().filter(|&&x| x > budget_us).count(),
        // Where they were (answered period index, latency): a late first period is QEMU
        // translating code the warm-up did not run, a late one mid-run the host's scheduling.
        "over_budget_first": v
            .iter()
            .enumerate()
            .filter(|(_, &x)| x > budget_us)
            .take(8)
            .map(|(k, &x)| json!([k, x]))
            .collect::<Vec<_>>(),
    })
}

/// summary.json's `realtime_target_paced`: the host's counts and the measured latencies.
fn paced_json(p: &crate::pil::link::Paced) -> Value {
    let budget_us = (crate::pil::COMMAND_LATENCY_BUDGET_S * 1e6).round() as u32;
    json!({
        "requests": p.requests,
        "requests_missed": p.requests_missed,
        "commands_on_time": p.on_time,
        "periods_held": p.held,
        "late_commands": p.late_commands,
        "latency_budget_us": budget_us,
        "first_command_us": p.first_command_us,
        "latency_us": percentiles_json(&p.latency_us, budget_us),
        "round_trip_us": percentiles_json(&p.round_trip_us, budget_us),
    })
}

/// Real time: QEMU without icount translates the step's code on its first runs (a first step
/// took 2.2 ms of host time): 100 throw-away periods (target-paced or host-paced), then, when
/// the target sets the pace, the calibration of the byte path ([`crate::pil::calibrate`]), then a
/// fresh controller. The throw-away samples hold the run's tilt `theta0_rad`, so that what the
/// first real periods compute (large commands) has run before.
fn warm_up(
    session: &RefCell<Option<PilSession>>,
    mode: ControllerMode,
    settings: fip_shared::frame::ControllerSettings,
    paced: bool,
    theta0_rad: f32,
) -> anyhow::Result<Option<Calibration>> {
    let mut guard = session.borrow_mut();
    let Some(pil) = guard.as_mut() else {
        anyhow::bail!("no PIL session");
    };
    const PERIODS: u32 = 100;
    let mut p = crate::pil::link::Paced::new(PERIODS as usize);
    let mut rt = crate::pil::link::RealtimeCounters::default();
    let (mut newest, mut sent) = (None, Default::default());
    let period = std::time::Duration::from_micros(fip_shared::SAMPLE_PERIOD_US);
    let t0 = std::time::Instant::now();
    for k in 0..PERIODS {
        let s = SensorSample {
            seq: k,
            t_us: u64::from(k) * fip_shared::SAMPLE_PERIOD_US,
            y2_rad: theta0_rad,
            ..Default::default()
        };
        if paced {
            PROGRESS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            pil.link.exchange_paced(&s, &mut p)?;
        } else {
            pil.link
                .exchange_until(&s, t0 + period * (k + 1), &mut rt, &mut newest, &mut sent)?;
        }
    }
    if !paced {
        pil.link
            .stream()
            .set_read_timeout(Some(crate::pil::REPLY_TIMEOUT))?;
    }
    // Target-paced: the byte path measured on the warm code (`pil::calibrate`).
    let calibration = if paced {
        Some(crate::pil::calibrate::calibrate(
            &mut pil.link,
            theta0_rad,
            PERIODS,
        )?)
    } else {
        None
    };
    pil.link.instructions.clear();
    pil.link.period_bytes.clear();
    pil.link.configure(mode, settings, 0)?;
    Ok(calibration)
}
