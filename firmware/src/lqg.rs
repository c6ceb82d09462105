//! The rigid-model LQG for u1 (Section VI): a discrete Kalman filter on y1 = x, y2 = theta in the
//! current-estimate form and the LQR u_c1 = -K x_hat(k|k).
//!
//! A cart set-point r (x_r = [r, 0, 0, 0]): u_c1 = -K (x_hat(k|k) - x_r) and
//! x_hat(k+1|k) = Acl (x_hat(k|k) - x_r) + x_r, i.e. Ad x_hat + Bd1 u_c1, since Ad x_r = x_r
//! (x enters no force of the rigid model). The filter stays on absolute coordinates; at r = 0
//! every operation is the regulator's, to the bit.
//!
//! The filter's time update uses the LQG's own output u_c1 (not the applied u1): the LQG is the
//! linear controller of eq. (5), a fixed LTI map from y to u_c1, as the paper's error dynamics
//! assume. With Acl = Ad - Bd1 K the update is x_hat(k+1|k) = Acl x_hat(k|k).
//!
//! Anti-windup (observer-based, Astrom and Wittenmark, "Computer-Controlled Systems", Sec. 9.4):
//! when u1 saturates, [`LqgState::add_input_deficit`] adds Bd1 (sat(u1) - u1) to the prediction,
//! so the filter predicts with u_c1 + sat(u1) - u1 = sat(u1) + u_ad1: the input the plant really
//! received while u_ad1 = 0 (the LQG's own share of it otherwise). While no limit binds the
//! deficit is zero and the LQG is the LTI map above.

use crate::linalg::{about_setpoint, from_setpoint, Mat, Row, Vector};

/// Designed coefficients (generated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LqgCoeffs {
    /// LQR gain K (1x4, V per state unit): u_c1 = -K x.
    pub k: Row<4>,
    /// Kalman gain L (4x2), current-estimate form.
    pub l: Mat<4, 2>,
    /// Ad - Bd1 K (4x4).
    pub acl: Mat<4, 4>,
}

/// Filter state: the prediction x_hat(k|k-1) = [x, theta, xdot, thetadot].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LqgState {
    /// x_hat(k|k-1).
    pub z: Vector<4>,
}

/// What one LQG update gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LqgOut {
    /// u_c1 (V).
    pub u_c1: f32,
    /// The prediction x_hat(k|k-1) used (the controller state x_c of the paper).
    pub z: Vector<4>,
}

impl LqgState {
    /// The state that makes x_hat(0|0) = [y1, y2, 0, 0]: the estimator starts at the first
    /// measurement (starting at zero needs 88 V instead of 33 V at a 10 degree tilt).
    pub fn from_measurement(y1: f32, y2: f32) -> Self {
        Self {
            z: Vector::from([y1, y2, 0.0, 0.0]),
        }
    }

    /// One period: measurement update with y = [y1, y2], u_c1 regulating to the cart
    /// set-point `r` (m; 0 for regulation), and the time update.
    pub fn step(&mut self, c: &LqgCoeffs, y: [f32; 2], r: f32) -> LqgOut {
        let z = self.z;
        let nu = Vector::from([y[0] - z.x, y[1] - z.y]);
        let xh = z + c.l * nu;
        let e = about_setpoint(xh, r);
        let u = -(c.k * e).x;
        self.z = from_setpoint(c.acl * e, r);
        LqgOut { u_c1: u, z }
    }

    /// Adds Bd1 du1 to x_hat(k+1|k): du1 = u1 applied - u1 commanded (V), the saturation
    /// deficit of period k; `bd` is the rigid Bd (4x2), column 0 is u1's.
    pub fn add_input_deficit(&mut self, bd: &Mat<4, 2>, du1: f32) {
        self.z += bd.column(0) * du1;
    }

    /// A period without a measurement: the time update alone from x_hat(k|k-1),
    /// x_hat(k+1|k) = Ad x_hat(k|k-1) + Bd1 u_c1, with `u_c1` the LQG's share of the command
    /// the plant held; `ad`, `bd` are the rigid model's.
    pub fn coast(&mut self, ad: &Mat<4, 4>, bd: &Mat<4, 2>, u_c1: f32) {
        self.z = ad * self.z + bd.column(0) * u_c1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coefficients::COEFFICIENTS;

    /// The rigid model under a 10 V limit from a 10 degree tilt (33 V asked): fed the deficit,
    /// the prediction x_hat(k|k-1) follows the plant within the Kalman filter's own one-step
    /// error; predicting with u_c1 alone it is off by far more (the LQG's windup).
    #[test]
    fn input_deficit_keeps_the_prediction_on_the_saturated_plant() {
        let c = &COEFFICIENTS;
        let run = |aw: bool| -> f32 {
            let mut x = Vector::from([0.0f32, 0.1745, 0.0, 0.0]);
            let mut s = LqgState::from_measurement(x[0], x[1]);
            let mut worst = 0.0f32;
            for k in 0..500 {
                let out = s.step(&c.lqg, [x[0], x[1]], 0.0);
                let u1 = out.u_c1.clamp(-10.0, 10.0);
                if aw {
                    s.add_input_deficit(&c.observer.bd, u1 - out.u_c1);
                }
                x = c.observer.ad * x + c.observer.bd * Vector::from([u1, 0.0]);
                if k < 10 {
                    assert!(u1.abs() == 10.0, "the limit binds at the start");
                }
                worst = worst.max((s.z[3] - x[3]).abs());
            }
            worst
        };
        let (with, without) = (run(true), run(false));
        assert!(
            with < 0.1 * without,
            "thetadot prediction error {with} vs {without}"
        );
    }

    /// Simulates the rigid discrete model (Ad, Bd from the observer coefficients) with the LQG
    /// in the loop from a 10 degree tilt: the state converges to zero.
    #[test]
    fn lqg_regulates_the_rigid_linear_model() {
        let c = &COEFFICIENTS;
        let mut x = Vector::from([0.0f32, 0.1745, 0.0, 0.0]);
        let mut s = LqgState::from_measurement(x[0], x[1]);
        let mut peak = 0.0f32;
        for _ in 0..5000 {
            let out = s.step(&c.lqg, [x[0], x[1]], 0.0);
            peak = peak.max(out.u_c1.abs());
            x = c.observer.ad * x + c.observer.bd * Vector::from([out.u_c1, 0.0]);
        }
        let n: f32 = x.norm_squared();
        assert!(n < 1e-8, "state after 10 s: {x:?}");
        // The first command is -K x_hat(0|0) with x_hat(0|0) = the measurement.
        assert!(peak > 10.0 && peak < 100.0, "peak u1 = {peak} V");
    }

    /// A set-point r: the LQG on the rigid linear model takes the cart to r (pendulum up,
    /// at rest), and its filter follows the plant on absolute coordinates.
    #[test]
    fn lqg_takes_the_rigid_linear_model_to_the_set_point() {
        let c = &COEFFICIENTS;
        let r = 0.15f32;
        let mut x = Vector::from([0.0f32, 0.0, 0.0, 0.0]);
        let mut s = LqgState::from_measurement(x[0], x[1]);
        for _ in 0..5000 {
            let out = s.step(&c.lqg, [x[0], x[1]], r);
            x = c.observer.ad * x + c.observer.bd * Vector::from([out.u_c1, 0.0]);
        }
        assert!((x[0] - r).abs() < 1e-4, "x after 10 s: {x:?}");
        assert!(
            x[1].abs() < 1e-5 && x[2].abs() < 1e-4 && x[3].abs() < 1e-4,
            "{x:?}"
        );
        assert!(
            (s.z[0] - r).abs() < 1e-4,
            "the estimate is absolute: {:?}",
            s.z
        );
    }

    /// The same plant and controller shifted by r along the track give the same input (the
    /// regulator is translation-invariant), to f32 rounding.
    #[test]
    fn a_shifted_start_and_set_point_give_the_same_input() {
        let c = &COEFFICIENTS;
        let (mut a, mut b) = (
            LqgState::from_measurement(0.01, 0.1),
            LqgState::from_measurement(0.21, 0.1),
        );
        for k in 0..200 {
            let y = [0.01 + 1e-4 * k as f32, 0.1 - 4e-4 * k as f32];
            let ua = a.step(&c.lqg, y, 0.0).u_c1;
            let ub = b.step(&c.lqg, [y[0] + 0.2, y[1]], 0.2).u_c1;
            assert!(
                (ua - ub).abs() <= 1e-4 * ua.abs().max(1.0),
                "{k}: {ua} vs {ub}"
            );
        }
    }

    #[test]
    fn first_step_uses_the_measurement() {
        let c = &COEFFICIENTS;
        let mut s = LqgState::from_measurement(0.01, 0.1);
        let out = s.step(&c.lqg, [0.01, 0.1], 0.0);
        let expect = -(c.lqg.k[0] * 0.01 + c.lqg.k[1] * 0.1);
        assert_eq!(out.u_c1, expect);
    }
}
