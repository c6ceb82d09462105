//! Real time on the host, for HIL and PIL alike: pinning threads to CPUs and their scheduling
//! class ([`affinity`]), what the machine does beside a run
//! ([`machine`]), how a run keeps its CPUs from idling ([`keeper`]), how late the machine wakes
//! a thread that only sleeps ([`probe`]), the three held together over a run ([`RunMachine`]),
//! and how a run refuses a host that cannot meet its budget ([`EXIT_CANNOT_MEET_BUDGET`]).

pub mod affinity;
pub mod keeper;
pub mod machine;
pub mod probe;

/// Exit code of a real-time run that refused to start: its calibration showed that this host
/// cannot meet the loop's latency budget (the figures are printed and in summary.json).
pub const EXIT_CANNOT_MEET_BUDGET: u8 = 5;

/// What a real-time run holds from its first period to its end, HIL and PIL alike: the CPU
/// keepers, the wake-up probe, and the machine's counters at the start.
pub struct RunMachine {
    keepers: Option<keeper::CpuKeepers>,
    keepers_json: serde_json::Value,
    probe: probe::WakeProbe,
    start: machine::Snapshot,
}

impl RunMachine {
    /// Starts keeping `cpus` busy as `keeping` says (around the releases of `clock`), probing their wake-up lateness against `slack`
    /// one priority above the run's SCHED_FIFO `priority`, and measuring the machine.
    pub fn start(
        keeping: keeper::Keeping,
        clock: Option<std::sync::Arc<keeper::ReleaseClock>>,
        cpus: &[usize],
        priority: Option<i32>,
        slack: std::time::Duration,
    ) -> Self {
        let (keepers, keepers_json) = keeper::for_run(keeping, cpus, clock);
        let probe = probe::WakeProbe::start(cpus, priority.map(|p| (p + 1).min(99)), slack);
        Self {
            keepers,
            keepers_json,
            probe,
            start: machine::Snapshot::take(),
        }
    }

    /// The machine so far (summary.json's `machine`, without the probe's figures).
    pub fn so_far(&self) -> serde_json::Value {
        machine::MachineReport::since(&self.start).json()
    }

    /// Ends the run's hold: the probe stopped, the machine measured, then the keepers stopped.
    /// Returns summary.json's `machine` (the probe's figures in `wakeup_probe`) and
    /// `cpu_keepers`.
    pub fn finish(self) -> (serde_json::Value, serde_json::Value) {
        let (slack, priority) = (self.probe.slack(), self.probe.priority());
        let seen = self.probe.finish();
        let mut m = machine::MachineReport::since(&self.start).json();
        m["wakeup_probe"] = probe::json(&seen, slack, priority);
        drop(self.keepers);
        (m, self.keepers_json)
    }
}
