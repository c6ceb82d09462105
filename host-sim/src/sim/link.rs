//! The one boundary between the plant and the controller: configure it, send a sample, get its
//! command, finish.
//!
//! Three implementations keep the plant side and the metrics identical in every way of running
//! the loop: a direct call (in-process, the reference for bit-identity), two processes over
//! iceoryx2 (HIL) and the Cortex-M4F image under QEMU behind a bridge (PIL).
//!
//! The lifecycle every link goes through (the command line's scenario runner, `cli::runner`,
//! drives it): [`ControllerLink::configure`] with the
//! run's [`ControllerSpec`] (mode, limits, coefficients; a link that cannot run that controller
//! refuses it), [`ControllerLink::exchange`] once per period, [`ControllerLink::finish`] once at
//! the end (also after a failure or an interruption), whose keys go into summary.json.

pub use crate::design::fingerprint::{
    coefficients_hash, coefficients_sha256, coefficients_sha256_hex,
};
pub use crate::provenance::hex;
use fip_firmware::{Coefficients, Config, Controller};
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use iceoryx2::prelude::ZeroCopySend;
use serde_json::{Map, Value};

/// The key of summary.json under which a link's [`ControllerLink::finish`] says that the run
/// failed one of its checks (e.g. the realtime deadline verdict): the command line's runner then
/// exits non-zero (`cli::runner::EXIT_CHECK_FAILED`).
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

    /// What summary.json records as the run's `link`: "in-process", "hil", "pil:BOARD"; the
    /// default ("custom") is for links of tests and tools.
    fn name(&self) -> String {
        "custom".into()
    }

    /// The command answering `sample` (same `seq`).
    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError>;

    /// The link's counters so far (misses, overruns, ...), read while the run goes (the live
    /// telemetry stream carries them); zero for a link that counts nothing.
    fn live_counters(&self) -> LiveCounters {
        LiveCounters::default()
    }

    /// When the command the last [`ControllerLink::exchange`] returned reaches the plant, in
    /// seconds after its sample (the period's start). 0 (the default): at the sample instant,
    /// the ideal ZOH of `run` and of every lockstep link. A real-time link returns the measured
    /// arrival; the plant then holds the previous input until then (quantised up to an
    /// integrator sub-step, [`crate::plant::Plant::advance_switching`]), and a value of one
    /// period or more holds it over the whole period.
    fn command_arrival_s(&self) -> f64 {
        0.0
    }

    /// Ends the run on this link (stops the far side where it was started for this run) and
    /// returns the keys it adds to summary.json. Called once, also after a failure.
    fn finish(&mut self) -> Map<String, Value> {
        Map::new()
    }
}

/// A link's counters while the run goes, in the layout the live telemetry record carries them
/// (`fip::TelemetryCounters/v1`; zero where a link has no such counter).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("fip::TelemetryCounters/v1")]
pub struct LiveCounters {
    /// Periods exchanged so far.
    pub exchanged: u64,
    /// Realtime: commands missing at the deadline of an on-time release (controller late).
    pub misses: u64,
    /// Realtime: releases later than the plant's slack (plant late).
    pub overruns: u64,
    /// Realtime: commands missing after a late release (charged to the overrun).
    pub misses_on_overrun: u64,
    /// Realtime: periods run with the safe output while the controller was away.
    pub absent_periods: u64,
    /// Commands that came after their deadline and were dropped.
    pub late_commands: u64,
    /// Frames of another session that were dropped.
    pub foreign_frames: u64,
    /// Controller restarts survived.
    pub reconnects: u64,
    /// Hello answers refused (another run's controller, another spec).
    pub refused: u64,
    /// PIL: frames sent again.
    pub resends: u64,
    /// PIL: frames the target refused (NACK).
    pub nacks: u64,
    /// PIL: bad frames on the host side.
    pub bad_frames: u64,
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
    fn name(&self) -> String {
        "in-process".into()
    }

    fn configure(&mut self, spec: &ControllerSpec) -> Result<(), LinkError> {
        *self = Self::of(spec);
        Ok(())
    }

    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        Ok(self.controller.step(sample))
    }
}
