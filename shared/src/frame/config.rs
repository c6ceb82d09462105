//! The `Config` and `ConfigAck` kinds: the controller's runtime configuration as the link
//! carries it ([`ControllerSettings`], its [`settings_flags`]), who sets the pace
//! ([`LinkMode`]), and their payloads.

use super::fields::{Reader, Writer};
use super::{FrameError, Message};

/// The controller's runtime configuration as the link carries it (mirrors
/// `fip_firmware::Config`; the firmware and the host convert to and from it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ControllerSettings {
    /// |u1| limit (V).
    pub u1_max_v: f32,
    /// |u2| limit (N).
    pub u2_max_n: f32,
    /// Error observer variant: 0 fixed, 1 as printed.
    pub observer: u32,
    /// Input guard: |y1| limit (m).
    pub y1_max_m: f32,
    /// Input guard: |y2| limit (rad).
    pub y2_max_rad: f32,
    /// Input guard: |y3| limit (m/s^2).
    pub y3_max_m_s2: f32,
    /// Input guard: allowed deviation of the sample spacing from the period (us).
    pub time_tolerance_us: u64,
    /// Input guard: refused samples during which the last good command is held; on a board,
    /// also the periods without a new sample before both outputs go to zero (host lost).
    pub hold_limit: u32,
    /// Bits from [`settings_flags`].
    pub flags: u32,
}

/// Bits of [`ControllerSettings::flags`].
pub mod settings_flags {
    /// Anti-windup: freeze the adaptation in a period whose command saturates.
    pub const FREEZE_ADAPTATION_ON_SATURATION: u32 = 1 << 0;
    /// The LQG's Kalman filter is propagated with the u1 really applied.
    pub const LQG_SEES_APPLIED_U1: u32 = 1 << 1;
    /// The estimators coast (time update only) over periods without an accepted sample.
    pub const COAST_UNMEASURED: u32 = 1 << 2;
}

/// Who sets the pace of the controller on the target.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LinkMode {
    /// The target computes command k only after sample k (at once when it arrives); the host
    /// waits for each command: deterministic, for bit-identical runs and metering. A board
    /// with a control timer still watches the host: a run of ticks without a new sample beyond
    /// the hold limit puts both outputs to zero (host lost) without touching the controller.
    #[default]
    Lockstep = 0,
    /// The target's timer sets the pace: each tick steps on the newest sample; a tick without
    /// a new one is counted stale and the controller's input guard sees the last sample again
    /// (and holds, then zeroes, the output).
    FreeRunning = 1,
    /// The target's timer sets the pace and the sampling instant, as on a board that reads its
    /// sensors at the tick: each tick sends [`Message::SampleRequest`]; the host answers with
    /// the plant's sample at that instant, the target steps as soon as it arrives and answers
    /// the command at once. A tick whose request went unanswered is counted stale (the input
    /// guard holds, then zeroes).
    TargetPaced = 2,
}

impl LinkMode {
    /// The mode with that wire code.
    pub const fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(LinkMode::Lockstep),
            1 => Some(LinkMode::FreeRunning),
            2 => Some(LinkMode::TargetPaced),
            _ => None,
        }
    }
}

/// Config: mode, link mode, status period, budget (4 x u32), then the settings (u1, u2,
/// observer, y1..y3 limits, tolerance u64, hold, flags).
pub(super) const CONFIG_LEN: usize = 4 * 4 + 10 * 4;
/// ConfigAck: mode, link mode, budget, refusal code.
pub(super) const CONFIG_ACK_LEN: usize = 4 * 4;

pub(super) fn write_config(
    w: &mut Writer<'_>,
    mode: u32,
    link: u32,
    status_every: u32,
    budget_instructions: u32,
    c: &ControllerSettings,
) {
    w.u32(mode);
    w.u32(link);
    w.u32(status_every);
    w.u32(budget_instructions);
    w.f32(c.u1_max_v);
    w.f32(c.u2_max_n);
    w.u32(c.observer);
    w.f32(c.y1_max_m);
    w.f32(c.y2_max_rad);
    w.f32(c.y3_max_m_s2);
    w.u64(c.time_tolerance_us);
    w.u32(c.hold_limit);
    w.u32(c.flags);
}

pub(super) fn read_config(r: &mut Reader<'_>) -> Result<Message, FrameError> {
    Ok(Message::Config {
        mode: r.mode()?,
        link: r.link_mode()?,
        status_every: r.u32(),
        budget_instructions: r.u32(),
        settings: ControllerSettings {
            u1_max_v: r.f32(),
            u2_max_n: r.f32(),
            observer: r.u32(),
            y1_max_m: r.f32(),
            y2_max_rad: r.f32(),
            y3_max_m_s2: r.f32(),
            time_tolerance_us: r.u64(),
            hold_limit: r.u32(),
            flags: r.u32(),
        },
    })
}

pub(super) fn read_config_ack(r: &mut Reader<'_>) -> Result<Message, FrameError> {
    Ok(Message::ConfigAck {
        mode: r.mode()?,
        link: r.link_mode()?,
        budget_instructions: r.u32(),
        refused: r.u32(),
    })
}
