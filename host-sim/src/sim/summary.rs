//! A run's summary.json and its terminal line: the scenario, the metrics, the controller's
//! fault counters and the plant's verdict on its commands, how the run ended (`completed`,
//! `aborted`, `interrupted`, `verdict`), the events' response, and the keys a link or a rig
//! adds.

use super::closed_loop::RunResult;
use super::interrupt;
use super::metrics::Report;
use super::scenario::Scenario;
use crate::plant::PlantKind;
use anyhow::Context;
use fip_shared::FaultCounters;
use serde::Serialize;
use std::path::Path;

/// `summary.json` of one run.
#[derive(Clone, Debug, Serialize)]
pub struct Summary<'a> {
    /// Controller mode.
    pub controller: &'static str,
    /// Plant model.
    pub plant: &'static str,
    /// Initial tilt (deg).
    pub theta0_deg: f64,
    /// Requested length (s).
    pub duration_s: f64,
    /// Actuator limits in force (V, N).
    pub u1_max_v: f64,
    /// Thruster limit (N).
    pub u2_max_n: f64,
    /// The metrics.
    #[serde(flatten)]
    pub report: &'a Report,
    /// The controller's fault counters.
    pub faults: FaultsJson,
    /// Link failure, or null.
    pub link_error: Option<&'a str>,
}

/// Fault counters as JSON.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FaultsJson {
    /// Non-finite samples.
    pub non_finite: u32,
    /// Out-of-range samples.
    pub out_of_range: u32,
    /// Time jumps.
    pub time_jump: u32,
    /// Repeated or backward times.
    pub time_repeat: u32,
}

impl From<FaultCounters> for FaultsJson {
    fn from(f: FaultCounters) -> Self {
        Self {
            non_finite: f.non_finite,
            out_of_range: f.out_of_range,
            time_jump: f.time_jump,
            time_repeat: f.time_repeat,
        }
    }
}

impl RunResult {
    /// The summary of this run of `scn`, with `extra` keys merged in (HIL/PIL figures).
    pub fn summary_json(
        &self,
        scn: &Scenario,
        extra: &serde_json::Map<String, serde_json::Value>,
    ) -> serde_json::Value {
        let s = Summary {
            controller: scn.mode.name(),
            plant: match scn.plant {
                PlantKind::Flexible => "flexible",
                PlantKind::Rigid => "rigid",
            },
            theta0_deg: scn.theta0_rad.to_degrees(),
            duration_s: scn.duration_s,
            u1_max_v: scn.params.limits.u1_max_v,
            u2_max_n: scn.params.limits.u2_max_n,
            report: &self.report,
            faults: self.faults.into(),
            link_error: self.link_error.as_deref(),
        };
        let mut v = serde_json::to_value(s).expect("plain data serialises");
        if let serde_json::Value::Object(m) = &mut v {
            let cut_short = self.aborted() || self.interrupted.is_some();
            m.insert("completed".into(), (!cut_short).into());
            m.insert("aborted".into(), self.aborted().into());
            m.insert("interrupted".into(), self.interrupted.is_some().into());
            m.insert(
                "signal".into(),
                self.interrupted
                    .map_or(serde_json::Value::Null, |s| interrupt::name(s).into()),
            );
            m.insert("t_reached_s".into(), self.t_reached_s.into());
            m.insert("controller_bad_commands".into(), self.bad_commands.into());
            m.insert("commands_clipped".into(), self.commands_clipped.into());
            if let Some(ev) = &self.events {
                m.insert(
                    "events".into(),
                    serde_json::to_value(ev).expect("plain data serialises"),
                );
            }
            m.insert("verdict".into(), self.verdict().into());
            if cut_short && !self.report.diverged {
                // Nothing is known about the part not run.
                m.insert("diverged".into(), serde_json::Value::Null);
            }
            for (k, x) in extra {
                m.insert(k.clone(), x.clone());
            }
        }
        v
    }

    /// Whether the link failed before the end (the plant went to the safe output).
    pub fn aborted(&self) -> bool {
        self.link_error.is_some()
    }

    /// Why the controller failed the run although the loop ran: it sent commands the plant
    /// could not apply (non-finite), if it did.
    pub fn controller_fault(&self) -> Option<String> {
        (self.bad_commands > 0).then(|| {
            format!(
                "the controller sent {} non-finite command(s) (controller_bad_commands); the \
                 plant applied the safe output (0 V, 0 N) over their periods",
                self.bad_commands
            )
        })
    }

    /// "diverged", "aborted", "interrupted", "controller_fault" (non-finite commands) or
    /// "completed".
    pub fn verdict(&self) -> &'static str {
        if self.report.diverged {
            "diverged"
        } else if self.aborted() {
            "aborted"
        } else if self.interrupted.is_some() {
            "interrupted"
        } else if self.bad_commands > 0 {
            "controller_fault"
        } else {
            "completed"
        }
    }

    /// Writes `dir/run.csv` and `dir/summary.json`.
    pub fn write(
        &self,
        dir: &Path,
        scn: &Scenario,
        extra: &serde_json::Map<String, serde_json::Value>,
    ) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        crate::report::csv::write_file(&dir.join("run.csv"), &self.rows)?;
        let json = serde_json::to_string_pretty(&self.summary_json(scn, extra))?;
        std::fs::write(dir.join("summary.json"), json + "\n")?;
        Ok(())
    }

    /// One line for the terminal.
    pub fn one_line(&self) -> String {
        let r = &self.report;
        let state = match (r.diverged, r.divergence, r.diverged_at_s) {
            (true, Some(d), Some(t)) => format!("DIVERGED ({d:?} at {t:.3} s)"),
            _ if self.aborted() => format!(
                "ABORTED at {:.3} s (link failed; bounded until then)",
                self.t_reached_s
            ),
            _ if self.interrupted.is_some() => format!(
                "INTERRUPTED by {} at {:.3} s (bounded until then)",
                interrupt::name(self.interrupted.unwrap_or(0)),
                self.t_reached_s
            ),
            _ if self.bad_commands > 0 => format!(
                "bounded, but {} non-finite command(s) from the controller",
                self.bad_commands
            ),
            _ => "bounded".to_string(),
        };
        format!(
            "{state}; rms x err {:.4} m, rms theta err {:.4} rad, rms y3 {:.3} m/s^2, max |u1| {:.1} V, max |u2| {:.2} N",
            r.rms_x_err_m, r.rms_theta_err_rad, r.rms_y3_m_s2, r.max_abs_u1_v, r.max_abs_u2_n
        )
    }
}
