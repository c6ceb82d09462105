//! Linearisation about upright (theta = 0, q = 0, at rest, no input), modal frequencies, poles.
//!
//! `M0 Qdd + D0 Qd + K0 Q = B0 u` with M0 = M(0, 0); K0 zero but K0_thth = -g S0,
//! K0_thq = K0_qth = -g e^T, K0_qq = K - g G; D0_xx = a2 + Beq, D0_qq = C (modal damping);
//! B0: x row [a1, -ka], theta row [0, -ka L], q rows [0, -ka phi(L)]. State
//! [x, theta, q1..qn, xdot, thetadot, qdot1..qdotn], inputs [u1, u2], outputs [y1, y2, y3] with
//! y3 = xdd + L thdd + phi(L)^T qdd (minus g (theta + phi'(L)^T q) when the accelerometer senses
//! gravity).

use super::model::Model;
use anyhow::{bail, Result};
use nalgebra::{Complex, DMatrix};

/// A continuous-time state-space model dx/dt = A x + B u, y = C x + D u (SI units).
#[derive(Clone, Debug)]
pub struct LinearModel {
    /// A (states x states).
    pub a: DMatrix<f64>,
    /// B (states x 2).
    pub b: DMatrix<f64>,
    /// C (3 x states).
    pub c: DMatrix<f64>,
    /// D (3 x 2).
    pub d: DMatrix<f64>,
    /// State names with units, in order.
    pub state_names: Vec<String>,
    /// Input names with units.
    pub input_names: Vec<String>,
    /// Output names with units.
    pub output_names: Vec<String>,
}

impl LinearModel {
    /// Eigenvalues of A (1/s).
    pub fn poles(&self) -> Vec<Complex<f64>> {
        self.a
            .clone()
            .complex_eigenvalues()
            .iter()
            .copied()
            .collect()
    }

    /// Largest pole magnitude |s| (rad/s).
    pub fn fastest_pole_rad_s(&self) -> f64 {
        self.poles().iter().map(|p| p.norm()).fold(0.0, f64::max)
    }
}

/// The linearised second-order matrices (M0, D0, K0, B0) of `model` about upright.
pub fn second_order(model: &Model) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let n = model.n;
    let dof = 2 + n;
    let g = model.g_m_s2;
    let mut m0 = DMatrix::zeros(dof, dof);
    let mut d0 = DMatrix::zeros(dof, dof);
    let mut k0 = DMatrix::zeros(dof, dof);
    let mut b0 = DMatrix::zeros(dof, 2);
    m0[(0, 0)] = model.m_total_kg;
    m0[(0, 1)] = model.s0_kgm;
    m0[(1, 0)] = model.s0_kgm;
    m0[(1, 1)] = model.i0_kgm2;
    d0[(0, 0)] = model.cart_damping_ns_m;
    k0[(1, 1)] = -g * model.s0_kgm;
    b0[(0, 0)] = model.a1_n_per_v;
    b0[(0, 1)] = -model.ka;
    b0[(1, 1)] = -model.ka * model.length_m;
    for i in 0..n {
        m0[(0, 2 + i)] = model.e[i];
        m0[(2 + i, 0)] = model.e[i];
        m0[(1, 2 + i)] = model.h[i];
        m0[(2 + i, 1)] = model.h[i];
        k0[(1, 2 + i)] = -g * model.e[i];
        k0[(2 + i, 1)] = -g * model.e[i];
        b0[(2 + i, 1)] = -model.ka * model.phi_tip[i];
        for j in 0..n {
            m0[(2 + i, 2 + j)] = model.m[i][j];
            k0[(2 + i, 2 + j)] = model.k[i][j] - g * model.gg[i][j];
            d0[(2 + i, 2 + j)] = model.c[i][j];
        }
    }
    (m0, d0, k0, b0)
}

/// The linearisation of `model` about upright.
pub fn linearize(model: &Model) -> Result<LinearModel> {
    let n = model.n;
    let dof = 2 + n;
    let (m0, d0, k0, b0) = second_order(model);
    let Some(chol) = m0.clone().cholesky() else {
        bail!("the mass matrix at upright is not positive definite");
    };
    let minv_k = chol.solve(&k0);
    let minv_d = chol.solve(&d0);
    let minv_b = chol.solve(&b0);
    let ns = 2 * dof;
    let mut a = DMatrix::zeros(ns, ns);
    let mut b = DMatrix::zeros(ns, 2);
    for i in 0..dof {
        a[(i, dof + i)] = 1.0;
        for j in 0..dof {
            a[(dof + i, j)] = -minv_k[(i, j)];
            a[(dof + i, dof + j)] = -minv_d[(i, j)];
        }
        for j in 0..2 {
            b[(dof + i, j)] = minv_b[(i, j)];
        }
    }
    // y3 = r^T Qdd with r = [1, L, phi(L)].
    let mut r = vec![1.0, model.length_m];
    r.extend_from_slice(&model.phi_tip[..n]);
    let mut c = DMatrix::zeros(3, ns);
    let mut d = DMatrix::zeros(3, 2);
    c[(0, 0)] = 1.0;
    c[(1, 1)] = 1.0;
    for j in 0..ns {
        c[(2, j)] = (0..dof).map(|i| r[i] * a[(dof + i, j)]).sum();
    }
    for j in 0..2 {
        d[(2, j)] = (0..dof).map(|i| r[i] * b[(dof + i, j)]).sum();
    }
    if model.accel_senses_gravity {
        c[(2, 1)] -= model.g_m_s2;
        for i in 0..n {
            c[(2, 2 + i)] -= model.g_m_s2 * model.dphi_tip[i];
        }
    }
    let mut state_names = vec!["x_m".to_string(), "theta_rad".to_string()];
    state_names.extend((1..=n).map(|i| format!("q{i}")));
    state_names.push("xdot_m_s".into());
    state_names.push("thetadot_rad_s".into());
    state_names.extend((1..=n).map(|i| format!("qdot{i}")));
    Ok(LinearModel {
        a,
        b,
        c,
        d,
        state_names,
        input_names: vec!["u1_v".into(), "u2_n".into()],
        output_names: vec!["y1_m".into(), "y2_rad".into(), "y3_m_s2".into()],
    })
}

/// Eigenvalues of the symmetric-definite pencil (k, m), ascending.
pub fn generalized_eigenvalues(k: &DMatrix<f64>, m: &DMatrix<f64>) -> Result<Vec<f64>> {
    let Some(chol) = m.clone().cholesky() else {
        bail!("mass matrix not positive definite");
    };
    let l = chol.l();
    let Some(linv) = l.clone().try_inverse() else {
        bail!("mass matrix singular");
    };
    let s = &linv * k * linv.transpose();
    let s = 0.5 * (&s + s.transpose());
    let mut ev: Vec<f64> = s.symmetric_eigenvalues().iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    Ok(ev)
}

/// Beam natural frequencies with cart and joint locked, gravity off: eigenvalues of (K, M) (Hz).
pub fn clamped_modes_hz(model: &Model) -> Result<Vec<f64>> {
    let n = model.n;
    let k = DMatrix::from_fn(n, n, |i, j| model.k[i][j]);
    let m = DMatrix::from_fn(n, n, |i, j| model.m[i][j]);
    Ok(generalized_eigenvalues(&k, &m)?
        .iter()
        .map(|w2| w2.max(0.0).sqrt() / (2.0 * std::f64::consts::PI))
        .collect())
}

/// Natural frequencies with everything free (cart and joint), gravity and damping off (Hz):
/// the n elastic ones, the two rigid-body zeros left out.
pub fn free_modes_hz(model: &Model) -> Result<Vec<f64>> {
    let mut free = model.clone();
    free.g_m_s2 = 0.0;
    let (m0, _, k0, _) = second_order(&free);
    let ev = generalized_eigenvalues(&k0, &m0)?;
    Ok(ev
        .iter()
        .skip(2)
        .map(|w2| w2.max(0.0).sqrt() / (2.0 * std::f64::consts::PI))
        .collect())
}
