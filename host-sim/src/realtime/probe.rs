//! The machine's own wake-up lateness over a real-time run: one thread per CPU, pinned there,
//! one real-time priority above the run's, that does nothing but sleep to absolute instants
//! every [`PROBE_PERIOD`] and record how late it woke.
//!
//! Why: the loop's lateness has two causes, the loop (a slow step, a late answer) and the
//! machine (interrupts, a kernel section that cannot be preempted, a vCPU the hypervisor took
//! away, counted as steal or not). A probe that only sleeps has no step of its own: when it
//! wakes late, the machine made it late, and a thread of the run at a lower priority on that
//! CPU was delayed at least as much. So a real-time run can tell "this machine delayed a thread
//! that did nothing" from "the loop was late", in the same run. Its cost: a few microseconds a
//! millisecond per CPU.

use serde_json::{json, Value};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the probe wakes: about twice a control period, at a period prime to it (997 us) so
/// that its wake-ups sweep every phase of the 2 ms period instead of locking to one.
pub const PROBE_PERIOD: Duration = Duration::from_micros(997);

/// The share of the probe's wake-ups later than the run's slack above which the machine, not
/// the loop, is taken to be the cause of a failed real-time criterion: 0.1 %, the share of late
/// periods a realtime run may have and pass.
pub const LATE_SHARE_LIMIT: f64 = 0.001;

/// What the probe saw on one CPU.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ProbeCpu {
    /// The CPU.
    pub cpu: usize,
    /// Wake-ups.
    pub wakeups: u64,
    /// Wake-ups later than the slack.
    pub late: u64,
    /// Wake-ups later than 1 ms.
    pub late_1ms: u64,
    /// The latest wake-up (us).
    pub max_late_us: f64,
}

/// The probe threads, running until [`WakeProbe::finish`] (or drop).
pub struct WakeProbe {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<ProbeCpu>>,
    slack: Duration,
    priority: Option<i32>,
}

impl WakeProbe {
    /// One probe on each of `cpus`, under SCHED_FIFO at `priority` (`None`, or where that is
    /// not permitted: normal scheduling), counting wake-ups later than `slack`.
    pub fn start(cpus: &[usize], priority: Option<i32>, slack: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = cpus
            .iter()
            .filter_map(|&cpu| {
                let stop = stop.clone();
                std::thread::Builder::new()
                    .name(format!("wake-probe-{cpu}"))
                    .spawn(move || probe(cpu, priority, slack, &stop))
                    .ok()
            })
            .collect();
        Self {
            stop,
            threads,
            slack,
            priority,
        }
    }

    /// Stops the probes; what each saw.
    pub fn finish(mut self) -> Vec<ProbeCpu> {
        self.stop_all()
    }

    fn stop_all(&mut self) -> Vec<ProbeCpu> {
        self.stop.store(true, Ordering::Relaxed);
        self.threads
            .drain(..)
            .filter_map(|t| t.join().ok())
            .collect()
    }

    /// The slack the probes count against.
    pub fn slack(&self) -> Duration {
        self.slack
    }

    /// The probes' priority.
    pub fn priority(&self) -> Option<i32> {
        self.priority
    }
}

impl Drop for WakeProbe {
    fn drop(&mut self) {
        self.stop_all();
    }
}

fn probe(cpu: usize, priority: Option<i32>, slack: Duration, stop: &AtomicBool) -> ProbeCpu {
    let _ = crate::realtime::affinity::pin_forever(cpu);
    if let Some(p) = priority {
        let _ = crate::realtime::affinity::set_fifo(p);
    }
    let mut r = ProbeCpu {
        cpu,
        ..Default::default()
    };
    let t0 = Instant::now();
    let mut k: u32 = 1;
    while !stop.load(Ordering::Relaxed) {
        let due = t0 + PROBE_PERIOD * k;
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        let late = Instant::now().saturating_duration_since(due);
        r.wakeups += 1;
        r.late += u64::from(late > slack);
        r.late_1ms += u64::from(late > Duration::from_millis(1));
        r.max_late_us = r.max_late_us.max(late.as_secs_f64() * 1e6);
        // After a long delay the schedule goes on from now (no burst of catch-up wake-ups).
        k = k.max((Instant::now().duration_since(t0).as_nanos() / PROBE_PERIOD.as_nanos()) as u32)
            + 1;
    }
    r
}

/// The share of the probes' wake-ups later than the slack (over all CPUs).
pub fn late_share(cpus: &[ProbeCpu]) -> f64 {
    let (late, n) = cpus
        .iter()
        .fold((0, 0), |(l, n), c| (l + c.late, n + c.wakeups));
    if n > 0 {
        late as f64 / n as f64
    } else {
        0.0
    }
}

/// summary.json's `machine.wakeup_probe`.
pub fn json(cpus: &[ProbeCpu], slack: Duration, priority: Option<i32>) -> Value {
    let share = late_share(cpus);
    json!({
        "period_us": PROBE_PERIOD.as_micros() as u64,
        "fifo_priority": priority,
        "slack_us": slack.as_micros() as u64,
        "wakeups": cpus.iter().map(|c| c.wakeups).sum::<u64>(),
        "late": cpus.iter().map(|c| c.late).sum::<u64>(),
        "late_1ms": cpus.iter().map(|c| c.late_1ms).sum::<u64>(),
        "max_late_us": cpus.iter().map(|c| c.max_late_us).fold(0.0, f64::max),
        "late_share": share,
        "late_share_limit": LATE_SHARE_LIMIT,
        "above_limit": share > LATE_SHARE_LIMIT,
        "per_cpu": cpus.iter().map(|c| json!({
            "cpu": c.cpu,
            "wakeups": c.wakeups,
            "late": c.late,
            "late_1ms": c.late_1ms,
            "max_late_us": c.max_late_us,
        })).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_wakes_about_once_a_period_and_counts_its_lateness() {
        let cpus = crate::realtime::affinity::allowed_cpus();
        let p = WakeProbe::start(&cpus, None, Duration::ZERO);
        // Waiting on the probe's own counts is not possible from outside; this sleep only
        // gives it periods to count (no figure of it is asserted but "some").
        std::thread::sleep(Duration::from_millis(50));
        let r = p.finish();
        assert_eq!(r.len(), cpus.len());
        for c in &r {
            assert!(c.wakeups >= 1, "{c:?}");
            // With zero slack every wake-up is late by something.
            assert_eq!(c.late, c.wakeups, "{c:?}");
            assert!(c.max_late_us > 0.0);
        }
        let j = json(&r, Duration::ZERO, None);
        assert_eq!(j["late_share"], 1.0);
        assert_eq!(j["above_limit"], true);
        assert_eq!(late_share(&[]), 0.0);
    }
}
