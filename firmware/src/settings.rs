//! Runtime settings: the checks that keep a configuration from switching the safety off, and the
//! conversion between [`Config`] and the link's [`ControllerSettings`] (both directions live
//! here, so the firmware and the host agree on every code).
//!
//! A limit must be a positive finite number: `clamp(v, NaN)` would pass `v` unclamped and a
//! negative limit would flip the output's sign. The hold limit is bounded, so that a refused
//! stream can never hold a stale command for longer than [`MAX_HOLD_LIMIT`] periods, and the
//! time tolerance is below half a period, so that the period grid stays unambiguous.

use crate::controller::{AntiWindup, Config};
use crate::error_observer::ObserverVariant;
use crate::input_guard::GuardConfig;
use fip_shared::frame::{settings_flags, ControllerSettings};
use fip_shared::SAMPLE_PERIOD_US;

/// The longest hold a configuration may ask for: 250 periods (0.5 s at 500 Hz).
pub const MAX_HOLD_LIMIT: u32 = 250;

/// The widest measurement ranges a configuration may set for the input guard (|y1| in m, |y2|
/// in rad, |y3| in m/s^2): 25 times the track's half-length, half a turn, 20 times the default
/// acceleration range. A wider range would let samples through whose values overflow the
/// estimators' f32 arithmetic (an angle of 3e38 rad made the reference model's y3 infinite): it
/// would switch the range check off.
pub const MAX_RANGE: [f32; 3] = [10.0, core::f32::consts::PI, 1.0e5];

/// Why a configuration was refused (the controller keeps the one it had).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SettingsError {
    /// A limit is NaN, infinite, zero or negative.
    BadLimit(Limit),
    /// The time tolerance is half a period or more (us).
    TimeTolerance(u64),
    /// The hold limit is above [`MAX_HOLD_LIMIT`].
    HoldLimit(u32),
    /// An observer code no variant has.
    UnknownObserver(u32),
    /// Flag bits no setting has.
    UnknownFlags(u32),
}

/// The limits a configuration sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Limit {
    /// |u1| (V).
    U1,
    /// |u2| (N).
    U2,
    /// |y1| (m).
    Y1,
    /// |y2| (rad).
    Y2,
    /// |y3| (m/s^2).
    Y3,
}

impl SettingsError {
    /// The refusal's code on the wire (`ConfigAck::refused`; 0 means accepted): 1-5 a bad limit
    /// (u1, u2, y1, y2, y3), 6 the time tolerance, 7 the hold limit, 8 the observer code, 9 the
    /// flags.
    pub const fn code(&self) -> u32 {
        match self {
            SettingsError::BadLimit(Limit::U1) => 1,
            SettingsError::BadLimit(Limit::U2) => 2,
            SettingsError::BadLimit(Limit::Y1) => 3,
            SettingsError::BadLimit(Limit::Y2) => 4,
            SettingsError::BadLimit(Limit::Y3) => 5,
            SettingsError::TimeTolerance(_) => 6,
            SettingsError::HoldLimit(_) => 7,
            SettingsError::UnknownObserver(_) => 8,
            SettingsError::UnknownFlags(_) => 9,
        }
    }
}

impl core::fmt::Display for SettingsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SettingsError::BadLimit(l) => write!(
                f,
                "{l:?} limit must be a positive finite number (a range at most {:?}, {:?}, {:?} \
                 for y1, y2, y3)",
                MAX_RANGE[0], MAX_RANGE[1], MAX_RANGE[2]
            ),
            SettingsError::TimeTolerance(t) => write!(
                f,
                "time tolerance {t} us must be below half the period ({} us)",
                SAMPLE_PERIOD_US / 2
            ),
            SettingsError::HoldLimit(h) => {
                write!(f, "hold limit {h} is above {MAX_HOLD_LIMIT} periods")
            }
            SettingsError::UnknownObserver(c) => write!(f, "unknown observer code {c}"),
            SettingsError::UnknownFlags(b) => write!(f, "unknown settings flags {b:#x}"),
        }
    }
}

/// Checks `config`: every limit positive and finite, the guard's ranges at most [`MAX_RANGE`],
/// the tolerance below half a period, the hold limit at most [`MAX_HOLD_LIMIT`].
pub fn validate(config: &Config) -> Result<(), SettingsError> {
    let g = &config.guard;
    for (v, limit) in [
        (config.u1_max_v, Limit::U1),
        (config.u2_max_n, Limit::U2),
        (g.y1_max_m, Limit::Y1),
        (g.y2_max_rad, Limit::Y2),
        (g.y3_max_m_s2, Limit::Y3),
    ] {
        // `!(v > 0)` is true for NaN too.
        if !(v > 0.0 && v.is_finite()) {
            return Err(SettingsError::BadLimit(limit));
        }
    }
    for (v, max, limit) in [
        (g.y1_max_m, MAX_RANGE[0], Limit::Y1),
        (g.y2_max_rad, MAX_RANGE[1], Limit::Y2),
        (g.y3_max_m_s2, MAX_RANGE[2], Limit::Y3),
    ] {
        if v > max {
            return Err(SettingsError::BadLimit(limit));
        }
    }
    if g.time_tolerance_us >= SAMPLE_PERIOD_US / 2 {
        return Err(SettingsError::TimeTolerance(g.time_tolerance_us));
    }
    if g.hold_limit > MAX_HOLD_LIMIT {
        return Err(SettingsError::HoldLimit(g.hold_limit));
    }
    Ok(())
}

/// The observer's wire code.
pub const fn observer_code(v: ObserverVariant) -> u32 {
    match v {
        ObserverVariant::Fixed => 0,
        ObserverVariant::Printed => 1,
    }
}

/// The link's form of `config`.
pub fn settings_of(config: &Config) -> ControllerSettings {
    let g = &config.guard;
    let mut flags = 0;
    if config.anti_windup == AntiWindup::Freeze {
        flags |= settings_flags::FREEZE_ADAPTATION_ON_SATURATION;
    }
    if config.lqg_sees_applied_u1 {
        flags |= settings_flags::LQG_SEES_APPLIED_U1;
    }
    if config.coast_unmeasured {
        flags |= settings_flags::COAST_UNMEASURED;
    }
    ControllerSettings {
        u1_max_v: config.u1_max_v,
        u2_max_n: config.u2_max_n,
        observer: observer_code(config.observer),
        y1_max_m: g.y1_max_m,
        y2_max_rad: g.y2_max_rad,
        y3_max_m_s2: g.y3_max_m_s2,
        time_tolerance_us: g.time_tolerance_us,
        hold_limit: g.hold_limit,
        flags,
    }
}

/// The configuration the link's `s` asks for, checked by [`validate`]; unknown codes refused.
pub fn config_from_settings(s: &ControllerSettings) -> Result<Config, SettingsError> {
    let observer = match s.observer {
        0 => ObserverVariant::Fixed,
        1 => ObserverVariant::Printed,
        c => return Err(SettingsError::UnknownObserver(c)),
    };
    let known = settings_flags::FREEZE_ADAPTATION_ON_SATURATION
        | settings_flags::LQG_SEES_APPLIED_U1
        | settings_flags::COAST_UNMEASURED;
    if s.flags & !known != 0 {
        return Err(SettingsError::UnknownFlags(s.flags & !known));
    }
    let config = Config {
        u1_max_v: s.u1_max_v,
        u2_max_n: s.u2_max_n,
        observer,
        guard: GuardConfig {
            y1_max_m: s.y1_max_m,
            y2_max_rad: s.y2_max_rad,
            y3_max_m_s2: s.y3_max_m_s2,
            time_tolerance_us: s.time_tolerance_us,
            hold_limit: s.hold_limit,
        },
        anti_windup: if s.flags & settings_flags::FREEZE_ADAPTATION_ON_SATURATION != 0 {
            AntiWindup::Freeze
        } else {
            AntiWindup::Off
        },
        lqg_sees_applied_u1: s.flags & settings_flags::LQG_SEES_APPLIED_U1 != 0,
        coast_unmeasured: s.flags & settings_flags::COAST_UNMEASURED != 0,
    };
    validate(&config)?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid_and_round_trips() {
        let c = Config::default();
        assert_eq!(validate(&c), Ok(()));
        assert_eq!(config_from_settings(&settings_of(&c)), Ok(c));
        let other = Config {
            u1_max_v: 10.0,
            observer: ObserverVariant::Printed,
            anti_windup: AntiWindup::Freeze,
            lqg_sees_applied_u1: false,
            coast_unmeasured: false,
            ..c
        };
        assert_eq!(config_from_settings(&settings_of(&other)), Ok(other));
    }

    #[test]
    fn each_bad_setting_is_refused_by_name() {
        let ok = settings_of(&Config::default());
        let cases: [(ControllerSettings, SettingsError); 12] = [
            (
                ControllerSettings {
                    u1_max_v: f32::NAN,
                    ..ok
                },
                SettingsError::BadLimit(Limit::U1),
            ),
            (
                ControllerSettings {
                    u1_max_v: -10.0,
                    ..ok
                },
                SettingsError::BadLimit(Limit::U1),
            ),
            (
                ControllerSettings {
                    u1_max_v: 0.0,
                    ..ok
                },
                SettingsError::BadLimit(Limit::U1),
            ),
            (
                ControllerSettings {
                    u2_max_n: f32::INFINITY,
                    ..ok
                },
                SettingsError::BadLimit(Limit::U2),
            ),
            (
                ControllerSettings {
                    u2_max_n: -0.0,
                    ..ok
                },
                SettingsError::BadLimit(Limit::U2),
            ),
            (
                ControllerSettings {
                    y1_max_m: f32::NAN,
                    ..ok
                },
                SettingsError::BadLimit(Limit::Y1),
            ),
            (
                ControllerSettings {
                    y2_max_rad: -1.0,
                    ..ok
                },
                SettingsError::BadLimit(Limit::Y2),
            ),
            (
                ControllerSettings {
                    y3_max_m_s2: 0.0,
                    ..ok
                },
                SettingsError::BadLimit(Limit::Y3),
            ),
            (
                ControllerSettings {
                    time_tolerance_us: 1000,
                    ..ok
                },
                SettingsError::TimeTolerance(1000),
            ),
            (
                ControllerSettings {
                    hold_limit: u32::MAX,
                    ..ok
                },
                SettingsError::HoldLimit(u32::MAX),
            ),
            (
                ControllerSettings { observer: 2, ..ok },
                SettingsError::UnknownObserver(2),
            ),
            (
                ControllerSettings {
                    flags: 1 << 7,
                    ..ok
                },
                SettingsError::UnknownFlags(1 << 7),
            ),
        ];
        for (s, why) in cases {
            assert_eq!(config_from_settings(&s), Err(why), "{s:?}");
        }
        let edge = ControllerSettings {
            time_tolerance_us: 999,
            hold_limit: MAX_HOLD_LIMIT,
            ..ok
        };
        assert!(config_from_settings(&edge).is_ok());
    }
}
