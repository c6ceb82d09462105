//! The plant's end of the HIL link: [`HilLink`], a drop-in [`ControllerLink`].
//!
//! Lockstep: publish sample k, wait (however long it takes, up to a timeout) for command k,
//! return it; the loop integrates only after that, so the run is bit-identical to the
//! in-process one. Realtime: release sample k at the absolute time `t0 + k d`, and take the
//! command only if it arrives within [`COMMAND_DEADLINE`]; otherwise hold the last command
//! (answering k) and count a deadline miss; a late command is dropped when it turns up.
//!
//! Both sides check sequence numbers: the plant refuses a command that does not answer the
//! sample it sent (out of order, duplicate), the controller refuses a sample that is not the
//! next one. While waiting, the plant checks every [`LIVENESS_SLICE`] whether the controller's
//! process still lives; when it is dead, its stale iceoryx2 resources are removed and the link
//! fails with [`LinkError::Disconnected`] or, with a restart window, waits for a new controller
//! and resends the sample flagged [`FLAG_RESYNC`].

use super::affinity::{self, Pin};
use super::pacer::Pacer;
use super::services::{
    self, reason, CommandFrame, Endpoint, Frame, FrameHeader, Ipc, Peer, SampleFrame, SendFailure,
    Services, Wake, FLAG_END, FLAG_REALTIME, FLAG_REJECT, FLAG_RESYNC, FLAG_WAKE_EVENT,
    LIVENESS_SLICE,
};
use super::spawn::{NodeCommand, NodeProcess};
use super::stats::{LinkStats, StatsHandle};
use crate::sim::link::{ControllerLink, LinkError};
use fip_shared::{ActuatorCommand, SensorSample, SAMPLE_PERIOD_US};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;
use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// Realtime: a command must arrive within this time after its sample's release (half a
/// period: the other half is the plant's own integration step).
pub const COMMAND_DEADLINE: Duration = Duration::from_micros(SAMPLE_PERIOD_US / 2);
/// Realtime: this many misses in a row end the run with [`LinkError::Timeout`] (0.1 s), unless
/// [`LinkOptions::max_consecutive_misses`] says otherwise.
pub const MAX_CONSECUTIVE_MISSES: u32 = 50;

/// Deliberate faults of the plant side, for the fault tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PlantFault {
    /// None.
    #[default]
    None,
    /// Flip one bit of sample k after sealing it (the controller must refuse it as corrupt).
    CorruptSampleAt(u32),
    /// Send sample k numbered k + 1 (the controller must refuse it as out of order).
    SkipSampleAt(u32),
}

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
    /// Lockstep: longest wait for one command.
    pub command_timeout: Duration,
    /// Longest wait for a controller to attach at the start.
    pub connect_timeout: Duration,
    /// After the controller died: how long to wait for a new one (`None`: fail at once).
    pub restart_wait: Option<Duration>,
    /// Realtime: misses in a row that end the run (a controller alive but silent).
    pub max_consecutive_misses: u32,
    /// Samples the run will exchange (statistics storage is allocated for them up front).
    pub expected_samples: usize,
    /// Busy-polled lockstep started by [`HilLink::spawn_and_connect`]: pin plant and node to
    /// two different CPUs (see [`super::affinity`]).
    pub pin: bool,
    /// Fault injection (tests only).
    pub fault: PlantFault,
}

impl LinkOptions {
    /// Lockstep defaults for rig `service`.
    pub fn lockstep(service: &str, iox_prefix: &str, wake: Wake) -> Self {
        Self {
            service: service.to_string(),
            iox_prefix: iox_prefix.to_string(),
            wake,
            realtime: false,
            command_timeout: Duration::from_secs(1),
            connect_timeout: Duration::from_secs(10),
            restart_wait: None,
            max_consecutive_misses: MAX_CONSECUTIVE_MISSES,
            expected_samples: 10_000,
            pin: true,
            fault: PlantFault::None,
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

/// The plant's end of the iceoryx2 link.
pub struct HilLink {
    // Field order = drop order: the node process is stopped before the ports go.
    process: Option<NodeProcess>,
    endpoint: Endpoint<SampleFrame, CommandFrame>,
    services: Services,
    node: Node<Ipc>,
    _domain: services::DomainGuard,
    opts: LinkOptions,
    session: u32,
    next_seq: Option<u32>,
    first_seq: u32,
    resync: bool,
    last_command: ActuatorCommand,
    consecutive_misses: u32,
    pacer: Pacer,
    stats: StatsHandle,
    failed: bool,
    // Last: the plant thread's CPU mask is restored after everything else is gone.
    _pin: Option<Pin>,
}

fn map_taken(e: PublisherCreateError, service: &str) -> anyhow::Error {
    match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => anyhow::anyhow!(
            "{} plant is already running on HIL service {service:?}: one plant per rig",
            services::ROLE_TAKEN
        ),
        e => anyhow::anyhow!("cannot create the sample publisher on {service:?}: {e:?}"),
    }
}

impl HilLink {
    /// Opens the rig, then waits for a controller (started as `process`, or already running
    /// when `process` is `None`) to attach.
    pub fn connect(opts: LinkOptions, process: Option<NodeProcess>) -> anyhow::Result<Self> {
        services::quiet_iceoryx2_log();
        let config = services::iox_config(&opts.iox_prefix)?;
        let cleaned = services::cleanup_dead_nodes(&config);
        let node = services::create_node(&config, "fip-plant")?;
        let services = Services::open(&node, &opts.service)?;
        let publisher = services
            .sample
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| map_taken(e, &opts.service))?;
        let subscriber = services
            .command
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to {}/command: {e:?}", opts.service))?;
        let notifier = services
            .sample_ready
            .notifier_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("cannot notify on {}: {e:?}", opts.service))?;
        let listener = services
            .command_ready
            .listener_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e:?}", opts.service))?;
        let endpoint = Endpoint {
            publisher,
            subscriber,
            notifier,
            listener,
            wake: opts.wake,
        };
        let stats = LinkStats::with_capacity(opts.expected_samples + 16, opts.realtime);
        let mut link = Self {
            process,
            endpoint,
            services,
            node,
            _domain: services::DomainGuard::new(&config),
            session: session_number(),
            next_seq: None,
            first_seq: 0,
            resync: true,
            last_command: ActuatorCommand::default(),
            consecutive_misses: 0,
            pacer: Pacer::new(Duration::from_micros(SAMPLE_PERIOD_US)),
            stats: Rc::new(RefCell::new(stats)),
            failed: false,
            _pin: None,
            opts,
        };
        link.stats.borrow_mut().dead_nodes_cleaned += cleaned as u64;
        let deadline = Instant::now() + link.opts.connect_timeout;
        link.wait_for_controller(deadline)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(link)
    }

    /// Starts a controller node in `mode` (this executable, `host-sim controller`, optionally
    /// clipping |u1| at `u1_max_v`, under SCHED_FIFO at `rt_priority`), then connects to it: the one call a scenario runner needs
    /// for HIL (`LinkOptions::lockstep(..)` for the options). Only from the `host-sim` binary;
    /// elsewhere (tests) spawn a [`NodeCommand`] with its path.
    pub fn start(
        mode: fip_shared::ControllerMode,
        opts: LinkOptions,
        u1_max_v: Option<f32>,
        rt_priority: Option<i32>,
    ) -> anyhow::Result<Self> {
        let mut cmd = NodeCommand::this_exe(&opts.service, &opts.iox_prefix, mode)?;
        if let Some(v) = u1_max_v {
            cmd.extra = vec!["--u1-max-v".into(), v.to_string()];
        }
        cmd.rt_priority = rt_priority;
        Self::spawn_and_connect(cmd, opts)
    }

    /// Starts the node `cmd`, then connects to it; with `opts.pin` and a busy-polled lockstep
    /// link, plant (this thread) and node run on two different CPUs.
    pub fn spawn_and_connect(mut cmd: NodeCommand, opts: LinkOptions) -> anyhow::Result<Self> {
        let pinned = if opts.pin && !opts.realtime && opts.wake == Wake::BusyPoll {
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
        let process = cmd.spawn()?;
        let mut link = Self::connect(opts, Some(process))?;
        link.stats.borrow_mut().pinned = pinned;
        link._pin = pin;
        Ok(link)
    }

    /// The statistics, shared (read them after the run, e.g. for summary.json).
    pub fn stats(&self) -> StatsHandle {
        self.stats.clone()
    }

    /// The keys this link adds to summary.json.
    pub fn summary(&self) -> serde_json::Map<String, serde_json::Value> {
        summary_of(&self.stats.borrow(), self.opts.realtime, self.opts.wake)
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

    fn process_status(&mut self) -> Option<String> {
        self.process.as_mut().and_then(|p| p.exit_status())
    }

    fn wait_for_controller(&mut self, deadline: Instant) -> Result<(), LinkError> {
        loop {
            if let Peer::Dead { .. } = self.services.peer(&self.node) {
                let n = self.services.cleanup_dead(&self.node);
                self.stats.borrow_mut().dead_nodes_cleaned += n;
            }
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

    fn frame_for(&self, sample: &SensorSample) -> SampleFrame {
        let mut flags = 0;
        if self.opts.wake == Wake::Event {
            flags |= FLAG_WAKE_EVENT;
        }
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
            sample: *sample,
        };
        match self.opts.fault {
            PlantFault::SkipSampleAt(k) if k == sample.seq && !self.resync => {
                frame.header.seq = k.wrapping_add(1);
                frame.sample.seq = k.wrapping_add(1);
                frame.seal();
            }
            PlantFault::CorruptSampleAt(k) if k == sample.seq => {
                frame.seal();
                frame.sample.y2_rad = f32::from_bits(frame.sample.y2_rad.to_bits() ^ 1);
            }
            _ => frame.seal(),
        }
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

    /// The controller died while sample `seq` was in flight: clean up after it, then fail or
    /// wait for a new controller and resend.
    fn handle_death(&mut self, pid: i32, seq: u32, waited: Duration) -> Result<(), LinkError> {
        let cleaned = self.services.cleanup_dead(&self.node);
        self.stats.borrow_mut().dead_nodes_cleaned += cleaned;
        let status = self
            .process_status()
            .map(|s| format!(", {s}"))
            .unwrap_or_default();
        let what = format!(
            "controller node (pid {pid}{status}) died while sample {seq} was in flight \
             (noticed {:.2} ms after sending it); {cleaned} dead node(s) cleaned up",
            waited.as_secs_f64() * 1e3
        );
        let Some(wait) = self.opts.restart_wait else {
            return Err(LinkError::Disconnected(what));
        };
        eprintln!("hil: {what}; waiting up to {wait:?} for a controller to attach");
        self.wait_for_controller(Instant::now() + wait)
            .map_err(|e| LinkError::Disconnected(format!("{what}; then {e}")))?;
        self.stats.borrow_mut().reconnects += 1;
        self.resync = true;
        if self.opts.realtime {
            // The loop stood still meanwhile: a new schedule from this sample on.
            self.pacer.rebase(seq.wrapping_sub(self.first_seq));
        }
        eprintln!("hil: a controller attached again; resynchronising at sample {seq}");
        Ok(())
    }

    fn send(&mut self, sample: &SensorSample) -> Result<Instant, LinkError> {
        let frame = self.frame_for(sample);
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

    fn exchange_inner(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        let seq = sample.seq;
        match self.next_seq {
            Some(expected) if expected != seq => {
                return Err(LinkError::Protocol(format!(
                    "the plant skipped or repeated a sample: sent {seq}, the next is {expected}"
                )))
            }
            None => self.first_seq = seq,
            _ => {}
        }
        if self.opts.realtime {
            let (_, late_ns) = self.pacer.wait_release(seq.wrapping_sub(self.first_seq));
            self.stats.borrow_mut().jitter.push(late_ns);
        }
        let idx = seq.wrapping_sub(self.first_seq);
        let mut t_send = self.send_or_recover(sample)?;
        // Realtime: due at the release (re-read: a restart re-bases the schedule).
        let mut deadline = self.command_deadline(idx);
        let mut give_up = deadline.unwrap_or(t_send + self.opts.command_timeout);
        loop {
            let slice_end = give_up.min(Instant::now() + LIVENESS_SLICE);
            let received = self
                .endpoint
                .receive_until(slice_end)
                .map_err(LinkError::Disconnected)?;
            if let Some(frame) = received {
                match self.judge(&frame, seq) {
                    Verdict::Answer(cmd) => {
                        let mut st = self.stats.borrow_mut();
                        st.round_trip.push(t_send.elapsed().as_nanos() as f64);
                        st.exchanged += 1;
                        drop(st);
                        self.next_seq = Some(seq.wrapping_add(1));
                        self.resync = false;
                        self.consecutive_misses = 0;
                        self.last_command = cmd;
                        return Ok(cmd);
                    }
                    Verdict::Foreign => self.stats.borrow_mut().foreign_frames += 1,
                    Verdict::Late => self.stats.borrow_mut().late_commands += 1,
                    Verdict::Fail(e) => return Err(e),
                }
                continue;
            }
            let now = Instant::now();
            if let Peer::Dead { pid } = self.services.peer(&self.node) {
                self.handle_death(pid, seq, t_send.elapsed())?;
                t_send = self.send_or_recover(sample)?;
                deadline = self.command_deadline(idx);
                give_up = deadline.unwrap_or(t_send + self.opts.command_timeout);
                continue;
            }
            if now < give_up {
                continue;
            }
            if self.opts.realtime {
                return self.miss(sample);
            }
            return Err(LinkError::Timeout { seq });
        }
    }

    /// Realtime: when the command for release `idx` is due.
    fn command_deadline(&self, idx: u32) -> Option<Instant> {
        if !self.opts.realtime {
            return None;
        }
        self.pacer.release_time(idx).map(|d| d + COMMAND_DEADLINE)
    }

    fn send_or_recover(&mut self, sample: &SensorSample) -> Result<Instant, LinkError> {
        match self.send(sample) {
            Ok(t) => Ok(t),
            Err(e) => match self.services.peer(&self.node) {
                Peer::Dead { pid } => {
                    self.handle_death(pid, sample.seq, Duration::ZERO)?;
                    self.send(sample)
                }
                _ => Err(e),
            },
        }
    }

    /// Realtime: no command by the deadline; hold the last one (renumbered to answer `sample`).
    fn miss(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        self.consecutive_misses += 1;
        if self.consecutive_misses > self.opts.max_consecutive_misses {
            return Err(LinkError::Timeout { seq: sample.seq });
        }
        let mut st = self.stats.borrow_mut();
        st.deadline_misses += 1;
        st.exchanged += 1;
        drop(st);
        self.next_seq = Some(sample.seq.wrapping_add(1));
        let mut held = self.last_command;
        held.seq = sample.seq;
        held.t_us = sample.t_us;
        Ok(held)
    }

    /// Tells the controller the session is over (it exits if it was started for this run).
    pub fn end_session(&mut self) {
        let mut frame = SampleFrame {
            header: FrameHeader {
                session: self.session,
                seq: self.next_seq.unwrap_or(0),
                flags: FLAG_END
                    | if self.opts.wake == Wake::Event {
                        FLAG_WAKE_EVENT
                    } else {
                        0
                    },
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
}

impl ControllerLink for HilLink {
    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        if self.failed {
            return Err(LinkError::Disconnected("the link failed earlier".into()));
        }
        let r = self.exchange_inner(sample);
        if r.is_err() {
            self.failed = true;
        }
        r
    }
}

impl Drop for HilLink {
    fn drop(&mut self) {
        self.end_session();
        if let Some(p) = self.process.as_mut() {
            p.finish(Duration::from_secs(2));
        }
        if let Peer::Dead { .. } = self.services.peer(&self.node) {
            self.services.cleanup_dead(&self.node);
        }
    }
}

/// The keys a HIL run adds to summary.json: [`LinkStats::summary`] plus mode and wake-up.
pub fn summary_of(
    stats: &LinkStats,
    realtime: bool,
    wake: Wake,
) -> serde_json::Map<String, serde_json::Value> {
    let mut m = stats.summary(realtime);
    m.insert("hil_wake".into(), wake.name().into());
    m.insert(
        "hil_mode".into(),
        if realtime { "realtime" } else { "lockstep" }.into(),
    );
    m
}

/// A session number unlikely to repeat between runs (pid and clock mixed).
fn session_number() -> u32 {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let x = t ^ (u64::from(std::process::id()) << 32);
    services::checksum(&x.to_le_bytes()) | 1
}
