//! Fixed-step classical RK4 with preallocated stages, apart from the model: anything that gives
//! a state derivative ([`System`]) can be stepped.
//!
//! # Sub-step choice
//! The control period d = 2 ms is split into `N` equal RK4 steps h = d/N with the input held
//! (zero-order hold). RK4 is stable for |s h| < 2.78 on the imaginary axis; on an undamped
//! oscillator its amplitude error per step is about (omega h)^6/144 and its phase error about
//! (omega h)^5/120. The automatic rule ([`auto_substeps`]) takes the fastest pole s_max of the
//! plant linearised about upright and sets `N = ceil(|s_max| d / 0.25)`, i.e. |s_max| h <= 0.25:
//! ten times inside the stability limit.
//!
//! Measured (nominal 3-mode plant; `host-sim plant-info`, `tests/plant_conservation.rs`):
//! the fastest pole is the third coupled beam mode, |s_max| = 1225 rad/s (195 Hz), so N = 10,
//! h = 0.2 ms. Lossless and unforced from a 0.5 rad tilt over 3 s (a swing over the bottom and
//! back, |thd| up to 9 rad/s), the energy drifts by 2.3e-9 of E0 and the horizontal momentum by
//! 1.4e-11 of the cart's. A beam bent at the start with 1 mJ in every mode swings much harder
//! (|thd| 18 rad/s): drift 1.2e-5 at N = 10, 3.7e-7 at 20, 1.0e-8 at 40 (RK4's order: the
//! drift is the integrator's, not the model's). With 8 modes the rule gives N = 76. One period
//! costs about 2.6 us on this machine (`host-sim bench --json`), i.e. ~40 model evaluations of
//! a few hundred ns each: the sub-step count, not the model, sets the real-time factor.

/// Largest state length (positions and velocities of up to 10 degrees of freedom).
pub const MAX_STATE: usize = 2 * super::model::MAX_DOF;

/// A state vector: the first `dim()` entries are used.
pub type StateVec = [f64; MAX_STATE];

/// |s_max| h of the automatic sub-step rule.
pub const AUTO_OMEGA_H: f64 = 0.25;

/// A first-order system dx/dt = f(x, u) with the input held over a step.
pub trait System {
    /// The held input.
    type Input: Copy;
    /// Length of the state used.
    fn dim(&self) -> usize;
    /// Writes dx/dt into `dx[..dim()]`.
    fn derivative(&self, x: &StateVec, u: &Self::Input, dx: &mut StateVec);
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
        let n = sys.dim();
        let [k1, k2, k3, k4] = &mut self.k;
        sys.derivative(x, u, k1);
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
}

/// Most sub-steps per period, automatic or given (`integrator.substeps_per_period`).
pub const MAX_SUBSTEPS: usize = 100_000;

/// Sub-steps per period `period_s` for a system whose fastest pole has magnitude
/// `fastest_pole_rad_s`: `ceil(|s_max| d / AUTO_OMEGA_H)`, at least 1. Refused, naming the
/// pole and the count it would need, when that is more than [`MAX_SUBSTEPS`] (or infinite):
/// such a plant (e.g. an absurdly stiff beam) is not run with a silently capped, inaccurate
/// step.
pub fn auto_substeps(fastest_pole_rad_s: f64, period_s: f64) -> anyhow::Result<usize> {
    let n = (fastest_pole_rad_s * period_s / AUTO_OMEGA_H).ceil();
    if n > MAX_SUBSTEPS as f64 {
        anyhow::bail!(
            "the automatic RK4 sub-step count would be {n:.0} per {:.0} ms period (fastest \
             linearised pole {fastest_pole_rad_s:.4e} rad/s, |s| h <= {AUTO_OMEGA_H}), more than \
             the {MAX_SUBSTEPS} allowed: check the parameters (beam.ei_nm2, beam.modes, the \
             masses), or set integrator.substeps_per_period explicitly",
            period_s * 1e3
        );
    }
    Ok(if n.is_finite() && n >= 1.0 {
        n as usize
    } else {
        1
    })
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
    fn auto_rule() {
        assert_eq!(auto_substeps(1000.0, 0.002).unwrap(), 8);
        assert_eq!(auto_substeps(f64::NAN, 0.002).unwrap(), 1);
        // At the limit it passes; one more is refused with the pole and the count named.
        assert_eq!(auto_substeps(12.5e6, 0.002).unwrap(), MAX_SUBSTEPS);
        let e = auto_substeps(12.6e6, 0.002).unwrap_err().to_string();
        assert!(e.contains("100800") && e.contains("1.2600e7"), "{e}");
        assert!(auto_substeps(f64::INFINITY, 0.002).is_err());
    }
}
