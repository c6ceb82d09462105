//! The adaptation law (21) with sigma-modification, discretised by forward Euler at d, plus a
//! Frobenius-norm bound on each weight matrix:
//!
//! Mdot = -Gamma_M [(sigma - sigma' N' mu) r + k M],
//! Ndot = -Gamma_N [mu r M' sigma' + k N],
//!
//! with r = [r1, r2] the training signal (22), sigma' = diag(sigma (1 - sigma)). Both updates use
//! the weights of period k (M in Ndot is the old M). After the step, a matrix whose Frobenius
//! norm exceeds its bound is scaled back onto the bound (flagged in the command's status).
//!
//! Each weight matrix gets one rank-1 update per period, written column by column of the
//! stored transposes (see [`Weights`]) with nalgebra's iterators (no index, no bounds check):
//! M'[:, j] -= gm (a_j r + k M'[:, j]) and N'[:, i] -= gn (mu_i rm + k N'[:, i]).
//! `Matrix::ger` (W = alpha x y' + beta W) would fold the leak into beta = 1 - gamma d k, and
//! 1 - 4e-6 rounded to f32 moves the leak rate by up to 0.75 %: the law is kept as (21) reads.

use crate::linalg::{sqrt, sum_sq, Mat, Vector};
use crate::shlnn::{Forward, Weights, INPUTS, OUTPUTS};

/// Designed gains (generated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptationCoeffs {
    /// Gamma_M (times I).
    pub gamma_m: f32,
    /// Gamma_N (times I).
    pub gamma_n: f32,
    /// sigma-modification k.
    pub sigma_k: f32,
    /// Euler step d (s).
    pub dt_s: f32,
    /// Frobenius bound on M-hat.
    pub m_max: f32,
    /// Frobenius bound on N-hat.
    pub n_max: f32,
}

/// What the update reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateOut {
    /// A bound was applied.
    pub clipped: bool,
    /// ||M-hat||_F after the update.
    pub norm_m: f32,
    /// ||N-hat||_F after the update.
    pub norm_n: f32,
}

/// One Euler step of law (21) from the forward pass `f` at input `mu` and training signal `r`.
pub fn update(
    c: &AdaptationCoeffs,
    w: &mut Weights,
    f: &Forward,
    mu: &Vector<INPUTS>,
    r: [f32; OUTPUTS],
) -> UpdateOut {
    let gm = c.gamma_m * c.dt_s;
    let gn = c.gamma_n * c.dt_s;
    let k = c.sigma_k;
    let r = Vector::from(r);
    // (M r)_j sigma'_j with the old M: M r = (M')' r, a dot product of two per neuron.
    let rm = w.m_t.tr_mul(&r).component_mul(&f.dsigma);
    // sigma - sigma' N' mu.
    let a = f.sigma - f.dsigma.component_mul(&f.z);
    for (mut col, a_j) in w.m_t.column_iter_mut().zip(a.as_slice()) {
        col.zip_apply(&r, |m, r_o| *m -= gm * (a_j * r_o + k * *m));
    }
    for (mut col, mu_i) in w.n_t.column_iter_mut().zip(mu.as_slice()) {
        col.zip_apply(&rm, |n, rm_j| *n -= gn * (mu_i * rm_j + k * *n));
    }
    let (cm, norm_m) = clip(&mut w.m_t, c.m_max);
    let (cn, norm_n) = clip(&mut w.n_t, c.n_max);
    UpdateOut {
        clipped: cm || cn,
        norm_m,
        norm_n,
    }
}

/// Scales `m` onto the Frobenius ball of radius `max`; returns (clipped, norm after).
fn clip<const R: usize, const C: usize>(m: &mut Mat<R, C>, max: f32) -> (bool, f32) {
    let sq = sum_sq(m);
    if sq > max * max {
        m.scale_mut(max / sqrt(sq));
        (true, sqrt(sum_sq(m)))
    } else {
        (false, sqrt(sq))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shlnn::{forward, input_vector, HIDDEN};

    const C: AdaptationCoeffs = AdaptationCoeffs {
        gamma_m: 0.1,
        gamma_n: 0.5,
        sigma_k: 0.02,
        dt_s: 0.002,
        m_max: 50.0,
        n_max: 50.0,
    };

    /// From M = 0, N = 0: sigma = 1/2, N' mu = 0, so Mdot = -Gamma_M r / 2 on every row and
    /// Ndot = 0 (M = 0): M(1) = -0.002 * 0.1 * 0.5 * r = -1e-4 r.
    #[test]
    fn first_step_from_zero_by_hand() {
        let mut w = Weights::default();
        let mu = input_vector(&[[0.1, -0.2, 3.0]; 3], [2.0, -1.0]);
        let f = forward(&w, &mu);
        let out = update(&C, &mut w, &f, &mu, [2.0, -4.0]);
        let m = w.m();
        for j in 0..HIDDEN {
            assert!((m[(j, 0)] - -2e-4).abs() < 1e-10);
            assert!((m[(j, 1)] - 4e-4).abs() < 1e-10);
        }
        assert_eq!(w.n(), Mat::<INPUTS, HIDDEN>::zeros());
        assert!(!out.clipped);
        assert!((out.norm_m - (10.0f32 * (4e-8 + 16e-8)).sqrt()).abs() < 1e-8);
    }

    /// A step with every term live, against the formula evaluated by hand in f64 for one
    /// neuron: N' mu = ln 3 on neuron 0 (sigma = 3/4, sigma' = 3/16), M[0] = [1, 2].
    #[test]
    fn general_step_by_hand() {
        let mut w = Weights::default();
        let ln3 = 3f32.ln();
        w.n_t[(0, 0)] = ln3; // mu[0] = 1 (bias), so z_0 = ln 3
        w.m_t[(0, 0)] = 1.0;
        w.m_t[(1, 0)] = 2.0;
        let mu = input_vector(&[[0.5, 0.0, 0.0], [0.0; 3], [0.0; 3]], [0.0, 0.0]);
        let f = forward(&w, &mu);
        let r = [0.4f32, -0.1];
        let old = w;
        update(&C, &mut w, &f, &mu, r);
        let (m, n, old_m) = (w.m(), w.n(), old.m());
        let (s, ds, z) = (0.75f64, 0.1875f64, ln3 as f64);
        let a = s - ds * z;
        for o in 0..2 {
            let m0 = old_m[(0, o)] as f64;
            let expect = m0 - 0.002 * 0.1 * (a * r[o] as f64 + 0.02 * m0);
            assert!((m[(0, o)] as f64 - expect).abs() < 1e-6, "M[0][{o}]");
        }
        let rm = (r[0] as f64 * 1.0 + r[1] as f64 * 2.0) * ds;
        let n00 = ln3 as f64 - 0.002 * 0.5 * (1.0 * rm + 0.02 * ln3 as f64);
        assert!((n[(0, 0)] as f64 - n00).abs() < 1e-6);
        let n10 = -0.002 * 0.5 * (0.5 * rm);
        assert!((n[(1, 0)] as f64 - n10).abs() < 1e-8);
        // Neuron 1 (z = 0, M = 0): only the sigma term on M, nothing on N.
        assert!((m[(1, 0)] as f64 - -0.002 * 0.1 * 0.5 * 0.4).abs() < 1e-9);
        assert_eq!(n[(1, 1)], 0.0);
    }

    #[test]
    fn norm_bound_clips_onto_the_ball() {
        let mut w = Weights {
            m_t: Mat::repeat(100.0),
            ..Weights::default()
        };
        let mu = input_vector(&[[0.0; 3]; 3], [0.0, 0.0]);
        let f = forward(&w, &mu);
        let out = update(&C, &mut w, &f, &mu, [0.0, 0.0]);
        assert!(out.clipped);
        assert!((out.norm_m - 50.0).abs() < 1e-3);
    }
}
