//! The `Sample` and `SampleCompact` kinds: one sensor sample host to target, in full or, on
//! the period grid, compact ([`SampleCompact`]: which frame a sample travels in, and what it
//! decodes to).

use super::fields::{Reader, Writer};
use super::Message;
use crate::SensorSample;

/// Sample: seq, t_us, y1..y3 and the cart set-point (the record's reserved word does not
/// travel). The set-point goes in every frame, not only on a change: 4 bytes a period (20 us at
/// 2 Mbaud), and a lost frame cannot lose a set-point step or make the target's reference
/// depend on which frames arrived.
pub(super) const SAMPLE_LEN: usize = 4 + 8 + 4 * 4;
/// Compact sample: seq, y1..y3 (t_us = seq x the period, no set-point: see
/// [`SampleCompact::of`]).
pub(super) const SAMPLE_COMPACT_LEN: usize = 4 + 3 * 4;

pub(super) fn write_full(s: &SensorSample, w: &mut Writer<'_>) {
    w.u32(s.seq);
    w.u64(s.t_us);
    w.f32(s.y1_m);
    w.f32(s.y2_rad);
    w.f32(s.y3_m_s2);
    w.f32(s.cart_setpoint_m);
}

pub(super) fn read_full(r: &mut Reader<'_>) -> SensorSample {
    SensorSample {
        seq: r.u32(),
        reserved: 0,
        t_us: r.u64(),
        y1_m: r.f32(),
        y2_rad: r.f32(),
        y3_m_s2: r.f32(),
        cart_setpoint_m: r.f32(),
    }
}

pub(super) fn write_compact(s: &SensorSample, w: &mut Writer<'_>) {
    w.u32(s.seq);
    w.f32(s.y1_m);
    w.f32(s.y2_rad);
    w.f32(s.y3_m_s2);
}

pub(super) fn read_compact(r: &mut Reader<'_>) -> SensorSample {
    let seq = r.u32();
    SampleCompact::decoded(&SensorSample {
        seq,
        y1_m: r.f32(),
        y2_rad: r.f32(),
        y3_m_s2: r.f32(),
        ..SensorSample::default()
    })
}

/// When a sample travels as [`Message::SampleCompact`].
pub struct SampleCompact;

impl SampleCompact {
    /// The sample the compact frame of `s` decodes to.
    pub fn decoded(s: &SensorSample) -> SensorSample {
        SensorSample {
            seq: s.seq,
            t_us: u64::from(s.seq) * crate::SAMPLE_PERIOD_US,
            y1_m: s.y1_m,
            y2_rad: s.y2_rad,
            y3_m_s2: s.y3_m_s2,
            ..SensorSample::default()
        }
    }

    /// The compact message for `s` if it decodes to exactly `s`, else the full
    /// [`Message::Sample`].
    pub fn of(s: &SensorSample) -> Message {
        if same_sample(&Self::decoded(s), s) {
            Message::SampleCompact(*s)
        } else {
            Message::Sample(*s)
        }
    }
}

/// Whether `a` and `b` are bit for bit the same in the fields a sample frame carries (seq,
/// t_us, y1..y3) and equal in all others (the reserved words, and any field added later).
pub(super) fn same_sample(a: &SensorSample, b: &SensorSample) -> bool {
    let bits = |s: &SensorSample| {
        (
            s.seq,
            s.t_us,
            s.y1_m.to_bits(),
            s.y2_rad.to_bits(),
            s.y3_m_s2.to_bits(),
        )
    };
    let rest = |s: &SensorSample| SensorSample {
        seq: 0,
        t_us: 0,
        y1_m: 0.0,
        y2_rad: 0.0,
        y3_m_s2: 0.0,
        ..*s
    };
    bits(a) == bits(b) && rest(a) == rest(b)
}
