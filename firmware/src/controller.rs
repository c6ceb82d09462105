//! The composed controller behind `step()`. Scaffolding: replaced by the real blocks.

use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};

/// The controller: one `step` per 2 ms sample.
#[derive(Clone, Debug)]
pub struct Controller {
    mode: ControllerMode,
}

impl Controller {
    /// A controller in `mode`, at rest.
    pub fn new(mode: ControllerMode) -> Self {
        Self { mode }
    }

    /// The running mode.
    pub fn mode(&self) -> ControllerMode {
        self.mode
    }

    /// One control period: the command answering `sample`. Deadline: well inside 2 ms.
    pub fn step(&mut self, sample: &SensorSample) -> ActuatorCommand {
        ActuatorCommand {
            seq: sample.seq,
            t_us: sample.t_us,
            ..Default::default()
        }
    }
}
