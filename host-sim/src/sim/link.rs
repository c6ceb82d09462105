//! The one boundary between the plant and the controller: send a sample, get its command.
//!
//! Three implementations keep the plant side and the metrics identical in every way of running
//! the loop: a direct call (in-process, the reference for bit-identity), two processes over
//! iceoryx2 (HIL) and the Cortex-M4F image under QEMU behind a bridge (PIL).

use fip_firmware::{Coefficients, Config, Controller};
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};

/// Why a link could not deliver the command for a sample.
#[derive(Debug)]
pub enum LinkError {
    /// No command arrived in time (the far side is gone or too slow).
    Timeout {
        /// The sample that went unanswered.
        seq: u32,
    },
    /// The far side disconnected or its process died.
    Disconnected(String),
    /// A command arrived that does not answer the sample sent (wrong seq, corrupt).
    Protocol(String),
}

impl core::fmt::Display for LinkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LinkError::Timeout { seq } => write!(f, "no command for sample {seq} in time"),
            LinkError::Disconnected(why) => write!(f, "controller disconnected: {why}"),
            LinkError::Protocol(why) => write!(f, "link protocol error: {why}"),
        }
    }
}

impl std::error::Error for LinkError {}

/// "Send a sample, get the command for it."
pub trait ControllerLink {
    /// The command answering `sample` (same `seq`).
    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError>;
}

/// The controller called directly, in this process.
pub struct InProcess {
    /// The controller.
    pub controller: Controller,
}

impl InProcess {
    /// A fresh controller in `mode`.
    pub fn new(mode: ControllerMode) -> Self {
        Self {
            controller: Controller::new(mode),
        }
    }

    /// A fresh controller in `mode` with `config`.
    pub fn with_config(mode: ControllerMode, config: Config) -> Self {
        Self {
            controller: Controller::with_config(mode, config),
        }
    }

    /// A fresh controller in `mode` with `config` and other coefficients (a design made at run
    /// time, see [`crate::design::codegen::coefficients`]).
    pub fn with_coefficients(mode: ControllerMode, config: Config, coeffs: Coefficients) -> Self {
        Self {
            controller: Controller::with_coefficients(mode, config, coeffs),
        }
    }
}

impl ControllerLink for InProcess {
    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        Ok(self.controller.step(sample))
    }
}
