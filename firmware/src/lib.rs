//! The controller core: fixed-size, allocation-free, `no_std`, f32.
//!
//! One module per block of the paper (Yang, Calise, Craig, Kim: "Adaptive coordination of
//! decentralized controllers using a centralized neural network"), composed by [`controller`].
//! Designed coefficients come from the generated module [`coefficients`] (written by
//! `host-sim design --emit`), mutable state lives apart from them.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]

pub mod accel_loop;
pub mod adaptation;
pub mod coefficients;
pub mod config;
pub mod controller;
pub mod delay_line;
pub mod design;
pub mod error_observer;
pub mod input_guard;
pub mod integral;
pub mod linalg;
pub mod lqg;
pub mod reference_model;
pub mod sensors;
pub mod service;
pub mod settings;
pub mod shlnn;

pub use config::{AntiWindup, Config};
pub use controller::{Controller, State};
pub use design::Coefficients;
pub use error_observer::ObserverVariant;
pub use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
pub use input_guard::GuardConfig;
pub use settings::SettingsError;
