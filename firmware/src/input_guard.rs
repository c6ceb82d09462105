//! Input guard: refuses samples that would corrupt the controller's state, counts them by cause
//! and tells the controller how many periods went by since the last accepted sample.
//!
//! Time is checked against the **period grid** t_ref + (seq - seq_ref) d of the run, not against
//! the previous sample, so:
//! - one late (or early) sample costs one refusal, and the next on-grid sample is accepted;
//! - a lost frame (seq and t both one period further on) is no fault at all: the sample is on
//!   the grid, and the controller is told that one period went by unseen;
//! - a gap of any length is accepted when the sample lands on the grid; the controller coasts
//!   its estimators over it, or restarts them when it is longer than the hold limit.
//!
//! Checks, in order: the sequence number and time against the last accepted sample (repeat: seq
//! or t not increasing), the time against the grid (jump: off by more than the tolerance), then
//! the values (non-finite, out of range; the cart set-point `cart_setpoint_m` with them: finite and
//! within the y1 range). An off-grid sample becomes a candidate grid: if the
//! next sample lies on the candidate's grid and not on the old one, the timeline itself moved
//! (counted once, as that one jump) and the guard follows it. A sequence number glitched into the
//! future makes the following samples look like repeats; after `hold_limit` of them the guard
//! resynchronises to the incoming timeline (counted as a jump), so no single bad sample can lock
//! the controller out for longer than that.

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
    /// Allowed deviation of a sample's time from its place on the period grid (us).
    pub time_tolerance_us: u64,
    /// Periods without an accepted sample during which the last good command is held; beyond,
    /// the output is zero and the estimators restart from the next good sample.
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
    /// Time off the period grid by more than the tolerance.
    TimeJump,
    /// Time or sequence number not increasing.
    TimeRepeat,
}

/// An accepted sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Accepted {
    /// Periods between the last accepted sample and this one that had no accepted sample
    /// (lost frames and refused samples alike); 0 in the normal case, and on the first sample.
    pub missed: u32,
}

/// A point of the period grid: a sample number and its time (us).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct GridPoint {
    seq: u32,
    t_us: u64,
}

impl GridPoint {
    fn of(s: &SensorSample) -> Self {
        Self {
            seq: s.seq,
            t_us: s.t_us,
        }
    }

    /// Whether `other` is later in both sequence number and time.
    fn is_after(&self, other: &GridPoint) -> bool {
        self.t_us > other.t_us && (self.seq.wrapping_sub(other.seq) as i32) > 0
    }

    /// Whether `s` is later than this point and on the grid through it within `tol_us`.
    fn on_grid(&self, s: &SensorSample, period_us: u64, tol_us: u64) -> bool {
        if !GridPoint::of(s).is_after(self) {
            return false;
        }
        let periods = s.seq.wrapping_sub(self.seq) as u64;
        let expected = self.t_us.wrapping_add(periods.wrapping_mul(period_us));
        s.t_us.abs_diff(expected) <= tol_us
    }
}

/// Guard state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InputGuard {
    /// The grid's reference point.
    grid: Option<GridPoint>,
    /// The last off-grid sample: the grid if the timeline itself moved.
    candidate: Option<GridPoint>,
    /// The last accepted sample.
    last_good: Option<GridPoint>,
    /// The last sample on the grid (accepted, or refused for its values).
    last_seen: Option<GridPoint>,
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
    ) -> Result<Accepted, Fault> {
        match self.classify(cfg, period_us, s) {
            Ok(()) => {
                let missed = self.last_good.map_or(0, |g| {
                    (s.seq.wrapping_sub(g.seq) as i32).saturating_sub(1).max(0) as u32
                });
                self.last_good = Some(GridPoint::of(s));
                self.consecutive = 0;
                Ok(Accepted { missed })
            }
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
                Err(f)
            }
        }
    }

    /// Forgets the timeline: the next sample starts a new grid (after a restart of the run).
    pub fn forget_timeline(&mut self) {
        self.grid = None;
        self.candidate = None;
        self.last_good = None;
        self.last_seen = None;
    }

    fn classify(
        &mut self,
        cfg: &GuardConfig,
        period_us: u64,
        s: &SensorSample,
    ) -> Result<(), Fault> {
        let here = GridPoint::of(s);
        if let Some(seen) = self.last_seen {
            if !here.is_after(&seen) {
                if self.consecutive < cfg.hold_limit {
                    return Err(Fault::TimeRepeat);
                }
                // Still "repeating" after hold_limit refusals: the reference itself was a
                // glitch that lay on the grid (seq and time both in the future); follow this
                // timeline.
                self.forget_timeline();
                self.grid = Some(here);
                self.last_seen = Some(here);
                return Err(Fault::TimeJump);
            }
        }
        let tol = cfg.time_tolerance_us;
        match self.grid {
            None => self.grid = Some(here),
            Some(g) if g.on_grid(s, period_us, tol) => self.candidate = None,
            // The timeline moved at the candidate: follow it.
            Some(_) if self.candidate.is_some_and(|c| c.on_grid(s, period_us, tol)) => {
                self.grid = self.candidate.take();
            }
            Some(_) => {
                // Off the grid: refused, and not a reference for the repeat check (a time
                // glitched into the future must not make the good samples after it repeats).
                self.candidate = Some(here);
                return Err(Fault::TimeJump);
            }
        }
        self.last_seen = Some(here);
        let y = [s.y1_m, s.y2_rad, s.y3_m_s2, s.cart_setpoint_m];
        if !y.iter().all(|v| v.is_finite()) {
            return Err(Fault::NonFinite);
        }
        // The set-point is bounded by the y1 range: a cart position the guard would refuse to
        // measure is no position the controller can be asked to hold.
        if !(s.y1_m.abs() <= cfg.y1_max_m
            && s.y2_rad.abs() <= cfg.y2_max_rad
            && s.y3_m_s2.abs() <= cfg.y3_max_m_s2
            && s.cart_setpoint_m.abs() <= cfg.y1_max_m)
        {
            return Err(Fault::OutOfRange);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const D: u64 = 2000;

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

    const OK: [f32; 3] = [0.0, 0.1, 1.0];
    const MISSED_0: Result<Accepted, Fault> = Ok(Accepted { missed: 0 });

    fn on_grid(seq: u32) -> SensorSample {
        s(seq, seq as u64 * D, OK)
    }

    #[test]
    fn each_fault_is_counted_and_the_next_good_sample_passes() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        assert_eq!(g.check(&cfg, D, &on_grid(0)), MISSED_0);
        assert_eq!(
            g.check(&cfg, D, &s(1, 2000, [f32::NAN, 0.0, 0.0])),
            Err(Fault::NonFinite)
        );
        assert_eq!(g.check(&cfg, D, &on_grid(2)), Ok(Accepted { missed: 1 }));
        assert_eq!(
            g.check(&cfg, D, &s(3, 6000, [0.0, f32::INFINITY, 0.0])),
            Err(Fault::NonFinite)
        );
        assert_eq!(
            g.check(&cfg, D, &s(4, 8000, [0.0, 0.0, 1e6])),
            Err(Fault::OutOfRange)
        );
        assert_eq!(g.check(&cfg, D, &on_grid(5)), Ok(Accepted { missed: 2 }));
        assert_eq!(g.check(&cfg, D, &on_grid(5)), Err(Fault::TimeRepeat));
        assert_eq!(g.check(&cfg, D, &s(6, 10000, OK)), Err(Fault::TimeRepeat));
        assert_eq!(g.check(&cfg, D, &on_grid(6)), MISSED_0);
        assert_eq!(g.consecutive, 0);
        let c = g.counters;
        assert_eq!(
            (c.non_finite, c.out_of_range, c.time_jump, c.time_repeat),
            (2, 1, 0, 2)
        );
        assert_eq!(c.total(), 5);
    }

    /// The cart set-point is a value like the measurements: non-finite or beyond the y1 range
    /// is refused (counted by cause), within it (either sign, up to the bound) accepted.
    #[test]
    fn the_set_point_is_checked_with_the_measurements() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        let with_r = |seq: u32, r: f32| SensorSample {
            cart_setpoint_m: r,
            ..on_grid(seq)
        };
        assert_eq!(g.check(&cfg, D, &with_r(0, 0.2)), MISSED_0);
        assert_eq!(g.check(&cfg, D, &with_r(1, -cfg.y1_max_m)), MISSED_0);
        assert_eq!(
            g.check(&cfg, D, &with_r(2, f32::NAN)),
            Err(Fault::NonFinite)
        );
        assert_eq!(
            g.check(&cfg, D, &with_r(3, f32::NEG_INFINITY)),
            Err(Fault::NonFinite)
        );
        assert_eq!(
            g.check(&cfg, D, &with_r(4, cfg.y1_max_m * 1.001)),
            Err(Fault::OutOfRange)
        );
        assert_eq!(
            g.check(&cfg, D, &with_r(5, 0.0)),
            Ok(Accepted { missed: 3 })
        );
        let c = g.counters;
        assert_eq!((c.non_finite, c.out_of_range), (2, 1));
    }

    /// One late sample is one refusal: the next one, on the grid, is accepted (checked against
    /// the previous sample it would have been a second, early, "jump").
    #[test]
    fn one_late_sample_costs_one_refusal() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        for k in 0..10 {
            assert_eq!(g.check(&cfg, D, &on_grid(k)), MISSED_0);
        }
        assert_eq!(
            g.check(&cfg, D, &s(10, 10 * D + 1500, OK)),
            Err(Fault::TimeJump)
        );
        assert_eq!(g.check(&cfg, D, &on_grid(11)), Ok(Accepted { missed: 1 }));
        assert_eq!(g.check(&cfg, D, &on_grid(12)), MISSED_0);
        assert_eq!(g.counters.total(), 1);
    }

    /// A lost frame is no fault: the next sample is on the grid, one period was missed.
    #[test]
    fn one_lost_frame_is_accepted_as_one_missed_period() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        for k in 0..10 {
            g.check(&cfg, D, &on_grid(k)).unwrap();
        }
        assert_eq!(g.check(&cfg, D, &on_grid(11)), Ok(Accepted { missed: 1 }));
        assert_eq!(g.check(&cfg, D, &on_grid(12)), MISSED_0);
        assert_eq!(g.counters.total(), 0);
    }

    /// Gaps of 20 ms and 1 s with the grid intact: accepted, the missed periods reported.
    #[test]
    fn gaps_on_the_grid_are_accepted_with_their_length() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        g.check(&cfg, D, &on_grid(0)).unwrap();
        assert_eq!(g.check(&cfg, D, &on_grid(10)), Ok(Accepted { missed: 9 }));
        assert_eq!(
            g.check(&cfg, D, &on_grid(510)),
            Ok(Accepted { missed: 499 })
        );
        assert_eq!(g.counters.total(), 0);
    }

    /// The timeline itself moves (the sender's clock stepped 20 ms, seq continuous): one
    /// refusal, then the guard follows the new grid.
    #[test]
    fn a_moved_timeline_costs_one_refusal() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        for k in 0..10 {
            g.check(&cfg, D, &on_grid(k)).unwrap();
        }
        let moved = |k: u32| s(k, k as u64 * D + 20_000, OK);
        assert_eq!(g.check(&cfg, D, &moved(10)), Err(Fault::TimeJump));
        assert_eq!(g.check(&cfg, D, &moved(11)), Ok(Accepted { missed: 1 }));
        for k in 12..20 {
            assert_eq!(g.check(&cfg, D, &moved(k)), MISSED_0);
        }
        assert_eq!(g.counters.time_jump, 1);
        assert_eq!(g.counters.total(), 1);
    }

    #[test]
    fn a_time_or_sequence_number_glitched_into_the_future_costs_one_refusal() {
        let cfg = GuardConfig::default();
        for glitch in [s(1, u64::MAX, OK), s(1_000_000, 2000, OK)] {
            let mut g = InputGuard::default();
            assert_eq!(g.check(&cfg, D, &on_grid(0)), MISSED_0);
            assert_eq!(g.check(&cfg, D, &glitch), Err(Fault::TimeJump));
            assert_eq!(g.check(&cfg, D, &on_grid(2)), Ok(Accepted { missed: 1 }));
            assert_eq!(g.counters.total(), 1);
        }
    }

    /// A duplicate of a late sample does not move the grid.
    #[test]
    fn a_repeated_late_sample_does_not_move_the_grid() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        for k in 0..5 {
            g.check(&cfg, D, &on_grid(k)).unwrap();
        }
        let late = s(5, 5 * D + 900, OK);
        assert_eq!(g.check(&cfg, D, &late), Err(Fault::TimeJump));
        assert_eq!(g.check(&cfg, D, &late), Err(Fault::TimeJump));
        assert_eq!(g.check(&cfg, D, &on_grid(6)), Ok(Accepted { missed: 1 }));
    }

    /// A glitch that lies on the grid in the future (seq and time both far ahead) is accepted;
    /// the good samples after it look like repeats until hold_limit refusals, then the guard
    /// follows them.
    #[test]
    fn a_future_glitch_on_the_grid_locks_out_at_most_hold_limit_samples() {
        let cfg = GuardConfig::default();
        let mut g = InputGuard::default();
        assert_eq!(g.check(&cfg, D, &on_grid(0)), MISSED_0);
        assert_eq!(
            g.check(&cfg, D, &on_grid(100_000)),
            Ok(Accepted { missed: 99_999 })
        );
        let mut k = 2;
        while g.check(&cfg, D, &on_grid(k)).is_err() {
            k += 1;
            assert!(k < 2 + cfg.hold_limit + 2, "locked out");
        }
        assert_eq!(g.counters.time_repeat, cfg.hold_limit);
        assert_eq!(g.counters.time_jump, 1);
        assert_eq!(g.check(&cfg, D, &on_grid(k + 1)), MISSED_0);
    }
}
