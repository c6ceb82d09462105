//! A link-only driver (synthetic samples, no plant) for soak runs, fault tests and benchmarks,
//! and the safe command the plant applies when the link fails.

use crate::sim::link::{ControllerLink, LinkError};
use fip_shared::{status, ActuatorCommand, SensorSample, SAMPLE_PERIOD_US};
use std::time::{Duration, Instant};

/// What the plant applies when the link fails: both outputs zero, flagged `SAFE_HOLD`.
pub fn safe_command(sample: &SensorSample) -> ActuatorCommand {
    ActuatorCommand {
        seq: sample.seq,
        status: status::SAFE_HOLD,
        t_us: sample.t_us,
        ..ActuatorCommand::default()
    }
}

/// Sample k of a deterministic synthetic sequence (smooth signals plus hashed "noise"), so two
/// links can be fed exactly the same samples.
pub fn synthetic_sample(k: u32) -> SensorSample {
    let t = f64::from(k) * SAMPLE_PERIOD_US as f64 * 1e-6;
    let h = super::services::checksum(&k.to_le_bytes());
    let noise = (f64::from(h) / f64::from(u32::MAX) - 0.5) * 1e-3;
    SensorSample {
        seq: k,
        reserved: 0,
        t_us: u64::from(k) * SAMPLE_PERIOD_US,
        y1_m: (0.2 * (1.3 * t).sin() + noise) as f32,
        y2_rad: (0.17 * (-0.8 * t).exp() * (9.0 * t).cos() + noise) as f32,
        y3_m_s2: (3.0 * (40.0 * t).sin() + 100.0 * noise) as f32,
        cart_setpoint_m: 0.0,
    }
}

/// How a link-only run ended.
#[derive(Debug)]
pub struct LinkOnlyRun {
    /// Samples answered.
    pub exchanged: u32,
    /// Wall time of the whole run.
    pub wall: Duration,
    /// The failure, with the sample it happened at.
    pub error: Option<(u32, LinkError)>,
    /// The last command applied (the safe command after a failure).
    pub last_command: ActuatorCommand,
}

impl LinkOnlyRun {
    /// Simulated time over wall time.
    pub fn realtime_factor(&self) -> f64 {
        f64::from(self.exchanged) * SAMPLE_PERIOD_US as f64 * 1e-6 / self.wall.as_secs_f64()
    }
}

/// Feeds `n` synthetic samples through `link`, as the plant would, stopping at the first error.
pub fn run_link_only(link: &mut dyn ControllerLink, n: u32) -> LinkOnlyRun {
    let t0 = Instant::now();
    let mut last = ActuatorCommand::default();
    for k in 0..n {
        let s = synthetic_sample(k);
        match link.exchange(&s) {
            Ok(cmd) => last = cmd,
            Err(e) => {
                return LinkOnlyRun {
                    exchanged: k,
                    wall: t0.elapsed(),
                    error: Some((k, e)),
                    last_command: safe_command(&s),
                }
            }
        }
    }
    LinkOnlyRun {
        exchanged: n,
        wall: t0.elapsed(),
        error: None,
        last_command: last,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::link::InProcess;
    use fip_shared::ControllerMode;

    #[test]
    fn synthetic_samples_are_the_documented_sequence_and_distinct() {
        // Sample 17 to the bit, as computed outside Rust (Python's math on the same formula:
        // t = 34 ms, noise from FNV-1a of 17 = 0x140c74bc), so a sequence that drew on a random
        // source, the clock or a changed formula fails here.
        let s = synthetic_sample(17);
        assert_eq!((s.seq, s.t_us, s.reserved), (17, 34_000, 0));
        assert_eq!(
            (s.y1_m.to_bits(), s.y2_rad.to_bits(), s.y3_m_s2.to_bits()),
            (0x3c09_e0e7, 0x3e21_1b7b, 0x4039_0d1d),
            "{s:?}"
        );
        assert_eq!(s.cart_setpoint_m, 0.0);
        assert_ne!(synthetic_sample(17).y3_m_s2, synthetic_sample(18).y3_m_s2);
        assert_eq!(synthetic_sample(5).t_us, 10_000);
    }

    #[test]
    fn link_only_run_answers_every_sample() {
        let mut link = InProcess::new(ControllerMode::Coordinated);
        let r = run_link_only(&mut link, 100);
        assert!(r.error.is_none());
        assert_eq!(r.exchanged, 100);
        assert_eq!(r.last_command.seq, 99);
    }
}
