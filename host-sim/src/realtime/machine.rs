//! What the machine did beside a real-time run, measured over the run itself: the hypervisor's
//! steal time and the idle time per CPU (`/proc/stat`), the interrupts each CPU took
//! (`/proc/interrupts`), the context switches and the load average. [`Snapshot::take`] before,
//! [`Snapshot::take`] after, [`MachineReport::between`] the two: the figures go into the run's
//! summary.json beside its own counters, so that a late period can be told from a machine that
//! took its CPU away.
//!
//! Steal is time the hypervisor ran something else while this guest's vCPU wanted to run. A
//! vCPU that halts (an idle guest CPU: a loop that sleeps between periods) is handed back to the
//! hypervisor and comes back late on a busy host: that shows as steal too, and it is the rig's
//! to weigh (keep the CPUs busy, [`super::keeper`], or let them idle, whichever measures
//! better for the build: docs/hil.md), not the machine's fault.

use serde_json::{json, Value};
use std::time::Instant;

/// The share of a run's CPU time stolen by the hypervisor above which the machine, not the
/// loop, is taken to be the cause of a failed real-time criterion (a retry is allowed): 2 % of
/// the wall time of the machine's CPUs. For scale, on the 2-core VMs this project runs on: 0.26 s
/// in a 60 s realtime HIL run beside two busy loops (0.2 %), 12.7 s in a 20 s run whose loop let
/// its vCPUs halt between periods (32 %, the rig's own doing).
pub const STEAL_SHARE_LIMIT: f64 = 0.02;

/// Cumulative times of one CPU line of `/proc/stat` (s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CpuTimes {
    /// Busy (user, nice, system, irq, softirq) time (s).
    pub busy_s: f64,
    /// Idle and iowait time (s): the CPU had nothing to run.
    pub idle_s: f64,
    /// Steal time (s): the vCPU wanted to run and the hypervisor ran something else.
    pub steal_s: f64,
}

/// The machine's counters at one instant.
#[derive(Clone, Debug)]
pub struct Snapshot {
    at: Instant,
    /// Per CPU (index in `/proc/stat`).
    cpus: Vec<(usize, CpuTimes)>,
    /// Interrupts taken per CPU so far (all lines of `/proc/interrupts`).
    interrupts: Vec<u64>,
    /// Context switches so far (`ctxt`).
    ctxt: u64,
    /// The 1-minute load average.
    load1: f64,
}

fn ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 {
        hz as f64
    } else {
        100.0
    }
}

/// Parses the `cpuN` lines of `/proc/stat` (and its `ctxt`).
fn parse_stat(text: &str, hz: f64) -> (Vec<(usize, CpuTimes)>, u64) {
    let mut cpus = Vec::new();
    let mut ctxt = 0;
    for line in text.lines() {
        let mut f = line.split_whitespace();
        let Some(name) = f.next() else { continue };
        if name == "ctxt" {
            ctxt = f.next().and_then(|v| v.parse().ok()).unwrap_or(0);
            continue;
        }
        let Some(idx) = name
            .strip_prefix("cpu")
            .and_then(|n| n.parse::<usize>().ok())
        else {
            continue;
        };
        let v: Vec<f64> = f.map(|x| x.parse().unwrap_or(0.0) / hz).collect();
        let at = |i: usize| v.get(i).copied().unwrap_or(0.0);
        // user nice system idle iowait irq softirq steal guest guest_nice
        cpus.push((
            idx,
            CpuTimes {
                busy_s: at(0) + at(1) + at(2) + at(5) + at(6),
                idle_s: at(3) + at(4),
                steal_s: at(7),
            },
        ));
    }
    (cpus, ctxt)
}

/// Sums the per-CPU columns of `/proc/interrupts`.
fn parse_interrupts(text: &str) -> Vec<u64> {
    let mut lines = text.lines();
    let ncpu = lines.next().map_or(0, |h| h.split_whitespace().count());
    let mut per_cpu = vec![0u64; ncpu];
    for line in lines {
        let mut f = line.split_whitespace();
        f.next(); // "LOC:", "24:", ...
        for (c, v) in f.take(ncpu).enumerate() {
            match v.parse::<u64>() {
                Ok(n) => per_cpu[c] += n,
                Err(_) => break, // a line with fewer columns (ERR:, MIS:)
            }
        }
    }
    per_cpu
}

impl Snapshot {
    /// The counters now (empty ones where `/proc` cannot be read).
    pub fn take() -> Self {
        let (cpus, ctxt) = std::fs::read_to_string("/proc/stat")
            .map(|t| parse_stat(&t, ticks_per_s()))
            .unwrap_or_default();
        let interrupts = std::fs::read_to_string("/proc/interrupts")
            .map(|t| parse_interrupts(&t))
            .unwrap_or_default();
        let load1 = std::fs::read_to_string("/proc/loadavg")
            .ok()
            .and_then(|t| t.split_whitespace().next()?.parse().ok())
            .unwrap_or(f64::NAN);
        Self {
            at: Instant::now(),
            cpus,
            interrupts,
            ctxt,
            load1,
        }
    }
}

/// One CPU's share of an interval.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CpuInterval {
    /// The CPU.
    pub cpu: usize,
    /// Steal time (s).
    pub steal_s: f64,
    /// Idle time (s).
    pub idle_s: f64,
    /// Interrupts taken.
    pub interrupts: u64,
}

/// What the machine did between two snapshots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MachineReport {
    /// Wall time between the snapshots (s).
    pub interval_s: f64,
    /// Per CPU.
    pub cpus: Vec<CpuInterval>,
    /// Context switches in the interval.
    pub context_switches: u64,
    /// The 1-minute load average at the start and at the end.
    pub load1: (f64, f64),
}

impl MachineReport {
    /// The interval from `a` to `b`.
    pub fn between(a: &Snapshot, b: &Snapshot) -> Self {
        let cpus = b
            .cpus
            .iter()
            .map(|&(cpu, t1)| {
                let t0 = a
                    .cpus
                    .iter()
                    .find(|(c, _)| *c == cpu)
                    .map_or(t1, |(_, t)| *t);
                CpuInterval {
                    cpu,
                    steal_s: (t1.steal_s - t0.steal_s).max(0.0),
                    idle_s: (t1.idle_s - t0.idle_s).max(0.0),
                    interrupts: b
                        .interrupts
                        .get(cpu)
                        .zip(a.interrupts.get(cpu))
                        .map_or(0, |(x, y)| x.saturating_sub(*y)),
                }
            })
            .collect();
        Self {
            interval_s: b.at.duration_since(a.at).as_secs_f64(),
            cpus,
            context_switches: b.ctxt.saturating_sub(a.ctxt),
            load1: (a.load1, b.load1),
        }
    }

    /// Since `a` until now.
    pub fn since(a: &Snapshot) -> Self {
        Self::between(a, &Snapshot::take())
    }

    /// Steal time over all CPUs (s).
    pub fn steal_s(&self) -> f64 {
        self.cpus.iter().map(|c| c.steal_s).sum()
    }

    /// Idle time over all CPUs (s).
    pub fn idle_s(&self) -> f64 {
        self.cpus.iter().map(|c| c.idle_s).sum()
    }

    /// Steal as a share of the CPU time of the interval (all CPUs).
    pub fn steal_share(&self) -> f64 {
        let cpu_s = self.interval_s * self.cpus.len().max(1) as f64;
        if cpu_s > 0.0 {
            self.steal_s() / cpu_s
        } else {
            0.0
        }
    }

    /// Whether the hypervisor took more than [`STEAL_SHARE_LIMIT`] of the machine.
    pub fn steal_above_limit(&self) -> bool {
        self.steal_share() > STEAL_SHARE_LIMIT
    }

    /// One line for a terminal: "steal 0.12 s (0.3 %), idle 1.5 s, 2500 interrupts/s, load 1.2-1.4".
    pub fn line(&self) -> String {
        let irq: u64 = self.cpus.iter().map(|c| c.interrupts).sum();
        format!(
            "machine over {:.1} s: steal {:.3} s ({:.2} % of {} CPUs; limit {:.0} %), idle {:.2} s, \
             {:.0} interrupts/s, load average {:.2} -> {:.2}",
            self.interval_s,
            self.steal_s(),
            self.steal_share() * 100.0,
            self.cpus.len(),
            STEAL_SHARE_LIMIT * 100.0,
            self.idle_s(),
            irq as f64 / self.interval_s.max(1e-9),
            self.load1.0,
            self.load1.1
        )
    }

    /// summary.json's `machine`.
    pub fn json(&self) -> Value {
        json!({
            "interval_s": self.interval_s,
            "steal_s": self.steal_s(),
            "steal_share": self.steal_share(),
            "steal_share_limit": STEAL_SHARE_LIMIT,
            "steal_above_limit": self.steal_above_limit(),
            "idle_s": self.idle_s(),
            "context_switches": self.context_switches,
            "interrupts": self.cpus.iter().map(|c| c.interrupts).sum::<u64>(),
            "load_average_1min": [self.load1.0, self.load1.1],
            "per_cpu": self.cpus.iter().map(|c| json!({
                "cpu": c.cpu,
                "steal_s": c.steal_s,
                "idle_s": c.idle_s,
                "interrupts": c.interrupts,
            })).collect::<Vec<_>>(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proc_stat_and_interrupts_parse() {
        let stat = "cpu  84152 2074 12489 22674 676 0 219 679 0 0\n\
                    cpu0 100 0 50 200 10 0 5 30 0 0\n\
                    cpu1 200 10 60 100 0 1 2 70 0 0\n\
                    intr 1 2 3\nctxt 678164\n";
        let (cpus, ctxt) = parse_stat(stat, 100.0);
        assert_eq!(ctxt, 678164);
        assert_eq!(cpus.len(), 2);
        assert_eq!(cpus[0].0, 0);
        assert!((cpus[0].1.steal_s - 0.30).abs() < 1e-12);
        assert!((cpus[0].1.idle_s - 2.10).abs() < 1e-12);
        assert!((cpus[1].1.busy_s - 2.73).abs() < 1e-12);
        let irq = "           CPU0       CPU1\n  24:   1   0  IO-APIC 5-edge ACPI\n\
                   LOC:  1000  2000  Local timer interrupts\nERR:  0\n";
        assert_eq!(parse_interrupts(irq), vec![1001, 2000]);
    }

    #[test]
    fn an_interval_reports_what_rose() {
        let a = Snapshot {
            at: Instant::now(),
            cpus: vec![(
                0,
                CpuTimes {
                    busy_s: 1.0,
                    idle_s: 1.0,
                    steal_s: 0.5,
                },
            )],
            interrupts: vec![10],
            ctxt: 5,
            load1: 1.0,
        };
        let mut b = a.clone();
        b.at = a.at + std::time::Duration::from_secs(10);
        b.cpus[0].1.steal_s = 0.9;
        b.interrupts[0] = 110;
        let r = MachineReport::between(&a, &b);
        assert!((r.steal_s() - 0.4).abs() < 1e-12);
        assert!((r.steal_share() - 0.04).abs() < 1e-12);
        assert!(r.steal_above_limit());
        assert_eq!(r.cpus[0].interrupts, 100);
        // A real interval reads /proc.
        let live = MachineReport::since(&Snapshot::take());
        assert!(!live.cpus.is_empty());
    }
}
