//! Controller design on the host (std, f64), from the plant parameters:
//!
//! - [`rigid`]: the rigid cart-pendulum, discretised by ZOH at d = 2 ms;
//! - discrete LQR (u1 only, Riccati by doubling, checked by iteration and residual);
//! - Kalman filter on y1, y2 in the current-estimate form;
//! - the reference model of eq. (7): the rigid model closed by that LQG;
//! - the 6 Hz acceleration filter (ZOH-exact first-order filter, output updated with the
//!   current sample) and the u2 law u_c2 = -Ka L(s)(y_d3 - y3);
//! - the error observer gain, the Lyapunov matrix P and B-bar H-hat (Assumption 4), whose product
//!   gives the training signal r = e_hat' P B-bar H-hat of eq. (22);
//! - [`codegen`]: the firmware's `coefficients.rs`; [`fingerprint`]: the design's SHA-256;
//! - [`linear`]: an f64 mirror of the firmware controller as a linear system, for closed-loop
//!   eigenvalues and the sign of the training signal.
//!
//! Choices (defaults of [`DesignConfig`]) and what they gave on the nominal plant:
//! - LQR: Q = diag(1, 6, 0, 0), R = 4e-4 on [x, theta, xdot, thetadot], u1 in volts, F1 =
//!   a1 u1 - (a2 + Beq) xdot. K = [-48.76, -187.24, -46.97, -33.04]; closed-loop poles
//!   -1.54 +- 1.23i and -14.44 +- 12.80i 1/s. A 10 degree start asks 32.7 V.
//! - Kalman: process noise on the u1 channel, W = w b b' with b = Bd1 / |Bd1| (trace w), w =
//!   1e3, V = I2. This is the paper's own picture of the modelling error (eqs. (9) and (12):
//!   Delta enters through the input matrix b-bar, matched) and the textbook structure of loop
//!   transfer recovery. It also reproduces what an independent prototype of the loop reported and
//!   the state-noise structure W = w I4 does not: LQG-only linear max Re +2.08 1/s (prototype
//!   +2.75; W = I4: +1.71), decentralized -0.072 1/s (prototype -0.07; I4: -0.091), the
//!   LQG-only loop stable from about 0.1-0.2 % modal damping (prototype 0.2 %; I4: 0.03 %), and
//!   the theta error cut of Fig. 4, 33 % (prototype 37 %; I4: 26 %). The window is narrow and
//!   `host-sim paper` prints it (`covariance_sensitivity`): with this structure the theta cut
//!   is 23 % at w = 3e2, 29 % at 5e2, 33-35 % at 1e3-5e3, while from 2e3 on the decentralized
//!   loop loses the softer beam (EI x0.7) and from 1e4 it is unstable on the nominal plant.
//!   w = 1e3 is the one value on this grid where the nominal and the robustness claims both
//!   hold; it was chosen after that comparison (the previous default, W = 1e5 I4, is
//!   [`ProcessNoise::States`]).
//! - Lyapunov Q = I (the paper: any Q > 0), P = diag(P1 from the 8-state rigid+LQG error
//!   dynamics, p2 = 1/(1 - a^2) for the filter), both discrete.
//!
//! All discrete: the controller runs at d = 2 ms; P comes from the discrete Lyapunov equation
//! of the discrete error dynamics (P_d ~ P_c / d and B_d ~ B_c d, so P_d B_d has the scale of the
//! paper's continuous P B-bar).

pub mod codegen;
pub mod fingerprint;
pub mod linalg;
pub mod linear;
pub mod rigid;

use anyhow::{ensure, Result};
use linalg::{
    dare_doubling, dare_iterate, dare_residual, dlyap_kron, dlyap_residual, max_abs, Mat,
};
use nalgebra::DVector;
use rigid::RigidModel;
use serde_json::{json, Value};

use crate::Params;
pub use fip_shared::ControllerMode;

/// Design choices (weights and gains), with the defaults used for the checked-in coefficients.
///
/// The adaptation gains are the paper's (Gamma_M = 0.1, Gamma_N = 0.5, k = 0.02, Lyapunov
/// Q = I). With the earlier estimator (W = 1e5 I4) the theta cut of Fig. 4 was 26 % at
/// 10 degrees, and no change to the adaptive part lifted it to 30 % (the `fip-host-sim`
/// example `tune_probe`; coordinated vs decentralized, x / theta cut and y3 change):
///
/// | change (earlier estimator)               | 5 deg             | 10 deg             | 15 deg             |
/// |------------------------------------------|-------------------|--------------------|--------------------|
/// | none                                     | 31 / -0.7 / +7 %  | 69 / 26.0 / +19 %  | 70 / 43.6 / +22 %  |
/// | Gamma_M and integral gain x10            | 43 / +0.1 / -9 %  | 72 / 29.3 / +5 %   | 74 / 50.3 / +19 %  |
/// | Gamma_M x30                              |                   | 73 / 29.1 / -1 %   |                    |
/// | r1 column of P B-bar H-hat x100          | 34 / -1.7 / -1 %  | 70 / 27.4 / +7 %   | 72 / 47.1 / +9 %   |
/// | Gamma_N x10 / x100 / x1000               | -1.0 / -1.2 / -0.3 % theta | 26.0 / 26.1 / 26.3 % theta |     |
///
/// The first 0.5 s of theta error (the flexible transient after the release) is the same with
/// and without the network, which bounds the cut; faster adaptation saturated at 29 %. The
/// lever turned out to be the baseline's estimator, which the paper leaves open: with process
/// noise on the u1 channel ([`ProcessNoise::InputChannel`]) the decentralized loop's transient
/// is smaller and the network cuts the theta error by 33 % (see the Kalman bullet above and
/// `covariance_sensitivity` in `host-sim paper`). The hidden layer stays inert either way
/// (`integral` gives the same numbers): with N(0) = 0 its update is proportional to M, which
/// stays small.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignConfig {
    /// LQR state weight diagonal on [x, theta, xdot, thetadot] (Quanser's 1, 6, 0, 0).
    pub q_diag: [f64; 4],
    /// LQR input weight on u1 (1/V^2).
    pub r: f64,
    /// Where the Kalman filter's process noise enters.
    pub process_noise: ProcessNoise,
    /// Kalman process-noise scale per period (see [`ProcessNoise`]).
    pub w: f64,
    /// Kalman measurement-noise covariance of y1, y2 (V = v I2). Only w/v shapes the gain.
    pub v: f64,
    /// Acceleration filter corner wa (rad/s): 6 Hz.
    pub wa_rad_s: f64,
    /// Acceleration loop gain Ka (N per m/s^2).
    pub ka: f64,
    /// Weight of the Lyapunov equation A'PA - P + Q = 0 (Q = q I).
    pub lyapunov_q: f64,
    /// Adaptation gain Gamma_M (times I).
    pub gamma_m: f64,
    /// Adaptation gain Gamma_N (times I).
    pub gamma_n: f64,
    /// sigma-modification constant k.
    pub sigma_k: f64,
    /// Frobenius-norm bound on M-hat.
    pub m_max: f64,
    /// Frobenius-norm bound on N-hat.
    pub n_max: f64,
    /// Integral baseline: gain from r to du_ad/dt (1/s per unit r).
    pub integral_gain: f64,
    /// Integral baseline: leak rate (1/s), the sigma-modification of the integrator.
    pub integral_leak: f64,
    /// Integral baseline: bound on |u_ad| (Euclidean).
    pub integral_max: f64,
}

/// The structure of the Kalman filter's process-noise covariance W, of scale `w`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProcessNoise {
    /// On the u1 channel: W = w b b', b = Bd1 / |Bd1| (the default).
    InputChannel,
    /// On every rigid state alike: W = w I4 (the previous default; its gain hardly depends
    /// on w/v).
    States,
}

impl ProcessNoise {
    /// The name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            ProcessNoise::InputChannel => "input-channel",
            ProcessNoise::States => "states",
        }
    }
}

/// Hidden neurons of the SHLNN (Section VI).
pub const HIDDEN: usize = 10;
/// Network inputs: bias, y1..y3 at k, k-1, k-2, u1, u2 at k-1.
pub const NN_INPUTS: usize = 12;

impl Default for DesignConfig {
    fn default() -> Self {
        let gamma_m = 0.1;
        let sigma_k = 0.02;
        Self {
            q_diag: [1.0, 6.0, 0.0, 0.0],
            r: 4e-4,
            process_noise: ProcessNoise::InputChannel,
            w: 1e3,
            v: 1.0,
            wa_rad_s: 12.0 * std::f64::consts::PI,
            ka: 1.0,
            lyapunov_q: 1.0,
            gamma_m,
            gamma_n: 0.5,
            sigma_k,
            m_max: 50.0,
            n_max: 50.0,
            // The network at its initial weights (N = 0: every sigma = 1/2, sigma' = 1/4)
            // integrates r with gain Gamma_M * HIDDEN * (1/2)^2 and leaks at Gamma_M k:
            // the same numbers make the integrator the network's linearisation.
            integral_gain: gamma_m * HIDDEN as f64 * 0.25,
            integral_leak: gamma_m * sigma_k,
            integral_max: 50.0,
        }
    }
}

/// The designed controller (f64), everything the firmware's coefficients are made of.
#[derive(Clone, Debug)]
pub struct Design {
    /// Design choices.
    pub config: DesignConfig,
    /// The rigid model.
    pub rigid: RigidModel,
    /// LQR weight Q (4x4).
    pub q: Mat,
    /// LQR weight R (1x1).
    pub r: Mat,
    /// Riccati solution of the LQR (4x4).
    pub x_lqr: Mat,
    /// LQR gain, u1 = -k x (1x4).
    pub k: Mat,
    /// Kalman W (4x4).
    pub w: Mat,
    /// Kalman V (2x2).
    pub v: Mat,
    /// Predicted (a priori) error covariance of the Kalman filter (4x4).
    pub sigma: Mat,
    /// Kalman gain, current-estimate form: x(k|k) = x(k|k-1) + l (y - C x(k|k-1)) (4x2).
    pub l: Mat,
    /// Ad - Bd1 k (4x4): the LQR closed loop, also the reference model's rigid dynamics.
    pub acl: Mat,
    /// Reference model of eq. (7): state [plant x_m (4), controller state (4)] (8x8).
    pub a_ref: Mat,
    /// Its input matrix from y_d = [x_d, theta_d] (8x2).
    pub b_ref: Mat,
    /// Its outputs [x_m, theta_m, y_m3 without the u feedthrough] (3x8).
    pub c_ref: Mat,
    /// Filter pole per period a = exp(-wa d).
    pub filter_a: f64,
    /// Filter input gain b = 1 - a.
    pub filter_b: f64,
    /// Error observer gain (4x2), same form as the Kalman filter.
    pub observer_l: Mat,
    /// Error dynamics of subsystem 1 (rigid + LQG) in [e_p, e_c] (8x8), equal to `a_ref`.
    pub abar1: Mat,
    /// Lyapunov P = diag(P1, p2) (9x9) over e = [e_p (4), e_c (4), filter state (1)].
    pub p: Mat,
    /// B-bar (9x2): b-bar_1 = [Bd1; 0] and b-bar_2 = the filter's u2 gain.
    pub b_bar: Mat,
    /// H-hat (2x2) so that B-bar H-hat approximates `b_bar_h_hat` (least squares per column).
    pub h_hat: Mat,
    /// The exact input matrix of u_ad into e(k+1) (9x2), used for the training signal.
    pub b_bar_h_hat: Mat,
    /// Training matrix P * b_bar_h_hat (9x2): r = e_hat' t.
    pub training: Mat,
}

fn diag(v: &[f64]) -> Mat {
    Mat::from_diagonal(&DVector::from_column_slice(v))
}

impl Design {
    /// Designs the controller for `p` at d = [`fip_shared::SAMPLE_PERIOD_S`].
    pub fn new(p: &Params, config: &DesignConfig) -> Result<Self> {
        let d = fip_shared::SAMPLE_PERIOD_S;
        let rigid = RigidModel::new(p, d);
        let (ad, c) = (&rigid.ad, &rigid.c);
        let bd1 = rigid.bd1();
        let q = diag(&config.q_diag);
        let r = Mat::from_element(1, 1, config.r);
        let x_lqr = dare_doubling(&rigid.ad, &bd1, &q, &r)?;
        let s = &r + bd1.transpose() * &x_lqr * &bd1;
        let k = s.try_inverse().expect("R + B'XB > 0") * bd1.transpose() * &x_lqr * ad;
        let acl = ad - &bd1 * &k;

        let w = match config.process_noise {
            ProcessNoise::InputChannel => &bd1 * bd1.transpose() * (config.w / bd1.norm_squared()),
            ProcessNoise::States => diag(&[config.w; 4]),
        };
        let v = diag(&[config.v; 2]);
        let sigma = dare_doubling(&ad.transpose(), &c.transpose(), &w, &v)?;
        let innov = c * &sigma * c.transpose() + &v;
        let l = &sigma * c.transpose() * innov.try_inverse().expect("C S C' + V > 0");

        let i4 = Mat::identity(4, 4);
        let ilc = &i4 - &l * c;
        let mut a_ref = Mat::zeros(8, 8);
        a_ref
            .view_mut((0, 0), (4, 4))
            .copy_from(&(ad - &bd1 * &k * &l * c));
        a_ref
            .view_mut((0, 4), (4, 4))
            .copy_from(&(-(&bd1 * &k * &ilc)));
        a_ref.view_mut((4, 0), (4, 4)).copy_from(&(&acl * &l * c));
        a_ref.view_mut((4, 4), (4, 4)).copy_from(&(&acl * &ilc));
        let mut b_ref = Mat::zeros(8, 2);
        b_ref.view_mut((0, 0), (4, 2)).copy_from(&(&bd1 * &k * &l));
        b_ref.view_mut((4, 0), (4, 2)).copy_from(&(-(&acl * &l)));
        let mut c_ref = Mat::zeros(3, 8);
        c_ref.view_mut((0, 0), (2, 4)).copy_from(c);
        c_ref.view_mut((2, 0), (1, 4)).copy_from(&rigid.c3);

        let filter_a = (-config.wa_rad_s * d).exp();
        let filter_b = 1.0 - filter_a;
        let observer_l = l.clone();
        let abar1 = a_ref.clone();

        let q1 = Mat::identity(8, 8) * config.lyapunov_q;
        let p1 = dlyap_kron(&abar1, &q1)?;
        let p2 = config.lyapunov_q / (1.0 - filter_a * filter_a);
        let mut pm = Mat::zeros(9, 9);
        pm.view_mut((0, 0), (8, 8)).copy_from(&p1);
        pm[(8, 8)] = p2;

        // u = u_c - u_ad and e = x_m - x: u_ad(k) enters e_p(k+1) through +Bd, and the filter
        // state f(k+1) through the y3 sensed at k+1 with u(k) held: (1-a)(c3 Bd + d3).
        let mut g = Mat::zeros(9, 2);
        g.view_mut((0, 0), (4, 2)).copy_from(&rigid.bd);
        let gf = (&rigid.c3 * &rigid.bd + &rigid.d3) * filter_b;
        g.view_mut((8, 0), (1, 2)).copy_from(&gf);
        let mut b_bar = Mat::zeros(9, 2);
        b_bar.view_mut((0, 0), (4, 1)).copy_from(&bd1);
        b_bar[(8, 1)] = gf[(0, 1)];
        let mut h_hat = Mat::zeros(2, 2);
        let b1n = bd1.norm_squared();
        for j in 0..2 {
            h_hat[(0, j)] = (bd1.transpose() * rigid.bd.column(j))[(0, 0)] / b1n;
            h_hat[(1, j)] = gf[(0, j)] / gf[(0, 1)];
        }
        let training = &pm * &g;

        let design = Self {
            config: config.clone(),
            rigid,
            q,
            r,
            x_lqr,
            k,
            w,
            v,
            sigma,
            l,
            acl,
            a_ref,
            b_ref,
            c_ref,
            filter_a,
            filter_b,
            observer_l,
            abar1,
            p: pm,
            b_bar,
            h_hat,
            b_bar_h_hat: g,
            training,
        };
        design.check()?;
        Ok(design)
    }

    /// The checks every design must pass: Riccati and Lyapunov residuals, Riccati by a second
    /// method, Schur-stable LQR, estimator and reference model.
    pub fn check(&self) -> Result<()> {
        let bd1 = self.rigid.bd1();
        let scale = max_abs(&self.x_lqr);
        let res = dare_residual(&self.rigid.ad, &bd1, &self.q, &self.r, &self.x_lqr)?;
        ensure!(res < 1e-8 * scale, "LQR Riccati residual {res}");
        let x2 = dare_iterate(&self.rigid.ad, &bd1, &self.q, &self.r)?;
        let diff = max_abs(&(&x2 - &self.x_lqr));
        ensure!(
            diff < 1e-7 * scale,
            "LQR Riccati: doubling and iteration differ by {diff}"
        );
        let res = dare_residual(
            &self.rigid.ad.transpose(),
            &self.rigid.c.transpose(),
            &self.w,
            &self.v,
            &self.sigma,
        )?;
        ensure!(
            res < 1e-8 * max_abs(&self.sigma),
            "Kalman Riccati residual {res}"
        );
        let p1 = self.p.view((0, 0), (8, 8)).into_owned();
        let q1 = Mat::identity(8, 8) * self.config.lyapunov_q;
        let res = dlyap_residual(&self.abar1, &q1, &p1);
        ensure!(res < 1e-8 * max_abs(&p1), "Lyapunov residual {res}");
        for (name, m) in [
            ("LQR closed loop", &self.acl),
            ("estimator", &self.estimator_error_matrix()),
            ("reference model", &self.a_ref),
        ] {
            let rho = linalg::spectral_radius(m);
            ensure!(rho < 1.0, "{name} not Schur stable: spectral radius {rho}");
        }
        Ok(())
    }

    /// Estimator error dynamics (I - L C) Ad of the current-estimate Kalman filter.
    pub fn estimator_error_matrix(&self) -> Mat {
        (Mat::identity(4, 4) - &self.l * &self.rigid.c) * &self.rigid.ad
    }

    /// The controller in `mode` as a discrete LTI system (f64) from [y1, y2, y3] at sample k to
    /// [u1, u2] applied over [k, k+1] (see [`linear`] for the state and what is left out).
    pub fn controller_discrete_ss(&self, mode: ControllerMode) -> (Mat, Mat, Mat, Mat) {
        self.controller_discrete_ss_with(mode, false)
    }

    /// [`Self::controller_discrete_ss`] with the error observer as printed (`printed_observer`)
    /// or fixed.
    pub fn controller_discrete_ss_with(
        &self,
        mode: ControllerMode,
        printed_observer: bool,
    ) -> (Mat, Mat, Mat, Mat) {
        linear::LinearController::new(self, mode, printed_observer).discrete_ss()
    }

    /// The design as JSON (matrices as arrays of rows), with the keys `host-sim design --json`
    /// promises.
    pub fn to_json(&self) -> Value {
        let eig = |m: &Mat| -> Value {
            linalg::eigenvalues(m)
                .into_iter()
                .map(|(re, im)| json!([re, im]))
                .collect()
        };
        let s_plane = |m: &Mat| -> Value {
            // s = ln(z) / d; deadbeat eigenvalues (z = 0, s = -inf) are left out.
            linalg::eigenvalues(m)
                .into_iter()
                .filter(|&(re, im)| re.hypot(im) > 1e-12)
                .map(|(re, im)| {
                    let z = nalgebra::Complex::new(re, im).ln() / self.rigid.d_s;
                    json!([z.re, z.im])
                })
                .collect()
        };
        let loop_eig: serde_json::Map<String, Value> = ControllerMode::ALL
            .iter()
            .map(|&m| {
                let a = linear::rigid_closed_loop(self, m, false).0;
                (m.name().to_string(), s_plane(&a))
            })
            .collect();
        json!({
            "sample_period_s": self.rigid.d_s,
            "rigid_model": {
                "states": ["x_m", "theta_rad", "xdot_m_s", "thetadot_rad_s"],
                "inputs": ["u1_v", "u2_n"],
                "a": rows(&self.rigid.a), "b": rows(&self.rigid.b),
                "ad": rows(&self.rigid.ad), "bd": rows(&self.rigid.bd), "c": rows(&self.rigid.c),
                "c3": rows(&self.rigid.c3), "d3": rows(&self.rigid.d3),
                "discretisation": "ZOH: exp([[A, B], [0, 0]] d), nalgebra Pade exp",
            },
            "lqr": {
                "q": rows(&self.q), "r": rows(&self.r), "k": rows(&self.k),
                "riccati_x": rows(&self.x_lqr),
                "closed_loop_eigenvalues_z": eig(&self.acl),
                "closed_loop_eigenvalues_s": s_plane(&self.acl),
            },
            "kalman": {
                "process_noise": self.config.process_noise.name(),
                "w": rows(&self.w), "v": rows(&self.v), "l": rows(&self.l),
                "form": "current estimate: x(k|k) = x(k|k-1) + L (y(k) - C x(k|k-1)), \
                         x(k+1|k) = Ad x(k|k) + Bd1 u_c1(k)",
                "predicted_covariance": rows(&self.sigma),
                "estimator_eigenvalues_z": eig(&self.estimator_error_matrix()),
            },
            "reference_model": {
                "a": rows(&self.a_ref), "b": rows(&self.b_ref), "c": rows(&self.c_ref),
                "state": "[x_m (4), LQG state x_hat_m(k|k-1) (4)]; input y_d = [x_d, theta_d]; \
                          outputs [x_m, theta_m, c3 x_m] (+ d3[0] u_m1(k-1) in y_m3); started \
                          at x_hat_m = x_m it reduces to the 4-state x_m(k+1) = Acl x_m(k) the \
                          firmware runs (firmware_coefficients.reference, docs/protocol.md)",
                "eigenvalues_s": s_plane(&self.a_ref),
            },
            "acceleration_filter": {
                "wa_rad_s": self.config.wa_rad_s, "ka": self.config.ka,
                "a": self.filter_a, "b": self.filter_b,
                "form": "f(k) = a f(k-1) + b (y_m3(k) - y3(k)), u_c2(k) = -Ka f(k); \
                         a = exp(-wa d), b = 1 - a (step-invariant)",
            },
            "observer": {
                "k": rows(&self.observer_l),
                "form": "e_p(k|k) = e_p(k|k-1) + K (s(k) - C e_p(k|k-1)), s = y_m - y; \
                         e_p(k+1|k) = Ad e_p(k|k) + Bd (u_m(k) - u(k)) (fixed) or \
                         Bd1 (u_m1 - u_c1) (as printed)",
            },
            "lyapunov_p": rows(&self.p),
            "lyapunov_q": self.config.lyapunov_q,
            "b_bar": rows(&self.b_bar),
            "h_hat": rows(&self.h_hat),
            "b_bar_h_hat": rows(&self.b_bar_h_hat),
            "training_matrix": rows(&self.training),
            "training_gain_steady_state": {
                "fixed": rows(&linear::training_gain(self, false)),
                "printed": rows(&linear::training_gain(self, true)),
                "meaning": "d r / d u_ad at steady state, rigid plant, decentralized loop",
            },
            "adaptation": {
                "gamma_m": self.config.gamma_m, "gamma_n": self.config.gamma_n,
                "sigma_k": self.config.sigma_k, "hidden": HIDDEN, "inputs": NN_INPUTS,
                "m_max": self.config.m_max, "n_max": self.config.n_max,
                "integral_gain": self.config.integral_gain,
                "integral_leak": self.config.integral_leak,
            },
            "rigid_closed_loop_eigenvalues_s": loop_eig,
        })
    }
}

/// A matrix as JSON arrays of rows.
pub fn rows(m: &Mat) -> Value {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<_>>())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_design_passes_its_checks() {
        let d = Design::new(&Params::nominal(), &DesignConfig::default()).unwrap();
        // LQR gain signs: pushing the cart toward a positive tilt (u1 > 0 for theta > 0).
        assert!(d.k[(0, 1)] < 0.0, "k = {}", d.k);
        assert!(linalg::spectral_radius(&d.acl) < 1.0);
    }

    #[test]
    fn factorised_b_bar_h_hat_reproduces_the_u1_column() {
        let d = Design::new(&Params::nominal(), &DesignConfig::default()).unwrap();
        let approx = &d.b_bar * &d.h_hat;
        let e0 = (approx.column(0) - d.b_bar_h_hat.column(0)).norm();
        assert!(e0 < 1e-9 * d.b_bar_h_hat.column(0).norm(), "{e0}");
    }
}
