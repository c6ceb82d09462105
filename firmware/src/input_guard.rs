//! Input guard: refuses samples that would corrupt the controller's state, counts them by cause
//! and lets the controller hold a safe output until good samples return.
//!
//! Checks, in order: the time stamp and sequence number against the last accepted-time sample
//! (repeat: t or seq not increasing; jump: the step differs from the period by more than the
//! tolerance), then the values (non-finite, out of the configured range). A repeated sample does
//! not move the time reference; a jumped or bad-valued one does (its time is the new timeline),
//! so one bad sample costs one period and the next on-time sample is accepted again. A time
//! stamp glitched into the future makes the following samples look like repeats; after
//! `hold_limit` of them the guard resynchronises to the incoming timeline (counted as a jump),
//! so no single bad time stamp can lock the controller out for longer than that.

use fip_shared::{FaultCounters, SensorSample};

/// Limits of plausible samples (runtime configuration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GuardConfig {
    /// |y1| above this (m) is out of range (the track is +-0.407 m).
    pub y1_max_m: f32,
    /// |y2| above this (rad) is out of range.
    pub y2_max_rad: f32,
    /// |y3| above this (m/s^2) is out of range.
    pub y3_max_m_s2: f32,
    /// Allowed deviation of the sample-to-sample time from the period (us).
    pub time_tolerance_us: u64,
    /// Consecutive refused samples during which the last good command is held; beyond, the
    /// output is zero and the estimators restart from the next good sample.
    pub hold_limit: u32,
}

impl Default for GuardConfig {
    fn default() -> Self {
        Self {
            y1_max_m: 1.0,
            y2_max_rad: 1.6,
            y3_max_m_s2: 5000.0,
            time_tolerance_us: 500,
            hold_limit: 25,
        }
    }
}

/// Why a sample was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// NaN or infinite measurement.
    NonFinite,
    /// Measurement outside its range.
    OutOfRange,
    /// Time step longer or shorter than the period allows.
    TimeJump,
    /// Time or sequence number not increasing.
    TimeRepeat,
}

/// Guard state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InputGuard {
    last: Option<(u64, u32)>,
    /// Counters by cause.
    pub counters: FaultCounters,
    /// Refused samples in a row.
    pub consecutive: u32,
}

impl InputGuard {
    /// Checks `s` (period `period_us`), counting a fault.
    pub fn check(
        &mut self,
        cfg: &GuardConfig,
        period_us: u64,
        s: &SensorSample,
    ) -> Result<(), Fault> {
        let r = self.classify(cfg, period_us, s);
        match r {
            Ok(()) => self.consecutive = 0,
            Err(f) => {
                self.consecutive = self.consecutive.saturating_add(1);
                let c = &mut self.counters;
                let n = match f {
                    Fault::NonFinite => &mut c.non_finite,
                    Fault::OutOfRange => &mut c.out_of_range,
                    Fault::TimeJump => &mut c.time_jump,
                    Fault::TimeRepeat => &mut c.time_repeat,
                };
                *n = n.wrapping_add(1);
            }
        }
        r
    }

    fn classify(
        &mut self,
        cfg: &GuardConfig,
        period_us: u64,
        s: &SensorSample,
    ) -> Result<(), Fault> {
        if let Some((t, seq)) = self.last {
            if s.t_us <= t || (s.seq.wrapping_sub(seq) as i32) <= 0 {
                if self.consecutive < cfg.hold_limit {
                    return Err(Fault::TimeRepeat);
                }
                // Still "repeating" after hold_limit refusals: the reference itself was a
                // glitch (a time stamp in the future); resynchronise to this sample's timeline.
                self.last = Some((s.t_us, s.seq));
                return Err(Fault::TimeJump);
            }
            self.last = Some((s.t_us, s.seq));
            if (s.t_us - t).abs_diff(period_us) > cfg.time_tolerance_us {
                return Err(Fault::TimeJump);
            }
        } else {
            self.last = Some((s.t_us, s.seq));
        }
        let y = [s.y1_m, s.y2_rad, s.y3_m_s2];
        if !y.iter().all(|v| v.is_finite()) {
            return Err(Fault::NonFinite);
        }
        if !(s.y1_m.abs() <= cfg.y1_max_m
            && s.y2_rad.abs() <= cfg.y2_max_rad
            && s.y3_m_s2.abs() <= cfg.y3_max_m_s2)
        {
            return Err(Fault::OutOfRange);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(seq: u32, t_us: u64, y: [f32; 3]) -> SensorSample {
        SensorSample {
            seq,
            t_us,
            y1_m: y[0],
            y2_rad: y[1],
            y3_m_s2: y[2],
            ..Default::default()
        }
    }

    #[test]
    fn each_fault_is_counted_and_the_next_good_sample_passes() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        let ok = [0.0, 0.1, 1.0];
        assert_eq!(g.check(&cfg, 2000, &s(0, 0, ok)), Ok(()));
        assert_eq!(
            g.check(&cfg, 2000, &s(1, 2000, [f32::NAN, 0.0, 0.0])),
            Err(Fault::NonFinite)
        );
        assert_eq!(g.check(&cfg, 2000, &s(2, 4000, ok)), Ok(()));
        assert_eq!(
            g.check(&cfg, 2000, &s(3, 6000, [0.0, f32::INFINITY, 0.0])),
            Err(Fault::NonFinite)
        );
        assert_eq!(
            g.check(&cfg, 2000, &s(4, 8000, [0.0, 0.0, 1e6])),
            Err(Fault::OutOfRange)
        );
        assert_eq!(g.check(&cfg, 2000, &s(5, 10000, ok)), Ok(()));
        assert_eq!(
            g.check(&cfg, 2000, &s(5, 10000, ok)),
            Err(Fault::TimeRepeat)
        );
        assert_eq!(
            g.check(&cfg, 2000, &s(6, 10000, ok)),
            Err(Fault::TimeRepeat)
        );
        assert_eq!(g.check(&cfg, 2000, &s(6, 12000, ok)), Ok(()));
        assert_eq!(g.check(&cfg, 2000, &s(7, 50000, ok)), Err(Fault::TimeJump));
        assert_eq!(g.check(&cfg, 2000, &s(8, 52000, ok)), Ok(()));
        assert_eq!(g.consecutive, 0);
        let c = g.counters;
        assert_eq!(
            (c.non_finite, c.out_of_range, c.time_jump, c.time_repeat),
            (2, 1, 1, 2)
        );
        assert_eq!(c.total(), 6);
    }

    #[test]
    fn a_future_glitch_locks_out_at_most_hold_limit_samples() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        let ok = [0.0, 0.1, 1.0];
        assert_eq!(g.check(&cfg, 2000, &s(0, 0, ok)), Ok(()));
        assert_eq!(
            g.check(&cfg, 2000, &s(1, u64::MAX, ok)),
            Err(Fault::TimeJump)
        );
        let mut k = 2;
        while g.check(&cfg, 2000, &s(k, k as u64 * 2000, ok)).is_err() {
            k += 1;
            assert!(k < 2 + cfg.hold_limit + 2, "locked out");
        }
        assert_eq!(g.counters.time_repeat, cfg.hold_limit - 1);
    }
}
