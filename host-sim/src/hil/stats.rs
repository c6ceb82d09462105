//! What the plant side of the link measures: round trips, release jitter, misses, reconnects.
//!
//! Storage is allocated once, before the run ([`Recorder::with_capacity`]); the per-period path
//! only writes into it.

use crate::bench::Percentiles;
use serde_json::{json, Map, Value};
use std::cell::RefCell;
use std::rc::Rc;

/// A fixed-capacity list of durations (ns); values beyond the capacity are counted, not kept.
#[derive(Clone, Debug, Default)]
pub struct Recorder {
    values_ns: Vec<f64>,
    dropped: u64,
}

impl Recorder {
    /// Room for `n` values, allocated and touched now: a fresh allocation is only mapped on
    /// its first write, and that page fault (3-4 us in this VM, every 512 values) would
    /// otherwise land inside the round trip being timed.
    pub fn with_capacity(n: usize) -> Self {
        // Not `vec![0.0; n]`: that asks for zeroed pages and leaves them unmapped.
        let mut values_ns = Vec::with_capacity(n);
        values_ns.resize(n, 0.0);
        values_ns.clear();
        Self {
            values_ns,
            dropped: 0,
        }
    }

    /// Records one value (ns) without allocating.
    pub fn push(&mut self, ns: f64) {
        if self.values_ns.len() < self.values_ns.capacity() {
            self.values_ns.push(ns);
        } else {
            self.dropped += 1;
        }
    }

    /// Values recorded.
    pub fn len(&self) -> usize {
        self.values_ns.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.values_ns.is_empty()
    }

    /// Percentiles (ns) of what was recorded.
    pub fn percentiles_ns(&self) -> Percentiles {
        Percentiles::of(&mut self.values_ns.clone())
    }

    /// `{p50, p99, p999, max}` in us.
    pub fn summary_us(&self) -> Value {
        let p = self.percentiles_ns();
        json!({
            "p50": p.p50 / 1e3,
            "p99": p.p99 / 1e3,
            "p999": p.p999 / 1e3,
            "max": p.max / 1e3,
            "count": self.values_ns.len(),
        })
    }
}

/// Everything the plant side of a HIL link counts during a run.
#[derive(Clone, Debug, Default)]
pub struct LinkStats {
    /// Send-to-receive time of every answered sample (ns).
    pub round_trip: Recorder,
    /// |actual release - scheduled release| of every period (ns); realtime only.
    pub jitter: Recorder,
    /// Samples exchanged.
    pub exchanged: u64,
    /// Realtime: commands that missed their deadline (the last command was held instead).
    pub deadline_misses: u64,
    /// Realtime: commands that arrived after their deadline and were dropped.
    pub late_commands: u64,
    /// Frames of another session (a previous run's leftovers) that were dropped.
    pub foreign_frames: u64,
    /// Controller restarts survived.
    pub reconnects: u64,
    /// Dead nodes whose stale resources were removed.
    pub dead_nodes_cleaned: u64,
    /// CPUs the plant and the controller node were pinned to (busy-polled lockstep).
    pub pinned: Option<(usize, usize)>,
}

impl LinkStats {
    /// Room for `periods` samples.
    pub fn with_capacity(periods: usize, realtime: bool) -> Self {
        Self {
            round_trip: Recorder::with_capacity(periods),
            jitter: Recorder::with_capacity(if realtime { periods } else { 0 }),
            ..Self::default()
        }
    }

    /// The keys this link adds to summary.json.
    pub fn summary(&self, realtime: bool) -> Map<String, Value> {
        let mut m = Map::new();
        m.insert("link".into(), json!("iceoryx2"));
        m.insert("link_samples".into(), json!(self.exchanged));
        m.insert("link_reconnects".into(), json!(self.reconnects));
        m.insert("link_foreign_frames".into(), json!(self.foreign_frames));
        m.insert(
            "link_dead_nodes_cleaned".into(),
            json!(self.dead_nodes_cleaned),
        );
        m.insert("round_trip_us".into(), self.round_trip.summary_us());
        m.insert(
            "hil_cpus".into(),
            self.pinned
                .map_or(Value::Null, |(p, c)| json!({"plant": p, "controller": c})),
        );
        if realtime {
            m.insert("period_jitter_us".into(), self.jitter.summary_us());
            m.insert("deadline_misses".into(), json!(self.deadline_misses));
            m.insert("late_commands".into(), json!(self.late_commands));
        }
        m
    }
}

/// Shared view of a link's statistics, readable after (or during) a run while the runner holds
/// the link mutably.
pub type StatsHandle = Rc<RefCell<LinkStats>>;
