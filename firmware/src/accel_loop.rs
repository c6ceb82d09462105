//! The decentralized acceleration loop for u2: u_c2 = -Ka L(s) (y_d3 - y3), L(s) = 1/(s/wa + 1),
//! wa = 12 pi rad/s (6 Hz), Ka = 1 (Section VI).
//!
//! Discretised step-invariantly (ZOH-exact for an input constant over a period): a = exp(-wa d),
//! b = 1 - a, with the output updated by the current sample, f(k) = a f(k-1) + b v(k), so that
//! the freshest y3 reaches u2 without an extra period of delay. Step response:
//! f(k) = 1 - a^(k+1), the sampled 1 - exp(-wa t) one period early.

/// Designed coefficients (generated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AccelCoeffs {
    /// Pole per period a = exp(-wa d).
    pub a: f32,
    /// Input gain b = 1 - a.
    pub b: f32,
    /// Loop gain Ka (N per m/s^2).
    pub ka: f32,
}

/// Filter state f = L(s)(y_d3 - y3) (m/s^2), the x_c2 of the paper.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AccelState {
    /// f(k-1) before the step, f(k) after.
    pub f: f32,
}

impl AccelState {
    /// Filters v = y_d3 - y3 (m/s^2) and returns u_c2 = -Ka f (N).
    pub fn step(&mut self, c: &AccelCoeffs, v: f32) -> f32 {
        self.f = c.a * self.f + c.b * v;
        -c.ka * self.f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coefficients::COEFFICIENTS;

    #[test]
    fn step_response_is_first_order_at_6_hz() {
        let c = &COEFFICIENTS.accel;
        let wa = 12.0 * core::f64::consts::PI;
        let mut s = AccelState::default();
        for k in 0..500u32 {
            let u = s.step(c, 1.0);
            let t = (k + 1) as f64 * 0.002;
            let expect = 1.0 - (-wa * t).exp();
            assert!(
                (s.f as f64 - expect).abs() < 2e-6,
                "k = {k}: {} vs {expect}",
                s.f
            );
            assert_eq!(u, -c.ka * s.f);
        }
        // DC gain one, time constant 1/wa: 63 % after 26.5 ms (13.26 periods).
        assert!((c.a as f64 - (-wa * 0.002).exp()).abs() < 1e-7);
        assert!((c.a + c.b - 1.0).abs() < 1e-7);
    }
}
