//! The rigid cart-pendulum (beam elasticity neglected), linearised about upright: the nominal
//! model of the paper's Section VI on which the LQG, the reference model and the error observer
//! are designed.
//!
//! States x = [x (m), theta (rad), xdot (m/s), thetadot (rad/s)], inputs u = [u1 (V), u2 (N at
//! ka = 1)]. Equations (docs/model.md, q = 0):
//! (m_c + m_t) xdd + S0 thdd = a1 u1 - (a2 + Beq) xd - ka u2,
//! S0 xdd + I0 thdd - g S0 th = -ka L u2.
//! Tip acceleration along b2, linearised: y3 = xdd + L thdd (- g th when the accelerometer
//! senses gravity), so y3 = c3 x + d3 u has direct feedthrough from both inputs.

use super::linalg::{zoh, Mat};
use crate::Params;

/// The continuous-time rigid model and its ZOH discretisation.
#[derive(Clone, Debug)]
pub struct RigidModel {
    /// Continuous state matrix (4x4, 1/s units per row).
    pub a: Mat,
    /// Continuous input matrix (4x2).
    pub b: Mat,
    /// Measured outputs y1 = x, y2 = theta (2x4).
    pub c: Mat,
    /// Tip acceleration row c3 (1x4): y3 = c3 x + d3 u.
    pub c3: Mat,
    /// Tip acceleration feedthrough d3 (1x2).
    pub d3: Mat,
    /// ZOH state matrix at the sample period (4x4).
    pub ad: Mat,
    /// ZOH input matrix at the sample period (4x2).
    pub bd: Mat,
    /// Sample period (s).
    pub d_s: f64,
}

impl RigidModel {
    /// The rigid model of `p`, discretised by ZOH at `d_s` (matrix exponential of the augmented
    /// matrix [[A, B], [0, 0]] d).
    pub fn new(p: &Params, d_s: f64) -> Self {
        let rb = p.rigid_body();
        let (g, l) = (p.gravity_m_s2, p.beam.length_m);
        let mass = Mat::from_row_slice(
            2,
            2,
            &[
                p.cart.mass_kg + rb.mass_kg,
                rb.first_moment_kgm,
                rb.first_moment_kgm,
                rb.inertia_kgm2,
            ],
        );
        let mi = mass
            .try_inverse()
            .expect("mass matrix is positive definite");
        let stiff = Mat::from_row_slice(2, 2, &[0.0, 0.0, 0.0, g * rb.first_moment_kgm]);
        let damp = Mat::from_row_slice(
            2,
            2,
            &[-(p.actuator.a2_ns_m + p.cart.friction_ns_m), 0.0, 0.0, 0.0],
        );
        let ka = p.actuator.ka;
        let bu = Mat::from_row_slice(2, 2, &[p.actuator.a1_n_per_v, -ka, 0.0, -ka * l]);
        let mut a = Mat::zeros(4, 4);
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        a.view_mut((2, 0), (2, 2)).copy_from(&(&mi * stiff));
        a.view_mut((2, 2), (2, 2)).copy_from(&(&mi * damp));
        let mut b = Mat::zeros(4, 2);
        b.view_mut((2, 0), (2, 2)).copy_from(&(&mi * bu));
        let c = Mat::from_row_slice(2, 4, &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let tip = Mat::from_row_slice(1, 2, &[1.0, l]);
        let mut c3 = &tip * a.view((2, 0), (2, 4));
        if p.sensors.accel_senses_gravity {
            c3[(0, 1)] -= g;
        }
        let d3 = &tip * b.view((2, 0), (2, 2));
        let (ad, bd) = zoh(&a, &b, d_s);
        Self {
            a,
            b,
            c,
            c3,
            d3,
            ad,
            bd,
            d_s,
        }
    }

    /// The u1 column of the discrete input matrix (4x1).
    pub fn bd1(&self) -> Mat {
        self.bd.columns(0, 1).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::linalg::{expm_series, max_abs};

    #[test]
    fn zoh_matches_series_and_integral() {
        let m = RigidModel::new(&Params::nominal(), 0.002);
        let ad = expm_series(&(&m.a * m.d_s));
        assert!(max_abs(&(&ad - &m.ad)) < 1e-13);
        // Bd = int_0^d exp(A s) ds B, by the midpoint rule on 2000 panels.
        let n = 2000;
        let h = m.d_s / n as f64;
        let mut acc = Mat::zeros(4, 4);
        for i in 0..n {
            acc += expm_series(&(&m.a * ((i as f64 + 0.5) * h))) * h;
        }
        let bd = acc * &m.b;
        assert!(max_abs(&(&bd - &m.bd)) < 1e-9 * max_abs(&m.bd));
    }

    #[test]
    fn rigid_pendulum_has_one_unstable_pole_at_the_analytic_value() {
        // With the cart held (xdot, x fixed) the pendulum's pole is sqrt(g S0 / I0); the free
        // cart with damping gives a different unstable pole: check it solves the
        // characteristic equation det(s^2 M + s D - K) = 0 instead.
        let p = Params::nominal();
        let m = RigidModel::new(&p, 0.002);
        let eig = m.a.complex_eigenvalues();
        let unstable: Vec<_> = eig.iter().filter(|e| e.re > 1e-9).collect();
        assert_eq!(unstable.len(), 1, "{eig:?}");
        let s = unstable[0].re;
        let rb = p.rigid_body();
        let (mm, s0, i0) = (
            p.cart.mass_kg + rb.mass_kg,
            rb.first_moment_kgm,
            rb.inertia_kgm2,
        );
        let dmp = p.actuator.a2_ns_m + p.cart.friction_ns_m;
        let det =
            (s * s * mm + s * dmp) * (s * s * i0 - p.gravity_m_s2 * s0) - (s * s * s0).powi(2);
        assert!(det.abs() < 1e-9, "det = {det}");
    }
}
