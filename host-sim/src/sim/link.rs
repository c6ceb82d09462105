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

/// SHA-256 of a coefficient set: the one fingerprint of a controller's design, recorded in
/// summary.json (`coefficients_sha256`) and, cut to 64 bits ([`coefficients_hash`]), compared
/// by both ends of a HIL link. Hashed in a fixed order, each value's bits little-endian: the
/// period (f32, then the u64 of us), then the blocks as `Coefficients` declares them (lqg,
/// reference, accel, observer, adaptation, integral), each block's fields as declared, each
/// matrix in nalgebra's column-major storage order. The destructuring below is exhaustive, so a
/// field added to the set does not compile until it is hashed.
pub fn coefficients_sha256(c: &Coefficients) -> [u8; 32] {
    use fip_firmware::{accel_loop, adaptation, error_observer, integral, lqg, reference_model};
    use sha2::{Digest, Sha256};
    let Coefficients {
        period_s,
        period_us,
        lqg,
        reference,
        accel,
        observer,
        adaptation,
        integral,
    } = c;
    let lqg::LqgCoeffs { k, l, acl } = lqg;
    let reference_model::ReferenceCoeffs {
        acl: r_acl,
        k: r_k,
        c3,
        d3_u1,
    } = reference;
    let accel_loop::AccelCoeffs { a, b, ka } = accel;
    let error_observer::ObserverCoeffs {
        ad,
        bd,
        l: o_l,
        training_t,
    } = observer;
    let adaptation::AdaptationCoeffs {
        gamma_m,
        gamma_n,
        sigma_k,
        dt_s,
        m_max,
        n_max,
    } = adaptation;
    let integral::IntegralCoeffs {
        gain,
        leak,
        dt_s: i_dt_s,
        u_max,
    } = integral;
    let blocks: [&[f32]; 14] = [
        k.as_slice(),
        l.as_slice(),
        acl.as_slice(),
        r_acl.as_slice(),
        r_k.as_slice(),
        c3.as_slice(),
        &[*d3_u1],
        &[*a, *b, *ka],
        ad.as_slice(),
        bd.as_slice(),
        o_l.as_slice(),
        training_t.as_slice(),
        &[*gamma_m, *gamma_n, *sigma_k, *dt_s, *m_max, *n_max],
        &[*gain, *leak, *i_dt_s, *u_max],
    ];
    let mut h = Sha256::new();
    h.update(period_s.to_bits().to_le_bytes());
    h.update(period_us.to_le_bytes());
    for block in blocks {
        for v in block {
            h.update(v.to_bits().to_le_bytes());
        }
    }
    h.finalize().into()
}

/// [`coefficients_sha256`] as 64 lower-case hex digits.
pub fn coefficients_sha256_hex(c: &Coefficients) -> String {
    hex(&coefficients_sha256(c))
}

/// Lower-case hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The hash both ends of a link compare to know they run the same coefficients: the first 8
/// bytes (big-endian) of [`coefficients_sha256`], so the handshake and summary.json name a
/// design by the same fingerprint (the hex of this is the first 16 digits of
/// `coefficients_sha256`).
pub fn coefficients_hash(c: &Coefficients) -> u64 {
    let d = coefficients_sha256(c);
    u64::from_be_bytes(d[..8].try_into().expect("8 bytes"))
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

    /// The link's counters for the live telemetry stream ([`crate::telemetry`]: misses,
    /// overruns, ...), read when a record is published; zero for a link that counts nothing.
    fn live_counters(&self) -> crate::telemetry::LiveCounters {
        crate::telemetry::LiveCounters::default()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coefficients_hash_sees_one_bit_of_one_coefficient() {
        let a = fip_firmware::coefficients::COEFFICIENTS;
        let mut b = a;
        b.period_s = f32::from_bits(b.period_s.to_bits() ^ 1);
        assert_ne!(coefficients_hash(&a), coefficients_hash(&b));
    }

    /// The hash is of the values alone: the coefficients designed now for the nominal plant
    /// (built apart from the compiled-in constant, equal to it bit for bit) hash alike, as the
    /// handshake between a node and a plant that designed its own controller needs. (The value
    /// itself is pinned by tests/protocol_layout.rs against the one docs/protocol.md states.)
    #[test]
    fn equal_coefficients_built_apart_hash_alike() {
        use crate::design::{codegen, Design, DesignConfig};
        let design = Design::new(&crate::Params::nominal(), &DesignConfig::default()).unwrap();
        let built = codegen::coefficients(&design);
        let shipped = fip_firmware::coefficients::COEFFICIENTS;
        assert_eq!(built, shipped);
        assert_eq!(coefficients_hash(&built), coefficients_hash(&shipped));
        assert_eq!(coefficients_sha256(&built), coefficients_sha256(&shipped));
    }

    #[test]
    fn the_sha256_sees_one_bit_of_any_block_and_the_handshake_hash_is_its_prefix() {
        let a = fip_firmware::coefficients::COEFFICIENTS;
        let base = coefficients_sha256_hex(&a);
        assert_eq!(base.len(), 64);
        assert_eq!(format!("{:016x}", coefficients_hash(&a)), base[..16]);
        let flip = |v: &mut f32| *v = f32::from_bits(v.to_bits() ^ 1);
        let mut variants = Vec::new();
        let mut b = a;
        flip(&mut b.lqg.l[(3, 1)]);
        variants.push(b);
        let mut b = a;
        flip(&mut b.observer.training_t[(1, 8)]);
        variants.push(b);
        let mut b = a;
        flip(&mut b.integral.u_max);
        variants.push(b);
        let mut b = a;
        b.period_us += 1;
        variants.push(b);
        for v in variants {
            assert_ne!(coefficients_sha256_hex(&v), base);
        }
        // Two entries swapped: the order counts.
        let mut b = a;
        let (x, y) = (b.lqg.k[(0, 0)], b.lqg.k[(0, 1)]);
        b.lqg.k[(0, 0)] = y;
        b.lqg.k[(0, 1)] = x;
        assert_ne!(coefficients_sha256_hex(&b), base);
    }
}
