//! The nonlinear equations of motion of the cart, the pinned flexible beam and the tip mass
//! (docs/model.md), as an immutable [`Model`] that gives accelerations, energy, momentum and the
//! tip kinematics of a state. The integrator is elsewhere (`integrator.rs`).
//!
//! # Derivation (docs/model.md writes it out)
//! Generalised coordinates Q = [x, theta, q1..qn]. A beam point at arc length r sits at
//! `R = (x, 0) + r e_a + w e_p`, e_a = (sin th, cos th), e_p = (cos th, -sin th),
//! w = phi(r)^T q, so `Rdot = xd e_X + (r thd + wd) e_p - w thd e_a`. Integrating
//! `1/2 rhoA |Rdot|^2` over the beam, adding the tip mass at r = L, its rotary inertia
//! `1/2 Jt (thd + betad)^2` and the hub `1/2 Jh thd^2` gives the kinetic energy T. The potential
//! V is the strain energy, gravity on `R . e_Y`, and the foreshortening of the inextensible beam
//! (`u(s) = 1/2 int_0^s w'^2` along e_a), which gives the `-1/2 g cos th q^T G q` term.
//! Lagrange's equations of these T and V give the three equations below term by term (the
//! `xd thd` terms of dT/dth cancel against d/dt of the x coupling), and the virtual work of the
//! follower force `-ka u2 b2` on `dR_L = dx e_X + (L dth + dw_L) e_p - w_L dth e_a` (with
//! e_X.b2 = cos(th+beta), e_p.b2 = cos beta, e_a.b2 = -sin beta) gives their right-hand sides.
//! y3 is the kinematic tip acceleration along b2. The tests in `tests/plant_*.rs` check all of
//! this numerically (energy and momentum conservation, the power balance, y3 against a
//! derivative of the tip velocity, exact beam frequencies, Greenhill).
//!
//! Two remarks on the model:
//! - with modal damping on, the linearisation's q block has `C = diag(2 zeta omega_i)`
//!   (mass-normalised modes) besides the cart's damping;
//! - like the usual linear-elastic assumed-modes model, it keeps the foreshortening in the
//!   gravity potential but not in the kinetic energy: the centrifugal term
//!   `-1/2 thd^2 q^T G_c q` with `G_c = int [rhoA (L^2 - s^2)/2 + Mt L] phi' phi'` (and the
//!   matching `xd thd` and `xd` couplings of the foreshortening, of the same order) are left out,
//!   so the q stiffness `K - thd^2 M^w` softens with spin instead of stiffening. The relative
//!   error is of order thd^2/omega_1^2: about 1 % at 1.5 rad/s for the nominal plant
//!   (omega_1 = 14.7 rad/s). The model stays conservative (the energy test holds for any swing),
//!   but fast spins (|thd| approaching omega_1) are outside its validity.
//!
//! Structural damping is `C qd` on the q rows, `C = diag(2 zeta omega_i)`. The state-dependent
//! mass matrix is solved at every evaluation, on the stack, by block elimination: its modal block
//! is constant and factored once (Cholesky) at construction, the 2x2 Schur complement of the
//! (x, theta) block is solved per evaluation. [`Model::mass_matrix`] and [`cholesky_solve`] give
//! the full (2+n) matrix and a general solve, which the tests use to check the block solve.

use super::modes::{ModalBasis, ModeMatrix, ModeVector, MAX_MODES};
use crate::params::Params;
use anyhow::{bail, Result};

/// Largest number of degrees of freedom (x, theta and up to 8 modes).
pub const MAX_DOF: usize = 2 + MAX_MODES;

/// The held actuator inputs, and an external force at the tip.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Input {
    /// Cart motor voltage u1 (V).
    pub u1_v: f64,
    /// Tip thruster command u2 (N per ka).
    pub u2_n: f64,
    /// A disturbance force on the tip along +b2 (N), normal to the beam at the tip (+X when
    /// upright): a scenario's impulse ([`crate::plant::Plant::push_tip`]); 0 otherwise. It
    /// enters where the thruster's force -ka u2 b2 does, as F b2.
    pub tip_n: f64,
}

/// Immutable coefficients of the equations of motion (SI units).
#[derive(Clone, Debug)]
pub struct Model {
    /// Number of elastic modes n (0 for the rigid cart-pendulum).
    pub n: usize,
    /// Cart plus pendulum mass m_c + m_t (kg).
    pub m_total_kg: f64,
    /// First moment of beam and tip about the pivot S0 (kg m).
    pub s0_kgm: f64,
    /// Inertia about the pivot I0 (kg m^2).
    pub i0_kgm2: f64,
    /// Gravity g (m/s^2).
    pub g_m_s2: f64,
    /// Motor gain a1 (N/V).
    pub a1_n_per_v: f64,
    /// Viscous cart damping a2 + Beq (N s/m).
    pub cart_damping_ns_m: f64,
    /// Thruster gain ka (N per unit u2).
    pub ka: f64,
    /// Beam length L (m).
    pub length_m: f64,
    /// e_i (kg).
    pub e: ModeVector,
    /// h_i (kg m).
    pub h: ModeVector,
    /// phi_i(L).
    pub phi_tip: ModeVector,
    /// phi_i'(L) (1/m).
    pub dphi_tip: ModeVector,
    /// Modal mass M (kg).
    pub m: ModeMatrix,
    /// M without the tip inertia term, M^w (kg).
    pub mw: ModeMatrix,
    /// Modal stiffness K (N/m).
    pub k: ModeMatrix,
    /// Geometric matrix G (kg/m).
    pub gg: ModeMatrix,
    /// Modal damping C (N s/m).
    pub c: ModeMatrix,
    /// Clamped natural frequencies of the retained modes (rad/s).
    pub omega_rad_s: ModeVector,
    /// y3 includes the gravity component -g sin(theta + beta).
    pub accel_senses_gravity: bool,
    /// Factors of the constant modal mass block, from `m`, `e`, `h` at construction (change
    /// those only through the constructors).
    mass_solve: MassSolve,
}

/// The constant parts of the mass matrix solve: M_qq^-1, M_qq^-1 e, M_qq^-1 h and the scalars
/// e^T M_qq^-1 e, e^T M_qq^-1 h, h^T M_qq^-1 h.
#[derive(Clone, Debug, Default)]
struct MassSolve {
    m_qq_inv: ModeMatrix,
    mi_e: ModeVector,
    mi_h: ModeVector,
    e_mi_e: f64,
    e_mi_h: f64,
    h_mi_h: f64,
}

impl MassSolve {
    fn new(n: usize, m: &ModeMatrix, e: &ModeVector, h: &ModeVector) -> Result<Self> {
        let mut out = MassSolve::default();
        for col in 0..n {
            let mut a = [[0.0; MAX_DOF]; MAX_DOF];
            let mut b = [0.0; MAX_DOF];
            for i in 0..n {
                for j in 0..n {
                    a[i][j] = m[i][j];
                }
            }
            b[col] = 1.0;
            if !cholesky_solve(&mut a, &mut b, n) {
                bail!("the modal mass matrix is not positive definite");
            }
            for i in 0..n {
                out.m_qq_inv[i][col] = b[i];
            }
        }
        for i in 0..n {
            for j in 0..n {
                out.mi_e[i] += out.m_qq_inv[i][j] * e[j];
                out.mi_h[i] += out.m_qq_inv[i][j] * h[j];
            }
        }
        for i in 0..n {
            out.e_mi_e += e[i] * out.mi_e[i];
            out.e_mi_h += e[i] * out.mi_h[i];
            out.h_mi_h += h[i] * out.mi_h[i];
        }
        Ok(out)
    }
}

/// Quantities of one state that several outputs share.
#[derive(Clone, Copy, Debug)]
struct Terms {
    c: f64,
    s: f64,
    cb: f64,
    sb: f64,
    c_tb: f64,
    s_tb: f64,
    eq: f64,
    eqd: f64,
    w_l: f64,
    wd_l: f64,
}

impl Model {
    /// The flexible plant of `params` (its `beam.modes` clamped-free modes).
    pub fn flexible(params: &Params) -> Result<Self> {
        let basis = ModalBasis::new(&params.beam, &params.tip, params.beam.modes)?;
        let mut model = Self::rigid(params);
        model.n = basis.n;
        model.e = basis.e;
        model.h = basis.h;
        model.phi_tip = basis.phi_tip;
        model.dphi_tip = basis.dphi_tip;
        model.m = basis.m;
        model.mw = basis.mw;
        model.k = basis.k;
        model.gg = basis.g;
        model.omega_rad_s = basis.omega_rad_s;
        for i in 0..basis.n {
            model.c[i][i] = 2.0 * params.beam.damping_ratio * basis.omega_rad_s[i] * basis.m[i][i];
        }
        model.mass_solve = MassSolve::new(model.n, &model.m, &model.e, &model.h)?;
        Ok(model)
    }

    /// The rigid cart-pendulum with `params.rigid_body()` constants and no elastic modes.
    pub fn rigid(params: &Params) -> Self {
        let rb = params.rigid_body();
        let zero_v = [0.0; MAX_MODES];
        let zero_m = [[0.0; MAX_MODES]; MAX_MODES];
        Model {
            n: 0,
            m_total_kg: params.cart.mass_kg + rb.mass_kg,
            s0_kgm: rb.first_moment_kgm,
            i0_kgm2: rb.inertia_kgm2,
            g_m_s2: params.gravity_m_s2,
            a1_n_per_v: params.actuator.a1_n_per_v,
            cart_damping_ns_m: params.actuator.a2_ns_m + params.cart.friction_ns_m,
            ka: params.actuator.ka,
            length_m: params.beam.length_m,
            e: zero_v,
            h: zero_v,
            phi_tip: zero_v,
            dphi_tip: zero_v,
            m: zero_m,
            mw: zero_m,
            k: zero_m,
            gg: zero_m,
            c: zero_m,
            omega_rad_s: zero_v,
            accel_senses_gravity: params.sensors.accel_senses_gravity,
            mass_solve: MassSolve::default(),
        }
    }

    /// Degrees of freedom 2 + n.
    pub fn dof(&self) -> usize {
        2 + self.n
    }

    fn terms(&self, pos: &[f64], vel: &[f64]) -> Terms {
        match self.n {
            0 => self.terms_n::<0>(pos, vel),
            1 => self.terms_n::<1>(pos, vel),
            2 => self.terms_n::<2>(pos, vel),
            3 => self.terms_n::<3>(pos, vel),
            4 => self.terms_n::<4>(pos, vel),
            5 => self.terms_n::<5>(pos, vel),
            6 => self.terms_n::<6>(pos, vel),
            7 => self.terms_n::<7>(pos, vel),
            _ => self.terms_n::<8>(pos, vel),
        }
    }

    /// [`Model::terms`] for N = n modes (a constant, so the loops unroll).
    #[inline(always)]
    fn terms_n<const N: usize>(&self, pos: &[f64], vel: &[f64]) -> Terms {
        let (s, c) = pos[1].sin_cos();
        let n = N;
        let (q, qd) = (&pos[2..2 + n], &vel[2..2 + n]);
        let (e, phi, dphi) = (&self.e[..n], &self.phi_tip[..n], &self.dphi_tip[..n]);
        let (mut eq, mut eqd, mut w_l, mut wd_l, mut beta) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            eq += e[i] * q[i];
            eqd += e[i] * qd[i];
            w_l += phi[i] * q[i];
            wd_l += phi[i] * qd[i];
            beta += dphi[i] * q[i];
        }
        let (sb, cb) = small_angle_sin_cos(beta);
        Terms {
            c,
            s,
            cb,
            sb,
            c_tb: c * cb - s * sb,
            s_tb: s * cb + c * sb,
            eq,
            eqd,
            w_l,
            wd_l,
        }
    }

    /// Accelerations `acc[..dof]` = [xdd, thdd, qdd] of the state (`pos`, `vel`) under `u`.
    /// Allocation-free. Returns the tip acceleration along b2 (y3, m/s^2, with gravity when the
    /// sensor is set to sense it) computed from these accelerations. A state whose mass matrix
    /// is not positive definite (only NaN/inf states) gives NaN accelerations.
    pub fn accelerations(&self, pos: &[f64], vel: &[f64], u: Input, acc: &mut [f64]) -> f64 {
        match self.n {
            0 => self.accelerations_n::<0>(pos, vel, u, acc),
            1 => self.accelerations_n::<1>(pos, vel, u, acc),
            2 => self.accelerations_n::<2>(pos, vel, u, acc),
            3 => self.accelerations_n::<3>(pos, vel, u, acc),
            4 => self.accelerations_n::<4>(pos, vel, u, acc),
            5 => self.accelerations_n::<5>(pos, vel, u, acc),
            6 => self.accelerations_n::<6>(pos, vel, u, acc),
            7 => self.accelerations_n::<7>(pos, vel, u, acc),
            _ => self.accelerations_n::<8>(pos, vel, u, acc),
        }
    }

    /// [`Model::accelerations`] for N = n modes (a constant, so the loops unroll).
    fn accelerations_n<const N: usize>(
        &self,
        pos: &[f64],
        vel: &[f64],
        u: Input,
        acc: &mut [f64],
    ) -> f64 {
        let n = N;
        let dof = 2 + n;
        let t = self.terms_n::<N>(pos, vel);
        let (xd, thd) = (vel[0], vel[1]);
        let g = self.g_m_s2;
        // The force on the tip is -f2 b2: the thruster's ka u2 and a disturbance's F along +b2
        // (exact for F = 0: x - 0 is x).
        let f2 = self.ka * u.u2_n - u.tip_n;
        let f1 = self.a1_n_per_v * u.u1_v - self.cart_damping_ns_m * xd;

        // Right-hand sides: generalised forces minus velocity and stiffness terms.
        let mut fq = [0.0; MAX_MODES];
        let (q, qd) = (&pos[2..dof], &vel[2..dof]);
        // q^T M^w q, q^T M^w qd, q^T G q, and the M^w q, G q, K q, C qd rows.
        let (mut qmwq, mut qmwqd, mut qgq) = (0.0, 0.0, 0.0);
        let (thd2, gc, gs, f2cb) = (thd * thd, g * t.c, g * t.s, f2 * t.cb);
        for i in 0..n {
            let (mw, gg, k, c) = (
                &self.mw[i][..n],
                &self.gg[i][..n],
                &self.k[i][..n],
                &self.c[i][..n],
            );
            let (mut mwq, mut gq, mut kq, mut cqd) = (0.0, 0.0, 0.0, 0.0);
            for j in 0..n {
                mwq += mw[j] * q[j];
                gq += gg[j] * q[j];
                kq += k[j] * q[j];
                cqd += c[j] * qd[j];
            }
            qmwq += q[i] * mwq;
            qmwqd += qd[i] * mwq;
            qgq += q[i] * gq;
            fq[i] = -f2cb * self.phi_tip[i] + thd2 * mwq - kq + gc * gq + gs * self.e[i] - cqd;
        }
        let mxt = self.s0_kgm * t.c - t.s * t.eq;
        let s_term = self.s0_kgm * t.s + t.c * t.eq;
        let fx = f1 - f2 * t.c_tb + s_term * thd * thd + 2.0 * t.s * thd * t.eqd;
        let fth = -f2 * (self.length_m * t.cb + t.w_l * t.sb) - 2.0 * thd * qmwqd + g * s_term
            - 0.5 * g * t.s * qgq;

        // Block solve of M acc = f. M = [[A, B], [B^T, M_qq]] with A = [[m, mxt], [mxt, Mtt]],
        // B = [c e^T; h^T] and M_qq constant: with M_qq^-1 factored once (`MassSolve`), the
        // 2x2 Schur complement A - B M_qq^-1 B^T is formed from precomputed scalars and solved
        // directly, then qdd = M_qq^-1 (f_q - B^T [xdd, thdd]). Exact, and ~4x cheaper than a
        // general (2+n) Cholesky (`cholesky_solve`, used by the tests to check this one).
        let ms = &self.mass_solve;
        let mut mi_fq = [0.0; MAX_MODES];
        let (mut ae_fq, mut ah_fq) = (0.0, 0.0);
        let fqn = &fq[..n];
        for i in 0..n {
            let row = &ms.m_qq_inv[i][..n];
            let mut v = 0.0;
            for j in 0..n {
                v += row[j] * fqn[j];
            }
            mi_fq[i] = v;
            ae_fq += self.e[i] * v;
            ah_fq += self.h[i] * v;
        }
        let s00 = self.m_total_kg - t.c * t.c * ms.e_mi_e;
        let s01 = mxt - t.c * ms.e_mi_h;
        let s11 = self.i0_kgm2 + qmwq - ms.h_mi_h;
        let det = s00 * s11 - s01 * s01;
        if !(s00 > 0.0 && det > 0.0) {
            acc[..dof].fill(f64::NAN);
            return f64::NAN;
        }
        let r0 = fx - t.c * ae_fq;
        let r1 = fth - ah_fq;
        let xdd = (s11 * r0 - s01 * r1) / det;
        let thdd = (s00 * r1 - s01 * r0) / det;
        acc[0] = xdd;
        acc[1] = thdd;
        for i in 0..n {
            acc[2 + i] = mi_fq[i] - ms.mi_e[i] * t.c * xdd - ms.mi_h[i] * thdd;
        }
        self.y3_from::<N>(&t, vel, acc)
    }

    /// The full mass matrix M(pos) (leading (2+n) block), for checks.
    pub fn mass_matrix(&self, pos: &[f64]) -> [[f64; MAX_DOF]; MAX_DOF] {
        let t = self.terms(pos, &[0.0; MAX_DOF]);
        let mut mm = [[0.0; MAX_DOF]; MAX_DOF];
        let mut qmwq = 0.0;
        for i in 0..self.n {
            for j in 0..self.n {
                mm[2 + i][2 + j] = self.m[i][j];
                qmwq += pos[2 + i] * self.mw[i][j] * pos[2 + j];
            }
            mm[0][2 + i] = t.c * self.e[i];
            mm[2 + i][0] = mm[0][2 + i];
            mm[1][2 + i] = self.h[i];
            mm[2 + i][1] = self.h[i];
        }
        mm[0][0] = self.m_total_kg;
        mm[0][1] = self.s0_kgm * t.c - t.s * t.eq;
        mm[1][0] = mm[0][1];
        mm[1][1] = self.i0_kgm2 + qmwq;
        mm
    }

    /// Tip acceleration along b2 from the state's terms and its accelerations.
    #[inline(always)]
    fn y3_from<const N: usize>(&self, t: &Terms, vel: &[f64], acc: &[f64]) -> f64 {
        let thd = vel[1];
        let (xdd, thdd) = (acc[0], acc[1]);
        let mut wdd_l = 0.0;
        for i in 0..N {
            wdd_l += self.phi_tip[i] * acc[2 + i];
        }
        let l = self.length_m;
        let mut y3 = xdd * t.c_tb
            + (l * thdd + wdd_l - t.w_l * thd * thd) * t.cb
            + (l * thd * thd + 2.0 * t.wd_l * thd + t.w_l * thdd) * t.sb;
        if self.accel_senses_gravity {
            y3 -= self.g_m_s2 * t.s_tb;
        }
        y3
    }

    /// Total mechanical energy T + V (J), gravity potential zero at the pivot height.
    pub fn energy_j(&self, pos: &[f64], vel: &[f64]) -> f64 {
        let t = self.terms(pos, vel);
        let (xd, thd) = (vel[0], vel[1]);
        let (mut qmwq, mut qkq, mut qgq, mut hqd, mut qdmqd) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..self.n {
            let (qi, qdi) = (pos[2 + i], vel[2 + i]);
            hqd += self.h[i] * qdi;
            for j in 0..self.n {
                let (qj, qdj) = (pos[2 + j], vel[2 + j]);
                qmwq += qi * self.mw[i][j] * qj;
                qkq += qi * self.k[i][j] * qj;
                qgq += qi * self.gg[i][j] * qj;
                qdmqd += qdi * self.m[i][j] * qdj;
            }
        }
        let kinetic = 0.5 * self.m_total_kg * xd * xd
            + 0.5 * (self.i0_kgm2 + qmwq) * thd * thd
            + thd * hqd
            + 0.5 * qdmqd
            + xd * thd * (self.s0_kgm * t.c - t.s * t.eq)
            + xd * t.c * t.eqd;
        let g = self.g_m_s2;
        let potential = 0.5 * qkq + g * (self.s0_kgm * t.c - t.s * t.eq) - 0.5 * g * t.c * qgq;
        kinetic + potential
    }

    /// Horizontal momentum of cart, beam and tip dT/dxd (kg m/s).
    pub fn momentum_x(&self, pos: &[f64], vel: &[f64]) -> f64 {
        let t = self.terms(pos, vel);
        self.m_total_kg * vel[0] + (self.s0_kgm * t.c - t.s * t.eq) * vel[1] + t.c * t.eqd
    }

    /// Tip deflection w(L) (m).
    pub fn tip_w_m(&self, pos: &[f64]) -> f64 {
        (0..self.n).map(|i| self.phi_tip[i] * pos[2 + i]).sum()
    }

    /// Tip position (X, Y) in the inertial frame (m).
    pub fn tip_position(&self, pos: &[f64]) -> [f64; 2] {
        let (s, c) = pos[1].sin_cos();
        let (l, w) = (self.length_m, self.tip_w_m(pos));
        [pos[0] + l * s + w * c, l * c - w * s]
    }

    /// Tip velocity (X, Y) (m/s).
    pub fn tip_velocity(&self, pos: &[f64], vel: &[f64]) -> [f64; 2] {
        let t = self.terms(pos, vel);
        let (xd, thd) = (vel[0], vel[1]);
        let along_p = self.length_m * thd + t.wd_l;
        let along_a = -t.w_l * thd;
        // xd e_X + along_p e_p + along_a e_a
        [
            xd + along_p * t.c + along_a * t.s,
            -along_p * t.s + along_a * t.c,
        ]
    }

    /// The tip normal b2 = (cos(th + beta), -sin(th + beta)).
    pub fn tip_normal(&self, pos: &[f64]) -> [f64; 2] {
        let t = self.terms(pos, &[0.0; MAX_DOF]);
        [t.c_tb, -t.s_tb]
    }

    /// Power of the external and dissipative forces (W): F1 xd + F2 . v_tip - qd^T C qd, with
    /// F1 = a1 u1 - (a2 + Beq) xd and F2 = (tip_n - ka u2) b2. Equals dE/dt along the motion.
    pub fn power_w(&self, pos: &[f64], vel: &[f64], u: Input) -> f64 {
        let f1 = self.a1_n_per_v * u.u1_v - self.cart_damping_ns_m * vel[0];
        let v = self.tip_velocity(pos, vel);
        let b2 = self.tip_normal(pos);
        let f2 = u.tip_n - self.ka * u.u2_n;
        let mut dissipated = 0.0;
        for i in 0..self.n {
            for j in 0..self.n {
                dissipated += vel[2 + i] * self.c[i][j] * vel[2 + j];
            }
        }
        f1 * vel[0] + f2 * (b2[0] * v[0] + b2[1] * v[1]) - dissipated
    }
}

/// (sin b, cos b): for |b| < 0.05 rad (the tip slope relative to the root, always small in the
/// runs) by their Taylor series to the b^9 / b^10 terms, whose first omitted terms are below
/// 1e-19 there, i.e. exact to rounding; beyond that by `f64::sin_cos`. It saves a libm call per
/// evaluation.
#[inline]
pub fn small_angle_sin_cos(b: f64) -> (f64, f64) {
    if b.abs() < 0.05 {
        let b2 = b * b;
        // Nested Horner form; the divisions by the constants are kept (exact coefficients).
        let sin = b * (1.0 - b2 / 6.0 * (1.0 - b2 / 20.0 * (1.0 - b2 / 42.0 * (1.0 - b2 / 72.0))));
        let cos = 1.0
            - b2 / 2.0
                * (1.0 - b2 / 12.0 * (1.0 - b2 / 30.0 * (1.0 - b2 / 56.0 * (1.0 - b2 / 90.0))));
        (sin, cos)
    } else {
        b.sin_cos()
    }
}

/// Solves `a x = b` in place (b becomes x) for the symmetric positive definite leading
/// `n x n` block of `a` by Cholesky (a is overwritten). Returns false if `a` is not positive
/// definite (or holds NaN).
pub fn cholesky_solve(a: &mut [[f64; MAX_DOF]; MAX_DOF], b: &mut [f64; MAX_DOF], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in (j + 1)..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i][k] * b[k];
        }
        b[i] = s / a[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= a[k][i] * b[k];
        }
        b[i] = s / a[i][i];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_angle_sin_cos_is_exact_to_rounding() {
        for i in -1000..=1000 {
            let b = i as f64 * 0.06 / 1000.0;
            let (s, c) = small_angle_sin_cos(b);
            assert!(
                (s - b.sin()).abs() <= 2.0 * f64::EPSILON * b.abs().max(1e-300),
                "{b}"
            );
            assert!((c - b.cos()).abs() <= 2.0 * f64::EPSILON, "{b}");
        }
    }
}
