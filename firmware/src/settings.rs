//! The link's [`ControllerSettings`] turned into the controller's [`Config`]: one place for the
//! conversion, used by every board's link service.

use crate::controller::AntiWindup;
use crate::{Config, GuardConfig, ObserverVariant};
use fip_shared::frame::{settings_flags, ControllerSettings};

/// The controller configuration the host's settings describe (an unknown observer code falls
/// back to the default observer).
pub fn config_from_settings(s: &ControllerSettings) -> Config {
    let observer = match s.observer {
        1 => ObserverVariant::Printed,
        _ => ObserverVariant::Fixed,
    };
    Config {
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
    }
}

/// The settings that describe `c` (the inverse of [`config_from_settings`]).
pub fn settings_of(c: &Config) -> ControllerSettings {
    ControllerSettings {
        u1_max_v: c.u1_max_v,
        u2_max_n: c.u2_max_n,
        observer: match c.observer {
            ObserverVariant::Fixed => 0,
            ObserverVariant::Printed => 1,
        },
        y1_max_m: c.guard.y1_max_m,
        y2_max_rad: c.guard.y2_max_rad,
        y3_max_m_s2: c.guard.y3_max_m_s2,
        time_tolerance_us: c.guard.time_tolerance_us,
        hold_limit: c.guard.hold_limit,
        flags: match c.anti_windup {
            AntiWindup::Off => 0,
            AntiWindup::Freeze => settings_flags::FREEZE_ADAPTATION_ON_SATURATION,
        } | if c.lqg_sees_applied_u1 {
            settings_flags::LQG_SEES_APPLIED_U1
        } else {
            0
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_round_trip() {
        let mut c = Config {
            u1_max_v: 10.0,
            observer: ObserverVariant::Printed,
            anti_windup: AntiWindup::Freeze,
            lqg_sees_applied_u1: false,
            ..Config::default()
        };
        c.guard.hold_limit = 3;
        assert_eq!(config_from_settings(&settings_of(&c)), c);
        assert_eq!(
            config_from_settings(&settings_of(&Config::default())),
            Config::default()
        );
    }
}
