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
//!
//! This module owns the link's state, its construction and its end; `options` the options
//! and fixed timing, `hello` the handshake, `exchange` one period's exchange, `recovery` a
//! controller that died or went silent.

mod exchange;
mod hello;
mod options;
mod recovery;

pub use options::*;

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

    fn wake_flag(&self) -> u32 {
        if self.opts.wake == Wake::Event {
            FLAG_WAKE_EVENT
        } else {
            0
        }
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
