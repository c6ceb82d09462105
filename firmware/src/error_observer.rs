//! The error observer of Section VI and the training signal of eq. (22).
//!
//! The tracking error e = x_m - x_t is split as in the paper, e = [e1, x_c2] with
//! e1 = [e_p, x_c^m - x_c]: the rigid-state error e_p = x_m - x (4, estimated here), the LQG
//! state error x_m - x_hat(k|k-1) (4, known), and the acceleration filter state f (1, known).
//! The reduced observer estimates e_p from s = [y_m1 - y1, y_m2 - y2] in the current-estimate
//! form, e_p(k|k) = e_p(k|k-1) + K (s - C e_p(k|k-1)), and propagates it with
//!
//! - [`ObserverVariant::Fixed`] (default): e_p(k+1|k) = Ad e_p(k|k) + Bd (u_m(k) - u(k)), with
//!   the applied inputs u = u_c - u_ad (both channels, after saturation) and u_m = [u_m1, 0];
//! - [`ObserverVariant::Printed`]: e_p(k+1|k) = Ad e_p(k|k) + Bd1 (u_c1(y_m) - u_c1(y)), exactly
//!   as printed. It ignores the rigid-body effect of u2 and of u_ad, which flips the sign of the
//!   training signal's steady-state gain (host-sim design: `training_gain_steady_state`).
//!
//! **The fixed variant departs from Sections IV and VI**, and the paper's Lyapunov argument
//! (24)-(26), written for the printed error dynamics, does not cover it: no proof of bounded
//! signals is claimed here for the loop the firmware runs. The evidence that exists is
//! numerical: the linearised sampled closed loop with the adaptation in it (the network
//! linearised about M = 0, N = 0) has its largest real part at -0.003 1/s with the fixed
//! variant on the nominal plant and on every plant of the robustness sweep (EI and tip mass
//! x0.7 and x1.3; flexible and rigid), and at +0.74 to +0.77 1/s with the printed one, even on
//! the rigid plant (`tests/linear_adaptive.rs`, `host-sim paper`'s `linear_adaptive_loop`); the
//! slowest pole sits next to the sigma-modification leak Gamma_M k = 0.002 1/s. That says
//! nothing about large weights, which the Frobenius bound (`adaptation`) keeps finite.
//!
//! The training signal is r = e_hat' P B-bar H-hat, one row-vector-matrix product with the
//! designed P B-bar H-hat (9x2), stored transposed as `training_t` (2x9).

use crate::linalg::{Mat, Vector};

/// Designed coefficients (generated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObserverCoeffs {
    /// Rigid model Ad (4x4).
    pub ad: Mat<4, 4>,
    /// Rigid model Bd (4x2), inputs [u1 (V), u2 (N)].
    pub bd: Mat<4, 2>,
    /// Observer gain K (4x2).
    pub l: Mat<4, 2>,
    /// (P B-bar H-hat)' (2x9, stored transposed: r = training_t e_hat by `gemv`) over
    /// e_hat = [e_p (4), x_m - x_hat (4), f (1)].
    pub training_t: Mat<2, 9>,
}

/// Which error observer drives the training signal.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ObserverVariant {
    /// Driven by Bd (u_m - u) with every applied input (the fix).
    #[default]
    Fixed,
    /// Driven by Bd1 (u_c1(y_m) - u_c1(y)) only, as printed in Section VI.
    Printed,
}

/// Observer state: e_p(k|k-1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ObserverState {
    /// e_p(k|k-1) = estimate of x_m - x.
    pub e: Vector<4>,
}

impl ObserverState {
    /// Measurement update with s = [y_m1 - y1, y_m2 - y2]: returns e_p(k|k).
    pub fn correct(&self, c: &ObserverCoeffs, s: [f32; 2]) -> Vector<4> {
        let inn = Vector::from([s[0] - self.e.x, s[1] - self.e.y]);
        self.e + c.l * inn
    }

    /// Time update from e_p(k|k) with the input difference du (see the module doc).
    pub fn advance(&mut self, c: &ObserverCoeffs, e_kk: &Vector<4>, du: [f32; 2]) {
        self.e = c.ad * e_kk + c.bd * Vector::from(du);
    }
}

/// The input difference that drives the observer in `variant`: u_m = [u_m1, 0], `u` applied,
/// `u_c1` the LQG's output.
pub fn input_difference(variant: ObserverVariant, u_m1: f32, u_c1: f32, u: [f32; 2]) -> [f32; 2] {
    match variant {
        ObserverVariant::Fixed => [u_m1 - u[0], -u[1]],
        ObserverVariant::Printed => [u_m1 - u_c1, 0.0],
    }
}

/// Training signal r = e_hat' P B-bar H-hat (eq. 22), [r1, r2], as (P B-bar H-hat)' e_hat.
pub fn training_signal(c: &ObserverCoeffs, e_hat: &Vector<9>) -> Vector<2> {
    c.training_t * e_hat
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coefficients::COEFFICIENTS;

    /// With the fixed variant and a rigid plant driven by (u_m - u), the estimate converges to
    /// the true error from a wrong start.
    #[test]
    fn observer_tracks_the_rigid_error() {
        let c = &COEFFICIENTS.observer;
        let mut e_true = Vector::from([0.01f32, -0.05, 0.0, 0.0]);
        let mut o = ObserverState::default();
        for k in 0..3000 {
            let du = [
                libm::sinf(k as f32 * 0.01),
                0.3 * libm::cosf(k as f32 * 0.013),
            ];
            let e_kk = o.correct(c, [e_true[0], e_true[1]]);
            o.advance(c, &e_kk, du);
            e_true = c.ad * e_true + c.bd * Vector::from(du);
        }
        for i in 0..4 {
            assert!((o.e[i] - e_true[i]).abs() < 1e-3 * (1.0 + e_true[i].abs()));
        }
    }

    #[test]
    fn variants_differ_only_in_what_drives_them() {
        assert_eq!(
            input_difference(ObserverVariant::Fixed, 1.0, 0.5, [0.25, 2.0]),
            [0.75, -2.0]
        );
        assert_eq!(
            input_difference(ObserverVariant::Printed, 1.0, 0.5, [0.25, 2.0]),
            [0.5, 0.0]
        );
    }
}
