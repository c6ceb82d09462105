//! The reference model of eq. (7): the rigid model closed by the LQG, driven by y_d = 0, or by
//! the cart set-point r (y_d = [r, 0]): x_m(k+1) = Acl (x_m - x_r) + x_r, u_m1 = -K (x_m - x_r)
//! with x_r = [r, 0, 0, 0], the LQG's own law (`lqg.rs`); at r = 0 exactly the regulator.
//!
//! Started at the same state as the LQG's estimate, x_hat(0|0) = [y1, y2, 0, 0], the reference
//! model's own Kalman filter sees no innovation and its estimate equals its plant state at every
//! step; so the 8-state model reduces exactly to x_m(k+1) = (Ad - Bd1 K) x_m(k) with
//! u_m1 = -K x_m and x_c^m = x_m. The model's tip acceleration is read like the sensor's y3:
//! y_m3(k) = c3 x_m(k) + d3[u1] u_m1(k-1) (the input held from the previous period).

use crate::linalg::{about_setpoint, from_setpoint, Mat, Row, Vector};

/// Designed coefficients (generated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceCoeffs {
    /// Ad - Bd1 K (4x4).
    pub acl: Mat<4, 4>,
    /// LQR gain K (1x4).
    pub k: Row<4>,
    /// Tip acceleration row c3 (1x4, (m/s^2) per state unit).
    pub c3: Row<4>,
    /// Tip acceleration per volt of u1 ((m/s^2)/V).
    pub d3_u1: f32,
}

/// Reference model state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReferenceState {
    /// x_m = [x, theta, xdot, thetadot] of the model.
    pub x: Vector<4>,
    /// u_m1(k-1) (V).
    pub u1_prev: f32,
}

/// The model's signals at sample k.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceOut {
    /// x_m(k).
    pub x: Vector<4>,
    /// u_m1(k) (V).
    pub u1: f32,
    /// y_m3(k) = y_d3 (m/s^2).
    pub y3: f32,
}

impl ReferenceState {
    /// Started at the first measurement.
    pub fn from_measurement(y1: f32, y2: f32) -> Self {
        Self {
            x: Vector::from([y1, y2, 0.0, 0.0]),
            u1_prev: 0.0,
        }
    }

    /// The model's signals at k with the cart set-point `r` (m), then advance to k+1.
    pub fn step(&mut self, c: &ReferenceCoeffs, r: f32) -> ReferenceOut {
        let x = self.x;
        let e = about_setpoint(x, r);
        let u1 = -(c.k * e).x;
        // y3 = d3 u_m1(k-1) + c3 x, summed from the input term on (gemv with beta = 1); the
        // tip acceleration does not depend on where the cart is (c3's x entry is 0).
        let mut y3 = nalgebra::Vector1::new(c.d3_u1 * self.u1_prev);
        y3.gemv(1.0, &c.c3, &e, 1.0);
        let y3 = y3.x;
        self.x = from_setpoint(c.acl * e, r);
        self.u1_prev = u1;
        ReferenceOut { x, u1, y3 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coefficients::COEFFICIENTS;
    use crate::lqg::LqgState;

    /// The reduction is exact: the model equals the rigid plant driven by the LQG from the same
    /// start (the LQG's estimate has no error to correct).
    #[test]
    fn reference_model_is_the_rigid_plant_closed_by_the_lqg() {
        for r in [0.0, 0.12, -0.3] {
            the_reduction_holds_at(r);
        }
    }

    /// ... also with a cart set-point r stepped in at k = 0 (the model goes to x = r).
    fn the_reduction_holds_at(r: f32) {
        let c = &COEFFICIENTS;
        let mut m = ReferenceState::from_measurement(0.02, 0.1);
        let mut x = Vector::from([0.02f32, 0.1, 0.0, 0.0]);
        let mut lqg = LqgState::from_measurement(x[0], x[1]);
        let mut last = m.x;
        for _ in 0..5000 {
            let out = m.step(&c.reference, r);
            let l = lqg.step(&c.lqg, [x[0], x[1]], r);
            last = out.x;
            for i in 0..4 {
                assert!((out.x[i] - x[i]).abs() < 1e-4, "{:?} vs {:?}", out.x, x);
            }
            assert!((out.u1 - l.u_c1).abs() < 1e-3);
            x = c.observer.ad * x + c.observer.bd * Vector::from([l.u_c1, 0.0]);
        }
        assert!(
            (last[0] - r).abs() < 1e-4,
            "x_m after 10 s: {last:?} (r = {r})"
        );
    }
}
