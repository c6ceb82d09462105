//! The records of one control period: a sensor sample one way, an actuator command the other.

/// One sample of the plant's sensors, taken at `t_us` and numbered `seq` (k = 0, 1, 2, ...).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SensorSample {
    /// Sample number k; the command answering it carries the same number.
    pub seq: u32,
    /// Reserved, zero (keeps `t_us` 8-byte aligned without hidden padding).
    pub reserved: u32,
    /// Sample time t_k (us since the start of the run).
    pub t_us: u64,
    /// y1: cart position x (m).
    pub y1_m: f32,
    /// y2: pendulum root angle theta from vertical (rad).
    pub y2_rad: f32,
    /// y3: tip acceleration along the tip normal b2 (m/s^2).
    pub y3_m_s2: f32,
    /// The cart set-point r (m) in force at t_k: the controller regulates the cart to x = r
    /// (0 for a regulation run). Refused by the input guard when non-finite or beyond the
    /// guard's y1 range. (Was `reserved2`, same offset: the HIL frame layout is unchanged.)
    pub cart_setpoint_m: f32,
}

/// Bits of [`ActuatorCommand::status`].
pub mod status {
    /// The sample was refused (non-finite, out of range, bad time): the output is the safe hold.
    pub const SAFE_HOLD: u32 = 1 << 0;
    /// An output was clipped at its configured limit.
    pub const SATURATED: u32 = 1 << 1;
    /// The network's weights were clipped at their norm bound.
    pub const WEIGHTS_CLIPPED: u32 = 1 << 2;
}

/// Counters of refused samples, by cause. They only count up (wrapping).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FaultCounters {
    /// Samples with a NaN or infinite measurement.
    pub non_finite: u32,
    /// Samples with a measurement outside its physical range.
    pub out_of_range: u32,
    /// Samples whose time jumped (more than one period after the last good one).
    pub time_jump: u32,
    /// Samples whose time or sequence number repeated or went backwards.
    pub time_repeat: u32,
}

impl FaultCounters {
    /// All refused samples.
    pub const fn total(&self) -> u32 {
        self.non_finite
            .wrapping_add(self.out_of_range)
            .wrapping_add(self.time_jump)
            .wrapping_add(self.time_repeat)
    }
}

/// What the controller exposes besides the command, for logs and plots (SI units).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Telemetry {
    /// Reference model cart position x_m (m).
    pub x_ref_m: f32,
    /// Reference model angle theta_m (rad).
    pub theta_ref_rad: f32,
    /// Reference model tip acceleration y_m3 = xdd_m + L thdd_m (m/s^2).
    pub y3_ref_m_s2: f32,
    /// Adaptive signal u_ad1 (V), subtracted from u_c1.
    pub u_ad1: f32,
    /// Adaptive signal u_ad2 (N), subtracted from u_c2.
    pub u_ad2: f32,
    /// Frobenius norm of the output weights M-hat.
    pub norm_m: f32,
    /// Frobenius norm of the hidden-layer weights N-hat.
    pub norm_n: f32,
    /// Reserved, zero.
    pub reserved: f32,
    /// Refused samples so far.
    pub faults: FaultCounters,
}

/// The controller's answer to the sample with the same `seq`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ActuatorCommand {
    /// Number of the sample this answers.
    pub seq: u32,
    /// Bits from [`status`].
    pub status: u32,
    /// Time of the sample this answers (us).
    pub t_us: u64,
    /// u1: cart motor voltage (V).
    pub u1_v: f32,
    /// u2: tip thruster command (N at ka = 1).
    pub u2_n: f32,
    /// Controller internals for logs.
    pub telemetry: Telemetry,
}

/// The controller configurations the paper compares.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ControllerMode {
    /// LQG designed on the rigid model, u1 only (Fig. 3).
    Lqg = 0,
    /// LQG plus the filtered acceleration loop on u2 (Fig. 4, without network).
    Decentralized = 1,
    /// Decentralized, augmented by the centralized SHLNN (Fig. 4, with network).
    #[default]
    Coordinated = 2,
    /// Decentralized, augmented by plain integral action on the same training signal.
    Integral = 3,
}

impl ControllerMode {
    /// Every mode, in order.
    pub const ALL: [ControllerMode; 4] = [
        ControllerMode::Lqg,
        ControllerMode::Decentralized,
        ControllerMode::Coordinated,
        ControllerMode::Integral,
    ];

    /// The mode's name as the CLI spells it.
    pub const fn name(self) -> &'static str {
        match self {
            ControllerMode::Lqg => "lqg",
            ControllerMode::Decentralized => "decentralized",
            ControllerMode::Coordinated => "coordinated",
            ControllerMode::Integral => "integral",
        }
    }

    /// The mode with that CLI name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The mode with that wire code.
    pub const fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(ControllerMode::Lqg),
            1 => Some(ControllerMode::Decentralized),
            2 => Some(ControllerMode::Coordinated),
            3 => Some(ControllerMode::Integral),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_have_no_hidden_padding() {
        assert_eq!(core::mem::size_of::<SensorSample>(), 32);
        assert_eq!(core::mem::size_of::<FaultCounters>(), 16);
        assert_eq!(core::mem::size_of::<Telemetry>(), 48);
        assert_eq!(core::mem::size_of::<ActuatorCommand>(), 72);
    }

    #[test]
    fn mode_names_round_trip() {
        for m in ControllerMode::ALL {
            assert_eq!(ControllerMode::from_name(m.name()), Some(m));
            assert_eq!(ControllerMode::from_code(m as u32), Some(m));
        }
        assert_eq!(ControllerMode::from_name("pid"), None);
    }
}
