//! A scenario's controller link over one PIL session ([`PilRun`]): it owns the session, paces
//! a real-time run (target-paced, or host-paced at 500 Hz), applies each command at the fixed
//! actuation instant, and at `finish()` ends the session and returns every figure of the run
//! for summary.json; the report stays with it for the caller to print. Before a real-time run:
//! SCHED_FIFO for QEMU and this process with a stall guard ([`schedule_realtime`]), and the
//! warm-up with the byte path's calibration or the host-paced check ([`warm_up`], [`WarmUp`]). No statics and no shared cells: the
//! stall guard watches a counter it shares with the link (an `Arc`), the results travel by
//! return value.

use super::calibrate::{Calibration, HostPacedCheck};
use super::link::{Paced, RealtimeCounters};
use super::{PilReport, PilSession, COMMAND_LATENCY_BUDGET_S};
use crate::realtime::{affinity, machine, RunMachine};
use crate::sim::link::{ControllerLink, ControllerSpec, LinkError};
use fip_shared::frame::ControllerSettings;
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample, SAMPLE_PERIOD_US};
use serde_json::{json, Map, Value};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Exchanges so far: the stall guard's sign of progress.
pub type Progress = Arc<AtomicU64>;

/// The image's size (arm-none-eabi-size's figures, as `firmware_image::Sizes` gives them).
#[derive(Clone, Copy, Debug)]
pub struct ImageSize {
    /// text + data (bytes).
    pub flash_bytes: u64,
    /// data + bss (bytes).
    pub static_ram_bytes: u64,
}

/// How a real-time run goes: who paces it and what it measured before it started.
pub struct RealtimeRun {
    /// The target's tick sets the sampling instant (else the host's 500 Hz pacer).
    pub target_paced: bool,
    /// The fixed actuation instant after the sample (us; 0: at arrival).
    pub actuation_us: u32,
    /// What the warm-up measured (the byte path's calibration, or the host-paced check).
    pub warm_up: WarmUp,
    /// summary.json `realtime_scheduling`.
    pub scheduling: Value,
    /// The CPU keepers and the wake-up probe, running since before the calibration.
    pub machine: Option<RunMachine>,
    /// The machine's counters when the run itself started (after the calibration).
    pub machine_before: machine::Snapshot,
}

/// What a real-time warm-up measured, and whether the run may go on.
#[derive(Clone, Debug)]
pub enum WarmUp {
    /// Target-paced: the byte path's calibration.
    Calibrated(Calibration),
    /// Host-paced: whether the target kept up with the host's pace.
    HostPaced(HostPacedCheck),
}

impl WarmUp {
    /// Why this host cannot run the loop, if it cannot.
    pub fn refusal(&self) -> Option<String> {
        match self {
            Self::Calibrated(c) => c.refusal(COMMAND_LATENCY_BUDGET_S),
            Self::HostPaced(h) => h.refusal(),
        }
    }

    /// One line for a terminal.
    pub fn line(&self) -> String {
        match self {
            Self::Calibrated(c) => c.line(COMMAND_LATENCY_BUDGET_S),
            Self::HostPaced(h) => h.line(),
        }
    }

    /// Its key and value in summary.json.
    pub fn json(&self) -> (&'static str, Value) {
        match self {
            Self::Calibrated(c) => ("realtime_calibration", c.json(COMMAND_LATENCY_BUDGET_S)),
            Self::HostPaced(h) => ("realtime_host_paced_check", h.json()),
        }
    }
}

/// The host's side of a host-paced real-time run.
struct HostPaced {
    pacer: crate::hil::pacer::Pacer,
    counters: RealtimeCounters,
    newest: Option<ActuatorCommand>,
    sent: VecDeque<(u32, u64, Instant)>,
}

/// A scenario's link over a PIL session: see the module's opening.
pub struct PilRun {
    session: Option<PilSession>,
    name: String,
    mode: ControllerMode,
    elf: PathBuf,
    size: ImageSize,
    realtime: Option<RealtimeRun>,
    host_paced: Option<HostPaced>,
    paced: Option<Paced>,
    progress: Progress,
    /// When the last command reached the plant after its sample (s).
    arrival_s: f64,
    /// The fixed actuation instant after the sample (s; 0: at arrival).
    actuation_s: f64,
    /// Commands that arrived after the actuation instant (applied at their arrival).
    after_actuation: u32,
    /// The session's report, once `finish()` has ended it.
    report: Option<anyhow::Result<PilReport>>,
}

impl PilRun {
    /// The link for a run of `steps` periods over `session`; `realtime` for a real-time one.
    pub fn new(
        session: PilSession,
        mode: ControllerMode,
        size: ImageSize,
        steps: usize,
        realtime: Option<RealtimeRun>,
        progress: Progress,
    ) -> Self {
        let target_paced = realtime.as_ref().is_some_and(|r| r.target_paced);
        let host_paced = realtime.as_ref().is_some_and(|r| !r.target_paced);
        Self {
            name: format!("pil:{}", session.machine.name()),
            elf: session.elf.clone(),
            session: Some(session),
            mode,
            size,
            actuation_s: realtime
                .as_ref()
                .map_or(0.0, |r| f64::from(r.actuation_us) * 1e-6),
            realtime,
            host_paced: host_paced.then(|| HostPaced {
                pacer: crate::hil::pacer::Pacer::new(Duration::from_micros(SAMPLE_PERIOD_US)),
                counters: RealtimeCounters::default(),
                newest: None,
                sent: VecDeque::new(),
            }),
            paced: target_paced.then(|| Paced::new(steps)),
            progress,
            arrival_s: 0.0,
            after_actuation: 0,
            report: None,
        }
    }

    /// The session's report: `Some` once `finish()` has run.
    pub fn take_report(&mut self) -> Option<anyhow::Result<PilReport>> {
        self.report.take()
    }

    /// Notes when a command reached the plant (`arrival_s` after its sample).
    fn arrived(&mut self, arrival_s: f64) {
        if arrival_s > self.actuation_s && self.actuation_s > 0.0 {
            self.after_actuation += 1;
        }
        self.arrival_s = arrival_s.max(self.actuation_s);
    }

    /// The real-time figures of summary.json (nothing for a lockstep run).
    fn realtime_json(&mut self, m: &mut Map<String, Value>) {
        let Some(rt) = self.realtime.as_mut() else {
            m.insert("pil_mode".into(), json!("lockstep"));
            return;
        };
        let (key, warm_up) = rt.warm_up.json();
        m.insert(key.into(), warm_up);
        // The run's machine; the probe's figures and the keepers over the calibration and the run.
        let mut run_machine = machine::MachineReport::since(&rt.machine_before).json();
        if let Some(keep) = rt.machine.take() {
            let (all, keepers) = keep.finish();
            run_machine["wakeup_probe"] = all["wakeup_probe"].clone();
            m.insert("cpu_keepers".into(), keepers);
        }
        m.insert("machine".into(), run_machine);
        m.insert("pil_mode".into(), json!("realtime"));
        m.insert(
            "realtime_actuation".into(),
            json!({
                "actuation_us": rt.actuation_us,
                "commands_after_actuation": self.after_actuation,
            }),
        );
        m.insert("realtime_scheduling".into(), rt.scheduling.clone());
        if let Some(p) = &self.paced {
            m.insert("realtime_pace".into(), json!("target"));
            m.insert("realtime_target_paced".into(), paced_json(p));
        } else if let Some(h) = &self.host_paced {
            let c = &h.counters;
            m.insert("realtime_pace".into(), json!("host"));
            m.insert(
                "realtime_host".into(),
                json!({
                    "commands_on_time": c.on_time,
                    "commands_held": c.held,
                    "late_releases": c.late_releases,
                    "answers": c.answers,
                    "answer_us_mean": c.answer_us_sum as f64 / f64::from(c.answers.max(1)),
                    "answer_us_max": c.answer_us_max,
                }),
            );
        }
    }
}

/// The session, while it has not ended.
fn live(session: &mut Option<PilSession>) -> Result<&mut PilSession, LinkError> {
    session
        .as_mut()
        .ok_or_else(|| LinkError::Disconnected("the PIL session has ended".into()))
}

impl ControllerLink for PilRun {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn configure(&mut self, spec: &ControllerSpec) -> Result<(), LinkError> {
        ControllerLink::configure(&mut live(&mut self.session)?.link, spec)
    }

    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        self.progress.fetch_add(1, Ordering::Relaxed);
        let pil = live(&mut self.session)?;
        if let Some(p) = self.paced.as_mut() {
            let (cmd, arrival_s) = pil.link.exchange_paced(sample, p)?;
            self.arrived(arrival_s);
            return Ok(cmd);
        }
        let Some(h) = self.host_paced.as_mut() else {
            return pil.link.exchange(sample);
        };
        let (due, late_ns) = h.pacer.wait_release(sample.seq);
        if late_ns > 500_000.0 {
            h.counters.late_releases += 1;
        }
        // The command must be in 0.1 ms before the next release (the plant's own step is
        // microseconds): the target's tick falls somewhere in the period.
        let deadline = due + Duration::from_micros(SAMPLE_PERIOD_US - 100);
        let r = pil.link.exchange_until(
            sample,
            deadline,
            &mut h.counters,
            &mut h.newest,
            &mut h.sent,
        );
        let arrival_s = pil.link.arrival_s;
        self.arrived(arrival_s);
        r
    }

    fn command_arrival_s(&self) -> f64 {
        self.arrival_s
    }

    /// Stats, stop, QEMU's exit and the log; the image's and the run's figures for summary.json.
    fn finish(&mut self) -> Map<String, Value> {
        let report = match self.session.take() {
            Some(pil) => pil.finish(),
            None => Err(anyhow::anyhow!("the PIL session had already ended")),
        };
        let mut m = match &report {
            Ok(r) => extras(self.mode, &self.elf, self.size, r),
            Err(e) => {
                let mut m = Map::new();
                m.insert("firmware_elf".into(), json!(self.elf.display().to_string()));
                m.insert("pil_error".into(), json!(format!("{e:#}")));
                m
            }
        };
        self.report = Some(report);
        self.realtime_json(&mut m);
        m
    }
}

/// SCHED_FIFO at `priority` for this thread and every thread of QEMU, all on `cpu` (default:
/// the last this process may use), memory locked, and a stall guard one priority higher
/// (`progress`); summary.json `realtime_scheduling`. Not set (a warning, the run goes on with
/// normal scheduling) when the process may not; `priority` 0: normal scheduling.
pub fn schedule_realtime(
    pil: &PilSession,
    priority: i32,
    cpu: Option<usize>,
    progress: &Progress,
) -> Value {
    if priority == 0 {
        return json!({ "fifo_priority": null, "cpu": null });
    }
    let cpu = cpu.or_else(|| affinity::allowed_cpus().last().copied());
    let result = (|| -> anyhow::Result<usize> {
        if !(1..=98).contains(&priority) {
            anyhow::bail!("--rt-priority {priority} not in 1..=98");
        }
        if let Some(c) = cpu {
            affinity::pin_forever(c)?;
        }
        affinity::set_fifo(priority)?;
        affinity::lock_memory()?;
        let n = pil.qemu.set_fifo(priority, cpu)?;
        if let Some(pid) = pil.qemu.pid() {
            spawn_stall_guard(pid, priority + 1, cpu, Arc::clone(progress));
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

/// A thread at `priority` (above the run's) that wakes every 100 ms and, when no exchange
/// progressed for 2 s (a guest spinning under SCHED_FIFO starves the host side on the shared
/// CPU), puts QEMU's threads back to normal scheduling, once; then it ends.
fn spawn_stall_guard(qemu_pid: u32, priority: i32, cpu: Option<usize>, progress: Progress) {
    std::thread::spawn(move || {
        if let Some(c) = cpu {
            let _ = affinity::pin_forever(c);
        }
        let _ = affinity::set_fifo(priority);
        let (mut last, mut since) = (progress.load(Ordering::Relaxed), Instant::now());
        loop {
            std::thread::sleep(Duration::from_millis(100));
            let now = progress.load(Ordering::Relaxed);
            if now != last {
                (last, since) = (now, Instant::now());
            } else if since.elapsed() > Duration::from_secs(2) {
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

/// Real time: QEMU without icount translates the step's code on its first runs (a first step
/// took 2.2 ms of host time): 100 throw-away periods (target-paced or host-paced), then, when
/// the target sets the pace, the calibration of the byte path ([`super::calibrate`]) (host-paced:
/// the warm-up's own counts, [`HostPacedCheck`]), then a fresh controller. The throw-away samples hold the run's tilt `theta0_rad`, so that what the
/// first real periods compute (large commands) has run before.
pub fn warm_up(
    pil: &mut PilSession,
    mode: ControllerMode,
    settings: ControllerSettings,
    target_paced: bool,
    theta0_rad: f32,
    progress: &Progress,
) -> anyhow::Result<WarmUp> {
    const PERIODS: u32 = 100;
    let mut p = Paced::new(PERIODS as usize);
    let mut rt = RealtimeCounters::default();
    let (mut newest, mut sent) = (None, VecDeque::new());
    let period = Duration::from_micros(SAMPLE_PERIOD_US);
    let t0 = Instant::now();
    for k in 0..PERIODS {
        let s = SensorSample {
            seq: k,
            t_us: u64::from(k) * SAMPLE_PERIOD_US,
            y2_rad: theta0_rad,
            ..Default::default()
        };
        progress.fetch_add(1, Ordering::Relaxed);
        if target_paced {
            pil.link.exchange_paced(&s, &mut p)?;
        } else {
            pil.link
                .exchange_until(&s, t0 + period * (k + 1), &mut rt, &mut newest, &mut sent)?;
        }
    }
    if !target_paced {
        pil.link
            .stream()
            .set_read_timeout(Some(super::REPLY_TIMEOUT))?;
    }
    // Target-paced: the byte path measured on the warm code; host-paced: the warm-up itself.
    let warm = if target_paced {
        WarmUp::Calibrated(super::calibrate::calibrate(
            &mut pil.link,
            theta0_rad,
            PERIODS,
        )?)
    } else {
        WarmUp::HostPaced(HostPacedCheck {
            periods: PERIODS,
            counters: rt,
        })
    };
    pil.link.instructions.clear();
    pil.link.period_bytes.clear();
    pil.link.configure(mode, settings, 0)?;
    Ok(warm)
}

/// The figures of the image and of the run that go into `summary.json`.
pub fn extras(
    mode: ControllerMode,
    elf: &std::path::Path,
    size: ImageSize,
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
    // Instructions per step of this run's mode, flat.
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
    m.insert("tx_dropped".into(), json!(report.firmware.tx_dropped));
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
    m.insert("flash_bytes".into(), json!(size.flash_bytes));
    m.insert("static_ram_bytes".into(), json!(size.static_ram_bytes));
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
fn paced_json(p: &Paced) -> Value {
    let budget_us = (COMMAND_LATENCY_BUDGET_S * 1e6).round() as u32;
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
