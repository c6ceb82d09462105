//! Keeping a real-time run's CPUs from idling: one spinning thread per CPU at the lowest
//! priority there is (`SCHED_IDLE`), for the length of the run ([`Keeping::Always`]) or only
//! in a window around each release ([`Keeping::AroundReleases`], sleeping the rest of the
//! period, on the schedule a [`ReleaseClock`] publishes).
//!
//! Why: in a VM, a guest CPU with nothing to run halts, and the hypervisor takes the vCPU back;
//! when the next period's timer or frame wakes it, the vCPU has to be scheduled again on the
//! host, and on a busy host that takes milliseconds (measured: 12.7 s of steal in a 20 s
//! realtime HIL run whose plant and controller slept between periods, about 0 beside two busy
//! loops). A keeper spins in that idle time, so the vCPU never halts; any other thread that
//! becomes runnable, SCHED_FIFO or SCHED_OTHER at any nice level (QEMU's among them),
//! preempts a `SCHED_IDLE` thread at once, so the keepers take only time nobody else wants.
//!
//! Why a window: a vCPU that never halts is always runnable for the hypervisor, which then
//! takes it away when the host is busy (steal); with a release build, whose loop needs little
//! CPU, that cost more than the halts it saved (docs/hil.md). Kept busy only from
//! [`WINDOW_LEAD`] before each release to [`WINDOW_HOLD`] after it, the CPUs are awake where the
//! sample, the controller's answer and the integration happen, and may halt in between.

use serde_json::{json, Value};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How a real-time run keeps its CPUs from halting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Keeping {
    /// A keeper per CPU spins over the whole run.
    Always,
    /// A keeper per CPU spins from [`WINDOW_LEAD`] before each release to [`WINDOW_HOLD`] after
    /// it, and sleeps the rest of the period.
    AroundReleases,
    /// No keepers: the CPUs idle between periods.
    Off,
}

impl Keeping {
    /// Its name in summary.json's `cpu_keepers.keeping` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Always => "always",
            Self::AroundReleases => "around-releases",
            Self::Off => "off",
        }
    }
}

/// The HIL rig's default, what measured best for each build (docs/hil.md, "Keeping the CPUs":
/// 60 s coordinated runs, each strategy against the others in one sitting). A release build's
/// loop needs little CPU, and kept CPUs only drew steal (0.16-0.27 s against 0.01-0.02 s, and
/// 21-114 plant overruns against 0-1): the CPUs are left to idle. A debug build's loop needs
/// several times the CPU, and there the keepers cut the controller misses fourfold.
pub const DEFAULT_KEEPING: Keeping = if cfg!(debug_assertions) {
    Keeping::Always
} else {
    Keeping::Off
};

/// How long before a release a window keeper starts spinning: the pacer's own spin margin (its
/// thread is awake from then on) plus 100 us for a keeper that wakes late.
pub const WINDOW_LEAD: Duration = Duration::from_micros(400);

/// How long after a release a window keeper goes on spinning: the controller's answer (about
/// 50 us in a release build) and the plant's integration, with room for a slow period.
pub const WINDOW_HOLD: Duration = Duration::from_micros(600);

/// A run's release schedule, published by its pacer (release k due at `t0 + k period`) and
/// read by the window keepers; unset until the first release.
#[derive(Debug)]
pub struct ReleaseClock {
    epoch: Instant,
    /// `t0` in ns after `epoch`; `u64::MAX`: not started.
    t0_ns: AtomicU64,
    period: Duration,
}

impl ReleaseClock {
    /// A clock for releases every `period`, not yet started.
    pub fn new(period: Duration) -> Self {
        Self {
            epoch: Instant::now(),
            t0_ns: AtomicU64::new(u64::MAX),
            period,
        }
    }

    /// Release 0 is (or was) due at `t0`, an instant after the clock was made (an earlier one
    /// is taken as the clock's creation).
    pub fn publish(&self, t0: Instant) {
        let ns = t0.saturating_duration_since(self.epoch).as_nanos();
        let ns = u64::try_from(ns).unwrap_or(u64::MAX - 1).min(u64::MAX - 1);
        self.t0_ns.store(ns, Ordering::Release);
    }

    /// When release 0 is due (`None`: not started).
    pub fn t0(&self) -> Option<Instant> {
        match self.t0_ns.load(Ordering::Acquire) {
            u64::MAX => None,
            ns => Some(self.epoch + Duration::from_nanos(ns)),
        }
    }

    /// The period.
    pub fn period(&self) -> Duration {
        self.period
    }
}

/// What a window keeper does at `now`, with release 0 due at `t0` and one every `period`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WindowStep {
    /// Spin until this instant (the end of the window `now` is in).
    SpinUntil(Instant),
    /// Sleep until this instant (the start of the next window).
    SleepUntil(Instant),
}

/// The window keeper's step at `now`: spin within `[t0 + k period - lead, t0 + k period +
/// hold)`, sleep outside (`lead + hold` below `period`; at or above it, always spin).
pub fn window_step(
    t0: Instant,
    period: Duration,
    lead: Duration,
    hold: Duration,
    now: Instant,
) -> WindowStep {
    let first = t0.checked_sub(lead).unwrap_or(t0);
    if now < first {
        return WindowStep::SleepUntil(first);
    }
    let p = period.as_nanos();
    let since = (now - first).as_nanos();
    let start = first + Duration::from_nanos(u64::try_from(since / p * p).unwrap_or(u64::MAX));
    let end = start + lead + hold;
    if now < end {
        WindowStep::SpinUntil(end)
    } else {
        WindowStep::SleepUntil(start + period)
    }
}

/// Spinning lowest-priority threads, one per CPU given; stopped and joined on drop.
pub struct CpuKeepers {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    cpus: Vec<usize>,
}

/// Puts the calling thread under `SCHED_IDLE` (below every nice level; no privilege needed).
pub fn set_idle_priority() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid pointer; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

impl CpuKeepers {
    /// One keeper on each of `cpus`, pinned there, under `SCHED_IDLE`: spinning throughout, or
    /// with `windows` only around the releases of that clock.
    pub fn start(cpus: &[usize], windows: Option<Arc<ReleaseClock>>) -> std::io::Result<Self> {
        // Built up as the keepers start: a failure drops (stops) the ones already running.
        let mut keepers = Self {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::with_capacity(cpus.len()),
            cpus: Vec::with_capacity(cpus.len()),
        };
        for &cpu in cpus {
            let stop = keepers.stop.clone();
            let windows = windows.clone();
            let (tx, rx) = std::sync::mpsc::channel();
            let t = std::thread::Builder::new()
                .name(format!("cpu-keeper-{cpu}"))
                .spawn(move || {
                    let set = crate::realtime::affinity::pin_forever(cpu)
                        .and_then(|_| set_idle_priority());
                    let ok = set.is_ok();
                    let _ = tx.send(set);
                    if !ok {
                        return;
                    }
                    match windows {
                        None => spin_while(&stop, None),
                        Some(clock) => keep_windows(&clock, &stop),
                    }
                })?;
            match rx.recv() {
                Ok(Ok(())) => {
                    keepers.threads.push(t);
                    keepers.cpus.push(cpu);
                }
                Ok(Err(e)) => {
                    let _ = t.join();
                    return Err(std::io::Error::new(
                        e.kind(),
                        format!("a CPU keeper on CPU {cpu}: {e}"),
                    ));
                }
                Err(_) => {
                    let _ = t.join();
                    return Err(std::io::Error::other(format!(
                        "the CPU keeper on CPU {cpu} did not start"
                    )));
                }
            }
        }
        Ok(keepers)
    }

    /// The CPUs kept busy.
    pub fn cpus(&self) -> &[usize] {
        &self.cpus
    }
}

/// Spins until `stop`, or until `until` has passed.
fn spin_while(stop: &AtomicBool, until: Option<Instant>) {
    while !stop.load(Ordering::Relaxed) && until.is_none_or(|t| Instant::now() < t) {
        core::hint::spin_loop();
    }
}

/// Longest sleep between two looks at `stop` (so that the run's end is not held up).
const STOP_POLL: Duration = Duration::from_millis(20);

/// A window keeper: spins until the clock starts (the run's first release follows at once),
/// then spins in each release's window and sleeps between them, until `stop`. Its timer slack
/// is 1 ns (a `SCHED_IDLE` thread's default is 50 us, half the margin [`WINDOW_LEAD`] leaves
/// over the pacer's own).
fn keep_windows(clock: &ReleaseClock, stop: &AtomicBool) {
    // SAFETY: prctl on the calling thread with plain integer arguments; a failure (an old
    // kernel) leaves the default slack.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    while !stop.load(Ordering::Relaxed) {
        let Some(t0) = clock.t0() else {
            core::hint::spin_loop();
            continue;
        };
        let now = Instant::now();
        match window_step(t0, clock.period(), WINDOW_LEAD, WINDOW_HOLD, now) {
            WindowStep::SpinUntil(end) => spin_while(stop, Some(end)),
            WindowStep::SleepUntil(next) => std::thread::sleep((next - now).min(STOP_POLL)),
        }
    }
}

/// Keeps `cpus` busy for a real-time run as `keeping` says (around the releases of `clock`):
/// the keepers (`None` when off, or when they could not start; then a warning is printed and
/// the run goes on without) and summary.json's `cpu_keepers` (the strategy, the CPUs kept, or
/// why none).
pub fn for_run(
    keeping: Keeping,
    cpus: &[usize],
    clock: Option<Arc<ReleaseClock>>,
) -> (Option<CpuKeepers>, Value) {
    let windows = match (keeping, clock) {
        (Keeping::Off, _) => {
            return (
                None,
                json!({ "keeping": keeping.name(), "cpus": null, "off": "not kept (--keep-cpus off)" }),
            );
        }
        (Keeping::Always, _) => None,
        (Keeping::AroundReleases, Some(clock)) => Some(clock),
        (Keeping::AroundReleases, None) => {
            let e = "no release schedule to keep the CPUs around (this rig paces no releases)";
            eprintln!("host-sim: warning: the CPUs of this run are not kept busy: {e}");
            return (
                None,
                json!({ "keeping": keeping.name(), "cpus": null, "error": e }),
            );
        }
    };
    match CpuKeepers::start(cpus, windows) {
        Ok(k) => {
            let mut v = json!({ "keeping": keeping.name(), "cpus": k.cpus() });
            if keeping == Keeping::AroundReleases {
                v["window_lead_us"] = json!(WINDOW_LEAD.as_micros());
                v["window_hold_us"] = json!(WINDOW_HOLD.as_micros());
            }
            (Some(k), v)
        }
        Err(e) => {
            eprintln!(
                "host-sim: warning: the CPUs of this run are not kept busy ({e}); an idle vCPU \
                 halts between periods and may come back late"
            );
            (
                None,
                json!({ "keeping": keeping.name(), "cpus": null, "error": e.to_string() }),
            )
        }
    }
}

impl Drop for CpuKeepers {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tests that count this process's `SCHED_IDLE` threads, one at a time.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

    #[test]
    fn keepers_spin_at_the_lowest_priority_and_stop_on_drop() {
        let _one_at_a_time = SERIAL.lock();
        let cpus = crate::realtime::affinity::allowed_cpus();
        let k = CpuKeepers::start(&cpus, None).expect("keepers");
        assert_eq!(k.cpus(), cpus.as_slice());
        // Each keeper is a thread of this process under SCHED_IDLE.
        assert_eq!(idle_threads(), cpus.len());
        drop(k);
        // A joined thread can stay listed in /proc, with its policy, while the kernel finishes
        // its exit (the join returns when its tid is cleared): wait for it to go. The deadline
        // only catches a keeper that never stops.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while idle_threads() != 0 {
            assert!(
                std::time::Instant::now() < deadline,
                "{} SCHED_IDLE threads 10 s after the keepers were dropped",
                idle_threads()
            );
            std::thread::yield_now();
        }
    }

    #[test]
    fn a_window_spans_lead_before_to_hold_after_each_release() {
        let ms = Duration::from_millis;
        let us = Duration::from_micros;
        let t0 = Instant::now() + ms(10);
        let (p, lead, hold) = (ms(2), us(400), us(600));
        let at = |t: Instant| window_step(t0, p, lead, hold, t);
        // Before the first window: sleep to its start.
        assert_eq!(at(t0 - ms(5)), WindowStep::SleepUntil(t0 - lead));
        // In release 0's window, either side of the release: spin to its end.
        assert_eq!(at(t0 - lead), WindowStep::SpinUntil(t0 + hold));
        assert_eq!(at(t0 + us(599)), WindowStep::SpinUntil(t0 + hold));
        // After it: sleep to release 1's window.
        assert_eq!(at(t0 + hold), WindowStep::SleepUntil(t0 + p - lead));
        assert_eq!(at(t0 + p - us(401)), WindowStep::SleepUntil(t0 + p - lead));
        // Release 7's window, far on: the phase, not a count of windows seen.
        assert_eq!(
            at(t0 + p * 7 + us(10)),
            WindowStep::SpinUntil(t0 + p * 7 + hold)
        );
        assert_eq!(
            at(t0 + p * 7 - us(10)),
            WindowStep::SpinUntil(t0 + p * 7 + hold)
        );
        assert_eq!(
            at(t0 + p * 7 + ms(1)),
            WindowStep::SleepUntil(t0 + p * 8 - lead)
        );
    }

    #[test]
    fn window_keepers_spin_around_releases_and_stop_on_drop() {
        let _one_at_a_time = SERIAL.lock();
        let cpus = crate::realtime::affinity::allowed_cpus();
        let clock = Arc::new(ReleaseClock::new(Duration::from_millis(2)));
        // Not started: the keepers spin (the first release follows at once), and still stop.
        let k = CpuKeepers::start(&cpus, Some(clock.clone())).expect("keepers");
        assert_eq!(idle_threads(), cpus.len());
        drop(k);
        let k = CpuKeepers::start(&cpus, Some(clock.clone())).expect("keepers");
        clock.publish(Instant::now());
        // Over 100 periods a keeper is on its CPU only in its windows, (400 + 600) us of 2 ms:
        // half the time at most (less when anything else wants the CPU), where a keeper that
        // spins throughout takes all of an idle CPU. Its own CPU clock, so nothing else counts.
        let cpu_ns = |k: &CpuKeepers| -> Vec<u64> { k.threads.iter().map(thread_cpu_ns).collect() };
        let (before, t0) = (cpu_ns(&k), Instant::now());
        std::thread::sleep(Duration::from_millis(200));
        let (after, wall) = (cpu_ns(&k), t0.elapsed().as_nanos() as f64);
        drop(k);
        for (b, a) in before.iter().zip(&after) {
            let busy = (a - b) as f64 / wall;
            assert!(
                busy < 0.8,
                "a window keeper was on its CPU {busy} of the time"
            );
        }
    }

    /// CPU time of thread `t` so far (ns).
    fn thread_cpu_ns(t: &JoinHandle<()>) -> u64 {
        use std::os::unix::thread::JoinHandleExt;
        let mut clock: libc::clockid_t = 0;
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a live thread's pthread_t (joined only on drop), valid out-pointers.
        unsafe {
            assert_eq!(libc::pthread_getcpuclockid(t.as_pthread_t(), &mut clock), 0);
            assert_eq!(libc::clock_gettime(clock, &mut ts), 0);
        }
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }

    #[test]
    fn window_keeping_without_a_schedule_keeps_nothing_and_says_why() {
        let (k, v) = for_run(Keeping::AroundReleases, &[0], None);
        assert!(k.is_none());
        assert_eq!(v["keeping"], "around-releases");
        assert!(v["cpus"].is_null() && v["error"].as_str().is_some(), "{v}");
        let (k, v) = for_run(Keeping::Off, &[0], None);
        assert!(
            k.is_none() && v["keeping"] == "off" && v["cpus"].is_null(),
            "{v}"
        );
    }

    #[test]
    fn a_clock_is_unset_until_published_and_then_exact_to_the_ns() {
        let c = ReleaseClock::new(Duration::from_millis(2));
        assert_eq!(c.t0(), None);
        let t0 = Instant::now() + Duration::from_nanos(1_234_567);
        c.publish(t0);
        assert_eq!(c.t0(), Some(t0));
    }

    /// Threads of this process under `SCHED_IDLE`.
    fn idle_threads() -> usize {
        std::fs::read_dir("/proc/self/task")
            .unwrap()
            .flatten()
            .filter(|t| {
                let tid: libc::pid_t = t.file_name().to_string_lossy().parse().unwrap();
                // SAFETY: tid is a thread of this process (or gone: -1).
                unsafe { libc::sched_getscheduler(tid) == libc::SCHED_IDLE }
            })
            .count()
    }
}
