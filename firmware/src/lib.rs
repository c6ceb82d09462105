//! The controller core: fixed-size, allocation-free, `no_std`, f32.
//!
//! One module per block of the paper (Yang, Calise, Craig, Kim: "Adaptive coordination of
//! decentralized controllers using a centralized neural network"), composed by [`controller`].
//! Designed coefficients come from the generated module [`coefficients`] (written by
//! `host-sim design --emit`), mutable state lives apart from them.
#![cfg_attr(not(test), no_std)]

pub mod controller;

pub use controller::Controller;
pub use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
