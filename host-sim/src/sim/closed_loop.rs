//! The closed loop, period by period: the plant sampled every d, the controller behind a
//! [`ControllerLink`], the command held over the next period (ZOH) or from its arrival on a
//! real-time link; what the plant makes of each command (a non-finite one is a controller
//! fault and gets the safe output, one beyond the plant's limit is clipped and counted); the
//! metrics against the controller's reference model. Each period is shown to an observer
//! ([`PeriodView`]: progress, the live telemetry stream).
//!
//! The scenario is in [`super::scenario`], the events' response in [`super::events`],
//! summary.json in [`super::summary`]; the command-line runner (signals, progress bar, files,
//! exit codes) is the CLI's (`cli::runner`).

use super::events::EventsReport;
use super::interrupt;
use super::link::{ControllerLink, LinkError};
use super::metrics::{DivergenceRule, Metrics, PeriodValues, Report};
use crate::plant::Plant;
use crate::report::csv::{ControllerColumns, Row};
use fip_shared::{ActuatorCommand, ControllerMode, FaultCounters, SAMPLE_PERIOD_S};

pub use super::events::{DisturbanceReport, SetpointReport, SETTLING_BAND};
pub use super::scenario::{
    design_for, DesignFor, Disturbance, Events, RunSetup, Scenario, SetpointStep,
};
pub use super::summary::{FaultsJson, Summary};

/// A finished run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// One row per period.
    pub rows: Vec<Row>,
    /// The metrics.
    pub report: Report,
    /// The controller's fault counters at the end.
    pub faults: FaultCounters,
    /// Why the link failed, if it did (the plant then held a safe zero input).
    pub link_error: Option<String>,
    /// The termination signal that stopped the run early, if one did.
    pub interrupted: Option<i32>,
    /// Simulated time of the last period run (s).
    pub t_reached_s: f64,
    /// The response to the scenario's events (null without any).
    pub events: Option<EventsReport>,
    /// Commands with a non-finite output (a controller fault: the plant applied the safe
    /// output, 0 V and 0 N, over their periods instead).
    pub bad_commands: u32,
    /// Commands with an output beyond the plant's limit (`limits.u1_max_v`, `u2_max_n`, as the
    /// controller is given them, in f32), which the plant clipped.
    pub commands_clipped: u32,
}

/// Runs `scn` with the controller behind `link`.
///
/// Per period k: the plant is sampled (y3 sees the input held since k-1), the link returns the
/// command for sample k, the plant holds it over [t_k, t_k + d]. A link failure ends the run with
/// the actuators at zero (the rig's safe output) and is reported, never hidden. A termination
/// request ([`interrupt`], when its handlers are installed) ends the run at the next period, with
/// the rows so far. The link is used as it is (configured by the caller: the runner of the
/// command line configures it with the scenario's controller first).
pub fn run(scn: &Scenario, link: &mut dyn ControllerLink) -> anyhow::Result<RunResult> {
    run_observed(scn, link, 1, &mut |_| {})
}

/// [`run`], keeping the row of every `keep_every`-th period only (k = 0, N, 2N, ...; the
/// metrics still see every period) and showing each period to `on_period` (progress, the live
/// telemetry).
pub fn run_observed(
    scn: &Scenario,
    link: &mut dyn ControllerLink,
    keep_every: u32,
    on_period: &mut dyn FnMut(&PeriodView<'_>),
) -> anyhow::Result<RunResult> {
    let keep_every = keep_every.max(1);
    let link_name = link.name();
    let mut plant = Plant::new(&scn.params, scn.plant)?;
    plant.reset(scn.theta0_rad);
    let periods = scn.periods();
    let mut metrics = Metrics::new(
        DivergenceRule::new(scn.params.limits.track_half_m),
        SAMPLE_PERIOD_S,
    );
    let mut rows = Vec::with_capacity((periods / keep_every) as usize + 1);
    let mut faults = FaultCounters::default();
    let mut link_error = None;
    let mut interrupted = None;
    let mut t_reached_s = 0.0;
    let (mut bad_commands, mut commands_clipped) = (0u32, 0u32);
    // (t, x, theta) of every period, for the events' response figures (only with events).
    let mut trace: Vec<[f64; 3]> = Vec::new();
    for k in 0..=periods {
        if let Some(sig) = interrupt::requested() {
            interrupted = Some(sig);
            break;
        }
        let mut sample = plant.sample(k);
        let setpoint_m = scn.events.setpoint_at(k);
        sample.cart_setpoint_m = setpoint_m as f32;
        let cmd = match link.exchange(&sample) {
            Ok(cmd) => cmd,
            Err(e) => {
                plant.apply(0.0, 0.0);
                // A signal that cut a wait short (or took the controller first) is an
                // interruption, not a link fault.
                match (&e, interrupt::requested()) {
                    (LinkError::Interrupted(sig), _) => interrupted = Some(*sig),
                    (_, Some(sig)) => interrupted = Some(sig),
                    _ => {
                        link_error = Some(format!("at sample {k} (t = {:.3} s): {e}", plant.t_s()))
                    }
                }
                break;
            }
        };
        t_reached_s = plant.t_s();
        faults = cmd.telemetry.faults;
        let tel = cmd.telemetry;
        let o = plant.observe();
        let (u1_v, u2_n) = match judge_command(&cmd, &scn.params.limits) {
            CommandVerdict::Bad => {
                bad_commands += 1;
                (0.0, 0.0)
            }
            CommandVerdict::Clipped => {
                commands_clipped += 1;
                (cmd.u1_v as f64, cmd.u2_n as f64)
            }
            CommandVerdict::Within => (cmd.u1_v as f64, cmd.u2_n as f64),
        };
        // When the command reaches the plant: at the sample (0, every lockstep link) or, on a
        // real-time link, at its measured arrival, in sub-steps of the integrator.
        let switch_at = arrival_substep(link.command_arrival_s(), plant.substeps());
        // What the plant applies over the coming period (after its own saturation).
        let applied = if switch_at == 0 {
            plant.apply(u1_v, u2_n);
            plant.held_input()
        } else {
            plant.saturated(u1_v, u2_n)
        };
        let ctrl = ControllerColumns {
            x_ref_m: tel.x_ref_m as f64,
            theta_ref_rad: tel.theta_ref_rad as f64,
            y3_ref_m_s2: tel.y3_ref_m_s2 as f64,
            u_ad1: tel.u_ad1 as f64,
            u_ad2: tel.u_ad2 as f64,
            norm_m: tel.norm_m as f64,
            norm_n: tel.norm_n as f64,
        };
        let mut row = Row::of_period(&o, &sample, (applied.u1_v, applied.u2_n), Some(ctrl));
        if scn.events.setpoint.is_some() {
            row.setpoint_m = Some(setpoint_m);
        }
        if scn.events.any() {
            trace.push([o.t_s, o.x_m, o.theta_rad]);
        }
        if k % keep_every == 0 {
            rows.push(row);
        }
        on_period(&PeriodView {
            k,
            periods,
            row: &row,
            plant: &plant,
            cmd: &cmd,
            link: &*link,
            link_name: &link_name,
            mode: scn.mode,
        });
        let diverged = metrics.add(&PeriodValues {
            t_s: o.t_s,
            x_m: o.x_m,
            theta_rad: o.theta_rad,
            x_ref_m: ctrl.x_ref_m,
            theta_ref_rad: ctrl.theta_ref_rad,
            y3_m_s2: o.y3_true_m_s2,
            u1_v: applied.u1_v,
            u2_n: applied.u2_n,
        });
        if diverged.is_some() && scn.stop_on_divergence {
            break;
        }
        if k < periods {
            if let Some(j) = scn.events.impulse_at(k) {
                plant.push_tip(j);
            }
            if switch_at == 0 {
                plant.advance();
            } else {
                plant.advance_switching(switch_at, applied.u1_v, applied.u2_n);
            }
        }
    }
    let events = scn
        .events
        .any()
        .then(|| EventsReport::of(&scn.events, &trace));
    Ok(RunResult {
        rows,
        report: metrics.report(),
        faults,
        link_error,
        interrupted,
        t_reached_s,
        events,
        bad_commands,
        commands_clipped,
    })
}

/// What the plant makes of a command's outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandVerdict {
    /// Both finite and within the plant's limits.
    Within,
    /// Both finite, one beyond its limit (the plant clips it).
    Clipped,
    /// One is NaN or infinite: a controller fault, answered with the safe output.
    Bad,
}

/// Judges `cmd` against the plant's `limits`. A limit is compared as the controller is given it
/// (its f32), so a controller that saturates at its own limit is never counted as clipped.
pub fn judge_command(cmd: &ActuatorCommand, limits: &crate::params::Limits) -> CommandVerdict {
    if !(cmd.u1_v.is_finite() && cmd.u2_n.is_finite()) {
        CommandVerdict::Bad
    } else if cmd.u1_v.abs() > limits.u1_max_v as f32 || cmd.u2_n.abs() > limits.u2_max_n as f32 {
        CommandVerdict::Clipped
    } else {
        CommandVerdict::Within
    }
}

/// What the runner shows its observer after each period (progress, the live telemetry).
pub struct PeriodView<'a> {
    /// Period k.
    pub k: u32,
    /// Periods of the run.
    pub periods: u32,
    /// The period's row (as run.csv has it).
    pub row: &'a Row,
    /// The plant (its state at t_k, the input applied).
    pub plant: &'a Plant,
    /// The command of period k, as the link returned it.
    pub cmd: &'a ActuatorCommand,
    /// The link (for its counters).
    pub link: &'a dyn ControllerLink,
    /// Its name ([`ControllerLink::name`]).
    pub link_name: &'a str,
    /// Controller mode.
    pub mode: ControllerMode,
}

/// The sub-step of the period at which a command that reaches the plant `arrival_s` after the
/// sample takes effect: rounded up (a command cannot act before it arrives; 1e-9 of a sub-step
/// absorbs the rounding of `arrival_s` itself), 0 for 0 or less, at most `substeps` (the next
/// period boundary).
pub fn arrival_substep(arrival_s: f64, substeps: usize) -> usize {
    if arrival_s.is_nan() || arrival_s <= 0.0 {
        return 0;
    }
    let h = SAMPLE_PERIOD_S / substeps as f64;
    let n = (arrival_s / h - 1e-9).ceil();
    if n >= substeps as f64 {
        substeps
    } else {
        n.max(0.0) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_arrival_takes_effect_at_the_next_sub_step_boundary() {
        // 10 sub-steps of 0.2 ms.
        for (arrival_s, at) in [
            (0.0, 0),
            (-1.0, 0),
            (f64::NAN, 0),
            (1e-6, 1),
            (0.0002, 1),
            (0.00020001, 2),
            (0.0006, 3),
            (0.0019, 10),
            (0.002, 10),
            (0.005, 10),
        ] {
            assert_eq!(arrival_substep(arrival_s, 10), at, "{arrival_s}");
        }
    }

    #[test]
    fn a_command_is_judged_against_the_limits_the_controller_is_given() {
        let limits = crate::params::Params::nominal().limits;
        let cmd = |u1: f32, u2: f32| ActuatorCommand {
            u1_v: u1,
            u2_n: u2,
            ..Default::default()
        };
        let u1 = limits.u1_max_v as f32;
        assert_eq!(
            judge_command(&cmd(u1, 0.0), &limits),
            CommandVerdict::Within
        );
        assert_eq!(
            judge_command(&cmd(-u1, 0.0), &limits),
            CommandVerdict::Within
        );
        let above = f32::from_bits(u1.to_bits() + 1);
        assert_eq!(
            judge_command(&cmd(above, 0.0), &limits),
            CommandVerdict::Clipped
        );
        assert_eq!(
            judge_command(&cmd(0.0, -5000.0), &limits),
            CommandVerdict::Clipped
        );
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(judge_command(&cmd(bad, 0.0), &limits), CommandVerdict::Bad);
            assert_eq!(judge_command(&cmd(0.0, bad), &limits), CommandVerdict::Bad);
        }
    }
}
