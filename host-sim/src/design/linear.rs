//! An f64 mirror of the firmware controller's linear part, as a step function that is linear
//! in (state, inputs); matrices are read off it by probing with unit vectors.
//!
//! State (16): z = LQG state x_hat(k|k-1) (0..4), filter f(k-1) (4), reference model x_m
//! (5..9), u_m1(k-1) (9), error observer e_p(k|k-1) (10..14), integrator u_ad (14..16).
//!
//! `coordinated` is linearised about its initial weights (M = 0, N = 0): there the network is
//! exactly the `integral` law with gain Gamma_M * HIDDEN / 4 and leak Gamma_M k.
//!
//! For [`LinearController::discrete_ss`] the reference model is left out: it is driven by no
//! input (autonomous, y_d = 0), so it only adds an exogenous signal and its own stable
//! eigenvalues; it is set to zero. The states a mode does not use are left out too.

use super::linalg::Mat;
use super::{ControllerMode, Design, HIDDEN};

/// Number of states of the full linear controller.
pub const NS: usize = 16;

/// The linear controller in one mode.
#[derive(Clone, Debug)]
pub struct LinearController<'a> {
    d: &'a Design,
    mode: ControllerMode,
    printed_observer: bool,
}

/// Outputs of one step.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepOut {
    /// Applied inputs [u1, u2].
    pub u: [f64; 2],
    /// Training signal r.
    pub r: [f64; 2],
}

fn mv(m: &Mat, x: &[f64]) -> Vec<f64> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)] * x[j]).sum())
        .collect()
}

impl<'a> LinearController<'a> {
    /// The controller of `design` in `mode`; `printed_observer` selects the observer variant.
    pub fn new(design: &'a Design, mode: ControllerMode, printed_observer: bool) -> Self {
        Self {
            d: design,
            mode,
            printed_observer,
        }
    }

    fn adaptive_gains(&self) -> Option<(f64, f64)> {
        let c = &self.d.config;
        match self.mode {
            ControllerMode::Integral => Some((c.integral_gain, c.integral_leak)),
            ControllerMode::Coordinated => {
                Some((c.gamma_m * HIDDEN as f64 * 0.25, c.gamma_m * c.sigma_k))
            }
            _ => None,
        }
    }

    /// One period: state s (NS), measurements y = [y1, y2, y3], an external u_ad added to the
    /// adaptive one (for the training-signal gain). Returns the next state and the outputs.
    pub fn step(&self, s: &[f64], y: [f64; 3], u_ad_ext: [f64; 2]) -> (Vec<f64>, StepOut) {
        let d = self.d;
        let dt = d.rigid.d_s;
        let z = &s[0..4];
        let xm = &s[5..9];
        let eh = &s[10..14];
        let nu = [y[0] - z[0], y[1] - z[1]];
        let lnu = mv(&d.l, &nu);
        let xh: Vec<f64> = (0..4).map(|i| z[i] + lnu[i]).collect();
        let uc1 = -mv(&d.k, &xh)[0];
        let z_next = mv(&d.acl, &xh);
        let um1 = -mv(&d.k, xm)[0];
        let ym3 = mv(&d.rigid.c3, xm)[0] + d.rigid.d3[(0, 0)] * s[9];
        let f = d.filter_a * s[4] + d.filter_b * (ym3 - y[2]);
        let uc2 = if self.mode == ControllerMode::Lqg {
            0.0
        } else {
            -d.config.ka * f
        };
        let se = [xm[0] - y[0], xm[1] - y[1]];
        let inn = [se[0] - eh[0], se[1] - eh[1]];
        let lo = mv(&d.observer_l, &inn);
        let ehk: Vec<f64> = (0..4).map(|i| eh[i] + lo[i]).collect();
        let mut e9 = ehk.clone();
        e9.extend((0..4).map(|i| xm[i] - z[i]));
        e9.push(f);
        let r = mv(&d.training.transpose(), &e9);
        let (uad, uad_next) = match self.adaptive_gains() {
            Some((g, leak)) => {
                let ua = [s[14], s[15]];
                (
                    ua,
                    [
                        ua[0] - dt * (g * r[0] + leak * ua[0]),
                        ua[1] - dt * (g * r[1] + leak * ua[1]),
                    ],
                )
            }
            None => ([0.0; 2], [0.0; 2]),
        };
        let u = [uc1 - uad[0] - u_ad_ext[0], uc2 - uad[1] - u_ad_ext[1]];
        let du = if self.printed_observer {
            [um1 - uc1, 0.0]
        } else {
            [um1 - u[0], -u[1]]
        };
        let ad_e = mv(&d.rigid.ad, &ehk);
        let bd_u = mv(&d.rigid.bd, &du);
        let mut next = vec![0.0; NS];
        next[0..4].copy_from_slice(&z_next);
        next[4] = f;
        next[5..9].copy_from_slice(&mv(&d.acl, xm));
        next[9] = um1;
        for i in 0..4 {
            next[10 + i] = ad_e[i] + bd_u[i];
        }
        next[14] = uad_next[0];
        next[15] = uad_next[1];
        (next, StepOut { u, r: [r[0], r[1]] })
    }

    /// The states this mode keeps in [`Self::discrete_ss`].
    pub fn kept_states(&self) -> Vec<usize> {
        match self.mode {
            ControllerMode::Lqg => (0..4).collect(),
            ControllerMode::Decentralized => (0..5).collect(),
            ControllerMode::Coordinated | ControllerMode::Integral => {
                (0..5).chain(10..16).collect()
            }
        }
    }

    /// (Ac, Bc, Cc, Dc): x_c(k+1) = Ac x_c + Bc y(k), u(k) = Cc x_c + Dc y(k), y = [y1, y2,
    /// y3], u = [u1, u2]. States: [`Self::kept_states`] of the full state (see the module doc).
    pub fn discrete_ss(&self) -> (Mat, Mat, Mat, Mat) {
        let keep = self.kept_states();
        let n = keep.len();
        let (mut ac, mut bc, mut cc, mut dc) = (
            Mat::zeros(n, n),
            Mat::zeros(n, 3),
            Mat::zeros(2, n),
            Mat::zeros(2, 3),
        );
        for (j, &sj) in keep.iter().enumerate() {
            let mut s = vec![0.0; NS];
            s[sj] = 1.0;
            let (next, out) = self.step(&s, [0.0; 3], [0.0; 2]);
            for (i, &si) in keep.iter().enumerate() {
                ac[(i, j)] = next[si];
            }
            cc[(0, j)] = out.u[0];
            cc[(1, j)] = out.u[1];
        }
        for j in 0..3 {
            let mut y = [0.0; 3];
            y[j] = 1.0;
            let (next, out) = self.step(&[0.0; NS], y, [0.0; 2]);
            for (i, &si) in keep.iter().enumerate() {
                bc[(i, j)] = next[si];
            }
            dc[(0, j)] = out.u[0];
            dc[(1, j)] = out.u[1];
        }
        (ac, bc, cc, dc)
    }
}

/// The loop closed on the rigid model (plant x (4), u(k-1) (2) for the y3 sensed with the held
/// input, then the full controller state): x' = A x + B u_ad_ext, r = C x + D u_ad_ext.
pub fn rigid_closed_loop(
    design: &Design,
    mode: ControllerMode,
    printed_observer: bool,
) -> (Mat, Mat, Mat, Mat) {
    let ctl = LinearController::new(design, mode, printed_observer);
    let rm = &design.rigid;
    let n = 6 + NS;
    let step = |s: &[f64], ext: [f64; 2]| -> (Vec<f64>, [f64; 2]) {
        let x = &s[0..4];
        let up = &s[4..6];
        let cx = mv(&rm.c, x);
        let y3 = mv(&rm.c3, x)[0] + mv(&rm.d3, up)[0];
        let (cnext, out) = ctl.step(&s[6..], [cx[0], cx[1], y3], ext);
        let xa = mv(&rm.ad, x);
        let xb = mv(&rm.bd, &out.u);
        let mut next: Vec<f64> = (0..4).map(|i| xa[i] + xb[i]).collect();
        next.extend_from_slice(&out.u);
        next.extend(cnext);
        (next, out.r)
    };
    let (mut a, mut b, mut c, mut d) = (
        Mat::zeros(n, n),
        Mat::zeros(n, 2),
        Mat::zeros(2, n),
        Mat::zeros(2, 2),
    );
    for j in 0..n {
        let mut s = vec![0.0; n];
        s[j] = 1.0;
        let (next, r) = step(&s, [0.0; 2]);
        for i in 0..n {
            a[(i, j)] = next[i];
        }
        c[(0, j)] = r[0];
        c[(1, j)] = r[1];
    }
    for j in 0..2 {
        let mut e = [0.0; 2];
        e[j] = 1.0;
        let (next, r) = step(&vec![0.0; n], e);
        for i in 0..n {
            b[(i, j)] = next[i];
        }
        d[(0, j)] = r[0];
        d[(1, j)] = r[1];
    }
    (a, b, c, d)
}

/// Steady-state gain d r / d u_ad (2x2) for a constant external u_ad, in the decentralized loop
/// on the rigid model: the sign the adaptation's stability needs is positive on the diagonal
/// (r = e' P B H and V = e' P e decreases when u_ad moves against r).
pub fn training_gain(design: &Design, printed_observer: bool) -> Mat {
    let (a, b, c, d) = rigid_closed_loop(design, ControllerMode::Decentralized, printed_observer);
    let n = a.nrows();
    let ss = (Mat::identity(n, n) - a)
        .lu()
        .solve(&b)
        .expect("closed loop has no eigenvalue at 1");
    c * ss + d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::{linalg::spectral_radius, DesignConfig};
    use crate::Params;

    fn design() -> Design {
        Design::new(&Params::nominal(), &DesignConfig::default()).unwrap()
    }

    #[test]
    fn lqg_on_the_rigid_model_is_stable_and_matches_separation() {
        let d = design();
        let (a, ..) = rigid_closed_loop(&d, ControllerMode::Lqg, false);
        // Separation: the LQG loop's eigenvalues are those of Ad - Bd1 K and of the estimator
        // (plus the observer's and the reference model's, which the loop does not feed back).
        let rho = spectral_radius(&a);
        assert!(rho < 1.0, "spectral radius {rho}");
        let lqr = spectral_radius(&d.acl);
        let est = spectral_radius(&d.estimator_error_matrix());
        assert!((rho - lqr.max(est)).abs() < 1e-9, "{rho} vs {lqr}, {est}");
        // Every LQR and estimator eigenvalue is one of the loop's.
        let ev = crate::design::linalg::eigenvalues(&a);
        for m in [d.acl.clone(), d.estimator_error_matrix()] {
            for (re, im) in crate::design::linalg::eigenvalues(&m) {
                let near = ev.iter().any(|e| (e.0 - re).hypot(e.1 - im) < 1e-6);
                assert!(near, "eigenvalue {re} + {im}i of the separation missing");
            }
        }
    }

    #[test]
    fn every_mode_is_stable_on_the_rigid_model() {
        let d = design();
        for m in ControllerMode::ALL {
            for printed in [false, true] {
                let (a, ..) = rigid_closed_loop(&d, m, printed);
                let rho = spectral_radius(&a);
                if printed && matches!(m, ControllerMode::Coordinated | ControllerMode::Integral) {
                    // The printed observer makes the adaptation positive feedback.
                    assert!(rho > 1.0, "{m:?} printed: spectral radius {rho}");
                } else {
                    assert!(rho < 1.0, "{m:?}: spectral radius {rho}");
                }
            }
        }
    }

    #[test]
    fn training_signal_sign_fixed_versus_printed() {
        let d = design();
        let fixed = training_gain(&d, false);
        let printed = training_gain(&d, true);
        eprintln!("fixed {fixed} printed {printed}");
        // The fixed observer: positive gain from u_ad to r on both channels.
        assert!(fixed[(0, 0)] > 0.0 && fixed[(1, 1)] > 0.0, "{fixed}");
        // As printed, the u2 channel's sign flips (docs/design-notes.md, the error observer).
        assert!(printed[(1, 1)] < 0.0, "{printed}");
    }
}
