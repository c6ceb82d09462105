//! The plant side's options and its fixed timing: the command deadline, the plant's slack,
//! the miss limits, the hello's waits and the restart limit ([`LinkOptions`]).

use super::*;

/// Realtime: a command must arrive within this time after its sample's release (half a
/// period: the other half is the plant's own integration step).
pub const COMMAND_DEADLINE: Duration = Duration::from_micros(SAMPLE_PERIOD_US / 2);
/// Realtime: a release later than this after its scheduled time is a plant overrun.
pub const PLANT_SLACK: Duration = Duration::from_micros(200);
/// Realtime: the default largest share of periods with a controller miss (and, apart, of plant
/// overruns) a run may have and still pass.
pub const DEFAULT_MAX_MISS_RATE: f64 = 0.001;
/// Realtime: this many controller misses in a row (on-time releases) end the run with [`LinkError::Timeout`] (0.1 s), unless
/// [`LinkOptions::max_consecutive_misses`] says otherwise.
pub const MAX_CONSECUTIVE_MISSES: u32 = 50;
/// Realtime: the wait for a command ends this long before the next release at the latest (the
/// plant's integration step needs 4 us; the rest is margin), also after a late release.
pub(super) const INTEGRATION_MARGIN: Duration = Duration::from_micros(100);
/// Realtime: after a late release (the plant catching up after a stall) the command is still
/// waited for this long, even past the next release.
pub(super) const CATCH_UP_WAIT: Duration = Duration::from_micros(250);
/// How long one hello waits for its answer before it is sent again.
pub(super) const HELLO_WAIT: Duration = Duration::from_millis(200);
/// Realtime, controller away: a hello without answer is sent again after this long.
pub(super) const HELLO_RETRY: Duration = Duration::from_millis(50);
/// At most this many restarts of a controller this link started.
pub(super) const MAX_RESPAWNS: u32 = 5;

/// How the plant side of the link behaves.
#[derive(Clone, Debug)]
pub struct LinkOptions {
    /// Rig name: the services are `NAME/sample`, `NAME/command`, ...
    pub service: String,
    /// File prefix of the iceoryx2 resources.
    pub iox_prefix: String,
    /// How both sides wait.
    pub wake: Wake,
    /// Realtime pacing (else lockstep).
    pub realtime: bool,
    /// The run's session token (default: a fresh random one; `hil --attach --session`).
    pub session: Option<u64>,
    /// Lockstep: longest wait for one command.
    pub command_timeout: Duration,
    /// Longest wait for this run's controller to attach and answer the hello at the start.
    pub connect_timeout: Duration,
    /// After the controller died: how long to wait for a new one (`None`: fail at once).
    pub restart_wait: Option<Duration>,
    /// Realtime: misses in a row that end the run (a controller alive but silent).
    pub max_consecutive_misses: u32,
    /// Realtime: a release later than this is a plant overrun.
    pub plant_slack: Duration,
    /// Realtime: the largest share of controller misses (and of plant overruns) the run may
    /// have and pass (`None`: reported, not enforced).
    pub max_miss_rate: Option<f64>,
    /// Samples the run will exchange (statistics storage is allocated for them up front).
    pub expected_samples: usize,
    /// Pin plant and node to two different CPUs (see [`crate::realtime::affinity`]) when the node is
    /// started by [`HilLink::spawn_and_connect`]: busy-polled lockstep, or with `rt_priority`.
    pub pin: bool,
    /// SCHED_FIFO priority of the node this link starts (the plant's own is set by the caller).
    pub rt_priority: Option<i32>,
    /// Realtime: how the machine's CPUs are kept from halting over the run, by lowest-priority
    /// spinning threads ([`crate::realtime::keeper`]).
    pub keep_cpus: crate::realtime::keeper::Keeping,
    /// Accept an external controller (not `fip_firmware`, e.g. `examples/python`) instead of
    /// the firmware's: the hello asks for [`super::frame::ORIGIN_EXTERNAL`] (`hil --attach
    /// --external`).
    pub external: bool,
}

impl LinkOptions {
    /// Lockstep defaults for rig `service`.
    pub fn lockstep(service: &str, iox_prefix: &str, wake: Wake) -> Self {
        Self {
            service: service.to_string(),
            iox_prefix: iox_prefix.to_string(),
            wake,
            realtime: false,
            session: None,
            command_timeout: Duration::from_secs(1),
            connect_timeout: Duration::from_secs(10),
            restart_wait: None,
            max_consecutive_misses: MAX_CONSECUTIVE_MISSES,
            plant_slack: PLANT_SLACK,
            max_miss_rate: None,
            expected_samples: 10_000,
            pin: true,
            rt_priority: None,
            keep_cpus: crate::realtime::keeper::DEFAULT_KEEPING,
            external: false,
        }
    }
}
