//! The sensors of the rig: two encoders (y1 = x, y2 = theta) quantised at the IP02 resolutions,
//! and the tip accelerometer (y3 along b2) with seeded white noise. Each effect is switchable
//! from `[sensors]` (quantize, accel_noise_m_s2 = 0, accel_senses_gravity).

use crate::params;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Sensor models and the noise generator's state.
#[derive(Clone, Debug)]
pub struct Sensors {
    quantize: bool,
    cart_m_per_count: f64,
    angle_rad_per_count: f64,
    accel_noise_m_s2: f64,
    rng: ChaCha8Rng,
}

/// One reading of the three sensors (SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// y1, cart position (m).
    pub y1_m: f64,
    /// y2, root angle (rad).
    pub y2_rad: f64,
    /// y3, tip acceleration along b2 (m/s^2).
    pub y3_m_s2: f64,
}

/// `value` rounded to the nearest multiple of `step` (an encoder zeroed on a count).
pub fn quantize(value: f64, step: f64) -> f64 {
    (value / step).round() * step
}

impl Sensors {
    /// The sensors of `cfg`, the noise generator seeded with `seed`.
    pub fn new(cfg: &params::Sensors, seed: u64) -> Self {
        Self {
            quantize: cfg.quantize,
            cart_m_per_count: cfg.cart_m_per_count,
            angle_rad_per_count: cfg.angle_rad_per_count,
            accel_noise_m_s2: cfg.accel_noise_m_s2,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Restarts the noise sequence from `seed`.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Reads the sensors for the true x (m), theta (rad) and y3 (m/s^2). Draws one normal
    /// variate per call when the noise is on (none when it is off).
    pub fn read(&mut self, x_m: f64, theta_rad: f64, y3_true_m_s2: f64) -> Reading {
        let (y1_m, y2_rad) = if self.quantize {
            (
                quantize(x_m, self.cart_m_per_count),
                quantize(theta_rad, self.angle_rad_per_count),
            )
        } else {
            (x_m, theta_rad)
        };
        let noise = if self.accel_noise_m_s2 > 0.0 {
            let z: f64 = self.rng.sample(StandardNormal);
            self.accel_noise_m_s2 * z
        } else {
            0.0
        };
        Reading {
            y1_m,
            y2_rad,
            y3_m_s2: y3_true_m_s2 + noise,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_error_is_half_a_count() {
        let step = 22.7485e-6;
        for i in 0..1000 {
            let v = i as f64 * 1.234e-6 - 5e-4;
            assert!((quantize(v, step) - v).abs() <= 0.5 * step + 1e-18);
        }
    }

    #[test]
    fn noise_is_seeded() {
        let mut cfg = crate::Params::nominal().sensors;
        cfg.accel_noise_m_s2 = 0.5;
        let mut a = Sensors::new(&cfg, 7);
        let mut b = Sensors::new(&cfg, 7);
        let mut c = Sensors::new(&cfg, 8);
        let ra: Vec<f64> = (0..10).map(|_| a.read(0.0, 0.0, 0.0).y3_m_s2).collect();
        let rb: Vec<f64> = (0..10).map(|_| b.read(0.0, 0.0, 0.0).y3_m_s2).collect();
        let rc: Vec<f64> = (0..10).map(|_| c.read(0.0, 0.0, 0.0).y3_m_s2).collect();
        assert_eq!(ra, rb);
        assert_ne!(ra, rc);
        a.reseed(7);
        assert_eq!(a.read(0.0, 0.0, 0.0).y3_m_s2, ra[0]);
    }
}
