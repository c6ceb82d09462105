//! The `Command` kind: the per-period answer ([`CommandFrame`]), as compact as run.csv
//! allows, and how the host rebuilds the full [`ActuatorCommand`] from it.

use super::fields::{Reader, Writer};
use crate::{ActuatorCommand, FaultCounters, Telemetry};

/// The per-period command, as compact as run.csv allows: what the controller computed for the
/// sample `seq` and what the step cost. The host rebuilds the [`ActuatorCommand`] from it with
/// the sample's time and the fault counters of the latest `Status`
/// ([`CommandFrame::to_command`]); `faults_total` tells it whether that status is current.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CommandFrame {
    /// Number of the sample this answers.
    pub seq: u32,
    /// Bits from [`crate::status`].
    pub status: u32,
    /// u1 (V).
    pub u1_v: f32,
    /// u2 (N).
    pub u2_n: f32,
    /// Telemetry: x_m (m).
    pub x_ref_m: f32,
    /// Telemetry: theta_m (rad).
    pub theta_ref_rad: f32,
    /// Telemetry: y_m3 (m/s^2).
    pub y3_ref_m_s2: f32,
    /// Telemetry: u_ad1 (V).
    pub u_ad1: f32,
    /// Telemetry: u_ad2 (N).
    pub u_ad2: f32,
    /// Telemetry: ||M-hat||.
    pub norm_m: f32,
    /// Telemetry: ||N-hat||.
    pub norm_n: f32,
    /// Instructions (cycles on silicon) of this step.
    pub instructions: u32,
    /// `FaultCounters::total()` after this step.
    pub faults_total: u32,
}

impl CommandFrame {
    /// The compact form of `c`, measured at `instructions`.
    pub fn of(c: &ActuatorCommand, instructions: u32) -> Self {
        let t = &c.telemetry;
        Self {
            seq: c.seq,
            status: c.status,
            u1_v: c.u1_v,
            u2_n: c.u2_n,
            x_ref_m: t.x_ref_m,
            theta_ref_rad: t.theta_ref_rad,
            y3_ref_m_s2: t.y3_ref_m_s2,
            u_ad1: t.u_ad1,
            u_ad2: t.u_ad2,
            norm_m: t.norm_m,
            norm_n: t.norm_n,
            instructions,
            faults_total: t.faults.total(),
        }
    }

    /// The full command, with the time of the sample it answers and the fault counters of the
    /// status in force (the caller checks `faults.total() == self.faults_total`).
    pub fn to_command(&self, t_us: u64, faults: FaultCounters) -> ActuatorCommand {
        ActuatorCommand {
            seq: self.seq,
            status: self.status,
            t_us,
            u1_v: self.u1_v,
            u2_n: self.u2_n,
            telemetry: Telemetry {
                x_ref_m: self.x_ref_m,
                theta_ref_rad: self.theta_ref_rad,
                y3_ref_m_s2: self.y3_ref_m_s2,
                u_ad1: self.u_ad1,
                u_ad2: self.u_ad2,
                norm_m: self.norm_m,
                norm_n: self.norm_n,
                reserved: 0.0,
                faults,
            },
        }
    }

    pub(super) fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.seq);
        w.u32(self.status);
        for v in [
            self.u1_v,
            self.u2_n,
            self.x_ref_m,
            self.theta_ref_rad,
            self.y3_ref_m_s2,
            self.u_ad1,
            self.u_ad2,
            self.norm_m,
            self.norm_n,
        ] {
            w.f32(v);
        }
        w.u32(self.instructions);
        w.u32(self.faults_total);
    }

    pub(super) fn read(r: &mut Reader<'_>) -> Self {
        Self {
            seq: r.u32(),
            status: r.u32(),
            u1_v: r.f32(),
            u2_n: r.f32(),
            x_ref_m: r.f32(),
            theta_ref_rad: r.f32(),
            y3_ref_m_s2: r.f32(),
            u_ad1: r.f32(),
            u_ad2: r.f32(),
            norm_m: r.f32(),
            norm_n: r.f32(),
            instructions: r.u32(),
            faults_total: r.u32(),
        }
    }
}

/// Command: seq, status, 9 floats, instructions, faults total.
pub(super) const COMMAND_LEN: usize = 13 * 4;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compact_command_rebuilds_the_full_one() {
        let mut c = ActuatorCommand {
            seq: 7,
            status: 3,
            t_us: 14_000,
            u1_v: 1.5,
            ..Default::default()
        };
        c.telemetry.norm_m = 2.5;
        c.telemetry.faults.time_jump = 9;
        let f = CommandFrame::of(&c, 77);
        assert_eq!(f.faults_total, 9);
        assert_eq!(f.to_command(c.t_us, c.telemetry.faults), c);
    }
}
