//! The plant: the nonlinear flexible inverted pendulum on a cart (the rig's "hardware").
//!
//! - [`modes`]: clamped-free mode shapes with a tip mass and their integrals;
//! - [`model`]: the equations of motion, energy, momentum and tip kinematics (docs/model.md);
//! - [`integrator`]: fixed-step RK4, sub-steps inside the 2 ms period, ZOH inputs;
//! - [`sensors`]: encoder quantisation and the seeded accelerometer noise;
//! - [`linear`]: the linearisation about upright and the modal frequencies.
//!
//! [`Plant`] puts them together behind the per-period interface the loop runners use:
//! `sample(k)`, `apply(u1, u2)`, `advance()`.

pub mod integrator;
pub mod linear;
pub mod model;
pub mod modes;
pub mod sensors;

pub use crate::params::Method;
use crate::params::{Limits, Params};
use anyhow::Result;
use fip_shared::{SensorSample, SAMPLE_PERIOD_S, SAMPLE_PERIOD_US};
use integrator::{Dp5, Etd, EtdMatrices, Rk4, StateVec, System, MAX_STATE};
pub use linear::LinearModel;
pub use model::{Input, Model};
use sensors::Sensors;
use std::cell::Cell;

/// Which plant model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantKind {
    /// The flexible beam with `beam.modes` elastic modes.
    Flexible,
    /// The rigid cart-pendulum with `Params::rigid_body()` constants and no elastic modes.
    Rigid,
}

impl Model {
    /// The model of `kind` for `params`.
    pub fn of_kind(params: &Params, kind: PlantKind) -> Result<Model> {
        match kind {
            PlantKind::Flexible => Model::flexible(params),
            PlantKind::Rigid => Ok(Model::rigid(params)),
        }
    }
}

/// The model as a first-order system: state [pos(0..dof), vel(0..dof)].
impl System for Model {
    type Input = Input;

    fn dim(&self) -> usize {
        2 * self.dof()
    }

    fn derivative(&self, x: &StateVec, u: &Input, dx: &mut StateVec) {
        let dof = self.dof();
        let (pos, vel) = x[..2 * dof].split_at(dof);
        let (dpos, dvel) = dx[..2 * dof].split_at_mut(dof);
        dpos.copy_from_slice(vel);
        self.accelerations(pos, vel, *u, dvel);
    }

    fn derivative_out(&self, x: &StateVec, u: &Input, dx: &mut StateVec) -> f64 {
        let dof = self.dof();
        let (pos, vel) = x[..2 * dof].split_at(dof);
        let (dpos, dvel) = dx[..2 * dof].split_at_mut(dof);
        dpos.copy_from_slice(vel);
        self.accelerations(pos, vel, *u, dvel)
    }
}

/// The model with a count of its evaluations (what the integrator costs, noise-free).
struct Counted<'a> {
    model: &'a Model,
    count: &'a Cell<u64>,
}

impl System for Counted<'_> {
    type Input = Input;

    fn dim(&self) -> usize {
        self.model.dim()
    }

    fn derivative(&self, x: &StateVec, u: &Input, dx: &mut StateVec) {
        self.count.set(self.count.get() + 1);
        self.model.derivative(x, u, dx);
    }

    fn derivative_out(&self, x: &StateVec, u: &Input, dx: &mut StateVec) -> f64 {
        self.count.set(self.count.get() + 1);
        self.model.derivative_out(x, u, dx)
    }
}

/// The derivative at the current state under a held input (keyed by the input's bits), and y3
/// from the same evaluation.
#[derive(Clone, Copy, Debug)]
struct Derivative {
    u_bits: (u64, u64, u64),
    dx: StateVec,
    y3: f64,
}

fn input_bits(u: &Input) -> (u64, u64, u64) {
    (u.u1_v.to_bits(), u.u2_n.to_bits(), u.tip_n.to_bits())
}

const ONES: StateVec = [1.0; MAX_STATE];

/// What the plant is doing now (true values, SI units).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    /// Time (s).
    pub t_s: f64,
    /// Cart position (m).
    pub x_m: f64,
    /// Root angle (rad).
    pub theta_rad: f64,
    /// Cart velocity (m/s).
    pub xdot_m_s: f64,
    /// Root angular rate (rad/s).
    pub thetadot_rad_s: f64,
    /// Tip deflection w(L) (m).
    pub tip_w_m: f64,
    /// Noise-free y3 with the held input: the tip acceleration along b2 (m/s^2), with gravity
    /// when the accelerometer is set to sense it.
    pub y3_true_m_s2: f64,
    /// Total mechanical energy (J).
    pub energy_j: f64,
    /// Horizontal momentum (kg m/s).
    pub momentum_x_kg_m_s: f64,
    /// Held u1 after saturation (V).
    pub u1_v: f64,
    /// Held u2 after saturation (N).
    pub u2_n: f64,
    /// |x| is at or past the end of the track (`limits.track_half_m`); the model has no end stop.
    pub at_track_end: bool,
}

/// The simulated rig: model, integrator, sensors, held input and time.
#[derive(Clone, Debug)]
pub struct Plant {
    kind: PlantKind,
    model: Model,
    method: Method,
    rk: Rk4,
    dp: Dp5,
    etd: Option<Etd>,
    x: StateVec,
    /// f(x, u) at the current state for the input it names: one evaluation serves `sample`,
    /// `observe` and the integrator's first stage (the same bits as evaluating again).
    now: Cell<Option<Derivative>>,
    evaluations: Cell<u64>,
    period_index: u64,
    held: Input,
    sensors: Sensors,
    seed: u64,
    substeps: usize,
    limits: Limits,
    /// The tip force of the next [`Plant::advance`] only (N, along +b2), from [`Plant::push_tip`].
    tip_pulse_n: f64,
}

impl Plant {
    /// A plant of `kind` at rest upright, t = 0. The integrator is `integrator.method` with
    /// `integrator.substeps_per_period` steps per period, or, when 0, the count its accuracy
    /// rule sets from the fastest linearised pole ([`integrator::auto_substeps`]).
    pub fn new(params: &Params, kind: PlantKind) -> Result<Plant> {
        params.validate()?;
        let model = Model::of_kind(params, kind)?;
        let method = params.integrator.method;
        let substeps = match params.integrator.substeps_per_period {
            0 => integrator::auto_substeps(
                method,
                linear::linearize(&model)?.fastest_pole_rad_s(),
                SAMPLE_PERIOD_S,
            )?,
            n => n,
        };
        let seed = params.sensors.seed;
        let etd = match method {
            Method::Etd2 | Method::Etd4 => {
                let a = linear::linearize(&model)?.a;
                let h = SAMPLE_PERIOD_S / substeps as f64;
                let order = if method == Method::Etd2 { 2 } else { 4 };
                Some(Etd::new(EtdMatrices::new(&a, h), order))
            }
            _ => None,
        };
        Ok(Plant {
            kind,
            model,
            method,
            rk: Rk4::default(),
            dp: Dp5::default(),
            etd,
            x: [0.0; MAX_STATE],
            now: Cell::new(None),
            evaluations: Cell::new(0),
            period_index: 0,
            held: Input::default(),
            sensors: Sensors::new(&params.sensors, seed),
            seed,
            substeps,
            limits: params.limits.clone(),
            tip_pulse_n: 0.0,
        })
    }

    /// The linearisation about upright of the plant of `kind` (A, B, C, D continuous).
    pub fn linearize(params: &Params, kind: PlantKind) -> Result<LinearModel> {
        linear::linearize(&Model::of_kind(params, kind)?)
    }

    /// Tilted start: theta = `theta0_rad`, everything else zero, no input, t = 0, and the noise
    /// generator re-seeded from the current seed (`params.sensors.seed` unless
    /// [`Plant::set_seed`] changed it).
    pub fn reset(&mut self, theta0_rad: f64) {
        self.x = [0.0; MAX_STATE];
        self.x[1] = theta0_rad;
        self.now.set(None);
        self.period_index = 0;
        self.held = Input::default();
        self.tip_pulse_n = 0.0;
        self.sensors.reseed(self.seed);
    }

    /// Replaces the noise seed (kept across [`Plant::reset`]) and re-seeds the generator now.
    pub fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
        self.sensors.reseed(seed);
    }

    /// The sensors now: sample time `t_us` = k * 2000, y1, y2 quantised, y3 from the
    /// accelerations with the input currently held, plus noise.
    pub fn sample(&mut self, seq: u32) -> SensorSample {
        let (x, th) = (self.x[0], self.x[1]);
        let y3 = self.y3_true();
        let r = self.sensors.read(x, th, y3);
        SensorSample {
            seq,
            t_us: self.period_index * SAMPLE_PERIOD_US,
            y1_m: r.y1_m as f32,
            y2_rad: r.y2_rad as f32,
            y3_m_s2: r.y3_m_s2 as f32,
            ..Default::default()
        }
    }

    /// Holds a new input (ZOH) until the next `apply`, saturated at `limits`; a non-finite
    /// command holds 0.
    pub fn apply(&mut self, u1_v: f64, u2_n: f64) {
        self.held = self.saturated(u1_v, u2_n);
    }

    /// Integrates one control period d = 2 ms with the held input (allocation-free), and the
    /// tip pulse of [`Plant::push_tip`] if there is one.
    pub fn advance(&mut self) {
        let pulse = std::mem::take(&mut self.tip_pulse_n);
        self.integrate_with_pulse(self.substeps, pulse);
        self.period_index += 1;
    }

    /// Integrates one control period with the held input for its first `at_substep` sub-steps
    /// and then with (u1, u2) (saturated as [`Plant::apply`] does) for the rest: a command that
    /// reaches the plant `at_substep` sub-steps after the sample (a command latency, quantised
    /// to the integrator's step). `at_substep` 0 is `apply` then `advance` (the same bits);
    /// `at_substep` >= [`Plant::substeps`] holds the old input over the whole period and the new
    /// one from the next period boundary. The resolution is the sub-step: 0.2 ms with the
    /// default rk4 (10 a period); the ETD methods may take a single sub-step a period, which
    /// turns any latency into a whole period.
    pub fn advance_switching(&mut self, at_substep: usize, u1_v: f64, u2_n: f64) {
        let pulse = std::mem::take(&mut self.tip_pulse_n);
        let first = at_substep.min(self.substeps);
        if first > 0 {
            self.integrate_with_pulse(first, pulse);
        }
        self.apply(u1_v, u2_n);
        if first < self.substeps {
            self.integrate_with_pulse(self.substeps - first, pulse);
        }
        self.period_index += 1;
    }

    /// The input [`Plant::apply`] would hold for (u1, u2): saturated, non-finite to 0.
    pub fn saturated(&self, u1_v: f64, u2_n: f64) -> Input {
        let sat = |u: f64, max: f64| {
            if u.is_finite() {
                u.clamp(-max, max)
            } else {
                0.0
            }
        };
        Input {
            u1_v: sat(u1_v, self.limits.u1_max_v),
            u2_n: sat(u2_n, self.limits.u2_max_n),
            tip_n: 0.0,
        }
    }

    /// An impulse of `impulse_ns` (N s) on the tip, normal to the beam (along +b2, +X when
    /// upright), delivered by the next [`Plant::advance`] (or [`Plant::advance_switching`]) as a
    /// rectangular force pulse `impulse_ns / d` over that whole period [t_k, t_k + d] (d = 2 ms),
    /// on top of the held input; it adds up if pushed twice before the advance. The pulse acts
    /// on the plant only: the samples at t_k and t_k + d (taken before and after it) do not see
    /// its force. Short against the rigid motion (poles of a few rad/s) and the first beam
    /// modes: against an ideal impulse its spectrum (sinc(pi f d)) is 2.1 % down at the 57 Hz
    /// mode, 23 % at 195 Hz. A finite value only (anything else is ignored).
    pub fn push_tip(&mut self, impulse_ns: f64) {
        if impulse_ns.is_finite() {
            self.tip_pulse_n += impulse_ns / SAMPLE_PERIOD_S;
        }
    }

    /// `n` integrator sub-steps with the held input and the period's tip pulse (0 without
    /// one: the held input's bits are then the ones it always had).
    fn integrate_with_pulse(&mut self, n: usize, pulse_n: f64) {
        self.held.tip_n = pulse_n;
        self.integrate(n);
        self.held.tip_n = 0.0;
    }

    /// `n` integrator sub-steps with the held input (the clock of whole periods is the
    /// caller's).
    fn integrate(&mut self, n: usize) {
        let h = SAMPLE_PERIOD_S / self.substeps as f64;
        let fx = self.derivative_now();
        let sys = Counted {
            model: &self.model,
            count: &self.evaluations,
        };
        match self.method {
            Method::Rk4 => {
                self.rk
                    .advance_from(&sys, &mut self.x, &self.held, h, n, &fx.dx);
                self.now.set(None);
            }
            Method::Dp5 => {
                self.dp.set_first_stage(&fx.dx);
                let (mut err, mut y3) = (0.0, 0.0);
                for _ in 0..n {
                    y3 = self
                        .dp
                        .step(&sys, &mut self.x, &self.held, h, &ONES, &mut err);
                }
                self.now.set(Some(Derivative {
                    u_bits: fx.u_bits,
                    dx: *self.dp.first_stage(),
                    y3,
                }));
            }
            Method::Etd2 | Method::Etd4 => {
                let etd = self.etd.as_mut().expect("made with the method");
                let mut f = fx.dx;
                for i in 0..n {
                    if i > 0 {
                        sys.derivative(&self.x, &self.held, &mut f);
                    }
                    etd.step(&sys, &mut self.x, &self.held, &f);
                }
                self.now.set(None);
            }
        }
    }

    /// f(x, u) and y3 at the current state and held input: the cached evaluation when there
    /// is one for this input, else a new one (counted, and cached).
    fn derivative_now(&self) -> Derivative {
        let bits = input_bits(&self.held);
        if let Some(d) = self.now.get() {
            if d.u_bits == bits {
                return d;
            }
        }
        let mut dx = [0.0; MAX_STATE];
        let sys = Counted {
            model: &self.model,
            count: &self.evaluations,
        };
        let y3 = sys.derivative_out(&self.x, &self.held, &mut dx);
        let d = Derivative {
            u_bits: bits,
            dx,
            y3,
        };
        self.now.set(Some(d));
        d
    }

    /// Model evaluations since the plant was made (the integrator's cost, noise-free).
    pub fn evaluations(&self) -> u64 {
        self.evaluations.get()
    }

    /// The integration method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Time t = k d (s).
    pub fn t_s(&self) -> f64 {
        self.period_index as f64 * SAMPLE_PERIOD_S
    }

    /// The true state and derived quantities now.
    pub fn observe(&self) -> Observation {
        let (pos, vel) = self.pos_vel();
        Observation {
            t_s: self.t_s(),
            x_m: pos[0],
            theta_rad: pos[1],
            xdot_m_s: vel[0],
            thetadot_rad_s: vel[1],
            tip_w_m: self.model.tip_w_m(pos),
            y3_true_m_s2: self.y3_true(),
            energy_j: self.model.energy_j(pos, vel),
            momentum_x_kg_m_s: self.model.momentum_x(pos, vel),
            u1_v: self.held.u1_v,
            u2_n: self.held.u2_n,
            at_track_end: pos[0].abs() >= self.limits.track_half_m,
        }
    }

    /// Which model this is.
    pub fn kind(&self) -> PlantKind {
        self.kind
    }

    /// The equations of motion in use.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Integrator steps per control period.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The held input.
    pub fn held_input(&self) -> Input {
        self.held
    }

    /// Positions [x, theta, q] and velocities of the current state.
    pub fn pos_vel(&self) -> (&[f64], &[f64]) {
        let dof = self.model.dof();
        self.x[..2 * dof].split_at(dof)
    }

    /// Sets the state (for tests and scenarios that start elsewhere than a tilt); extra entries
    /// are ignored, missing ones are zero.
    pub fn set_state(&mut self, pos: &[f64], vel: &[f64]) {
        let dof = self.model.dof();
        self.x = [0.0; MAX_STATE];
        self.now.set(None);
        for (i, p) in pos.iter().take(dof).enumerate() {
            self.x[i] = *p;
        }
        for (i, v) in vel.iter().take(dof).enumerate() {
            self.x[dof + i] = *v;
        }
    }

    fn y3_true(&self) -> f64 {
        self.derivative_now().y3
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Method;

    fn plant(method: Method) -> Plant {
        let mut p = Params::nominal();
        p.integrator.method = method;
        let mut plant = Plant::new(&p, PlantKind::Flexible).unwrap();
        plant.reset(0.1);
        plant
    }

    fn bits(p: &Plant) -> Vec<u64> {
        let (pos, vel) = p.pos_vel();
        pos.iter().chain(vel).map(|v| v.to_bits()).collect()
    }

    /// The nominal parameters without the cart's viscous forces (a2 = Beq = 0), so an impulse
    /// is the only external impulse over the pulse.
    fn frictionless() -> Params {
        let mut p = Params::nominal();
        p.actuator.a2_ns_m = 0.0;
        p.cart.friction_ns_m = 0.0;
        p
    }

    /// A tip impulse J on the rigid cart-pendulum at rest upright changes its generalised
    /// momenta by the generalised impulse of a force F b2 at the tip: about the pivot
    /// p_theta = dT/dthetadot = S0 cos(theta) xdot + I0 thetadot by J L (the textbook change of
    /// angular momentum, J times the lever arm L; b2 is normal to the beam), along the track
    /// p_x = dT/dxdot by J cos(theta) = J. Over the 2 ms pulse gravity and the tilt it starts
    /// act only at second order (theta moves by ~1e-5 rad): 1e-3 relative holds, a pulse that
    /// missed the factor 1/d, the lever arm or the sign would not.
    #[test]
    fn a_tip_impulse_gives_the_rigid_pendulum_j_times_l_of_angular_momentum() {
        let params = frictionless();
        let mut plant = Plant::new(&params, PlantKind::Rigid).unwrap();
        plant.reset(0.0);
        let j = 0.02;
        plant.push_tip(j);
        plant.advance();
        let (pos, vel) = plant.pos_vel();
        let m = plant.model();
        let l = m.length_m;
        let p_theta = m.s0_kgm * pos[1].cos() * vel[0] + m.i0_kgm2 * vel[1];
        let p_x = m.momentum_x(pos, vel);
        assert!(
            (p_theta - j * l).abs() < 1e-3 * j * l,
            "p_theta {p_theta} vs {}",
            j * l
        );
        assert!((p_x - j).abs() < 1e-3 * j, "p_x {p_x} vs {j}");
        // The pendulum is kicked toward +x (theta grows), and the pulse is gone after it.
        assert!(vel[1] > 0.0);
        assert_eq!(plant.held_input().tip_n, 0.0);
        let before = *plant.pos_vel().1.first().unwrap();
        plant.advance();
        let after = *plant.pos_vel().1.first().unwrap();
        assert!(
            (after - before).abs() < 0.05 * before.abs(),
            "{before} -> {after}"
        );
    }

    /// The same on the flexible beam: the horizontal momentum of cart, beam and tip grows by
    /// J (b2 is horizontal at rest), whatever the modes do with it.
    #[test]
    fn a_tip_impulse_gives_the_flexible_plant_j_of_horizontal_momentum() {
        let params = frictionless();
        let mut plant = Plant::new(&params, PlantKind::Flexible).unwrap();
        plant.reset(0.0);
        let j = 0.02;
        plant.push_tip(j);
        plant.advance();
        let o = plant.observe();
        assert!(
            (o.momentum_x_kg_m_s - j).abs() < 1e-3 * j,
            "p_x {} vs {j}",
            o.momentum_x_kg_m_s
        );
        // The tip is kicked toward +X (the root angle need not follow at once: the beam bends).
        let (pos, vel) = plant.pos_vel();
        assert!(plant.model().tip_velocity(pos, vel)[0] > 0.0 && o.tip_w_m != 0.0);
    }

    /// Without a pushed impulse the plant is the one it was: same bits as a plant that was
    /// never able to take one (the pulse path is not entered), and the held input is untouched
    /// by a pulse (u2 as commanded, the pulse gone after its period).
    #[test]
    fn no_impulse_no_change() {
        let params = Params::nominal();
        let mut a = Plant::new(&params, PlantKind::Flexible).unwrap();
        let mut b = a.clone();
        a.reset(0.1);
        b.reset(0.1);
        b.push_tip(0.0);
        b.push_tip(f64::NAN);
        for k in 0..50 {
            a.apply(1.0, 0.1);
            b.apply(1.0, 0.1);
            assert_eq!(a.sample(k), b.sample(k));
            a.advance();
            b.advance();
        }
        assert_eq!(a.pos_vel(), b.pos_vel());
    }

    #[test]
    fn a_switch_at_sub_step_0_is_apply_then_advance_and_at_the_end_advance_then_apply() {
        for method in [Method::Rk4, Method::Dp5, Method::Etd2, Method::Etd4] {
            let (mut a, mut b) = (plant(method), plant(method));
            a.apply(3.0, 0.5);
            a.advance();
            b.advance_switching(0, 3.0, 0.5);
            assert_eq!(bits(&a), bits(&b), "{method:?} at 0");
            let n = a.substeps();
            a.advance();
            a.apply(-2.0, 0.0);
            b.advance_switching(n, -2.0, 0.0);
            assert_eq!(bits(&a), bits(&b), "{method:?} at the end");
            assert_eq!((a.t_s(), a.held_input()), (b.t_s(), b.held_input()));
            // In between (with 2 sub-steps or more; the ETD methods may take one a period):
            // neither, and between the two in effect.
            if n >= 2 {
                let (mut c, mut d, mut e) = (a.clone(), a.clone(), a.clone());
                c.advance_switching(n / 2, 30.0, 0.0);
                d.advance_switching(0, 30.0, 0.0);
                e.advance_switching(n, 30.0, 0.0);
                let v = |p: &Plant| p.pos_vel().1[0];
                assert!(v(&e) < v(&c) && v(&c) < v(&d), "{method:?}");
            }
        }
    }
}
