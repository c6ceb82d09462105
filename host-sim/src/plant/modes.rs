//! Assumed modes of the beam: the exact clamped-free mode shapes of a uniform Euler-Bernoulli
//! beam carrying a tip mass Mt with rotary inertia Jt, mass-normalised, and the integrals the
//! equations of motion need (docs/model.md, "The beam's modes"), computed by composite Gauss-Legendre
//! quadrature.
//!
//! Shape i, with x = lambda_i r / L:
//! `phi(r) = cosh x - cos x - sigma (sinh x - sin x)`, which is clamped at the root
//! (phi = phi' = 0). The tip conditions `EI phi''(L) = omega^2 Jt phi'(L)` (moment of the tip
//! inertia) and `EI phi'''(L) = -omega^2 Mt phi(L)` (shear of the tip mass) give, with
//! mu = Mt/(rhoA L), j = Jt/(rhoA L^3), C = cosh l, c = cos l, S = sinh l, s = sin l:
//! `a1 - sigma b1 = 0`, `a2 - sigma b2 = 0` where
//! `a1 = C + c - j l^3 (S + s)`, `b1 = S + s - j l^3 (C - c)`,
//! `a2 = S - s + mu l (C - c)`, `b2 = C + c + mu l (S - s)`,
//! so lambda solves `a1 b2 - a2 b1 = 0` (in a cancellation-free form, found here by scanning and
//! bisection) and
//! sigma = a2/b2 (b2 > 0 for every l > 0). The shapes are evaluated in a cancellation-free form
//! (`cosh x - sigma sinh x = e^-x + (1 - sigma) sinh x` with 1 - sigma computed directly), so the
//! 8th mode is as accurate as the first.

use crate::params::{Beam, Tip};
use anyhow::{bail, Result};

/// Largest number of assumed modes (the parameter file allows 1..=8).
pub const MAX_MODES: usize = 8;

/// Gauss-Legendre points per panel.
const GAUSS_POINTS: usize = 8;
/// Panels of the composite rule along the beam.
const PANELS: usize = 24;

/// One clamped-free mode shape (not normalised): phi, phi', phi'' at an arc length.
#[derive(Clone, Copy, Debug)]
pub struct ModeShape {
    /// Eigenvalue lambda = beta L of the frequency equation (dimensionless).
    pub lambda: f64,
    /// Wavenumber beta = lambda / L (1/m).
    pub beta_1_m: f64,
    /// sigma = a2 / b2.
    sigma: f64,
    /// 1 - sigma, computed without cancellation.
    one_minus_sigma: f64,
    /// Scale applied to the shape (mass normalisation).
    scale: f64,
}

impl ModeShape {
    fn new(lambda: f64, mu: f64, length_m: f64) -> Self {
        let (s, c) = lambda.sin_cos();
        let (sh, ch) = (lambda.sinh(), lambda.cosh());
        let em = (-lambda).exp();
        let b2 = ch + c + mu * lambda * (sh - s);
        let a2 = sh - s + mu * lambda * (ch - c);
        // b2 - a2 = (C - S) + c + s - mu l (C - S) + mu l (c - s), with C - S = e^-l.
        let b2_minus_a2 = em * (1.0 - mu * lambda) + c + s + mu * lambda * (c - s);
        ModeShape {
            lambda,
            beta_1_m: lambda / length_m,
            sigma: a2 / b2,
            one_minus_sigma: b2_minus_a2 / b2,
            scale: 1.0,
        }
    }

    /// (phi, phi' (1/m), phi'' (1/m^2)) at arc length `r_m` from the root.
    pub fn eval(&self, r_m: f64) -> (f64, f64, f64) {
        let x = self.beta_1_m * r_m;
        let (s, c) = x.sin_cos();
        let (sh, ch) = (x.sinh(), x.cosh());
        let em = (-x).exp();
        let (sg, oms) = (self.sigma, self.one_minus_sigma);
        // cosh - sigma sinh = e^-x + (1 - sigma) sinh; sinh - sigma cosh = -e^-x + (1 - sigma) cosh
        let phi = em + oms * sh - c + sg * s;
        let d1 = -em + oms * ch + s + sg * c;
        let d2 = em + oms * sh + c - sg * s;
        let b = self.beta_1_m;
        (
            self.scale * phi,
            self.scale * b * d1,
            self.scale * b * b * d2,
        )
    }
}

/// The frequency function whose roots are the clamped-free eigenvalues lambda
/// (mu = Mt/(rhoA L), j = Jt/(rhoA L^3)): the 2x2 determinant `a1 b2 - a2 b1`, expanded, halved
/// and divided by cosh l:
/// `1/C + c + mu l (c tanh l - s) - j l^3 (s + c tanh l) + mu j l^4 (1/C - c)`.
/// Expanded, the products of cosh-sized terms cancel exactly (`C^2 - S^2 = 1`); evaluating
/// `a1 b2 - a2 b1` as written would lose them to rounding and misplace the 8th root by ~1e-6.
pub fn frequency_determinant(lambda: f64, mu: f64, j: f64) -> f64 {
    let (s, c) = lambda.sin_cos();
    let inv_ch = 1.0 / lambda.cosh();
    let th = lambda.tanh();
    let ml = mu * lambda;
    let jl3 = j * lambda.powi(3);
    inv_ch + c + ml * (c * th - s) - jl3 * (s + c * th) + ml * jl3 * (inv_ch - c)
}

/// The first `count` roots lambda of [`frequency_determinant`], by scanning in steps of 0.01 and
/// bisecting each sign change to machine precision.
pub fn clamped_free_lambdas(mu: f64, j: f64, count: usize) -> Result<Vec<f64>> {
    let mut roots = Vec::with_capacity(count);
    let step = 0.01;
    let mut lo = 1e-3;
    let mut f_lo = frequency_determinant(lo, mu, j);
    while roots.len() < count {
        let hi = lo + step;
        if hi > 200.0 {
            bail!(
                "clamped-free frequency equation: found only {} roots below 200",
                roots.len()
            );
        }
        let f_hi = frequency_determinant(hi, mu, j);
        if f_lo == 0.0 || f_lo.signum() != f_hi.signum() {
            roots.push(bisect(|l| frequency_determinant(l, mu, j), lo, hi));
        }
        lo = hi;
        f_lo = f_hi;
    }
    Ok(roots)
}

/// Bisection of a bracketed sign change of `f` on [a, b].
pub fn bisect(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let mut fa = f(a);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            break;
        }
        let fm = f(m);
        if fm == 0.0 {
            return m;
        }
        if fm.signum() == fa.signum() {
            a = m;
            fa = fm;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// Gauss-Legendre nodes and weights on [-1, 1] (Newton iteration on P_n).
pub fn gauss_legendre<const N: usize>() -> ([f64; N], [f64; N]) {
    let mut x = [0.0; N];
    let mut w = [0.0; N];
    for i in 0..N {
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (N as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, z);
            for k in 2..=N {
                let kf = k as f64;
                let p2 = ((2.0 * kf - 1.0) * z * p1 - (kf - 1.0) * p0) / kf;
                p0 = p1;
                p1 = p2;
            }
            dp = N as f64 * (z * p1 - p0) / (z * z - 1.0);
            let dz = p1 / dp;
            z -= dz;
            if dz.abs() < 1e-16 {
                break;
            }
        }
        x[i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * dp * dp);
    }
    (x, w)
}

/// A square matrix over the modes (only the leading n x n block is used).
pub type ModeMatrix = [[f64; MAX_MODES]; MAX_MODES];
/// A vector over the modes (only the first n entries are used).
pub type ModeVector = [f64; MAX_MODES];

/// The retained modes and the constant integrals of docs/model.md, for mass-normalised shapes
/// (so `m` is the identity up to quadrature error and `k` is diag(omega^2)).
#[derive(Clone, Debug)]
pub struct ModalBasis {
    /// Number of retained modes n.
    pub n: usize,
    /// The shapes (normalised).
    pub shapes: Vec<ModeShape>,
    /// Exact clamped natural frequencies omega_i = lambda_i^2 sqrt(EI/(rhoA L^4)) (rad/s).
    pub omega_rad_s: ModeVector,
    /// phi_i(L).
    pub phi_tip: ModeVector,
    /// phi_i'(L) (1/m).
    pub dphi_tip: ModeVector,
    /// e_i = rhoA int phi_i + Mt phi_i(L) (kg).
    pub e: ModeVector,
    /// h_i = rhoA int r phi_i + Mt L phi_i(L) + Jt phi_i'(L) (kg m).
    pub h: ModeVector,
    /// M_ij = rhoA int phi_i phi_j + Mt phi_i(L) phi_j(L) + Jt phi_i'(L) phi_j'(L) (kg).
    pub m: ModeMatrix,
    /// M^w: M without the Jt term (kg).
    pub mw: ModeMatrix,
    /// K_ij = EI int phi_i'' phi_j'' (N/m).
    pub k: ModeMatrix,
    /// G_ij = int [rhoA (L - s) + Mt] phi_i' phi_j' ds (kg/m); g G is the geometric softening.
    pub g: ModeMatrix,
}

impl ModalBasis {
    /// The first `n` clamped-free modes of `beam` with `tip`.
    pub fn new(beam: &Beam, tip: &Tip, n: usize) -> Result<Self> {
        if !(1..=MAX_MODES).contains(&n) {
            bail!("beam.modes = {n} must be between 1 and {MAX_MODES}");
        }
        let (l, ra, ei) = (beam.length_m, beam.mass_per_length_kg_m, beam.ei_nm2);
        let (mt, jt) = (tip.mass_kg, tip.inertia_kgm2);
        let mu = mt / (ra * l);
        let j = jt / (ra * l.powi(3));
        let lambdas = clamped_free_lambdas(mu, j, n)?;
        let omega0 = (ei / (ra * l.powi(4))).sqrt();
        let mut shapes: Vec<ModeShape> = lambdas
            .iter()
            .map(|&lam| ModeShape::new(lam, mu, l))
            .collect();

        let (xg, wg) = gauss_legendre::<GAUSS_POINTS>();
        let panel = l / PANELS as f64;
        // Quadrature points along the beam: (r, weight).
        let points: Vec<(f64, f64)> = (0..PANELS)
            .flat_map(|p| {
                let a = p as f64 * panel;
                (0..GAUSS_POINTS)
                    .map(move |g| (a + 0.5 * panel * (xg[g] + 1.0), 0.5 * panel * wg[g]))
            })
            .collect();

        // Mass-normalise: raw M_ii with the tip terms.
        for shape in shapes.iter_mut() {
            let mut mii = 0.0;
            for &(r, w) in &points {
                let (p, _, _) = shape.eval(r);
                mii += w * ra * p * p;
            }
            let (pl, dpl, _) = shape.eval(l);
            mii += mt * pl * pl + jt * dpl * dpl;
            let sign = if pl < 0.0 { -1.0 } else { 1.0 };
            shape.scale = sign / mii.sqrt();
        }

        let mut basis = ModalBasis {
            n,
            shapes: shapes.clone(),
            omega_rad_s: [0.0; MAX_MODES],
            phi_tip: [0.0; MAX_MODES],
            dphi_tip: [0.0; MAX_MODES],
            e: [0.0; MAX_MODES],
            h: [0.0; MAX_MODES],
            m: [[0.0; MAX_MODES]; MAX_MODES],
            mw: [[0.0; MAX_MODES]; MAX_MODES],
            k: [[0.0; MAX_MODES]; MAX_MODES],
            g: [[0.0; MAX_MODES]; MAX_MODES],
        };
        for i in 0..n {
            basis.omega_rad_s[i] = lambdas[i] * lambdas[i] * omega0;
            let (pl, dpl, _) = shapes[i].eval(l);
            basis.phi_tip[i] = pl;
            basis.dphi_tip[i] = dpl;
        }
        for &(r, w) in &points {
            let mut v = [(0.0, 0.0, 0.0); MAX_MODES];
            for i in 0..n {
                v[i] = shapes[i].eval(r);
            }
            let axial = ra * (l - r) + mt;
            for i in 0..n {
                basis.e[i] += w * ra * v[i].0;
                basis.h[i] += w * ra * r * v[i].0;
                for jx in 0..n {
                    basis.mw[i][jx] += w * ra * v[i].0 * v[jx].0;
                    basis.k[i][jx] += w * ei * v[i].2 * v[jx].2;
                    basis.g[i][jx] += w * axial * v[i].1 * v[jx].1;
                }
            }
        }
        for i in 0..n {
            let (pi, dpi) = (basis.phi_tip[i], basis.dphi_tip[i]);
            basis.e[i] += mt * pi;
            basis.h[i] += mt * l * pi + jt * dpi;
            for jx in 0..n {
                let (pj, dpj) = (basis.phi_tip[jx], basis.dphi_tip[jx]);
                basis.mw[i][jx] += mt * pi * pj;
                basis.m[i][jx] = basis.mw[i][jx] + jt * dpi * dpj;
            }
        }
        Ok(basis)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_lambdas() {
        let l0 = clamped_free_lambdas(0.0, 0.0, 3).unwrap();
        assert!((l0[0] - 1.875_104_068_711_961).abs() < 1e-9, "{l0:?}");
        assert!((l0[1] - 4.694_091_132_974_175).abs() < 1e-9, "{l0:?}");
        let l1 = clamped_free_lambdas(1.0, 0.0, 1).unwrap();
        assert!((l1[0] - 1.247_917).abs() < 1e-6, "{l1:?}");
    }

    #[test]
    fn gauss_integrates_polynomials() {
        let (x, w) = gauss_legendre::<8>();
        let s: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(14)).sum();
        assert!((s - 2.0 / 15.0).abs() < 1e-14);
    }

    #[test]
    fn shapes_are_clamped_and_orthonormal() {
        let p = crate::Params::nominal();
        let b = ModalBasis::new(&p.beam, &p.tip, 8).unwrap();
        for i in 0..8 {
            let (p0, d0, _) = b.shapes[i].eval(0.0);
            assert!(p0.abs() < 1e-12 && d0.abs() < 1e-10);
            for j in 0..8 {
                let id = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (b.m[i][j] - id).abs() < 1e-12,
                    "M[{i}][{j}] = {}",
                    b.m[i][j]
                );
                let kk = if i == j {
                    b.omega_rad_s[i].powi(2)
                } else {
                    0.0
                };
                assert!((b.k[i][j] - kk).abs() < 1e-7 * b.omega_rad_s[7].powi(2));
            }
        }
    }
}
