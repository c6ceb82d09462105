//! Run metrics: errors against the reference model, peaks, and the divergence rule.

use serde::Serialize;

/// When a run counts as diverged. Three ways, because the LQG-only loop on the flexible plant
/// does not simply fall: it saturates into a bounded limit cycle of the beam near 50 Hz with the
/// pendulum still up, which a rule on |theta| alone would miss.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DivergenceRule {
    /// The pendulum has fallen: |theta| beyond this (rad).
    pub max_abs_theta_rad: f64,
    /// The cart is at the end of the track: |x| beyond this (m).
    pub track_half_m: f64,
    /// A hard limit cycle: the rms of y3 over the last `window_s` beyond this (m/s^2) ...
    pub limit_cycle_rms_y3_m_s2: f64,
    /// ... over a window this long (s) ...
    pub window_s: f64,
    /// ... lying wholly after this settling time (s): the first flexible transient of a
    /// 10 degree start is allowed to be violent.
    pub settle_s: f64,
}

impl DivergenceRule {
    /// 45 degrees, the track ends, and 20 m/s^2 rms of tip acceleration over any 0.5 s after
    /// the first second (a settled loop from 10 degrees stays far below that).
    pub fn new(track_half_m: f64) -> Self {
        Self {
            max_abs_theta_rad: 45f64.to_radians(),
            track_half_m,
            limit_cycle_rms_y3_m_s2: 20.0,
            window_s: 0.5,
            settle_s: 1.0,
        }
    }
}

/// Why a run diverged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Divergence {
    /// |theta| beyond the limit.
    Fell,
    /// |x| beyond the track.
    TrackEnd,
    /// Sustained tip vibration beyond the limit.
    LimitCycle,
    /// The state is no longer finite.
    NonFinite,
}

/// What one period contributes to the metrics.
#[derive(Clone, Copy, Debug, Default)]
pub struct PeriodValues {
    /// Time (s).
    pub t_s: f64,
    /// True cart position (m).
    pub x_m: f64,
    /// True angle (rad).
    pub theta_rad: f64,
    /// Reference model position (m).
    pub x_ref_m: f64,
    /// Reference model angle (rad).
    pub theta_ref_rad: f64,
    /// Tip acceleration along b2 (m/s^2).
    pub y3_m_s2: f64,
    /// Applied u1 (V).
    pub u1_v: f64,
    /// Applied u2 (N).
    pub u2_n: f64,
}

/// Running metrics of one run; allocation-free per period apart from the y3 window.
#[derive(Clone, Debug)]
pub struct Metrics {
    rule: DivergenceRule,
    n: u64,
    sum_x_err2: f64,
    sum_theta_err2: f64,
    sum_y3_2: f64,
    max_abs_theta: f64,
    max_abs_u1: f64,
    max_abs_u2: f64,
    window: std::collections::VecDeque<f64>,
    window_sum: f64,
    window_len: usize,
    diverged: Option<(Divergence, f64)>,
}

/// The metrics of a finished run, as `summary.json` holds them.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Whether the run diverged (see `divergence_rule`).
    pub diverged: bool,
    /// When (s), or null.
    pub diverged_at_s: Option<f64>,
    /// How, or null.
    pub divergence: Option<Divergence>,
    /// rms of x - x_ref (m).
    pub rms_x_err_m: f64,
    /// rms of theta - theta_ref (rad).
    pub rms_theta_err_rad: f64,
    /// rms of the tip acceleration (m/s^2).
    pub rms_y3_m_s2: f64,
    /// Peak |theta| (rad).
    pub max_abs_theta_rad: f64,
    /// Peak |u1| (V).
    pub max_abs_u1_v: f64,
    /// Peak |u2| (N).
    pub max_abs_u2_n: f64,
    /// The rule applied.
    pub divergence_rule: DivergenceRule,
}

impl Metrics {
    /// Empty metrics for periods of `period_s`.
    pub fn new(rule: DivergenceRule, period_s: f64) -> Self {
        let window_len = (rule.window_s / period_s).round().max(1.0) as usize;
        Self {
            rule,
            n: 0,
            sum_x_err2: 0.0,
            sum_theta_err2: 0.0,
            sum_y3_2: 0.0,
            max_abs_theta: 0.0,
            max_abs_u1: 0.0,
            max_abs_u2: 0.0,
            window: std::collections::VecDeque::with_capacity(window_len + 1),
            window_sum: 0.0,
            window_len,
            diverged: None,
        }
    }

    /// Adds one period; returns the divergence if this period is the first diverged one.
    pub fn add(&mut self, v: &PeriodValues) -> Option<Divergence> {
        self.n += 1;
        self.sum_x_err2 += (v.x_m - v.x_ref_m).powi(2);
        self.sum_theta_err2 += (v.theta_rad - v.theta_ref_rad).powi(2);
        self.sum_y3_2 += v.y3_m_s2 * v.y3_m_s2;
        self.max_abs_theta = self.max_abs_theta.max(v.theta_rad.abs());
        self.max_abs_u1 = self.max_abs_u1.max(v.u1_v.abs());
        self.max_abs_u2 = self.max_abs_u2.max(v.u2_n.abs());

        let y3_2 = v.y3_m_s2 * v.y3_m_s2;
        self.window.push_back(y3_2);
        self.window_sum += y3_2;
        if self.window.len() > self.window_len {
            self.window_sum -= self.window.pop_front().unwrap_or(0.0);
        }
        if self.diverged.is_some() {
            return None;
        }
        let window_rms = (self.window_sum.max(0.0) / self.window_len as f64).sqrt();
        let how = if ![v.x_m, v.theta_rad, v.y3_m_s2]
            .iter()
            .all(|x| x.is_finite())
        {
            Some(Divergence::NonFinite)
        } else if v.theta_rad.abs() > self.rule.max_abs_theta_rad {
            Some(Divergence::Fell)
        } else if v.x_m.abs() > self.rule.track_half_m {
            Some(Divergence::TrackEnd)
        } else if v.t_s >= self.rule.settle_s + self.rule.window_s - 1e-9
            && window_rms > self.rule.limit_cycle_rms_y3_m_s2
        {
            Some(Divergence::LimitCycle)
        } else {
            None
        };
        if let Some(h) = how {
            self.diverged = Some((h, v.t_s));
        }
        how
    }

    /// The metrics so far.
    pub fn report(&self) -> Report {
        let n = self.n.max(1) as f64;
        Report {
            diverged: self.diverged.is_some(),
            diverged_at_s: self.diverged.map(|d| d.1),
            divergence: self.diverged.map(|d| d.0),
            rms_x_err_m: (self.sum_x_err2 / n).sqrt(),
            rms_theta_err_rad: (self.sum_theta_err2 / n).sqrt(),
            rms_y3_m_s2: (self.sum_y3_2 / n).sqrt(),
            max_abs_theta_rad: self.max_abs_theta,
            max_abs_u1_v: self.max_abs_u1,
            max_abs_u2_n: self.max_abs_u2,
            divergence_rule: self.rule,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn period(t_s: f64, theta: f64, y3: f64) -> PeriodValues {
        PeriodValues {
            t_s,
            theta_rad: theta,
            y3_m_s2: y3,
            ..Default::default()
        }
    }

    #[test]
    fn rms_of_a_constant_error() {
        let mut m = Metrics::new(DivergenceRule::new(0.4), 0.002);
        for k in 0..100 {
            m.add(&PeriodValues {
                t_s: k as f64 * 0.002,
                x_m: 0.1,
                ..Default::default()
            });
        }
        let r = m.report();
        assert!((r.rms_x_err_m - 0.1).abs() < 1e-15);
        assert!(!r.diverged);
    }

    #[test]
    fn a_fall_and_a_limit_cycle_are_caught() {
        let mut m = Metrics::new(DivergenceRule::new(0.4), 0.002);
        assert_eq!(m.add(&period(0.0, 1.0, 0.0)), Some(Divergence::Fell));
        assert_eq!(m.report().diverged_at_s, Some(0.0));

        let mut m = Metrics::new(DivergenceRule::new(0.4), 0.002);
        let mut caught = None;
        for k in 0..1000 {
            let t = k as f64 * 0.002;
            let y3 = 30.0 * (2.0 * std::f64::consts::PI * 50.0 * t).sin().signum();
            if let Some(d) = m.add(&period(t, 0.01, y3)) {
                caught = Some((d, t));
            }
        }
        let (d, t) = caught.expect("a 30 m/s^2 square wave is a limit cycle");
        assert_eq!(d, Divergence::LimitCycle);
        assert!(
            (t - 1.5).abs() < 1e-9,
            "caught at the first window after settling: {t}"
        );
    }

    #[test]
    fn a_short_transient_is_not_a_limit_cycle() {
        let mut m = Metrics::new(DivergenceRule::new(0.4), 0.002);
        for k in 0..2000 {
            let t = k as f64 * 0.002;
            let y3 = if t < 0.9 { 60.0 } else { 1.0 };
            assert_eq!(m.add(&period(t, 0.01, y3)), None, "t = {t}");
        }
    }
}
