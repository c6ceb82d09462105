//! The plant's end of the HIL link: [`HilLink`], a drop-in [`ControllerLink`].
//!
//! [`ControllerLink::configure`] says hello ([`super::handshake`]): the run's session and the
//! controller it needs; nothing is exchanged before a controller of this run with this spec has
//! answered. Lockstep: publish sample k, wait (however long it takes, up to a timeout) for
//! command k, return it; the loop integrates only after that, so the run is bit-identical to
//! the in-process one. Realtime: release sample k at the absolute time `t0 + k d`, and take the
//! command only if it arrives within [`COMMAND_DEADLINE`] of the release; otherwise hold the
//! last command (answering k) and count a miss; a late command is dropped when it turns up.
//!
//! Realtime deadlines are charged to whoever was late: a release later than the plant's slack
//! ([`LinkOptions::plant_slack`]) is a **plant overrun** (the plant, not the controller, was
//! late; a command that then misses is counted apart, `misses_on_overrun`); a command missing
//! for an on-time release is a **controller miss**. Round-trip percentiles include every miss at
//! its time-out value (and the answered ones alone are reported beside). The miss rates against
//! [`LinkOptions::max_miss_rate`] give the run's deadline verdict.
//!
//! Both sides check sequence numbers: the plant refuses a command that does not answer the
//! sample it sent (out of order, duplicate), the controller refuses a sample that is not the
//! next one. While waiting, the plant checks whether the controller's process still lives: in
//! lockstep every [`LIVENESS_SLICE`]; in realtime in the period after a miss, right after
//! sending its sample, while the controller computes (never after a deadline, where it would
//! delay the next release); when it is dead, its stale iceoryx2 resources are removed and the link
//! fails with [`LinkError::Disconnected`] or, with a restart window, a controller this link
//! started is started again and the link waits for it: in lockstep the plant waits (its time
//! stands still), in realtime the plant's time runs on with the safe output held
//! (`absent_periods`) until the controller is back, says hello, and is resynchronised
//! ([`FLAG_RESYNC`]).

use super::handshake::{self, judge_answer, HelloVerdict, REFUSAL_FLAGS};
use super::pacer::Pacer;
use super::run::safe_command;
use super::services::{
    self, reason, CommandFrame, Frame, FrameHeader, Ipc, Peer, PlantEndpoint, SampleFrame,
    SendFailure, Services, Wake, WireSpec, FLAG_END, FLAG_HELLO, FLAG_REALTIME, FLAG_REJECT,
    FLAG_RESYNC, FLAG_WAKE_EVENT, LIVENESS_SLICE,
};
use super::spawn::{NodeCommand, NodeProcess};
use super::stats::LinkStats;
use crate::realtime::affinity::{self, Pin};
use crate::sim::interrupt;
use crate::sim::link::{ControllerLink, ControllerSpec, LinkError};
use fip_shared::{ActuatorCommand, SensorSample, SAMPLE_PERIOD_US};
use iceoryx2::prelude::*;
use serde_json::{Map, Value};
use std::time::{Duration, Instant};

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
const INTEGRATION_MARGIN: Duration = Duration::from_micros(100);
/// Realtime: after a late release (the plant catching up after a stall) the command is still
/// waited for this long, even past the next release.
const CATCH_UP_WAIT: Duration = Duration::from_micros(250);
/// How long one hello waits for its answer before it is sent again.
const HELLO_WAIT: Duration = Duration::from_millis(200);
/// Realtime, controller away: a hello without answer is sent again after this long.
const HELLO_RETRY: Duration = Duration::from_millis(50);
/// At most this many restarts of a controller this link started.
const MAX_RESPAWNS: u32 = 5;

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
    /// Realtime: keep the machine's CPUs busy over the run with lowest-priority spinning
    /// threads ([`crate::realtime::keeper`]), so that no vCPU halts between periods.
    pub keep_cpus: bool,
    /// Accept an external controller (not `fip_firmware`, e.g. `examples/python`) instead of
    /// the firmware's: the hello asks for [`super::frame::ORIGIN_EXTERNAL`] (`hil --attach
    /// --external`).
    pub external: bool,
}

/// The controller that answered the hello, as recorded in summary.json.
#[derive(Clone, Debug)]
struct AnsweredBy {
    /// The pid its answer carries.
    pid: u32,
    /// Its spec.
    spec: WireSpec,
    /// The name of the node of that pid in iceoryx2's registry (None: no live node of the rig
    /// has that pid).
    node: Option<String>,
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
            keep_cpus: true,
            external: false,
        }
    }
}

/// What a received command frame means for the sample in flight.
enum Verdict {
    Answer(ActuatorCommand),
    Foreign,
    Late,
    Fail(LinkError),
}

/// Realtime: the controller is away; the plant's time runs on.
#[derive(Clone, Copy, Debug)]
struct Absent {
    since: Instant,
    hello_sent: Option<Instant>,
}

/// The plant's end of the iceoryx2 link.
pub struct HilLink {
    // Field order = drop order: the node process is stopped before the ports go.
    process: Option<NodeProcess>,
    respawn: Option<NodeCommand>,
    endpoint: PlantEndpoint,
    services: Services,
    node: Node<Ipc>,
    _domain: services::DomainGuard,
    opts: LinkOptions,
    session: u64,
    configured: Option<WireSpec>,
    next_seq: Option<u32>,
    first_seq: u32,
    resync: bool,
    last_command: ActuatorCommand,
    consecutive_misses: u32,
    pacer: Pacer,
    stats: LinkStats,
    absent: Option<Absent>,
    last_refusal: Option<String>,
    answered_by: Option<AnsweredBy>,
    /// The time of the sample in flight: its command must carry it.
    in_flight_t_us: u64,
    /// Realtime: a command missed since the controller's liveness was last checked.
    liveness_due: bool,
    /// Realtime: from the first release to the end, the CPU keepers, the wake-up probe and
    /// the machine's counters; then what they measured (summary.json's `machine` and
    /// `cpu_keepers`).
    rt_machine: Option<crate::realtime::RunMachine>,
    rt_machine_report: Option<(Value, Value)>,
    /// Realtime: when the first and the latest period were released.
    releases: Option<(Instant, Instant)>,
    /// Realtime: the CPUs to keep busy over the run (the process's, before any pinning).
    keep_cpus_on: Vec<usize>,
    failed: bool,
    finished: bool,
    // Last: the plant thread's CPU mask is restored after everything else is gone.
    _pin: Option<Pin>,
}

impl HilLink {
    /// Opens the rig, then waits for a controller (started as `process`, or already running
    /// when `process` is `None`) to take its seat. [`ControllerLink::configure`] (the hello)
    /// must follow before the first exchange.
    pub fn connect(opts: LinkOptions, process: Option<NodeProcess>) -> anyhow::Result<Self> {
        let mut process = process;
        match Self::open(opts, &mut process) {
            Ok(mut link) => {
                link.process = process;
                let deadline = Instant::now() + link.opts.connect_timeout;
                link.wait_for_controller(deadline)
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                Ok(link)
            }
            Err(e) => {
                if let Some(p) = process.as_mut() {
                    p.stop_now();
                }
                Err(e)
            }
        }
    }

    fn open(opts: LinkOptions, _process: &mut Option<NodeProcess>) -> anyhow::Result<Self> {
        services::quiet_iceoryx2_log();
        let config = services::iox_config(&opts.iox_prefix)?;
        let cleaned = services::cleanup_dead_nodes(&config);
        let node = services::create_node(&config, "fip-plant")?;
        let services = Services::open(&node, &opts.service)?;
        let endpoint = PlantEndpoint::plant(&services, &opts.service, opts.wake)
            .map_err(|e| e.into_error())?;
        let mut stats = LinkStats::with_capacity(opts.expected_samples + 16, opts.realtime);
        stats.dead_nodes_cleaned += cleaned as u64;
        Ok(Self {
            process: None,
            respawn: None,
            endpoint,
            services,
            node,
            _domain: services::DomainGuard::new(&config),
            session: opts.session.unwrap_or_else(handshake::new_session),
            configured: None,
            next_seq: None,
            first_seq: 0,
            resync: true,
            last_command: ActuatorCommand::default(),
            consecutive_misses: 0,
            pacer: Pacer::new(Duration::from_micros(SAMPLE_PERIOD_US)),
            stats,
            absent: None,
            last_refusal: None,
            answered_by: None,
            in_flight_t_us: 0,
            liveness_due: false,
            rt_machine: None,
            rt_machine_report: None,
            releases: None,
            keep_cpus_on: affinity::allowed_cpus(),
            failed: false,
            finished: false,
            _pin: None,
            opts,
        })
    }

    /// Starts a controller node for `spec` (this executable, `host-sim controller`, with the
    /// spec's mode and limits, under SCHED_FIFO at `opts.rt_priority`), then connects to it and
    /// says hello: the one call a scenario runner needs for HIL (`LinkOptions::lockstep(..)` for
    /// the options). Only from the `host-sim` binary; elsewhere (tests) spawn a
    /// [`NodeCommand`] with its path.
    pub fn start(spec: &ControllerSpec, opts: LinkOptions) -> anyhow::Result<Self> {
        Self::start_designed(spec, opts, None)
    }

    /// [`Self::start`] with the node designing its controller for the plant of
    /// `design_params` (`controller --params FILE --design-for params`), so that it runs the
    /// coefficients `spec` has when they were designed from that file.
    pub fn start_designed(
        spec: &ControllerSpec,
        opts: LinkOptions,
        design_params: Option<std::path::PathBuf>,
    ) -> anyhow::Result<Self> {
        refuse_unsent(spec).map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut cmd = NodeCommand::this_exe(&opts.service, &opts.iox_prefix, spec.mode)?;
        cmd.design = design_params.map(|p| (p, spec.coefficients));
        cmd.u1_max_v = Some(spec.config.u1_max_v);
        cmd.u2_max_n = Some(spec.config.u2_max_n);
        cmd.rt_priority = opts.rt_priority;
        let mut link = Self::spawn_and_connect(cmd, opts)?;
        link.configure(spec).map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(link)
    }

    /// Starts the node `cmd` for this run's session, connects to it and says hello with the
    /// spec the node was started with (mode and limits of `cmd`, the nominal coefficients);
    /// with `opts.pin` and a busy-polled lockstep link (or a node under SCHED_FIFO), plant (this
    /// thread) and node run on two different CPUs. With a restart window the node is started
    /// again if it dies.
    pub fn spawn_and_connect(mut cmd: NodeCommand, mut opts: LinkOptions) -> anyhow::Result<Self> {
        // The keepers' CPUs: all of the process's, not just the plant's after pinning.
        let all_cpus = affinity::allowed_cpus();
        let pinned = if opts.pin
            && ((!opts.realtime && opts.wake == Wake::BusyPoll) || opts.rt_priority.is_some())
        {
            affinity::pair()
        } else {
            None
        };
        let pin = match pinned {
            Some((plant, node)) => {
                cmd.cpu = Some(node);
                Some(
                    Pin::to(plant)
                        .map_err(|e| anyhow::anyhow!("cannot pin to cpu {plant}: {e}"))?,
                )
            }
            None => None,
        };
        let session = opts.session.unwrap_or_else(handshake::new_session);
        opts.session = Some(session);
        cmd.session = Some(session);
        let spec = cmd.spec();
        let process = cmd.spawn()?;
        let mut link = Self::connect(opts, Some(process))?;
        link.stats.pinned = pinned;
        link._pin = pin;
        link.keep_cpus_on = all_cpus;
        link.respawn = Some(cmd);
        link.configure(&spec).map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(link)
    }

    /// The statistics so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// This run's session token.
    pub fn session(&self) -> u64 {
        self.session
    }

    /// The keys this link adds to summary.json (see [`summary_of`]).
    pub fn summary(&self) -> Map<String, Value> {
        let mut m = summary_of(&self.stats, &self.opts);
        if let Some((first, last)) = self.releases {
            // From the first release to the last: (periods - 1) x 2 ms on a pacer that keeps
            // wall time.
            m.insert(
                "realtime_release_span_s".into(),
                last.duration_since(first).as_secs_f64().into(),
            );
        }
        if let Some((machine, keepers)) = &self.rt_machine_report {
            m.insert("machine".into(), machine.clone());
            m.insert("cpu_keepers".into(), keepers.clone());
        } else if let Some(rt) = &self.rt_machine {
            m.insert("machine".into(), rt.so_far());
        }
        // Who answered (the last accepted hello): its origin and pid as its answer says, and
        // the node iceoryx2's registry has for that pid (null: none of the rig's nodes).
        if let Some(a) = &self.answered_by {
            m.insert("controller_origin".into(), a.spec.origin_name().into());
            m.insert("controller_pid".into(), a.pid.into());
            m.insert(
                "controller_node".into(),
                a.node.clone().map_or(Value::Null, Value::from),
            );
            m.insert("controller_spec".into(), a.spec.describe().into());
            m.insert("controller_own_law".into(), a.spec.own_law().into());
        }
        m
    }

    /// Whether a controller is attached: alive and subscribed to samples, publishing commands.
    fn controller_attached(&self) -> bool {
        self.services
            .sample
            .dynamic_config()
            .number_of_subscribers()
            >= 1
            && self
                .services
                .command
                .dynamic_config()
                .number_of_publishers()
                >= 1
            && self.services.peer(&self.node) == Peer::Alive
    }

    /// The controller's node: the process that answered the hello once one has (a dead node
    /// of another run on this rig is not a death of this run's controller).
    fn controller_peer(&self) -> Peer {
        self.services
            .peer_of(&self.node, self.answered_by.as_ref().map(|a| a.pid))
    }

    fn process_status(&mut self) -> Option<String> {
        self.process.as_mut().and_then(|p| p.exit_status())
    }

    fn cleanup_if_dead(&mut self) {
        if let Peer::Dead { .. } = self.services.peer(&self.node) {
            let n = self.services.cleanup_dead(&self.node);
            self.stats.dead_nodes_cleaned += n;
        }
    }

    fn wait_for_controller(&mut self, deadline: Instant) -> Result<(), LinkError> {
        loop {
            if let Some(sig) = interrupt::requested() {
                return Err(LinkError::Interrupted(sig));
            }
            self.cleanup_if_dead();
            if self.controller_attached() {
                let _ = self.endpoint.drain();
                return Ok(());
            }
            if let Some(status) = self.process_status() {
                return Err(LinkError::Disconnected(format!(
                    "the controller node process exited ({status}) before attaching to {:?}",
                    self.opts.service
                )));
            }
            if Instant::now() >= deadline {
                return Err(LinkError::Disconnected(format!(
                    "no controller attached to HIL service {:?} within the wait",
                    self.opts.service
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn wake_flag(&self) -> u32 {
        if self.opts.wake == Wake::Event {
            FLAG_WAKE_EVENT
        } else {
            0
        }
    }

    fn send_hello(&mut self, wanted: &WireSpec, flags: u32, why: u32) {
        let mut frame = SampleFrame {
            header: FrameHeader {
                session: self.session,
                seq: self.next_seq.unwrap_or(0),
                flags: flags | self.wake_flag(),
                reason: why,
                pid: std::process::id(),
                ..FrameHeader::default()
            },
            spec: *wanted,
            ..SampleFrame::default()
        };
        frame.seal();
        let _ = self.endpoint.send(frame);
    }

    /// Reads a hello answer: `Some(verdict)` for an answer to a hello (of this session or, a
    /// controller's mistake, of another: refused, as one naming no process, pid 0).
    fn hello_answer(&mut self, frame: &CommandFrame, wanted: &WireSpec) -> Option<HelloVerdict> {
        let h = frame.header;
        if !frame.verify() || (h.flags & FLAG_HELLO == 0 && h.session != self.session) {
            self.stats.foreign_frames += 1;
            return None;
        }
        if h.flags & FLAG_HELLO == 0 {
            self.stats.late_commands += 1;
            return None;
        }
        let verdict = if h.session != self.session {
            HelloVerdict::Refused(format!(
                "the controller (pid {}, {}) answered the hello with session {}, this run is \
                 session {}",
                h.pid,
                frame.spec.describe(),
                handshake::format_session(h.session),
                handshake::format_session(self.session)
            ))
        } else if h.pid == 0 {
            HelloVerdict::Refused(format!(
                "the controller ({}) answered the hello with pid 0: a controller names its \
                 process in every frame",
                frame.spec.describe()
            ))
        } else {
            judge_answer(self.session, wanted, h.flags, h.reason, &frame.spec, h.pid)
        };
        if verdict == HelloVerdict::Accepted {
            self.answered_by = Some(AnsweredBy {
                pid: h.pid,
                spec: frame.spec,
                node: self.services.node_name_of(&self.node, h.pid),
            });
        }
        if let HelloVerdict::Refused(msg) = &verdict {
            if h.flags & FLAG_REJECT == 0 {
                // The controller accepted, this side does not: tell it.
                let wrong_session = h.session != self.session
                    || (frame.spec.bound_session != 0 && frame.spec.bound_session != self.session);
                let why = if wrong_session {
                    reason::WRONG_SESSION
                } else {
                    reason::SPEC_MISMATCH
                };
                self.send_hello(wanted, REFUSAL_FLAGS, why);
            }
            self.stats.hellos_refused += 1;
            if self.last_refusal.as_deref() != Some(msg) {
                eprintln!("hil: {msg}; waiting for this run's controller");
                self.last_refusal = Some(msg.clone());
            }
        }
        Some(verdict)
    }

    /// Says hello until a controller of this session and spec answers (or `deadline`).
    fn handshake(&mut self, wanted: WireSpec, deadline: Instant) -> Result<(), LinkError> {
        let refused = |link: &Self, what: String| {
            LinkError::Refused(match &link.last_refusal {
                Some(r) => format!("{what}; last refusal: {r}"),
                None => what,
            })
        };
        loop {
            if let Err(e) = self.wait_for_controller(deadline) {
                return Err(match e {
                    LinkError::Interrupted(s) => LinkError::Interrupted(s),
                    e => refused(self, e.to_string()),
                });
            }
            self.send_hello(&wanted, FLAG_HELLO, 0);
            let until = (Instant::now() + HELLO_WAIT).min(deadline);
            loop {
                let frame = self
                    .endpoint
                    .receive_until(until)
                    .map_err(LinkError::Disconnected)?;
                let Some(frame) = frame else { break };
                match self.hello_answer(&frame, &wanted) {
                    Some(HelloVerdict::Accepted) => {
                        self.resync = true;
                        self.last_refusal = None;
                        return Ok(());
                    }
                    Some(HelloVerdict::Refused(_)) => break,
                    None => {}
                }
            }
            if let Some(sig) = interrupt::requested() {
                return Err(LinkError::Interrupted(sig));
            }
            if let Some(status) = self.process_status() {
                return Err(refused(
                    self,
                    format!("the controller node this run started exited ({status})"),
                ));
            }
            if Instant::now() >= deadline {
                return Err(refused(
                    self,
                    format!(
                        "no controller of this run ({}, session {}) answered on HIL service {:?} \
                         within {:?}",
                        wanted.describe(),
                        handshake::format_session(self.session),
                        self.opts.service,
                        self.opts.connect_timeout
                    ),
                ));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn frame_for(&self, sample: &SensorSample) -> SampleFrame {
        let mut flags = self.wake_flag();
        if self.resync {
            flags |= FLAG_RESYNC;
        }
        if self.opts.realtime {
            flags |= FLAG_REALTIME;
        }
        let mut frame = SampleFrame {
            header: FrameHeader {
                session: self.session,
                seq: sample.seq,
                flags,
                ..FrameHeader::default()
            },
            spec: WireSpec::default(),
            sample: *sample,
        };
        frame.seal();
        frame
    }

    fn judge(&mut self, frame: &CommandFrame, seq: u32) -> Verdict {
        if !frame.verify() {
            return Verdict::Fail(LinkError::Protocol(format!(
                "command frame for sample {seq} is corrupt (magic {:#x}, checksum mismatch)",
                frame.header.magic
            )));
        }
        if frame.header.session != self.session {
            return Verdict::Foreign;
        }
        let h = &frame.header;
        if h.flags & FLAG_HELLO != 0 {
            return Verdict::Late; // a repeated hello answer
        }
        if h.flags & FLAG_REJECT != 0 {
            return Verdict::Fail(LinkError::Protocol(format!(
                "the controller refused sample {}: {}",
                h.seq,
                reason::describe(h.reason)
            )));
        }
        if h.seq != frame.command.seq {
            return Verdict::Fail(LinkError::Protocol(format!(
                "command frame numbered {} carries command {}",
                h.seq, frame.command.seq
            )));
        }
        if h.seq == seq {
            let by = self.answered_by.as_ref().map_or(0, |a| a.pid);
            if h.pid != by {
                return Verdict::Fail(LinkError::Protocol(format!(
                    "the command for sample {seq} comes from pid {}, the controller that answered \
                     the hello is pid {by}",
                    h.pid
                )));
            }
            if frame.command.t_us != self.in_flight_t_us {
                return Verdict::Fail(LinkError::Protocol(format!(
                    "the command for sample {seq} carries t_us {}, the sample's is {}",
                    frame.command.t_us, self.in_flight_t_us
                )));
            }
            return Verdict::Answer(frame.command);
        }
        if h.seq.wrapping_sub(seq) as i32 > 0 {
            return Verdict::Fail(LinkError::Protocol(format!(
                "out-of-order command: waiting for {seq}, got {}",
                h.seq
            )));
        }
        if self.opts.realtime {
            Verdict::Late
        } else {
            Verdict::Fail(LinkError::Protocol(format!(
                "duplicated or replayed command: waiting for {seq}, got {} again",
                h.seq
            )))
        }
    }

    /// Starts the controller again if this link started it (and may restart it).
    fn respawn_if_ours(&mut self) -> Result<(), LinkError> {
        let Some(cmd) = self.respawn.clone() else {
            return Ok(());
        };
        if self.process_status().is_none() && self.process.is_some() {
            return Ok(()); // still running (dead in iceoryx2's eyes only for a moment)
        }
        if self.stats.respawns >= u64::from(MAX_RESPAWNS) {
            return Err(LinkError::Disconnected(format!(
                "the controller died again after {MAX_RESPAWNS} restarts"
            )));
        }
        if let Some(mut old) = self.process.take() {
            old.finish(Duration::ZERO);
        }
        let p = cmd
            .spawn()
            .map_err(|e| LinkError::Disconnected(format!("cannot restart the controller: {e}")))?;
        eprintln!(
            "hil: restarted the controller node (pid {})",
            p.pid().unwrap_or(0)
        );
        self.process = Some(p);
        self.stats.respawns += 1;
        Ok(())
    }

    fn describe_death(&mut self, pid: i32, seq: u32, waited: Duration) -> String {
        let cleaned = self.services.cleanup_dead(&self.node);
        self.stats.dead_nodes_cleaned += cleaned;
        let status = self
            .process_status()
            .map(|s| format!(", {s}"))
            .unwrap_or_default();
        format!(
            "controller node (pid {pid}{status}) died while sample {seq} was in flight \
             (noticed {:.2} ms after sending it); {cleaned} dead node(s) cleaned up",
            waited.as_secs_f64() * 1e3
        )
    }

    /// Lockstep: the controller died while sample `seq` was in flight: clean up after it, then
    /// fail, or (re)start and wait for a controller, say hello and resend.
    fn handle_death_lockstep(
        &mut self,
        pid: i32,
        seq: u32,
        waited: Duration,
    ) -> Result<(), LinkError> {
        let what = self.describe_death(pid, seq, waited);
        let Some(wait) = self.opts.restart_wait else {
            return Err(LinkError::Disconnected(what));
        };
        eprintln!("hil: {what}; waiting up to {wait:?} for a controller to attach");
        self.respawn_if_ours()?;
        let wanted = self.configured.expect("configured before exchanging");
        self.handshake(wanted, Instant::now() + wait)
            .map_err(|e| LinkError::Disconnected(format!("{what}; then {e}")))?;
        self.stats.reconnects += 1;
        self.stats.answered_since_reconnect = 0;
        self.resync = true;
        eprintln!("hil: a controller attached again; resynchronising at sample {seq}");
        Ok(())
    }

    fn send(&mut self, sample: &SensorSample) -> Result<Instant, LinkError> {
        let frame = self.frame_for(sample);
        self.in_flight_t_us = sample.t_us;
        let t = Instant::now();
        match self.endpoint.send(frame) {
            Ok(()) => Ok(t),
            Err(SendFailure::NoReceiver) => Err(LinkError::Disconnected(format!(
                "no controller subscribes to {:?}",
                self.opts.service
            ))),
            Err(SendFailure::Middleware(e)) => Err(LinkError::Disconnected(e)),
        }
    }

    fn check_seq(&mut self, seq: u32) -> Result<u32, LinkError> {
        match self.next_seq {
            Some(expected) if expected != seq => {
                return Err(LinkError::Protocol(format!(
                    "the plant skipped or repeated a sample: sent {seq}, the next is {expected}"
                )))
            }
            None => self.first_seq = seq,
            _ => {}
        }
        Ok(seq.wrapping_sub(self.first_seq))
    }

    fn answered(&mut self, seq: u32, cmd: ActuatorCommand, rt_ns: f64) -> ActuatorCommand {
        self.stats.round_trip.push(rt_ns);
        self.stats.answered_round_trip.push(rt_ns);
        self.stats.exchanged += 1;
        self.stats.answered += 1;
        self.stats.answered_since_reconnect += 1;
        self.next_seq = Some(seq.wrapping_add(1));
        self.resync = false;
        self.consecutive_misses = 0;
        self.last_command = cmd;
        cmd
    }

    /// Receives until `until` for the command answering `seq` (sent at `t_send`): frames of
    /// another session and late answers are counted and skipped; `Ok(None)` when none came.
    fn answer_until(
        &mut self,
        seq: u32,
        t_send: Instant,
        until: Instant,
    ) -> Result<Option<ActuatorCommand>, LinkError> {
        while let Some(frame) = self
            .endpoint
            .receive_until(until)
            .map_err(LinkError::Disconnected)?
        {
            match self.judge(&frame, seq) {
                Verdict::Answer(cmd) => {
                    let rt = t_send.elapsed().as_nanos() as f64;
                    return Ok(Some(self.answered(seq, cmd, rt)));
                }
                Verdict::Foreign => self.stats.foreign_frames += 1,
                Verdict::Late => self.stats.late_commands += 1,
                Verdict::Fail(e) => return Err(e),
            }
        }
        Ok(None)
    }

    fn exchange_lockstep(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        let seq = sample.seq;
        self.check_seq(seq)?;
        let mut t_send = self.send_or_recover(sample)?;
        let mut give_up = t_send + self.opts.command_timeout;
        loop {
            let slice_end = give_up.min(Instant::now() + LIVENESS_SLICE);
            if let Some(cmd) = self.answer_until(seq, t_send, slice_end)? {
                return Ok(cmd);
            }
            if let Some(sig) = interrupt::requested() {
                return Err(LinkError::Interrupted(sig));
            }
            if let Peer::Dead { pid } = self.controller_peer() {
                self.handle_death_lockstep(pid, seq, t_send.elapsed())?;
                t_send = self.send_or_recover(sample)?;
                give_up = t_send + self.opts.command_timeout;
                continue;
            }
            if Instant::now() >= give_up {
                return Err(LinkError::Timeout { seq });
            }
        }
    }

    fn send_or_recover(&mut self, sample: &SensorSample) -> Result<Instant, LinkError> {
        match self.send(sample) {
            Ok(t) => Ok(t),
            Err(e) => match self.controller_peer() {
                Peer::Dead { pid } => {
                    self.handle_death_lockstep(pid, sample.seq, Duration::ZERO)?;
                    self.send(sample)
                }
                _ => Err(e),
            },
        }
    }

    /// Realtime: the controller is gone (`what`); fail, or with a restart window go on with
    /// the safe output while it comes back.
    fn lost_realtime(
        &mut self,
        sample: &SensorSample,
        what: String,
    ) -> Result<ActuatorCommand, LinkError> {
        let Some(wait) = self.opts.restart_wait else {
            return Err(LinkError::Disconnected(what));
        };
        eprintln!(
            "hil: {what}; the plant runs on with the safe output held, for up to {wait:?} \
             until a controller is back"
        );
        self.respawn_if_ours()?;
        self.absent = Some(Absent {
            since: Instant::now(),
            hello_sent: None,
        });
        self.absent_period(sample)
    }

    /// Realtime, controller away: the safe output for this period; says hello to a controller
    /// that attached and takes it back when it answers.
    fn absent_period(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        let Some(mut a) = self.absent else {
            unreachable!("only called while the controller is away")
        };
        let wait = self.opts.restart_wait.unwrap_or_default();
        self.stats.absent_periods += 1;
        self.stats.exchanged += 1;
        self.stats
            .round_trip
            .push(COMMAND_DEADLINE.as_nanos() as f64);
        self.next_seq = Some(sample.seq.wrapping_add(1));
        if a.since.elapsed() > wait {
            return Err(LinkError::Disconnected(format!(
                "no controller came back within {wait:?}{}",
                self.last_refusal
                    .as_ref()
                    .map(|r| format!(" (last refusal: {r})"))
                    .unwrap_or_default()
            )));
        }
        self.cleanup_if_dead();
        if self.process_status().is_some() {
            self.respawn_if_ours()?;
        }
        let wanted = self.configured.expect("configured before exchanging");
        if a.hello_sent.is_none_or(|t| t.elapsed() > HELLO_RETRY) && self.controller_attached() {
            self.send_hello(&wanted, FLAG_HELLO, 0);
            a.hello_sent = Some(Instant::now());
        }
        while let Some(frame) = self
            .endpoint
            .try_receive()
            .map_err(LinkError::Disconnected)?
        {
            match self.hello_answer(&frame, &wanted) {
                Some(HelloVerdict::Accepted) => {
                    self.absent = None;
                    self.resync = true;
                    self.last_refusal = None;
                    self.stats.reconnects += 1;
                    self.stats.answered_since_reconnect = 0;
                    eprintln!(
                        "hil: a controller attached again after {:.0} ms; resynchronising at \
                         sample {}",
                        a.since.elapsed().as_secs_f64() * 1e3,
                        sample.seq.wrapping_add(1)
                    );
                    return Ok(safe_command(sample));
                }
                Some(HelloVerdict::Refused(_)) => a.hello_sent = None,
                None => {}
            }
        }
        self.absent = Some(a);
        Ok(safe_command(sample))
    }

    fn exchange_realtime(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        let seq = sample.seq;
        let idx = self.check_seq(seq)?;
        if self.rt_machine.is_none() && self.rt_machine_report.is_none() {
            // From the first release to the end of the run: the CPUs kept busy, the machine's
            // wake-up lateness probed against the plant's slack, the machine measured.
            self.rt_machine = Some(crate::realtime::RunMachine::start(
                self.opts.keep_cpus,
                &self.keep_cpus_on,
                self.opts.rt_priority,
                self.opts.plant_slack,
            ));
        }
        let (due, late_ns) = self.pacer.wait_release(idx);
        let now = Instant::now();
        self.releases = Some(self.releases.map_or((now, now), |(first, _)| (first, now)));
        self.stats.jitter.push(late_ns);
        let overrun = late_ns > self.opts.plant_slack.as_nanos() as f64;
        if overrun {
            self.stats.plant_overruns += 1;
        }
        if let Some(sig) = interrupt::requested() {
            return Err(LinkError::Interrupted(sig));
        }
        if self.absent.is_some() {
            return self.absent_period(sample);
        }
        let t_send = match self.send(sample) {
            Ok(t) => t,
            Err(e) => {
                let what = match self.controller_peer() {
                    Peer::Dead { pid } => self.describe_death(pid, seq, Duration::ZERO),
                    _ => e.to_string(),
                };
                return self.lost_realtime(sample, what);
            }
        };
        // After a miss: is the controller still alive? Read from the node registry (tens of
        // us, more in a debug build) while the controller computes this period's answer.
        if std::mem::take(&mut self.liveness_due) {
            if let Peer::Dead { pid } = self.controller_peer() {
                let what = self.describe_death(pid, seq, t_send.elapsed());
                return self.lost_realtime(sample, what);
            }
        }
        // Due within the deadline, and before the next release; a late release (catching up
        // after a stall) still waits a little for its command, which usually comes in 50 us.
        let period = Duration::from_micros(SAMPLE_PERIOD_US);
        let wait_end = (t_send + COMMAND_DEADLINE)
            .min((due + period - INTEGRATION_MARGIN).max(t_send + CATCH_UP_WAIT));
        if let Some(cmd) = self.answer_until(seq, t_send, wait_end)? {
            return Ok(cmd);
        }
        self.liveness_due = true;
        // No command by the deadline: hold the last one (renumbered to answer `sample`).
        self.stats
            .round_trip
            .push(wait_end.duration_since(t_send).as_nanos() as f64);
        if overrun {
            // The plant was late: not the controller's miss, and not evidence that it is silent.
            self.stats.misses_on_overrun += 1;
        } else {
            self.stats.controller_misses += 1;
            self.consecutive_misses += 1;
            if self.consecutive_misses > self.opts.max_consecutive_misses {
                return Err(LinkError::Timeout { seq });
            }
        }
        self.stats.exchanged += 1;
        self.next_seq = Some(seq.wrapping_add(1));
        let mut held = self.last_command;
        held.seq = seq;
        held.t_us = sample.t_us;
        Ok(held)
    }

    /// Tells the controller the session is over (it exits if it was started for this run).
    pub fn end_session(&mut self) {
        let mut frame = SampleFrame {
            header: FrameHeader {
                session: self.session,
                seq: self.next_seq.unwrap_or(0),
                flags: FLAG_END | self.wake_flag(),
                pid: std::process::id(),
                ..FrameHeader::default()
            },
            ..SampleFrame::default()
        };
        frame.seal();
        let _ = self.endpoint.send(frame);
    }

    /// Whether a previous exchange failed (the link is not usable any more).
    pub fn failed(&self) -> bool {
        self.failed
    }

    /// Ends the session, stops the node this link started and cleans up after dead nodes.
    fn shut_down(&mut self) {
        if self.finished {
            return;
        }
        self.finished = true;
        if let Some(rt) = self.rt_machine.take() {
            self.rt_machine_report = Some(rt.finish());
        }
        self.end_session();
        if let Some(p) = self.process.as_mut() {
            p.finish(Duration::from_secs(2));
        }
        if let Peer::Dead { .. } = self.services.peer(&self.node) {
            self.services.cleanup_dead(&self.node);
        }
    }
}

impl ControllerLink for HilLink {
    /// Says hello with `spec` (once; again only if the spec changes): see [`super::handshake`].
    /// A spec with a setting the hello cannot carry (anything of `Config` but the two limits,
    /// away from its default) is refused, naming it: the controller at the far end would run
    /// without it.
    fn configure(&mut self, spec: &ControllerSpec) -> Result<(), LinkError> {
        refuse_unsent(spec)?;
        let mut wanted = WireSpec::of(spec, None);
        if self.opts.external {
            wanted = wanted.external();
        }
        if self.configured == Some(wanted) {
            return Ok(());
        }
        self.configured = None;
        let deadline = Instant::now() + self.opts.connect_timeout;
        self.handshake(wanted, deadline)?;
        self.configured = Some(wanted);
        Ok(())
    }

    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        if self.failed {
            return Err(LinkError::Disconnected("the link failed earlier".into()));
        }
        if self.configured.is_none() {
            return Err(LinkError::Protocol(
                "HilLink::configure (the hello) must come before the first exchange".into(),
            ));
        }
        let r = if self.opts.realtime {
            self.exchange_realtime(sample)
        } else {
            self.exchange_lockstep(sample)
        };
        if r.is_err() {
            self.failed = true;
        }
        r
    }

    fn finish(&mut self) -> Map<String, Value> {
        self.shut_down();
        self.summary()
    }

    fn live_counters(&self) -> crate::sim::link::LiveCounters {
        let s = &self.stats;
        crate::sim::link::LiveCounters {
            exchanged: s.exchanged,
            misses: s.controller_misses,
            overruns: s.plant_overruns,
            misses_on_overrun: s.misses_on_overrun,
            absent_periods: s.absent_periods,
            late_commands: s.late_commands,
            foreign_frames: s.foreign_frames,
            reconnects: s.reconnects,
            refused: s.hellos_refused,
            ..Default::default()
        }
    }

    fn name(&self) -> String {
        "hil".into()
    }
}

impl Drop for HilLink {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// Refuses a spec with settings the hello cannot carry ([`handshake::unsent_config_fields`]).
fn refuse_unsent(spec: &ControllerSpec) -> Result<(), LinkError> {
    let unsent = handshake::unsent_config_fields(&spec.config);
    if unsent.is_empty() {
        return Ok(());
    }
    Err(LinkError::Refused(format!(
        "HIL carries the controller's mode, output limits and coefficients, not {} (set away \
         from the default here): run this controller in-process or over PIL",
        unsent.join(", ")
    )))
}

/// The keys a HIL run adds to summary.json: [`LinkStats::summary`] plus mode, wake-up and, in
/// realtime, the deadline verdict (see [`LinkStats::deadline_verdict`]).
pub fn summary_of(stats: &LinkStats, opts: &LinkOptions) -> Map<String, Value> {
    let mut m = stats.summary(opts.realtime);
    m.insert("hil_wake".into(), opts.wake.name().into());
    m.insert(
        "hil_mode".into(),
        if opts.realtime {
            "realtime"
        } else {
            "lockstep"
        }
        .into(),
    );
    if opts.realtime {
        m.insert(
            "plant_slack_us".into(),
            (opts.plant_slack.as_secs_f64() * 1e6).into(),
        );
        m.insert(
            "command_deadline_us".into(),
            (COMMAND_DEADLINE.as_secs_f64() * 1e6).into(),
        );
        let (verdict, failed) = stats.deadline_verdict(opts.max_miss_rate);
        m.insert(
            "max_miss_rate".into(),
            opts.max_miss_rate.map_or(Value::Null, Value::from),
        );
        m.insert("deadline_verdict".into(), verdict.into());
        if let Some(why) = failed {
            m.insert(crate::sim::link::CHECK_FAILED_KEY.into(), why.into());
        }
    }
    m
}
