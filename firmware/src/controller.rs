//! The composed controller behind `step()`: LQG (u1) + filtered acceleration loop (u2) +
//! reference model + error observer + centralized SHLNN (or the integral baseline), eq. (8):
//! u = u_c - u_ad.
//!
//! Per period k: the sample k (y3 sensed with the input of period k-1 still held) goes in, the
//! command for [t_k, t_k + d] comes out. The designed coefficients (immutable, generated) are
//! kept apart from the mutable [`State`] (their shape is [`crate::design`]); the runtime
//! [`Config`] ([`crate::config`]) holds limits and switches.
//!
//! The sample's cart set-point r (`cart_setpoint_m`, 0 for regulation) shifts the LQG and the
//! reference model to x_r = [r, 0, 0, 0] and the network's y1 to y1 - r: the controller is
//! translation-invariant in x, and at r = 0 bit-identical to the regulator.

use crate::accel_loop::AccelState;
use crate::adaptation;
use crate::coefficients::COEFFICIENTS;
pub use crate::config::{AntiWindup, Config};
use crate::delay_line::DelayLine;
pub use crate::design::Coefficients;
use crate::error_observer::{input_difference, training_signal, ObserverState};
use crate::input_guard::InputGuard;
use crate::integral::IntegralState;
use crate::linalg::Vector;
use crate::lqg::LqgState;
use crate::reference_model::ReferenceState;
use crate::settings::{self, SettingsError};
use crate::shlnn::{self, Weights};
use fip_shared::frame::ControllerSettings;
use fip_shared::{status, ActuatorCommand, ControllerMode, SensorSample, Telemetry};

/// The mutable state of every block.
#[derive(Clone, Debug)]
pub struct State {
    /// False until the first good sample initialises the estimators (and after a long outage).
    pub started: bool,
    /// LQG filter.
    pub lqg: LqgState,
    /// Reference model.
    pub reference: ReferenceState,
    /// Acceleration filter.
    pub accel: AccelState,
    /// Error observer.
    pub observer: ObserverState,
    /// Network weights (coordinated).
    pub weights: Weights,
    /// Integrators (integral).
    pub integral: IntegralState,
    /// y at k, k-1, k-2.
    pub y_hist: DelayLine<[f32; 3], 3>,
    /// The applied u of the previous period.
    pub u_prev: [f32; 2],
    /// The last command answering a good sample (held on a refused one).
    pub last: ActuatorCommand,
    /// The cart set-point of the last accepted sample (m): what the reference model and the
    /// LQG regulate to over a period without a sample.
    pub setpoint_m: f32,
}

impl Default for State {
    fn default() -> Self {
        Self {
            started: false,
            lqg: LqgState::default(),
            reference: ReferenceState::default(),
            accel: AccelState::default(),
            observer: ObserverState::default(),
            weights: Weights::default(),
            integral: IntegralState::default(),
            y_hist: DelayLine::new([0.0; 3]),
            u_prev: [0.0; 2],
            last: ActuatorCommand::default(),
            setpoint_m: 0.0,
        }
    }
}

/// The controller: one `step` per 2 ms sample.
#[derive(Clone, Debug)]
pub struct Controller {
    mode: ControllerMode,
    coeffs: Coefficients,
    config: Config,
    guard: InputGuard,
    state: State,
    /// Periods without a sample since the last accepted one ([`Controller::missing_sample`]).
    missing: u32,
    /// Configurations refused so far.
    settings_refused: u32,
}

#[inline]
fn clamp(v: f32, max: f32) -> (f32, bool) {
    if v > max {
        (max, true)
    } else if v < -max {
        (-max, true)
    } else {
        (v, false)
    }
}

impl Controller {
    /// A controller in `mode` with the generated coefficients and the default configuration.
    pub fn new(mode: ControllerMode) -> Self {
        Self::with_config(mode, Config::default())
    }

    /// A controller in `mode` with the generated coefficients and `config`; a `config` that
    /// fails [`settings::validate`] is refused (counted) and the default runs instead.
    pub fn with_config(mode: ControllerMode, config: Config) -> Self {
        Self::with_coefficients(mode, config, COEFFICIENTS)
    }

    /// A controller with other coefficients (for example designed on the host for other
    /// parameters).
    pub fn with_coefficients(mode: ControllerMode, config: Config, coeffs: Coefficients) -> Self {
        let mut c = Self {
            mode,
            coeffs,
            config: Config::default(),
            guard: InputGuard::default(),
            state: State::default(),
            missing: 0,
            settings_refused: 0,
        };
        // A refusal keeps the default and is counted.
        let _ = c.set_config(config);
        c
    }

    /// The running mode.
    pub fn mode(&self) -> ControllerMode {
        self.mode
    }

    /// Switches the mode; the adaptive part (weights, integrators) restarts from zero.
    pub fn set_mode(&mut self, mode: ControllerMode) {
        if mode != self.mode {
            self.state.weights = Weights::default();
            self.state.integral = IntegralState::default();
            self.mode = mode;
        }
    }

    /// The runtime configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Replaces the runtime configuration (limits apply from the next step). A configuration
    /// that fails [`settings::validate`] is refused and counted; the previous one stays.
    pub fn set_config(&mut self, config: Config) -> Result<(), SettingsError> {
        match settings::validate(&config) {
            Ok(()) => {
                self.config = config;
                Ok(())
            }
            Err(e) => {
                self.settings_refused = self.settings_refused.wrapping_add(1);
                Err(e)
            }
        }
    }

    /// Applies the link's settings (see [`settings::config_from_settings`]); refused settings
    /// are counted and the previous configuration stays.
    pub fn configure(&mut self, s: &ControllerSettings) -> Result<(), SettingsError> {
        match settings::config_from_settings(s) {
            Ok(config) => self.set_config(config),
            Err(e) => {
                self.settings_refused = self.settings_refused.wrapping_add(1);
                Err(e)
            }
        }
    }

    /// Configurations refused so far.
    pub fn settings_refused(&self) -> u32 {
        self.settings_refused
    }

    /// The coefficients in use.
    pub fn coefficients(&self) -> &Coefficients {
        &self.coeffs
    }

    /// The mutable state (for inspection).
    pub fn state(&self) -> &State {
        &self.state
    }

    /// One control period: the command answering `sample`, to be applied for [t_k, t_k + d].
    /// Deadline: well inside 2 ms (about 0.1 us on the host); no allocation, no panic.
    pub fn step(&mut self, sample: &SensorSample) -> ActuatorCommand {
        match self
            .guard
            .check(&self.config.guard, self.coeffs.period_us, sample)
        {
            Ok(accepted) => {
                // Periods on the sample grid that went by unmeasured (the target's own stale
                // periods are not among them: a late sample still lies one period after the
                // one before it).
                let unseen = accepted.missed;
                self.missing = 0;
                if unseen > self.config.guard.hold_limit {
                    // Longer than the hold: the estimators' state is stale, start over.
                    self.state.started = false;
                } else if self.state.started && self.config.coast_unmeasured {
                    for _ in 0..unseen {
                        self.coast();
                    }
                }
                self.step_good(sample)
            }
            Err(_) => {
                let (seq, t_us) = (sample.seq, sample.t_us);
                self.hold(self.guard.consecutive, seq, t_us)
            }
        }
    }

    /// A period in which no sample arrived (a free-running target's timer found none): the
    /// safe output, as for a refused sample, stamped with the last command's seq and time.
    pub fn missing_sample(&mut self) -> ActuatorCommand {
        self.missing = self.missing.saturating_add(1);
        let unseen = self.missing.saturating_add(self.guard.consecutive);
        let (seq, t_us) = (self.state.last.seq, self.state.last.t_us);
        self.hold(unseen, seq, t_us)
    }

    /// The safe output after `unseen` periods without an accepted sample: the last good
    /// command for up to `hold_limit` of them, zero beyond (and the estimators restart on the
    /// next good sample).
    fn hold(&mut self, unseen: u32, seq: u32, t_us: u64) -> ActuatorCommand {
        let mut cmd = self.state.last;
        if unseen > self.config.guard.hold_limit || !self.state.started {
            cmd.u1_v = 0.0;
            cmd.u2_n = 0.0;
            self.state.started = false;
        }
        // A command held across a configuration that lowered the limits obeys the new ones.
        cmd.u1_v = clamp(cmd.u1_v, self.config.u1_max_v).0;
        cmd.u2_n = clamp(cmd.u2_n, self.config.u2_max_n).0;
        cmd.seq = seq;
        cmd.t_us = t_us;
        cmd.status = status::SAFE_HOLD;
        cmd.telemetry.faults = self.guard.counters;
        cmd
    }

    /// One period without a measurement, the last command held by the plant: the model-based
    /// parts advance by their time update alone (the Kalman filter and the error observer
    /// predict, the reference model runs on); the acceleration filter, the delay line and the
    /// adaptation wait for a measurement. Measured in `tests/controller_faults.rs`
    /// (`coasting_over_lost_periods_measures_better_than_skipping_them`).
    // Out of line: the rare path need not be inlined into `step` (it cost 1.9 KB of flash).
    #[inline(never)]
    fn coast(&mut self) {
        let c = &self.coeffs;
        let st = &mut self.state;
        let held = st.last;
        // The LQG's own share of the held command: u_c1 = u1 + u_ad1.
        let u_c1 = held.u1_v + held.telemetry.u_ad1;
        st.lqg.coast(&c.observer.ad, &c.observer.bd, u_c1);
        let rf = st.reference.step(&c.reference, st.setpoint_m);
        let du = input_difference(self.config.observer, rf.u1, u_c1, [held.u1_v, held.u2_n]);
        let e = st.observer.e;
        st.observer.advance(&c.observer, &e, du);
    }

    /// `y` is the measurement, `y_net` the network's view of it (y1 about the set-point).
    fn start(&mut self, y: [f32; 3], y_net: [f32; 3]) {
        let st = &mut self.state;
        st.lqg = LqgState::from_measurement(y[0], y[1]);
        st.reference = ReferenceState::from_measurement(y[0], y[1]);
        st.accel = AccelState::default();
        st.observer = ObserverState::default();
        st.y_hist.fill(y_net);
        st.u_prev = [0.0; 2];
        st.started = true;
    }

    fn step_good(&mut self, sample: &SensorSample) -> ActuatorCommand {
        let y = [sample.y1_m, sample.y2_rad, sample.y3_m_s2];
        // The cart set-point: the LQG and the reference model regulate to x_r = [r, 0, 0, 0]
        // (the rigid model is translation-invariant in x), so the errors between plant and
        // reference model, and the training signal from them, are the paper's. The network
        // sees y1 about r too: the whole controller is then translation-invariant.
        let r = sample.cart_setpoint_m;
        let y_net = [y[0] - r, y[1], y[2]];
        if !self.state.started {
            self.start(y, y_net);
        }
        let c = &self.coeffs;
        let st = &mut self.state;
        st.setpoint_m = r;
        let lqg = st.lqg.step(&c.lqg, [y[0], y[1]], r);
        let rf = st.reference.step(&c.reference, r);
        let u_c2 = st.accel.step(&c.accel, rf.y3 - y[2]);
        let u_c2 = if self.mode == ControllerMode::Lqg {
            0.0
        } else {
            u_c2
        };
        let e_kk = st
            .observer
            .correct(&c.observer, [rf.x[0] - y[0], rf.x[1] - y[1]]);
        let ex = rf.x - lqg.z;
        let e_hat = Vector::from([
            e_kk.x, e_kk.y, e_kk.z, e_kk.w, ex.x, ex.y, ex.z, ex.w, st.accel.f,
        ]);
        let r: [f32; 2] = training_signal(&c.observer, &e_hat).into();
        st.y_hist.push(y_net);

        // u_ad(k) comes from the weights (integrators) of period k; they are updated below,
        // once it is known whether an output limit binds.
        let mu = shlnn::input_vector(&st.y_hist.newest_first(), st.u_prev);
        let fwd = shlnn::forward(&st.weights, &mu);
        let u_ad = match self.mode {
            ControllerMode::Coordinated => fwd.u_ad.into(),
            ControllerMode::Integral => st.integral.u_ad.into(),
            ControllerMode::Lqg | ControllerMode::Decentralized => [0.0; 2],
        };
        let u_cmd = [lqg.u_c1 - u_ad[0], u_c2 - u_ad[1]];
        let (u1, s1) = clamp(u_cmd[0], self.config.u1_max_v);
        let (u2, s2) = clamp(u_cmd[1], self.config.u2_max_n);
        let mut status_bits = 0u32;
        if s1 || s2 {
            status_bits |= status::SATURATED;
        }
        // Conditional integration: with a limit binding, the error holds a share the network
        // did not cause and cannot act on; the adaptation does not integrate it.
        let r = if self.config.anti_windup == AntiWindup::Freeze && (s1 || s2) {
            [0.0; 2]
        } else {
            r
        };
        let (mut norm_m, mut norm_n) = (0.0f32, 0.0f32);
        match self.mode {
            ControllerMode::Coordinated => {
                let out = adaptation::update(&c.adaptation, &mut st.weights, &fwd, &mu, r);
                if out.clipped {
                    status_bits |= status::WEIGHTS_CLIPPED;
                }
                norm_m = out.norm_m;
                norm_n = out.norm_n;
            }
            ControllerMode::Integral => {
                let (_, clipped) = st.integral.step(&c.integral, &r.into());
                if clipped {
                    status_bits |= status::WEIGHTS_CLIPPED;
                }
                norm_m = st.integral.norm();
            }
            ControllerMode::Lqg | ControllerMode::Decentralized => {}
        }
        let mut u = [u1, u2];
        if !(u1.is_finite() && u2.is_finite()) {
            // Cannot happen with guarded inputs and bounded weights; if it ever does, refuse
            // to act on it and restart everything from the next sample.
            u = [0.0; 2];
            status_bits |= status::SAFE_HOLD;
            st.started = false;
            st.weights = Weights::default();
            st.integral = IntegralState::default();
        }
        if self.config.lqg_sees_applied_u1 && st.started {
            st.lqg.add_input_deficit(&c.observer.bd, u[0] - u_cmd[0]);
        }
        let du = input_difference(self.config.observer, rf.u1, lqg.u_c1, u);
        st.observer.advance(&c.observer, &e_kk, du);
        st.u_prev = u;

        let cmd = ActuatorCommand {
            seq: sample.seq,
            status: status_bits,
            t_us: sample.t_us,
            u1_v: u[0],
            u2_n: u[1],
            telemetry: Telemetry {
                x_ref_m: rf.x[0],
                theta_ref_rad: rf.x[1],
                y3_ref_m_s2: rf.y3,
                u_ad1: u_ad[0],
                u_ad2: u_ad[1],
                norm_m,
                norm_n,
                reserved: 0.0,
                faults: self.guard.counters,
            },
        };
        st.last = cmd;
        cmd
    }
}
