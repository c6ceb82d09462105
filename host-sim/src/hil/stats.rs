//! What the plant side of the link measures: round trips, release jitter, misses, reconnects.
//!
//! Storage is allocated once, before the run ([`Recorder::with_capacity`]); the per-period path
//! only writes into it.

use crate::sim::stats::Percentiles;
use serde_json::{json, Map, Value};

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
    /// Send-to-receive time of every period (ns); realtime: a miss counts at its time-out value.
    pub round_trip: Recorder,
    /// Send-to-receive time of the answered samples only (ns).
    pub answered_round_trip: Recorder,
    /// |actual release - scheduled release| of every period (ns); realtime only.
    pub jitter: Recorder,
    /// Periods exchanged (answered, missed or held while the controller was away).
    pub exchanged: u64,
    /// Samples answered by the controller in time.
    pub answered: u64,
    /// Answered since the last reconnect (all of them if none).
    pub answered_since_reconnect: u64,
    /// Realtime: releases later than the plant's slack (the plant was late).
    pub plant_overruns: u64,
    /// Realtime: commands missing at the deadline of an on-time release (the controller was
    /// late); the last command was held instead.
    pub controller_misses: u64,
    /// Realtime: commands missing after a late release (charged to the plant's overrun).
    pub misses_on_overrun: u64,
    /// Realtime: periods run with the safe output while the controller was away (restart).
    pub absent_periods: u64,
    /// Realtime: commands that arrived after their deadline and were dropped.
    pub late_commands: u64,
    /// Frames of another session (another run's or a previous run's) that were dropped.
    pub foreign_frames: u64,
    /// Hello answers refused (another run's controller, another spec).
    pub hellos_refused: u64,
    /// Controller restarts survived.
    pub reconnects: u64,
    /// Times the controller node this link started was started again.
    pub respawns: u64,
    /// Dead nodes whose stale resources were removed.
    pub dead_nodes_cleaned: u64,
    /// CPUs the plant and the controller node were pinned to.
    pub pinned: Option<(usize, usize)>,
}

impl LinkStats {
    /// Room for `periods` samples.
    pub fn with_capacity(periods: usize, realtime: bool) -> Self {
        Self {
            round_trip: Recorder::with_capacity(periods),
            answered_round_trip: Recorder::with_capacity(if realtime { periods } else { 0 }),
            jitter: Recorder::with_capacity(if realtime { periods } else { 0 }),
            ..Self::default()
        }
    }

    /// Share of periods with a controller miss (misses plus periods without a controller).
    pub fn controller_miss_rate(&self) -> f64 {
        (self.controller_misses + self.absent_periods) as f64 / self.exchanged.max(1) as f64
    }

    /// Share of periods whose release was late (plant overruns).
    pub fn plant_overrun_rate(&self) -> f64 {
        self.plant_overruns as f64 / self.exchanged.max(1) as f64
    }

    /// The realtime verdict against `max_rate`: `("pass" | "fail" | "not enforced", why failed)`.
    pub fn deadline_verdict(&self, max_rate: Option<f64>) -> (&'static str, Option<String>) {
        let Some(max) = max_rate else {
            return ("not enforced", None);
        };
        let mut why = Vec::new();
        if self.controller_miss_rate() > max {
            why.push(format!(
                "controller miss rate {:.5} ({} misses + {} periods without a controller in {}) \
                 above --max-miss-rate {max}",
                self.controller_miss_rate(),
                self.controller_misses,
                self.absent_periods,
                self.exchanged
            ));
        }
        if self.plant_overrun_rate() > max {
            why.push(format!(
                "plant overrun rate {:.5} ({} late releases in {}) above --max-miss-rate {max}",
                self.plant_overrun_rate(),
                self.plant_overruns,
                self.exchanged
            ));
        }
        if why.is_empty() {
            ("pass", None)
        } else {
            ("fail", Some(why.join("; ")))
        }
    }

    /// The keys this link adds to summary.json.
    pub fn summary(&self, realtime: bool) -> Map<String, Value> {
        let mut m = Map::new();
        m.insert("transport".into(), json!("iceoryx2"));
        m.insert("link_samples".into(), json!(self.exchanged));
        m.insert("link_answered".into(), json!(self.answered));
        m.insert(
            "link_answered_since_reconnect".into(),
            json!(self.answered_since_reconnect),
        );
        m.insert("link_reconnects".into(), json!(self.reconnects));
        m.insert("link_respawns".into(), json!(self.respawns));
        m.insert("link_foreign_frames".into(), json!(self.foreign_frames));
        m.insert("link_hellos_refused".into(), json!(self.hellos_refused));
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
            m.insert(
                "round_trip_answered_us".into(),
                self.answered_round_trip.summary_us(),
            );
            m.insert("period_jitter_us".into(), self.jitter.summary_us());
            m.insert("plant_overruns".into(), json!(self.plant_overruns));
            m.insert("controller_misses".into(), json!(self.controller_misses));
            m.insert("misses_on_overrun".into(), json!(self.misses_on_overrun));
            m.insert("absent_periods".into(), json!(self.absent_periods));
            m.insert("late_commands".into(), json!(self.late_commands));
            m.insert(
                "controller_miss_rate".into(),
                json!(self.controller_miss_rate()),
            );
            m.insert(
                "plant_overrun_rate".into(),
                json!(self.plant_overrun_rate()),
            );
        }
        m
    }
}
