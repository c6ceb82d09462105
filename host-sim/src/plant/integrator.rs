//! Fixed-step integrators with preallocated stages, apart from the model: anything that gives a
//! state derivative ([`System`]) can be stepped. The plant's `[integrator]` picks one:
//! classical RK4 ([`Rk4`], the default and the reference), Dormand-Prince 5(4) ([`Dp5`], first
//! same as last, embedded error estimate) and exponential Runge-Kutta of order 2 and 4 ([`Etd`]:
//! the linearised plant propagated exactly, the nonlinear remainder explicit).
//!
//! # Sub-step choice
//! The control period d = 2 ms is split into `N` equal steps h = d/N with the input held
//! (zero-order hold). RK4 is stable for |s h| < 2.83 on the imaginary axis; on an undamped
//! oscillator its amplitude error per step is about (omega h)^6/144 and its phase error about
//! (omega h)^5/120. The automatic rule ([`auto_substeps`]) takes the fastest pole s_max of the
//! plant linearised about upright and sets `N = ceil(|s_max| d / 0.25)` for RK4, i.e.
//! |s_max| h <= 0.25.
//!
//! Measured (nominal 3-mode plant; `host-sim plant-info`, `tests/plant_conservation.rs`):
//! the fastest pole is the third coupled beam mode, |s_max| = 1225 rad/s (195 Hz), so N = 10,
//! h = 0.2 ms. Lossless and unforced from a 0.5 rad tilt over 3 s (a swing over the bottom and
//! back, |thd| up to 9 rad/s), the energy drifts by 2.3e-9 of E0; from 37 degrees over 2.5 s by
//! 3.4e-9 (8 modes: 6.8e-11 at N = 76). A beam bent at the start with 1 mJ in every mode swings
//! much harder (|thd| 18 rad/s): drift 1.2e-5 at N = 10, 3.7e-7 at 20, 1.0e-8 at 40 (RK4's
//! order: the drift is the integrator's, not the model's).
//!
//! # Why the default stays RK4 at |s_max| h <= 0.25 (`host-sim bench --json`)
//! The run metrics' rms y3 weights the 195 Hz mode by omega^2, so it must be integrated with
//! little numerical damping: RK4 at 3 sub-steps (equivalent damping ratio 2.3e-3 there, 6e-6
//! at 10) moves rms y3 by 11 % on unquantised runs; Dormand-Prince at 2 steps has
//! |R(i omega h)| > 1 there (omega h = 1.22) and the LQG-only limit cycle blows up; ETDRK4 at 3
//! steps is closer to converged than RK4-10 on the stable loops (3.5e-4 against 1.1e-3) but
//! 19 % off on the strongly nonlinear LQG-only limit cycle, unstable on an 8-mode large swing at
//! one step, and its dense propagator products cost more than the evaluations they save. And on
//! the quantised runs no integrator other than a bit-identical one reproduces the metrics to
//! 0.1 %: RK4 at 20 or 80 sub-steps differs from 10 or 40 by up to 36 %, because one encoder
//! count flipping a period earlier sends the adaptive loops into other vibration episodes.
//! One evaluation per (state, input) is shared between the plant's `sample`, `observe` and the
//! first stage ([`Rk4::advance_from`]), which changes no bit.

/// Largest state length (positions and velocities of up to 10 degrees of freedom).
pub const MAX_STATE: usize = 2 * super::model::MAX_DOF;

/// A state vector: the first `dim()` entries are used.
pub type StateVec = [f64; MAX_STATE];

/// |s_max| h of the automatic sub-step rule of the reference scheme (RK4, 10 sub-steps on the
/// nominal plant).
pub const AUTO_OMEGA_H: f64 = 0.25;

/// |s_max| h of the automatic rule of each method (the accuracy-based default).
pub fn auto_omega_h(method: crate::params::Method) -> f64 {
    match method {
        crate::params::Method::Rk4 => AUTO_OMEGA_H,
        crate::params::Method::Dp5 => DP5_OMEGA_H,
        // The linear part is exact at any step: one step per period.
        crate::params::Method::Etd2 | crate::params::Method::Etd4 => f64::INFINITY,
    }
}

/// |s_max| h of the automatic rule for Dormand-Prince.
pub const DP5_OMEGA_H: f64 = 1.25;

/// A first-order system dx/dt = f(x, u) with the input held over a step.
pub trait System {
    /// The held input.
    type Input: Copy;
    /// Length of the state used.
    fn dim(&self) -> usize;
    /// Writes dx/dt into `dx[..dim()]`.
    fn derivative(&self, x: &StateVec, u: &Self::Input, dx: &mut StateVec);
    /// The same, returning an output computed with it (the plant's y3); 0 unless overridden.
    fn derivative_out(&self, x: &StateVec, u: &Self::Input, dx: &mut StateVec) -> f64 {
        self.derivative(x, u, dx);
        0.0
    }
}

/// Classical RK4 with its four stages and a scratch state kept here (no allocation per step).
#[derive(Clone, Debug)]
pub struct Rk4 {
    k: [StateVec; 4],
    tmp: StateVec,
}

impl Default for Rk4 {
    fn default() -> Self {
        Self {
            k: [[0.0; MAX_STATE]; 4],
            tmp: [0.0; MAX_STATE],
        }
    }
}

impl Rk4 {
    /// One step of `h` seconds, `x` updated in place, the input held.
    pub fn step<S: System>(&mut self, sys: &S, x: &mut StateVec, u: &S::Input, h: f64) {
        sys.derivative(x, u, &mut self.k[0]);
        self.step_from_k1(sys, x, u, h);
    }

    /// One step whose first stage f(x) is already in `self.k[0]`.
    fn step_from_k1<S: System>(&mut self, sys: &S, x: &mut StateVec, u: &S::Input, h: f64) {
        let n = sys.dim();
        let [k1, k2, k3, k4] = &mut self.k;
        for i in 0..n {
            self.tmp[i] = x[i] + 0.5 * h * k1[i];
        }
        sys.derivative(&self.tmp, u, k2);
        for i in 0..n {
            self.tmp[i] = x[i] + 0.5 * h * k2[i];
        }
        sys.derivative(&self.tmp, u, k3);
        for i in 0..n {
            self.tmp[i] = x[i] + h * k3[i];
        }
        sys.derivative(&self.tmp, u, k4);
        let h6 = h / 6.0;
        for i in 0..n {
            x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
    }

    /// `steps` steps of `h` seconds each, the input held.
    pub fn advance<S: System>(
        &mut self,
        sys: &S,
        x: &mut StateVec,
        u: &S::Input,
        h: f64,
        steps: usize,
    ) {
        for _ in 0..steps {
            self.step(sys, x, u, h);
        }
    }

    /// [`Rk4::advance`] with the first stage of the first step, f(x), given (a derivative
    /// already evaluated at this state and input: the same bits as evaluating it again).
    pub fn advance_from<S: System>(
        &mut self,
        sys: &S,
        x: &mut StateVec,
        u: &S::Input,
        h: f64,
        steps: usize,
        fx: &StateVec,
    ) {
        for i in 0..steps {
            if i == 0 {
                self.k[0] = *fx;
            } else {
                sys.derivative(x, u, &mut self.k[0]);
            }
            self.step_from_k1(sys, x, u, h);
        }
    }
}

/// Dormand-Prince 5(4): the fifth-order solution is kept, its last stage is f at the new
/// state (first same as last, so a step costs 6 evaluations after the first), and the embedded
/// fourth-order solution gives an error estimate per step for free.
#[derive(Clone, Debug)]
pub struct Dp5 {
    k: [StateVec; 7],
    tmp: StateVec,
}

impl Default for Dp5 {
    fn default() -> Self {
        Self {
            k: [[0.0; MAX_STATE]; 7],
            tmp: [0.0; MAX_STATE],
        }
    }
}

/// The Dormand-Prince tableau (a_ij by rows; row 7 is the fifth-order weights b).
const DP_A: [[f64; 6]; 6] = [
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];

/// Fifth minus fourth-order weights (the error estimate), stages 1..7.
const DP_E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

impl Dp5 {
    /// The first stage f(x) of the next step (after a step: f at the new state).
    pub fn first_stage(&self) -> &StateVec {
        &self.k[0]
    }

    /// Sets the first stage f(x) of the next step.
    pub fn set_first_stage(&mut self, fx: &StateVec) {
        self.k[0] = *fx;
    }

    /// One step of `h` from `x` (updated in place) whose f(x) is the first stage already set;
    /// afterwards the first stage holds f(x_new) and the output of that evaluation is returned.
    /// `err` receives the largest |5th - 4th order| difference of the entries, scaled entry by
    /// entry by `scale` (inf-norm).
    pub fn step<S: System>(
        &mut self,
        sys: &S,
        x: &mut StateVec,
        u: &S::Input,
        h: f64,
        scale: &StateVec,
        err: &mut f64,
    ) -> f64 {
        let n = sys.dim();
        for s in 0..5 {
            let a = &DP_A[s];
            for i in 0..n {
                let mut acc = 0.0;
                for (j, aj) in a.iter().enumerate().take(s + 1) {
                    acc += aj * self.k[j][i];
                }
                self.tmp[i] = x[i] + h * acc;
            }
            sys.derivative(&self.tmp, u, &mut self.k[s + 1]);
        }
        // The fifth-order solution, then f there (stage 7).
        let b = &DP_A[5];
        for i in 0..n {
            let mut acc = 0.0;
            for (j, bj) in b.iter().enumerate() {
                acc += bj * self.k[j][i];
            }
            self.tmp[i] = x[i] + h * acc;
        }
        let out = sys.derivative_out(&self.tmp, u, &mut self.k[6]);
        let mut e_max: f64 = 0.0;
        for i in 0..n {
            let mut e = 0.0;
            for (j, ej) in DP_E.iter().enumerate() {
                e += ej * self.k[j][i];
            }
            e_max = e_max.max((h * e).abs() * scale[i]);
        }
        *err = err.max(e_max);
        x[..n].copy_from_slice(&self.tmp[..n]);
        self.k[0] = self.k[6];
        out
    }
}

pub use crate::params::MAX_SUBSTEPS;

/// Sub-steps per period `period_s` for a system whose fastest pole has magnitude
/// `fastest_pole_rad_s`: `ceil(|s_max| d / omega_h)` with the method's `omega_h`
/// ([`auto_omega_h`]), at least 1. Refused, naming the pole and the count it would need, when
/// that is more than [`MAX_SUBSTEPS`] (or infinite): such a plant (e.g. an absurdly stiff
/// beam) is not run with a silently capped, inaccurate step.
pub fn auto_substeps(
    method: crate::params::Method,
    fastest_pole_rad_s: f64,
    period_s: f64,
) -> anyhow::Result<usize> {
    let omega_h = auto_omega_h(method);
    let n = (fastest_pole_rad_s * period_s / omega_h).ceil();
    if n > MAX_SUBSTEPS as f64 {
        anyhow::bail!(
            "the automatic {method:?} sub-step count would be {n:.0} per {:.0} ms period \
             (fastest linearised pole {fastest_pole_rad_s:.4e} rad/s, |s| h <= {omega_h}), more \
             than the {MAX_SUBSTEPS} allowed: check the parameters (beam.ei_nm2, beam.modes, \
             the masses), or set integrator.substeps_per_period explicitly",
            period_s * 1e3
        );
    }
    Ok(if n.is_finite() && n >= 1.0 {
        n as usize
    } else {
        1
    })
}

/// A dense square matrix of the largest state size (leading `dim` block used).
pub type StateMat = [[f64; MAX_STATE]; MAX_STATE];

/// `y = m v` on the leading `n` entries.
#[inline(always)]
fn matvec(m: &StateMat, v: &StateVec, n: usize, y: &mut StateVec) {
    for i in 0..n {
        let row = &m[i][..n];
        let mut acc = 0.0;
        for j in 0..n {
            acc += row[j] * v[j];
        }
        y[i] = acc;
    }
}

/// `y += m v` on the leading `n` entries.
#[inline(always)]
fn matvec_add(m: &StateMat, v: &StateVec, n: usize, y: &mut StateVec) {
    for i in 0..n {
        let row = &m[i][..n];
        let mut acc = 0.0;
        for j in 0..n {
            acc += row[j] * v[j];
        }
        y[i] += acc;
    }
}

/// The propagators of an exponential integrator for dx/dt = A x + N(x) over steps of h:
/// e^{hA}, h phi_k(hA) and the half-step ones, phi_k(z) = sum_j z^j / (j + k)!.
#[derive(Clone, Debug)]
pub struct EtdMatrices {
    n: usize,
    a: StateMat,
    e: StateMat,
    p1: StateMat,
    p2: StateMat,
    e_half: StateMat,
    p1_half: StateMat,
    b1: StateMat,
    b23: StateMat,
    b4: StateMat,
}

/// [phi_0(Z), phi_1(Z), phi_2(Z), phi_3(Z)] of the n x n matrix Z, from the exponential of the
/// block matrix [[Z, I, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]], whose first block row
/// is exactly these.
fn phis(z: &nalgebra::DMatrix<f64>) -> [nalgebra::DMatrix<f64>; 4] {
    let n = z.nrows();
    let mut w = nalgebra::DMatrix::zeros(4 * n, 4 * n);
    w.view_mut((0, 0), (n, n)).copy_from(z);
    for k in 0..3 {
        for i in 0..n {
            w[(k * n + i, (k + 1) * n + i)] = 1.0;
        }
    }
    let e = w.exp();
    std::array::from_fn(|k| e.view((0, k * n), (n, n)).into_owned())
}

fn to_state_mat(m: &nalgebra::DMatrix<f64>, scale: f64) -> StateMat {
    let mut out = [[0.0; MAX_STATE]; MAX_STATE];
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out[i][j] = scale * m[(i, j)];
        }
    }
    out
}

impl EtdMatrices {
    /// The propagators of `a` (n x n, n <= MAX_STATE) for steps of `h` seconds.
    pub fn new(a: &nalgebra::DMatrix<f64>, h: f64) -> Self {
        let n = a.nrows();
        assert!(n <= MAX_STATE && a.ncols() == n, "state too large");
        let [e, p1, p2, p3] = phis(&(a * h));
        let [e_half, p1_half, _, _] = phis(&(a * (0.5 * h)));
        let b1 = &p1 - &p2 * 3.0 + &p3 * 4.0;
        let b23 = &p2 * 2.0 - &p3 * 4.0;
        let b4 = -&p2 + &p3 * 4.0;
        Self {
            n,
            a: to_state_mat(a, 1.0),
            e: to_state_mat(&e, 1.0),
            p1: to_state_mat(&p1, h),
            p2: to_state_mat(&p2, h),
            e_half: to_state_mat(&e_half, 1.0),
            p1_half: to_state_mat(&p1_half, 0.5 * h),
            b1: to_state_mat(&b1, h),
            b23: to_state_mat(&b23, h),
            b4: to_state_mat(&b4, h),
        }
    }
}

/// Exponential Runge-Kutta for dx/dt = f(x) = A x + N(x), N(x) = f(x) - A x: the linear part
/// (here the plant linearised about upright: every elastic mode and its coupling) is propagated
/// exactly by e^{hA} whatever h, the remainder (the nonlinear coupling and the held input) is
/// treated explicitly. Order 2: Cox and Matthews' ETD2RK (2 evaluations a step); order 4: their
/// ETDRK4 (4 evaluations a step), with the weights phi_1 - 3 phi_2 + 4 phi_3,
/// 2 phi_2 - 4 phi_3 (twice), 4 phi_3 - phi_2.
#[derive(Clone, Debug)]
pub struct Etd {
    m: Box<EtdMatrices>,
    order: u8,
    n0: StateVec,
    na: StateVec,
    nb: StateVec,
    nc: StateVec,
    sa: StateVec,
    sb: StateVec,
    sc: StateVec,
    f: StateVec,
    y: StateVec,
}

impl Etd {
    /// An integrator of order 2 or 4 with the propagators `m`.
    pub fn new(m: EtdMatrices, order: u8) -> Self {
        assert!(order == 2 || order == 4);
        let z = [0.0; MAX_STATE];
        Self {
            m: Box::new(m),
            order,
            n0: z,
            na: z,
            nb: z,
            nc: z,
            sa: z,
            sb: z,
            sc: z,
            f: z,
            y: z,
        }
    }

    /// N(s) = f(s) - A s into `out`, from f(s) in `f`.
    #[inline(always)]
    fn remainder(m: &EtdMatrices, s: &StateVec, f: &StateVec, out: &mut StateVec) {
        let n = m.n;
        matvec(&m.a, s, n, out);
        for i in 0..n {
            out[i] = f[i] - out[i];
        }
    }

    /// One step of h (the h of the matrices) from `x` (updated), f(x) given in `fx`.
    pub fn step<S: System>(&mut self, sys: &S, x: &mut StateVec, u: &S::Input, fx: &StateVec) {
        let m = &*self.m;
        let n = m.n;
        debug_assert_eq!(n, sys.dim());
        Self::remainder(m, x, fx, &mut self.n0);
        if self.order == 2 {
            // a = e^{hA} x + h phi1 N(x); x1 = a + h phi2 (N(a) - N(x)).
            matvec(&m.e, x, n, &mut self.sa);
            matvec_add(&m.p1, &self.n0, n, &mut self.sa);
            sys.derivative(&self.sa, u, &mut self.f);
            Self::remainder(m, &self.sa, &self.f, &mut self.na);
            for i in 0..n {
                self.y[i] = self.na[i] - self.n0[i];
            }
            x[..n].copy_from_slice(&self.sa[..n]);
            matvec_add(&m.p2, &self.y, n, x);
            return;
        }
        // a = e^{hA/2} x + h/2 phi1(hA/2) N(x)
        matvec(&m.e_half, x, n, &mut self.sc);
        self.sa[..n].copy_from_slice(&self.sc[..n]);
        matvec_add(&m.p1_half, &self.n0, n, &mut self.sa);
        sys.derivative(&self.sa, u, &mut self.f);
        Self::remainder(m, &self.sa, &self.f, &mut self.na);
        // b = e^{hA/2} x + h/2 phi1(hA/2) N(a)
        self.sb[..n].copy_from_slice(&self.sc[..n]);
        matvec_add(&m.p1_half, &self.na, n, &mut self.sb);
        sys.derivative(&self.sb, u, &mut self.f);
        Self::remainder(m, &self.sb, &self.f, &mut self.nb);
        // c = e^{hA/2} a + h/2 phi1(hA/2) (2 N(b) - N(x))
        matvec(&m.e_half, &self.sa, n, &mut self.sc);
        for i in 0..n {
            self.y[i] = 2.0 * self.nb[i] - self.n0[i];
        }
        matvec_add(&m.p1_half, &self.y, n, &mut self.sc);
        sys.derivative(&self.sc, u, &mut self.f);
        Self::remainder(m, &self.sc, &self.f, &mut self.nc);
        // x1 = e^{hA} x + h [b1 N(x) + b23 (N(a) + N(b)) + b4 N(c)]
        matvec(&m.e, x, n, &mut self.sa);
        matvec_add(&m.b1, &self.n0, n, &mut self.sa);
        for i in 0..n {
            self.y[i] = self.na[i] + self.nb[i];
        }
        matvec_add(&m.b23, &self.y, n, &mut self.sa);
        matvec_add(&m.b4, &self.nc, n, &mut self.sa);
        x[..n].copy_from_slice(&self.sa[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Oscillator(f64);
    impl System for Oscillator {
        type Input = ();
        fn dim(&self) -> usize {
            2
        }
        fn derivative(&self, x: &StateVec, _: &(), dx: &mut StateVec) {
            dx[0] = x[1];
            dx[1] = -self.0 * self.0 * x[0];
        }
    }

    #[test]
    fn rk4_is_fourth_order() {
        let err = |steps: usize| {
            let mut x = [0.0; MAX_STATE];
            x[0] = 1.0;
            let mut rk = Rk4::default();
            rk.advance(&Oscillator(2.0), &mut x, &(), 1.0 / steps as f64, steps);
            (x[0] - 2.0f64.cos()).abs()
        };
        let ratio = err(50) / err(100);
        assert!((ratio - 16.0).abs() < 0.5, "error ratio {ratio}");
    }

    #[test]
    fn dp5_is_fifth_order_with_a_fourth_order_error_estimate() {
        let run = |steps: usize| {
            let mut x = [0.0; MAX_STATE];
            x[0] = 1.0;
            let sys = Oscillator(2.0);
            let mut dp = Dp5::default();
            let mut fx = [0.0; MAX_STATE];
            sys.derivative(&x, &(), &mut fx);
            dp.set_first_stage(&fx);
            let mut err = 0.0;
            let h = 1.0 / steps as f64;
            for _ in 0..steps {
                dp.step(&sys, &mut x, &(), h, &[1.0; MAX_STATE], &mut err);
            }
            // FSAL: the first stage now is f at the final state.
            let mut f_end = [0.0; MAX_STATE];
            sys.derivative(&x, &(), &mut f_end);
            assert_eq!(dp.first_stage()[..2], f_end[..2]);
            ((x[0] - 2.0f64.cos()).abs(), err)
        };
        // (At 20/40/80/160 steps the ratio is 24.3, 28.6, 30.4, then rounding: 32 in the limit;
        // a fourth-order method would give 16.)
        let ((e1, est1), (e2, est2)) = (run(40), run(80));
        let ratio = e1 / e2;
        assert!(ratio > 26.0 && ratio < 36.0, "error ratio {ratio}");
        // The local estimate is h^5-order: halving h divides it by about 32.
        let r = est1 / est2;
        assert!(r > 26.0 && r < 38.0, "estimate ratio {r}");
    }

    /// x'' = -w^2 x - x^3 with the linear part A = [[0, 1], [-w^2, 0]].
    struct Duffing(f64);
    impl System for Duffing {
        type Input = ();
        fn dim(&self) -> usize {
            2
        }
        fn derivative(&self, x: &StateVec, _: &(), dx: &mut StateVec) {
            dx[0] = x[1];
            dx[1] = -self.0 * self.0 * x[0] - x[0].powi(3);
        }
    }

    fn etd_run(order: u8, w: f64, steps: usize, x0: f64) -> f64 {
        let a = nalgebra::DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w * w, 0.0]);
        let h = 1.0 / steps as f64;
        let mut etd = Etd::new(EtdMatrices::new(&a, h), order);
        let sys = Duffing(w);
        let mut x = [0.0; MAX_STATE];
        x[0] = x0;
        let mut f = [0.0; MAX_STATE];
        for _ in 0..steps {
            sys.derivative(&x, &(), &mut f);
            etd.step(&sys, &mut x, &(), &f);
        }
        x[0]
    }

    #[test]
    fn etd_is_exact_on_the_linear_part_and_of_its_order_on_the_rest() {
        // Linear (x0 tiny, so x^3 is below rounding): exact at any step, even |s| h = 30.
        let (w, x0) = (30.0, 1e-9);
        let exact = x0 * (w * 1.0f64).cos();
        for order in [2, 4] {
            assert!((etd_run(order, w, 1, x0) - exact).abs() < 1e-12 * x0);
        }
        // Nonlinear: against a fine RK4, the error falls at least at the method's order (ETDRK4
        // measured 24.6 here, ETD2RK about 4).
        let truth = {
            let mut x = [0.0; MAX_STATE];
            x[0] = 1.0;
            Rk4::default().advance(&Duffing(3.0), &mut x, &(), 1e-4, 10_000);
            x[0]
        };
        for (order, ratio_expected) in [(2u8, 4.0), (4, 16.0)] {
            let e1 = (etd_run(order, 3.0, 50, 1.0) - truth).abs();
            let e2 = (etd_run(order, 3.0, 100, 1.0) - truth).abs();
            let r = e1 / e2;
            assert!(
                r > 0.8 * ratio_expected && r < 2.0 * ratio_expected,
                "order {order}: error ratio {r}"
            );
        }
    }

    #[test]
    fn auto_rule() {
        use crate::params::Method;
        assert_eq!(auto_substeps(Method::Rk4, 1000.0, 0.002).unwrap(), 8);
        assert_eq!(auto_substeps(Method::Rk4, f64::NAN, 0.002).unwrap(), 1);
        // At the limit it passes; one more is refused with the pole and the count named.
        assert_eq!(
            auto_substeps(Method::Rk4, 12.5e6, 0.002).unwrap(),
            MAX_SUBSTEPS
        );
        let e = auto_substeps(Method::Rk4, 12.6e6, 0.002)
            .unwrap_err()
            .to_string();
        assert!(e.contains("100800") && e.contains("1.2600e7"), "{e}");
        assert!(auto_substeps(Method::Rk4, f64::INFINITY, 0.002).is_err());
    }
}
