//! Runtime settings: the checks that keep a configuration from switching the safety off, and the
//! conversion between [`Config`] and the link's [`ControllerSettings`] (both directions live
//! here, so the firmware and the host agree on every code).
//!
//! A limit must be a positive finite number: `clamp(v, NaN)` would pass `v` unclamped and a
//! negative limit would flip the output's sign. The hold limit is bounded, so that a refused
//! stream can never hold a stale command for longer than [`MAX_HOLD_LIMIT`] periods, and the
//! time tolerance is below half a period, so that the period grid stays unambiguous. On a board,
//! no output limit may exceed what its output stage delivers ([`within_full_scale`]): a limit
//! above it would clip in the hardware while the controller, and the estimator it feeds with
//! the applied u1, believe in a command the board never delivered.

use crate::config::{AntiWindup, Config};
use crate::error_observer::ObserverVariant;
use crate::input_guard::GuardConfig;
use fip_shared::frame::{settings_flags, ControllerSettings, OutputFullScale};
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
    /// An output limit above the board's full scale (the limit; the full scale is the board's
    /// `Hello`).
    AboveFullScale(Limit),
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
    /// flags, 10 the u1 limit above the board's full scale, 11 the u2 limit above it.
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
            SettingsError::AboveFullScale(Limit::U1) => 10,
            SettingsError::AboveFullScale(_) => 11,
        }
    }

    /// What the code of [`SettingsError::code`] means, for the host's messages (`None` for 0
    /// and for a code no refusal has).
    pub const fn describe(code: u32) -> Option<&'static str> {
        Some(match code {
            1 => "the u1 limit is not a positive finite number",
            2 => "the u2 limit is not a positive finite number",
            3 => "the y1 limit is not a positive finite number",
            4 => "the y2 limit is not a positive finite number",
            5 => "the y3 limit is not a positive finite number",
            6 => "the time tolerance is half a period or more",
            7 => "the hold limit is above 250 periods",
            8 => "the observer code is unknown",
            9 => "unknown settings flags",
            10 => "the u1 limit is above the board's full scale",
            11 => "the u2 limit is above the board's full scale",
            _ => return None,
        })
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
            SettingsError::AboveFullScale(l) => {
                write!(f, "{l:?} limit is above the board's full scale")
            }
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

/// Checks `config`'s output limits against the board's full scale `fs` (see the module
/// comment): a limit equal to it is accepted, one above it refused.
pub fn within_full_scale(config: &Config, fs: &OutputFullScale) -> Result<(), SettingsError> {
    // Anything but "at most the full scale" is refused: a NaN too (validate refuses it first
    // anyway).
    let within = |limit: f32, full: f32| matches!(limit.partial_cmp(&full), Some(o) if o.is_le());
    if !within(config.u1_max_v, fs.u1_v) {
        return Err(SettingsError::AboveFullScale(Limit::U1));
    }
    if !within(config.u2_max_n, fs.u2_n) {
        return Err(SettingsError::AboveFullScale(Limit::U2));
    }
    Ok(())
}

/// The default configuration of a board whose output stage delivers `fs`: the controller's
/// defaults with each output limit no higher than the full scale.
pub fn default_for(fs: &OutputFullScale) -> Config {
    let d = Config::default();
    Config {
        u1_max_v: d.u1_max_v.min(fs.u1_v),
        u2_max_n: d.u2_max_n.min(fs.u2_n),
        ..d
    }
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

    #[test]
    fn a_limit_above_the_full_scale_is_refused_naming_it_and_the_full_scale_itself_passes() {
        let fs = OutputFullScale {
            u1_v: 10.0,
            u2_n: 1.0,
        };
        let at = default_for(&fs);
        assert_eq!((at.u1_max_v, at.u2_max_n), (10.0, 1.0));
        assert_eq!(within_full_scale(&at, &fs), Ok(()));
        let e = within_full_scale(
            &Config {
                u1_max_v: 1e30,
                ..at
            },
            &fs,
        )
        .unwrap_err();
        assert_eq!(e, SettingsError::AboveFullScale(Limit::U1));
        assert_eq!(e.code(), 10);
        assert_eq!(
            SettingsError::describe(e.code()),
            Some("the u1 limit is above the board's full scale")
        );
        let just_above = Config {
            u2_max_n: f32::from_bits(1.0f32.to_bits() + 1),
            ..at
        };
        assert_eq!(
            within_full_scale(&just_above, &fs).map_err(|e| e.code()),
            Err(11)
        );
        // No output stage: nothing is above it.
        let none = OutputFullScale::NONE;
        assert_eq!(default_for(&none), Config::default());
        assert_eq!(within_full_scale(&Config::default(), &none), Ok(()));
        // Every refusal has a description, and 0 (accepted) has none.
        assert_eq!(SettingsError::describe(0), None);
        assert!((1..=11).all(|c| SettingsError::describe(c).is_some()));
    }
}
