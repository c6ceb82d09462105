//! Calibration of a real-time PIL run: before the run, measure what this host's emulator makes
//! of a period's byte path, and refuse to run when it cannot meet the loop's latency budget
//! ([`super::COMMAND_LATENCY_BUDGET_S`]) rather than run into a limit cycle and call that a
//! result.
//!
//! The figure must be the host's, not the loop's: a loop that is late by design (a slow
//! controller step, a command held back on the host) must still run, and fail. So the
//! calibration runs [`PERIODS`] target-paced periods on the warm code and takes, for each
//! command, the time from its period's request (the sampling instant) to its arrival at the
//! host, less the step's own time as the target measured it (the command frame's meter: ns of
//! the emulator's clock on the STM32 image under QEMU without icount). What is left is the byte
//! path: the host's reaction to the request, the sample's bytes in (QEMU's USART takes about
//! one byte per main-loop pass: 20 us a byte on a fast host), the target's receive interrupts
//! and frame handling, the command's bytes out. The latencies themselves (step included) and
//! the round trips are reported beside it, with the machine's steal and interrupts over the
//! calibration. A period whose command never came counts as over any budget.
//!
//! A host-paced run (`--pace host`: the target steps on its own tick, unsynchronised) has no
//! request to date a sample by; its warm-up is judged by [`HostPacedCheck`]: the target must
//! answer nearly every period, within a period on average, or the run is refused.

use super::link::{Answer, Paced, PilLink, RealtimeCounters};
use crate::realtime::machine::{MachineReport, Snapshot};
use crate::sim::link::LinkError;
use crate::sim::stats::Percentiles;
use fip_shared::{SensorSample, SAMPLE_PERIOD_US};
use serde_json::{json, Value};
use std::net::TcpStream;

/// Periods of a calibration (0.8 s).
pub const PERIODS: u32 = 400;

/// What a calibration measured.
#[derive(Clone, Debug, Default)]
pub struct Calibration {
    /// Periods run.
    pub periods: u32,
    /// The commands that came, on time or late.
    pub answers: Vec<Answer>,
    /// Round trips of the periods answered in time, from sending the sample to the command (us).
    pub round_trip_us: Vec<u32>,
    /// Periods whose command came after the next request.
    pub periods_held: u32,
    /// The machine over the calibration.
    pub machine: MachineReport,
}

fn us_percentiles(v: impl Iterator<Item = f64>) -> Percentiles {
    Percentiles::of(&mut v.collect::<Vec<f64>>())
}

impl Calibration {
    /// Per period: the byte path (us), the latency less the step's own time; infinite for a
    /// period whose command never came.
    pub fn path_us(&self) -> Vec<f64> {
        let missing = (self.periods as usize).saturating_sub(self.answers.len());
        self.answers
            .iter()
            .map(|a| f64::from(a.latency_us) - f64::from(a.step) * 1e-3)
            .chain(std::iter::repeat_n(f64::INFINITY, missing))
            .collect()
    }

    /// Percentiles of [`Self::path_us`] (us).
    pub fn path(&self) -> Percentiles {
        us_percentiles(self.path_us().into_iter())
    }

    /// Percentiles of the latencies, the step included (us).
    pub fn latency(&self) -> Percentiles {
        us_percentiles(self.answers.iter().map(|a| f64::from(a.latency_us)))
    }

    /// Percentiles of the step's own time (us).
    pub fn step(&self) -> Percentiles {
        us_percentiles(self.answers.iter().map(|a| f64::from(a.step) * 1e-3))
    }

    /// The refusal, if this host cannot meet `budget_s` at the 99th percentile.
    pub fn refusal(&self, budget_s: f64) -> Option<String> {
        let p = self.path();
        let p99_ms = p.p99 * 1e-3;
        // A NaN p99 (no measurement) is no evidence of a fast host: refused too.
        let within = p99_ms
            .partial_cmp(&(budget_s * 1e3))
            .is_some_and(|o| o.is_le());
        (!within).then(|| {
            format!(
                "the emulator on this host answers in p99 {p99_ms:.2} ms (p50 {:.2} ms: a \
                 period's byte path, from the target's request to its command less the step, \
                 over {} calibration periods); the loop needs {:.1} ms: refused, not run. {}",
                p.p50 * 1e-3,
                self.periods,
                budget_s * 1e3,
                self.machine.line()
            )
        })
    }

    /// One line for a terminal.
    pub fn line(&self, budget_s: f64) -> String {
        let (p, l, s) = (self.path(), self.latency(), self.step());
        format!(
            "calibration: a period's byte path p50 {:.2} ms, p99 {:.2} ms (budget {:.1} ms); \
             latency p50 {:.2} ms, p99 {:.2} ms with the step's p50 {:.0} us; {} of {} periods \
             held; {}",
            p.p50 * 1e-3,
            p.p99 * 1e-3,
            budget_s * 1e3,
            l.p50 * 1e-3,
            l.p99 * 1e-3,
            s.p50,
            self.periods_held,
            self.periods,
            self.machine.line()
        )
    }

    /// summary.json's `realtime_calibration`.
    pub fn json(&self, budget_s: f64) -> Value {
        let pct = |p: Percentiles| {
            let f = |x: f64| {
                if x.is_finite() {
                    json!(x)
                } else {
                    json!("inf")
                }
            };
            json!({ "p50": f(p.p50), "p99": f(p.p99), "max": f(p.max) })
        };
        json!({
            "periods": self.periods,
            "answers": self.answers.len(),
            "late_answers": self.answers.iter().filter(|a| a.late).count(),
            "periods_held": self.periods_held,
            "path_us": pct(self.path()),
            "latency_us": pct(self.latency()),
            "step_us": pct(self.step()),
            "round_trip_us": pct(us_percentiles(
                self.round_trip_us.iter().map(|&v| f64::from(v))
            )),
            "budget_us": budget_s * 1e6,
            "refused": self.refusal(budget_s).is_some(),
            "machine": self.machine.json(),
        })
    }
}

/// Calibrates a configured target-paced link: [`PERIODS`] periods, the samples at the tilt
/// `theta0_rad` numbered from `first_seq`.
pub fn calibrate(
    link: &mut PilLink<TcpStream>,
    theta0_rad: f32,
    first_seq: u32,
) -> Result<Calibration, LinkError> {
    let before = Snapshot::take();
    let mut p = Paced::new(PERIODS as usize);
    for seq in first_seq..first_seq + PERIODS {
        let s = SensorSample {
            seq,
            t_us: u64::from(seq) * SAMPLE_PERIOD_US,
            y2_rad: theta0_rad,
            ..Default::default()
        };
        link.exchange_paced(&s, &mut p)?;
    }
    Ok(Calibration {
        periods: PERIODS,
        answers: std::mem::take(&mut p.answers),
        round_trip_us: std::mem::take(&mut p.round_trip_us),
        periods_held: p.held,
        machine: MachineReport::since(&before),
    })
}

/// What a host-paced warm-up measured: its periods and the host's counters over them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HostPacedCheck {
    /// Periods of the warm-up.
    pub periods: u32,
    /// The host's counts over them.
    pub counters: RealtimeCounters,
}

/// The share of a host-paced warm-up's periods that must bring a command.
pub const HOST_PACED_MIN_ANSWERED: f64 = 0.9;

impl HostPacedCheck {
    /// The mean time from a sample to its command (us; infinite with no answer).
    pub fn answer_us_mean(&self) -> f64 {
        let c = &self.counters;
        if c.answers == 0 {
            f64::INFINITY
        } else {
            c.answer_us_sum as f64 / f64::from(c.answers)
        }
    }

    /// The refusal, if the target did not keep up with the host's pace: fewer than
    /// [`HOST_PACED_MIN_ANSWERED`] of the periods answered, or the answers later than a period
    /// on average (samples queue up in the byte path and every command acts on an old one).
    pub fn refusal(&self) -> Option<String> {
        let c = &self.counters;
        let answered = f64::from(c.answers) / f64::from(self.periods.max(1));
        let mean = self.answer_us_mean();
        let keeps_up = answered >= HOST_PACED_MIN_ANSWERED && mean <= SAMPLE_PERIOD_US as f64;
        (!keeps_up).then(|| {
            format!(
                "host-paced warm-up: the target answered {} of {} periods, {:.2} ms after the \
                 sample on average (at most {:.1} ms, the period, and {:.0} % of the periods \
                 needed); this host's emulator does not keep up with the 500 Hz pace: refused, \
                 not run",
                c.answers,
                self.periods,
                mean * 1e-3,
                SAMPLE_PERIOD_US as f64 * 1e-3,
                HOST_PACED_MIN_ANSWERED * 100.0
            )
        })
    }

    /// One line for a terminal.
    pub fn line(&self) -> String {
        let c = &self.counters;
        format!(
            "host-paced warm-up: {} of {} periods answered ({} on time, {} held), {:.2} ms mean \
             and {:.2} ms longest from sample to command",
            c.answers,
            self.periods,
            c.on_time,
            c.held,
            self.answer_us_mean() * 1e-3,
            c.answer_us_max as f64 * 1e-3
        )
    }

    /// summary.json's `realtime_host_paced_check`.
    pub fn json(&self) -> Value {
        let c = &self.counters;
        let mean = self.answer_us_mean();
        json!({
            "periods": self.periods,
            "answers": c.answers,
            "commands_on_time": c.on_time,
            "commands_held": c.held,
            "answer_us_mean": if mean.is_finite() { json!(mean) } else { json!("inf") },
            "answer_us_max": c.answer_us_max,
            "min_answered_share": HOST_PACED_MIN_ANSWERED,
            "refused": self.refusal().is_some(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(latency_us: u32, step_us: u32) -> Answer {
        Answer {
            latency_us,
            step: step_us * 1000,
            late: false,
        }
    }

    #[test]
    fn the_path_is_the_latency_less_the_step() {
        let c = Calibration {
            periods: 1,
            answers: vec![answer(700, 30)],
            ..Calibration::default()
        };
        assert_eq!(c.path_us(), vec![670.0]);
    }

    #[test]
    fn a_slow_host_is_refused_with_its_figures_and_a_slow_step_is_not() {
        let fast = Calibration {
            periods: 100,
            answers: (0..100).map(|i| answer(600 + i, 30)).collect(),
            ..Calibration::default()
        };
        assert_eq!(fast.refusal(0.0014), None);
        // 2 of 100 above the budget: the p99 is.
        let mut slow = fast.clone();
        slow.answers[10] = answer(2100, 30);
        slow.answers[20] = answer(2200, 30);
        let why = slow.refusal(0.0014).expect("refused");
        assert!(why.contains("p99 2.07 ms"), "{why}");
        assert!(why.contains("the loop needs 1.4 ms"), "{why}");
        // A step slow by design is the loop's: the host is not refused for it.
        let slow_step = Calibration {
            periods: 100,
            answers: (0..100).map(|i| answer(2100 + i, 1500)).collect(),
            ..Calibration::default()
        };
        assert_eq!(slow_step.refusal(0.0014), None);
        // Two periods without a command: over any budget.
        let mut lost = fast.clone();
        lost.answers.truncate(98);
        assert!(lost.refusal(0.0014).is_some());
        // No measurement at all is no evidence of a fast host.
        assert!(Calibration::default().refusal(0.0014).is_some());
    }

    /// The host-paced rule: 90 of 100 periods answered within a period on average passes;
    /// 89 answered, a 2.1 ms mean, or no answer at all is refused.
    #[test]
    fn a_host_paced_warm_up_is_refused_when_the_target_falls_behind() {
        let check = |answers: u32, mean_us: u64| HostPacedCheck {
            periods: 100,
            counters: RealtimeCounters {
                answers,
                answer_us_sum: mean_us * u64::from(answers),
                ..Default::default()
            },
        };
        assert_eq!(check(90, 2000).refusal(), None);
        assert_eq!(check(100, 800).refusal(), None);
        assert!(check(89, 800).refusal().is_some());
        assert!(check(100, 2100).refusal().is_some());
        let none = check(0, 0);
        assert!(none.refusal().unwrap().contains("answered 0 of 100"));
        assert_eq!(none.json()["answer_us_mean"], "inf");
    }
}
