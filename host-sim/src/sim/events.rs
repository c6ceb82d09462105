//! The response to a run's events: the tip impulse (peak tilt, cart excursion, decay) and the
//! cart set-point step (overshoot, undershoot, settling, tracking error), measured from the
//! (t, x, theta) of every period; summary.json's `events`.

use super::scenario::{first_period_at, Disturbance, Events, SetpointStep};
use fip_shared::SAMPLE_PERIOD_S;
use serde::Serialize;

/// The response to a run's events, as summary.json's `events` holds it (times in s from the
/// start of the run, unless named `_after_`: from the event). Each response is measured from
/// its event to the other event when that comes later, else to the end of the run ("final":
/// at the end of that window).
#[derive(Clone, Debug, Serialize)]
pub struct EventsReport {
    /// The tip impulse and its response, or null.
    pub disturbance: Option<DisturbanceReport>,
    /// The set-point step and its response, or null.
    pub setpoint: Option<SetpointReport>,
}

/// A tip impulse and the response to it.
#[derive(Clone, Debug, Serialize)]
pub struct DisturbanceReport {
    /// As given.
    #[serde(flatten)]
    pub spec: Disturbance,
    /// Start of the pulse: the first sample time at or after `t_s` (s).
    pub t_applied_s: f64,
    /// The pulse's width (s): one period.
    pub pulse_width_s: f64,
    /// Peak |theta| from the impulse on (rad).
    pub peak_abs_theta_rad: f64,
    /// Peak |x - x(t_applied)| from the impulse on (m).
    pub peak_abs_x_dev_m: f64,
    /// Time from the impulse until |theta| stays within 10 % of that peak (s), or null when
    /// its window ends outside it.
    pub theta_decay_after_s: Option<f64>,
    /// |theta| at the end of its window (rad).
    pub final_abs_theta_rad: f64,
}

/// A cart set-point step and the response to it.
#[derive(Clone, Debug, Serialize)]
pub struct SetpointReport {
    /// As given.
    #[serde(flatten)]
    pub spec: SetpointStep,
    /// The first sample time at or after `t_s`: from there the samples carry X (s).
    pub t_applied_s: f64,
    /// rms of x - r(t) over the run (m), r(t) the set-point in force (0 before the step):
    /// the cart error of a tracking run.
    pub rms_x_setpoint_err_m: f64,
    /// max |x - r(t)| over the run (m).
    pub max_abs_x_setpoint_err_m: f64,
    /// Overshoot past X after the step, in % of the step X - x(t_applied) (0 if none).
    pub overshoot_pct: f64,
    /// The largest move opposite to the step after it (m; the cart first swings the
    /// pendulum over), 0 if none.
    pub undershoot_m: f64,
    /// Time from the step until |x - X| stays within [`SETTLING_BAND`] (5 %) of the step (s),
    /// or null when its window ends outside it.
    pub settling_after_s: Option<f64>,
    /// x - X at the end of its window (m).
    pub final_x_err_m: f64,
    /// Peak |theta| from the step on (rad).
    pub peak_abs_theta_rad: f64,
}

impl EventsReport {
    /// From the (t, x, theta) of every period run.
    pub fn of(events: &Events, trace: &[[f64; 3]]) -> Self {
        let d = SAMPLE_PERIOD_S;
        let at = |t_s: f64| first_period_at(t_s) as usize;
        // Each event's response is measured from it to the other event, when that comes later,
        // else to the end of the run: a later impulse is not the step's overshoot.
        let (k_dist, k_step) = (
            events.disturbance.map(|q| at(q.t_s)),
            events.setpoint.map(|r| at(r.t_s)),
        );
        let window = |k0: usize, other: Option<usize>| -> &[[f64; 3]] {
            let end = other
                .filter(|&k| k > k0)
                .unwrap_or(usize::MAX)
                .min(trace.len());
            trace.get(k0..end).unwrap_or(&[])
        };
        let disturbance = events.disturbance.map(|q| {
            let k0 = at(q.t_s);
            let after = window(k0, k_step);
            let x0 = after.first().map_or(0.0, |p| p[1]);
            let peak = after.iter().fold(0.0f64, |m, p| m.max(p[2].abs()));
            let dev = after.iter().fold(0.0f64, |m, p| m.max((p[1] - x0).abs()));
            let decay = settled_after(after, |p| p[2].abs() <= 0.1 * peak);
            DisturbanceReport {
                spec: q,
                t_applied_s: k0 as f64 * d,
                pulse_width_s: d,
                peak_abs_theta_rad: peak,
                peak_abs_x_dev_m: dev,
                theta_decay_after_s: decay,
                final_abs_theta_rad: after.last().map_or(f64::NAN, |p| p[2].abs()),
            }
        });
        let setpoint = events.setpoint.map(|r| {
            let k0 = at(r.t_s);
            let n = trace.len().max(1) as f64;
            let err = |k: usize, p: &[f64; 3]| p[1] - events.setpoint_at(k as u32);
            let rms = (trace
                .iter()
                .enumerate()
                .map(|(k, p)| err(k, p).powi(2))
                .sum::<f64>()
                / n)
                .sqrt();
            let max = trace
                .iter()
                .enumerate()
                .fold(0.0f64, |m, (k, p)| m.max(err(k, p).abs()));
            let after = window(k0, k_dist);
            let x0 = after.first().map_or(0.0, |p| p[1]);
            let step = r.x_m - x0;
            let dir = if step < 0.0 { -1.0 } else { 1.0 };
            let past = after
                .iter()
                .fold(0.0f64, |m, p| m.max(dir * (p[1] - r.x_m)));
            let back = after.iter().fold(0.0f64, |m, p| m.max(-dir * (p[1] - x0)));
            let band = SETTLING_BAND * step.abs();
            SetpointReport {
                spec: r,
                t_applied_s: k0 as f64 * d,
                rms_x_setpoint_err_m: rms,
                max_abs_x_setpoint_err_m: max,
                overshoot_pct: if step != 0.0 {
                    100.0 * past / step.abs()
                } else {
                    0.0
                },
                undershoot_m: back,
                settling_after_s: settled_after(after, |p| (p[1] - r.x_m).abs() <= band),
                final_x_err_m: after.last().map_or(f64::NAN, |p| p[1] - r.x_m),
                peak_abs_theta_rad: after.iter().fold(0.0f64, |m, p| m.max(p[2].abs())),
            }
        });
        Self {
            disturbance,
            setpoint,
        }
    }
}

/// The settling band of a set-point step, as a fraction of the step: 5 %. Not 2 %: the
/// encoders' quantisation (1.5 mrad of theta a count) keeps a settled loop in a slow limit
/// cycle of the cart of +-1 to +-5 mm (4 s period; measured after a 0.1 m step, larger with the
/// adaptation), which a 2 mm band would call unsettled forever.
pub const SETTLING_BAND: f64 = 0.05;

impl EventsReport {
    /// Lines for the terminal, one per event.
    pub fn lines(&self) -> Vec<String> {
        let secs =
            |t: Option<f64>| t.map_or("- (not by the end)".to_string(), |t| format!("{t:.2} s"));
        let mut out = Vec::new();
        if let Some(r) = &self.setpoint {
            out.push(format!(
                "set-point {} m at {:.3} s: overshoot {:.1} %, undershoot {:.1} mm, settled \
                 (5 %) after {}, rms x - r {:.4} m, final x - r {:+.2} mm",
                r.spec.x_m,
                r.t_applied_s,
                r.overshoot_pct,
                r.undershoot_m * 1e3,
                secs(r.settling_after_s),
                r.rms_x_setpoint_err_m,
                r.final_x_err_m * 1e3
            ));
        }
        if let Some(q) = &self.disturbance {
            out.push(format!(
                "tip impulse {} N s at {:.3} s: peak |theta| {:.2} deg, cart excursion {:.1} mm, \
                 |theta| within 10 % of its peak after {}",
                q.spec.impulse_ns,
                q.t_applied_s,
                q.peak_abs_theta_rad.to_degrees(),
                q.peak_abs_x_dev_m * 1e3,
                secs(q.theta_decay_after_s)
            ));
        }
        out
    }
}

/// Time from the first entry of `after` until `inside` holds for every entry to the end, or
/// None if the last entry is outside.
fn settled_after(after: &[[f64; 3]], inside: impl Fn(&[f64; 3]) -> bool) -> Option<f64> {
    let t0 = after.first()?[0];
    match after.iter().rposition(|p| !inside(p)) {
        None => Some(0.0),
        Some(i) if i + 1 < after.len() => Some(after[i + 1][0] - t0),
        Some(_) => None,
    }
}
