//! The controller's runtime configuration: output limits, the input guard's limits, the
//! observer variant and the switches ([`Config`], [`AntiWindup`]). Its checks and its wire form
//! are [`crate::settings`]; the controller ([`crate::controller`]) runs only a configuration
//! that passed them.

use crate::error_observer::ObserverVariant;
use crate::input_guard::GuardConfig;

/// Runtime configuration. A controller only ever runs a configuration that passed
/// [`crate::settings::validate`]: positive finite limits, a bounded hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// |u1| limit (V). The default (1000 V) does not bind; 10 V is the amplifier's.
    pub u1_max_v: f32,
    /// |u2| limit (N). The default (1000 N) does not bind.
    pub u2_max_n: f32,
    /// Which error observer drives the training signal.
    pub observer: ObserverVariant,
    /// Input guard limits.
    pub guard: GuardConfig,
    /// What the adaptation does in a period whose command saturates (default: adapt, see
    /// [`AntiWindup`] for why). No effect while no limit binds.
    pub anti_windup: AntiWindup,
    /// Observer-based anti-windup of the LQG: its Kalman filter is propagated with
    /// u_c1 + (sat(u1) - u1) instead of u_c1 alone (identical while no limit binds). With
    /// u1 = u_c1 - u_ad1 that is sat(u1) + u_ad1: the u1 the plant really receives only while
    /// u_ad1 = 0; otherwise the filter keeps treating the network's share as a disturbance, as
    /// it does without saturation.
    pub lqg_sees_applied_u1: bool,
    /// Over periods that had no accepted sample (lost frames, refused samples; up to the hold
    /// limit), advance the model-based parts by their time update (the default), or leave
    /// them where they were.
    pub coast_unmeasured: bool,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            u1_max_v: 1000.0,
            u2_max_n: 1000.0,
            observer: ObserverVariant::Fixed,
            guard: GuardConfig::default(),
            anti_windup: AntiWindup::Off,
            lqg_sees_applied_u1: true,
            coast_unmeasured: true,
        }
    }
}

/// How the adaptation treats periods in which an output limit binds.
///
/// Measured with the IP02's 10 V limit on u1 (`host-sim paper`, 10 degrees; x / theta cut of
/// coordinated against decentralized, both with [`Config::lqg_sees_applied_u1`]): adapting
/// always gives 47 / 1.8 %, freezing 43 / 1.5 % (5 deg: 36 vs 22 % x cut). The saturation
/// lasts under 0.1 s; the windup that made coordinated 3.5x worse than decentralized was the
/// LQG's Kalman filter predicting with 33 V the plant never received, not the adaptation. An
/// augmented error (Karason and Annaswamy 1994: the training signal minus the deficit's
/// response through the rigid LQG loop) was worse still (x cut -99 %): that rigid model
/// predicted half of the flexible loop's deviation after the 23 V deficit and a much slower
/// decay, so the correction itself became an error for the adaptation to integrate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AntiWindup {
    /// Adapt on every period (the default).
    #[default]
    Off,
    /// Conditional integration: no weight (integrator) update in a period whose command
    /// saturates (the sigma-modification leak is frozen too).
    Freeze,
}
