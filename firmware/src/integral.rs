//! The `integral` baseline: the same training signal r driving plain (leaky) integrators
//! instead of the network,
//!
//! u_ad(k+1) = u_ad(k) - d (g r(k) + l u_ad(k)),
//!
//! with the defaults g = Gamma_M * 10 * (1/2)^2 = 0.25 and l = Gamma_M k = 0.002 1/s: exactly
//! what the network does at its initial weights (N = 0, every sigma = 1/2), so the comparison
//! isolates what the hidden layer adds. |u_ad| is bounded by `u_max` (flagged like the weights).

use crate::linalg::{sqrt, Vector};

/// Designed gains (generated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntegralCoeffs {
    /// g (1/s per unit of r).
    pub gain: f32,
    /// l, leak (1/s).
    pub leak: f32,
    /// Euler step d (s).
    pub dt_s: f32,
    /// Bound on the Euclidean norm of u_ad.
    pub u_max: f32,
}

/// The integrator state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IntegralState {
    /// u_ad = [V, N].
    pub u_ad: Vector<2>,
}

impl IntegralState {
    /// Returns u_ad(k) and whether the bound was applied to u_ad(k+1).
    pub fn step(&mut self, c: &IntegralCoeffs, r: &Vector<2>) -> (Vector<2>, bool) {
        let out = self.u_ad;
        self.u_ad
            .zip_apply(r, |u, r_i| *u -= c.dt_s * (c.gain * r_i + c.leak * *u));
        let sq = self.u_ad.norm_squared();
        let clipped = sq > c.u_max * c.u_max;
        if clipped {
            self.u_ad.scale_mut(c.u_max / sqrt(sq));
        }
        (out, clipped)
    }

    /// |u_ad|.
    pub fn norm(&self) -> f32 {
        sqrt(self.u_ad.norm_squared())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const C: IntegralCoeffs = IntegralCoeffs {
        gain: 0.25,
        leak: 0.002,
        dt_s: 0.002,
        u_max: 5.0,
    };

    #[test]
    fn integrates_by_hand_and_saturates() {
        let mut s = IntegralState::default();
        let (u0, _) = s.step(&C, &Vector::from([1.0, -2.0]));
        assert_eq!(u0, Vector::<2>::zeros());
        assert!((s.u_ad[0] - -5e-4).abs() < 1e-9 && (s.u_ad[1] - 1e-3).abs() < 1e-9);
        let mut clipped = false;
        for _ in 0..100_000 {
            clipped |= s.step(&C, &Vector::from([100.0, 0.0])).1;
        }
        assert!(clipped);
        assert!((s.norm() - 5.0).abs() < 1e-4);
    }
}
