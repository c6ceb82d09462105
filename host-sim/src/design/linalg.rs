//! Dense linear algebra for the design (f64): matrix exponential check, discrete Riccati and
//! Lyapunov solvers, each by two independent methods so one can check the other.

use anyhow::{bail, Result};
use nalgebra::DMatrix;

/// Dense f64 matrix.
pub type Mat = DMatrix<f64>;

/// Largest absolute entry.
pub fn max_abs(m: &Mat) -> f64 {
    m.iter().fold(0.0, |a, v| a.max(v.abs()))
}

/// exp(A) by its Taylor series after scaling by 2^-s and squaring back: an independent check of
/// nalgebra's Pade-based `exp()` (used by the design).
pub fn expm_series(a: &Mat) -> Mat {
    let n = a.nrows();
    let norm = max_abs(a) * n as f64;
    let mut s = 0;
    while norm / 2f64.powi(s) > 0.5 {
        s += 1;
    }
    let a_s = a / 2f64.powi(s);
    let mut term = Mat::identity(n, n);
    let mut sum = Mat::identity(n, n);
    for k in 1..40 {
        term = &term * &a_s / k as f64;
        sum += &term;
    }
    for _ in 0..s {
        sum = &sum * &sum;
    }
    sum
}

/// ZOH discretisation of xdot = A x + B u over `d` seconds: exp([[A, B], [0, 0]] d) = [[Ad, Bd],
/// [0, I]].
pub fn zoh(a: &Mat, b: &Mat, d: f64) -> (Mat, Mat) {
    let (n, m) = (a.nrows(), b.ncols());
    let mut aug = Mat::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(a);
    aug.view_mut((0, n), (n, m)).copy_from(b);
    let e = (aug * d).exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

fn inv(m: &Mat, what: &str) -> Result<Mat> {
    match m.clone().try_inverse() {
        Some(i) => Ok(i),
        None => bail!("{what}: singular matrix"),
    }
}

/// Residual of the discrete algebraic Riccati equation
/// X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q (max abs entry).
pub fn dare_residual(a: &Mat, b: &Mat, q: &Mat, r: &Mat, x: &Mat) -> Result<f64> {
    let s = r + b.transpose() * x * b;
    let k = inv(&s, "R + B'XB")? * b.transpose() * x * a;
    let rhs = a.transpose() * x * a - a.transpose() * x * b * &k + q;
    Ok(max_abs(&(rhs - x)))
}

/// DARE by iterating the Riccati difference equation from X = Q to a fixed point.
pub fn dare_iterate(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<Mat> {
    let mut x = q.clone();
    for _ in 0..2_000_000 {
        let s = r + b.transpose() * &x * b;
        let k = inv(&s, "R + B'XB")? * b.transpose() * &x * a;
        let next = a.transpose() * &x * a - a.transpose() * &x * b * k + q;
        let next = (&next + next.transpose()) * 0.5;
        let change = max_abs(&(&next - &x));
        x = next;
        if change <= 1e-13 * max_abs(&x).max(1.0) {
            return Ok(x);
        }
    }
    bail!("Riccati iteration did not converge")
}

/// DARE by the structure-preserving doubling algorithm (Chu, Fan, Lin 2005):
/// A_{k+1} = A_k W A_k, G_{k+1} = G_k + A_k W G_k A_k', H_{k+1} = H_k + A_k' H_k W A_k with
/// W = (I + G_k H_k)^-1; H converges quadratically to X.
pub fn dare_doubling(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<Mat> {
    let n = a.nrows();
    let mut ak = a.clone();
    let mut gk = b * inv(r, "R")? * b.transpose();
    let mut hk = q.clone();
    for _ in 0..200 {
        let w = inv(&(Mat::identity(n, n) + &gk * &hk), "I + GH")?;
        let a_next = &ak * &w * &ak;
        let g_next = &gk + &ak * &w * &gk * ak.transpose();
        let h_next = &hk + ak.transpose() * &hk * &w * &ak;
        let change = max_abs(&(&h_next - &hk));
        ak = a_next;
        gk = (&g_next + g_next.transpose()) * 0.5;
        hk = (&h_next + h_next.transpose()) * 0.5;
        if change <= 1e-14 * max_abs(&hk).max(1.0) {
            return Ok(hk);
        }
    }
    bail!("doubling did not converge")
}

/// Residual of the discrete Lyapunov equation A'PA - P + Q = 0 (max abs entry).
pub fn dlyap_residual(a: &Mat, q: &Mat, p: &Mat) -> f64 {
    max_abs(&(a.transpose() * p * a - p + q))
}

/// Discrete Lyapunov A'PA - P + Q = 0 by the Kronecker form (I - A'(x)A') vec P = vec Q.
pub fn dlyap_kron(a: &Mat, q: &Mat) -> Result<Mat> {
    let n = a.nrows();
    let at = a.transpose();
    let big = Mat::identity(n * n, n * n) - at.kronecker(&at);
    let vq = Mat::from_column_slice(n * n, 1, q.as_slice());
    let Some(vp) = big.lu().solve(&vq) else {
        bail!("Lyapunov equation singular: A has eigenvalues with product 1")
    };
    let p = Mat::from_column_slice(n, n, vp.as_slice());
    Ok((&p + p.transpose()) * 0.5)
}

/// Discrete Lyapunov by Smith's doubling: P = sum_k (A')^k Q A^k, summed in 2^j blocks.
pub fn dlyap_smith(a: &Mat, q: &Mat) -> Result<Mat> {
    let mut p = q.clone();
    let mut ak = a.clone();
    for _ in 0..60 {
        let add = ak.transpose() * &p * &ak;
        p += &add;
        ak = &ak * &ak;
        if max_abs(&add) <= 1e-16 * max_abs(&p) {
            return Ok(p);
        }
    }
    bail!("Smith iteration did not converge (A not Schur stable?)")
}

/// Largest eigenvalue modulus (spectral radius).
pub fn spectral_radius(a: &Mat) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .fold(0.0, |m, e| m.max(e.norm()))
}

/// Eigenvalues as (re, im) pairs, sorted by decreasing modulus.
pub fn eigenvalues(a: &Mat) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = a
        .complex_eigenvalues()
        .iter()
        .map(|e| (e.re, e.im))
        .collect();
    v.sort_by(|x, y| (y.0.hypot(y.1)).total_cmp(&x.0.hypot(x.1)));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_a() -> Mat {
        Mat::from_row_slice(
            4,
            4,
            &[
                0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -3.0, -7.0, 0.0, 0.0, 30.0, 9.0, 0.0,
            ],
        )
    }

    #[test]
    fn pade_exp_matches_series() {
        for d in [0.002, 0.1, 1.0] {
            let a = test_a() * d;
            let e1 = a.clone().exp();
            let e2 = expm_series(&a);
            let err = max_abs(&(&e1 - &e2)) / max_abs(&e1);
            assert!(err < 1e-12, "d = {d}: relative difference {err}");
        }
    }

    #[test]
    fn riccati_methods_agree_and_solve() {
        let (ad, bd) = zoh(
            &test_a(),
            &Mat::from_column_slice(4, 1, &[0.0, 0.0, 1.0, -2.0]),
            0.01,
        );
        let q = Mat::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 6.0, 0.0, 0.0]));
        let r = Mat::from_element(1, 1, 4e-4);
        let x1 = dare_iterate(&ad, &bd, &q, &r).unwrap();
        let x2 = dare_doubling(&ad, &bd, &q, &r).unwrap();
        let scale = max_abs(&x1);
        assert!(dare_residual(&ad, &bd, &q, &r, &x1).unwrap() < 1e-9 * scale);
        assert!(dare_residual(&ad, &bd, &q, &r, &x2).unwrap() < 1e-9 * scale);
        assert!(max_abs(&(&x1 - &x2)) < 1e-8 * scale);
    }

    #[test]
    fn lyapunov_methods_agree_and_solve() {
        let (ad, _) = zoh(
            &(test_a() - Mat::identity(4, 4) * 8.0),
            &Mat::zeros(4, 1),
            0.01,
        );
        let q = Mat::identity(4, 4);
        let p1 = dlyap_kron(&ad, &q).unwrap();
        let p2 = dlyap_smith(&ad, &q).unwrap();
        assert!(dlyap_residual(&ad, &q, &p1) < 1e-9 * max_abs(&p1));
        assert!(max_abs(&(&p1 - &p2)) < 1e-9 * max_abs(&p1));
    }
}
