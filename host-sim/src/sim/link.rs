//! The one boundary between the plant and the controller: configure it, send a sample, get its
//! command, finish.
//!
//! Three implementations keep the plant side and the metrics identical in every way of running
//! the loop: a direct call (in-process, the reference for bit-identity), two processes over
//! iceoryx2 (HIL) and the Cortex-M4F image under QEMU behind a bridge (PIL).
//!
//! The lifecycle every link goes through (the scenario runner
//! [`crate::sim::closed_loop::run_with_link`] drives it): [`ControllerLink::configure`] with the
//! run's [`ControllerSpec`] (mode, limits, coefficients; a link that cannot run that controller
//! refuses it), [`ControllerLink::exchange`] once per period, [`ControllerLink::finish`] once at
//! the end (also after a failure or an interruption), whose keys go into summary.json.

use fip_firmware::{Coefficients, Config, Controller};
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use serde_json::{Map, Value};

/// The key of summary.json under which a link's [`ControllerLink::finish`] says that the run
/// failed one of its checks (e.g. the realtime deadline verdict): the runner then exits non-zero
/// ([`crate::sim::closed_loop::EXIT_CHECK_FAILED`]).
pub const CHECK_FAILED_KEY: &str = "link_check_failed";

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
    /// The controller at the far end is not the one this run asked for (another run's, another
    /// mode, other limits or coefficients), or none matching came within the wait.
    Refused(String),
    /// A termination signal (SIGINT, SIGTERM) arrived while the link waited.
    Interrupted(i32),
}

impl core::fmt::Display for LinkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LinkError::Timeout { seq } => write!(f, "no command for sample {seq} in time"),
            LinkError::Disconnected(why) => write!(f, "controller disconnected: {why}"),
            LinkError::Protocol(why) => write!(f, "link protocol error: {why}"),
            LinkError::Refused(why) => write!(f, "controller refused: {why}"),
            LinkError::Interrupted(sig) => write!(f, "interrupted by signal {sig}"),
        }
    }
}

impl std::error::Error for LinkError {}

/// Everything that defines the controller of a run: what `configure` hands every link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerSpec {
    /// Controller mode.
    pub mode: ControllerMode,
    /// Runtime configuration (output limits, observer, guard, anti-windup).
    pub config: Config,
    /// The designed coefficients.
    pub coefficients: Coefficients,
}

impl ControllerSpec {
    /// `mode` with `config` and the nominal coefficients (the firmware's generated ones).
    pub fn new(mode: ControllerMode, config: Config) -> Self {
        Self {
            mode,
            config,
            coefficients: fip_firmware::coefficients::COEFFICIENTS,
        }
    }

    /// `mode` with the default configuration and the nominal coefficients.
    pub fn nominal(mode: ControllerMode) -> Self {
        Self::new(mode, Config::default())
    }

    /// [`coefficients_hash`] of this spec's coefficients.
    pub fn coefficients_hash(&self) -> u64 {
        coefficients_hash(&self.coefficients)
    }
}

/// The hash both ends of a link compare to know they run the same coefficients: 64-bit FNV-1a
/// over their `Debug` text, which prints every `f32` as the shortest decimal that parses back to
/// the same bits (so any change of any coefficient's bits, and any change of the set's layout,
/// changes the text; only the sign of a zero and NaN payloads are not told apart).
pub fn coefficients_hash(c: &Coefficients) -> u64 {
    fnv1a64(format!("{c:?}").as_bytes())
}

/// 64-bit FNV-1a.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// "Configure the controller, send a sample, get the command for it, finish."
pub trait ControllerLink {
    /// Sets up the controller of the run (before the first exchange). A link that cannot run
    /// `spec` (another mode, limits or coefficients at the far end) returns
    /// [`LinkError::Refused`]. The default accepts any spec: for links configured when they
    /// were built (the PIL session takes its settings at start).
    fn configure(&mut self, spec: &ControllerSpec) -> Result<(), LinkError> {
        let _ = spec;
        Ok(())
    }

    /// The command answering `sample` (same `seq`).
    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError>;

    /// Ends the run on this link (stops the far side where it was started for this run) and
    /// returns the keys it adds to summary.json. Called once, also after a failure.
    fn finish(&mut self) -> Map<String, Value> {
        Map::new()
    }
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

    /// A fresh controller as `spec` says.
    pub fn of(spec: &ControllerSpec) -> Self {
        Self::with_coefficients(spec.mode, spec.config, spec.coefficients)
    }
}

impl ControllerLink for InProcess {
    fn configure(&mut self, spec: &ControllerSpec) -> Result<(), LinkError> {
        *self = Self::of(spec);
        Ok(())
    }

    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        Ok(self.controller.step(sample))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coefficients_hash_sees_one_bit_of_one_coefficient() {
        let a = fip_firmware::coefficients::COEFFICIENTS;
        let mut b = a;
        b.period_s = f32::from_bits(b.period_s.to_bits() ^ 1);
        assert_ne!(coefficients_hash(&a), coefficients_hash(&b));
        assert_eq!(coefficients_hash(&a), coefficients_hash(&a.clone()));
    }
}
