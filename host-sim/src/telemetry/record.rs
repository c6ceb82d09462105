//! The live telemetry record: one per published period, plain data, versioned by its iceoryx2
//! type name.

use iceoryx2::prelude::ZeroCopySend;

/// Magic word of every record ("FIPT").
pub const TELEMETRY_MAGIC: u32 = 0x5450_4946;
/// Layout version (also in the iceoryx2 type name, `fip::Telemetry/v1`).
pub const TELEMETRY_VERSION: u32 = 1;
/// The iceoryx2 type name of [`LiveRecord`] (what a subscriber in another language declares).
pub const TELEMETRY_TYPE_NAME: &str = "fip::Telemetry/v1";

/// Flag: the run is over (the last record of a run; its counters are the final ones, its plant
/// and controller values those of the last published period).
pub const FLAG_END: u32 = 1 << 0;
/// Flag: the loop runs in real time (HIL or PIL realtime), else as fast as the link allows.
pub const FLAG_REALTIME: u32 = 1 << 1;
/// Flag (with [`FLAG_END`]): the run diverged.
pub const FLAG_DIVERGED: u32 = 1 << 2;
/// Flag (with [`FLAG_END`]): the link failed and the plant went to the safe output.
pub const FLAG_ABORTED: u32 = 1 << 3;
/// Flag (with [`FLAG_END`]): a termination signal stopped the run.
pub const FLAG_INTERRUPTED: u32 = 1 << 4;

/// Number of modal coordinates carried (the first ones; zero past the plant's mode count).
pub const MODAL: usize = 4;

pub use crate::sim::link::LiveCounters;

/// One period of a run, as `host-sim watch` and the Python subscriber see it.
///
/// `#[repr(C)]`, 8-byte fields first, no padding (asserted in the tests): the same layout in
/// every language. `seq` numbers the published records 0, 1, 2, ... without gaps, so a
/// subscriber counts the records it lost as the jumps in `seq`; `k` is the period (t = k d).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("fip::Telemetry/v1")]
pub struct LiveRecord {
    /// [`TELEMETRY_MAGIC`].
    pub magic: u32,
    /// [`TELEMETRY_VERSION`].
    pub version: u32,
    /// Record number (0, 1, 2, ... per run, the end record included).
    pub seq: u64,
    /// Period k of this record.
    pub k: u64,
    /// Periods of the run (k runs from 0 to this).
    pub periods: u64,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// A record every this many periods.
    pub every: u32,
    /// Time t_k (s).
    pub t_s: f64,
    /// Cart position x (m).
    pub x_m: f64,
    /// Root angle theta (rad).
    pub theta_rad: f64,
    /// Cart velocity (m/s).
    pub xdot_m_s: f64,
    /// Root angular rate (rad/s).
    pub thetadot_rad_s: f64,
    /// Tip deflection w(L) (m).
    pub tip_w_m: f64,
    /// The first [`MODAL`] modal coordinates q_i (zero past `n_modes`).
    pub q: [f64; MODAL],
    /// Sensed y1 (m).
    pub y1_m: f64,
    /// Sensed y2 (rad).
    pub y2_rad: f64,
    /// Sensed y3 (m/s^2).
    pub y3_m_s2: f64,
    /// Applied u1 over the period (V, after the plant's saturation).
    pub u1_v: f64,
    /// Applied u2 over the period (N).
    pub u2_n: f64,
    /// Total mechanical energy (J).
    pub energy_j: f64,
    /// Reference model x_m (m).
    pub x_ref_m: f64,
    /// Reference model theta_m (rad).
    pub theta_ref_rad: f64,
    /// Reference model y_m3 (m/s^2).
    pub y3_ref_m_s2: f64,
    /// Adaptive signal u_ad1 (V).
    pub u_ad1: f64,
    /// Adaptive signal u_ad2 (N).
    pub u_ad2: f64,
    /// ||M-hat||_F.
    pub norm_m: f64,
    /// ||N-hat||_F.
    pub norm_n: f64,
    /// The link's counters so far.
    pub counters: LiveCounters,
    /// Samples the controller refused so far (its fault counters, all causes).
    pub faults: u32,
    /// The command's status bits (`fip_shared::status`).
    pub status: u32,
    /// Elastic modes of the plant.
    pub n_modes: u32,
    /// Controller mode (`ControllerMode as u32`).
    pub mode: u32,
    /// The link's name, NUL-padded ASCII ("in-process", "hil", "pil:stm32f405").
    pub link: [u8; 16],
}

impl LiveRecord {
    /// The link name as text.
    pub fn link_name(&self) -> &str {
        let end = self.link.iter().position(|&b| b == 0).unwrap_or(16);
        core::str::from_utf8(&self.link[..end]).unwrap_or("?")
    }

    /// Whether this is the end record of a run.
    pub fn is_end(&self) -> bool {
        self.flags & FLAG_END != 0
    }

    /// Whether magic and version are the ones this build writes.
    pub fn is_valid(&self) -> bool {
        self.magic == TELEMETRY_MAGIC && self.version == TELEMETRY_VERSION
    }
}

/// `name` cut to 16 bytes, NUL-padded.
pub fn link_bytes(name: &str) -> [u8; 16] {
    let mut b = [0u8; 16];
    for (d, s) in b.iter_mut().zip(name.bytes()) {
        *d = s;
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    #[test]
    fn the_record_has_no_padding_and_the_documented_layout() {
        assert_eq!(size_of::<LiveCounters>(), 12 * 8);
        // magic and version, 3 u64, 2 u32, 23 f64 (t, 5 states, 4 modal, 3 outputs, 3 inputs and
        // energy, 7 controller values), the counters, 4 u32, 16 bytes of link name.
        let expected = 8 + 3 * 8 + 8 + (1 + 5 + MODAL + 3 + 3 + 7) * 8 + 96 + 16 + 16;
        assert_eq!(size_of::<LiveRecord>(), expected);
        assert_eq!(offset_of!(LiveRecord, seq), 8);
        assert_eq!(offset_of!(LiveRecord, t_s), 40);
        assert_eq!(offset_of!(LiveRecord, q), 88);
        assert_eq!(offset_of!(LiveRecord, counters), 224);
        assert_eq!(offset_of!(LiveRecord, link), 336);
        assert_eq!(size_of::<LiveRecord>(), 352);
    }

    #[test]
    fn link_names_round_trip() {
        let r = LiveRecord {
            link: link_bytes("pil:stm32f405"),
            ..Default::default()
        };
        assert_eq!(r.link_name(), "pil:stm32f405");
        assert_eq!(
            &link_bytes("a-much-longer-name-than-16"),
            b"a-much-longer-na"
        );
    }
}
