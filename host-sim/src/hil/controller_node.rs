//! The controller node: `fip_firmware::Controller` behind the rig's services, in its own
//! process, as a controller board would be.
//!
//! Per sample: check the frame (magic, checksum, session, sequence number: the next one, or any
//! one when the plant flags a resync), step the controller, publish the command with the same
//! number. The plant leads the wake-up strategy: the node follows the flag in its samples (and
//! waits on the event, polling every millisecond, while no session runs). A refused sample is answered with [`FLAG_REJECT`] and a
//! [`reason`] code (the controller's state is left untouched).

use super::services::{
    self, reason, CommandFrame, Endpoint, Frame, FrameHeader, Ipc, Peer, SampleFrame, Services,
    Wake, FLAG_END, FLAG_REALTIME, FLAG_REJECT, FLAG_RESYNC, FLAG_WAKE_EVENT,
};
use fip_firmware::Controller;
use fip_shared::{status, ActuatorCommand, ControllerMode, SensorSample};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::*;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Deliberate faults of the controller side, for the fault tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NodeFault {
    /// None.
    #[default]
    None,
    /// Flip one bit of command k after sealing it (the plant must refuse it as corrupt).
    CorruptCommandAt(u32),
    /// Answer sample k with the command of sample k - 1 again (the plant must refuse it).
    ReplayCommandAt(u32),
    /// Hang at sample k without answering, until killed (a crashed-but-alive board).
    StallAt(u32),
}

/// How the node runs.
#[derive(Clone, Debug)]
pub struct NodeOptions {
    /// Rig name.
    pub service: String,
    /// iceoryx2 file prefix.
    pub iox_prefix: String,
    /// Controller mode.
    pub mode: ControllerMode,
    /// The controller's |u1| limit (V), `Config::u1_max_v` (it sets `status::SATURATED`).
    pub u1_max_v: Option<f32>,
    /// Answer with seq/time only, without running the controller (link benchmarks).
    pub echo: bool,
    /// Exit when the first plant session ends (else serve sessions until SIGINT/SIGTERM).
    pub once: bool,
    /// Exit if no sample arrives for this long.
    pub idle_exit: Option<Duration>,
    /// Fault injection (tests only).
    pub fault: NodeFault,
}

/// What answers the samples of a plant session: the firmware controller (the node) or the
/// firmware on the emulated target behind the PIL link (the PIL bridge).
pub(crate) trait Answer {
    /// Prepares a fresh controller for a new plant session.
    fn reset(&mut self) -> anyhow::Result<()>;
    /// The command for `sample`, which came in the frame numbered `seq`.
    fn answer(&mut self, seq: u32, sample: &SensorSample) -> anyhow::Result<ActuatorCommand>;
    /// Seals the command frame `out` before it is sent; `last` is the previous command of the
    /// session served before, if any (fault injection hooks in here).
    fn seal(&mut self, out: &mut CommandFrame, _last: Option<ActuatorCommand>) {
        out.seal();
    }
}

/// How [`serve`] runs: the differences between the node and the PIL bridge, as data.
pub(crate) struct ServePolicy {
    /// Name in messages ("controller", "PIL bridge").
    pub who: &'static str,
    /// Longest wait for a sample while no session runs.
    pub idle_slice: Duration,
    /// Longest wait for a sample while a session runs.
    pub busy_slice: Duration,
    /// Stop if no sample arrives for this long.
    pub idle_exit: Option<Duration>,
    /// Print each refusal on stderr.
    pub log_refusals: bool,
    /// A command that cannot be sent is an error (else it is reported and serving goes on).
    pub send_errors_fatal: bool,
    /// Stop when a termination request (SIGINT/SIGTERM) arrived.
    pub watch_termination: bool,
}

/// What [`serve`] did.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ServeStats {
    /// Samples answered and sent.
    pub forwarded: u64,
    /// Samples refused (corrupt, out of order, duplicate).
    pub refused: u64,
    /// Plant sessions started.
    pub sessions: u32,
    /// Realtime samples overwritten in the queue before they were taken.
    pub lost: u64,
}

/// What the node knows about the plant session it serves.
struct Session {
    id: u32,
    next_seq: u32,
    last: ActuatorCommand,
}

/// Longest wait for the first sample of a session before polling again.
const IDLE_SLICE: Duration = Duration::from_millis(1);

/// Why [`serve`] stopped.
pub(crate) enum Stop {
    /// The plant ended its session.
    SessionEnded,
    /// The plant's process died during the session (its pid).
    PlantDied(i32),
    /// The plant's node deregistered during the session.
    PlantLeft,
    /// A termination request arrived.
    Terminated,
    /// No sample for the policy's `idle_exit`.
    Idle,
}

fn taken(service: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{} controller is already attached to HIL service {service:?}: one controller per \
         plant (stop the other node, or use another --service)",
        services::ROLE_TAKEN
    )
}

/// The node's [`Answer`]: the firmware controller in the node's mode (or the echo), with the
/// test faults.
struct Firmware<'a> {
    opts: &'a NodeOptions,
    controller: Controller,
}

impl Answer for Firmware<'_> {
    fn reset(&mut self) -> anyhow::Result<()> {
        self.controller = new_controller(self.opts);
        Ok(())
    }

    fn answer(&mut self, seq: u32, sample: &SensorSample) -> anyhow::Result<ActuatorCommand> {
        if self.opts.fault == NodeFault::StallAt(seq) {
            eprintln!("controller: stalling at sample {seq} (test fault)");
            loop {
                std::thread::sleep(Duration::from_secs(1));
            }
        }
        Ok(step(self.opts, &mut self.controller, sample))
    }

    fn seal(&mut self, out: &mut CommandFrame, last: Option<ActuatorCommand>) {
        let seq = out.header.seq;
        match (self.opts.fault, last) {
            (NodeFault::ReplayCommandAt(k), Some(last)) if k == seq => {
                out.header.seq = last.seq;
                out.command = last;
                out.seal();
            }
            (NodeFault::CorruptCommandAt(k), _) if k == seq => {
                out.seal();
                out.command.u1_v = f32::from_bits(out.command.u1_v.to_bits() ^ 1);
            }
            _ => out.seal(),
        }
    }
}

/// Runs the node until its session ends (with `once`), it is terminated or left idle.
pub fn run(opts: &NodeOptions) -> anyhow::Result<ExitCode> {
    services::quiet_iceoryx2_log();
    let config = services::iox_config(&opts.iox_prefix)?;
    services::cleanup_dead_nodes(&config);
    let _domain = services::DomainGuard::new(&config);
    let node = services::create_node(&config, "fip-controller")?;
    let svc = Services::open(&node, &opts.service)?;
    // The sample subscriber is the controller's seat: iceoryx2 allows one.
    let subscriber = svc
        .sample
        .subscriber_builder()
        .create()
        .map_err(|e| match e {
            SubscriberCreateError::ExceedsMaxSupportedSubscribers => taken(&opts.service),
            e => anyhow::anyhow!("cannot subscribe to {}/sample: {e:?}", opts.service),
        })?;
    let publisher = svc
        .command
        .publisher_builder()
        .max_loaned_samples(2)
        .create()
        .map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => taken(&opts.service),
            e => anyhow::anyhow!("cannot publish on {}/command: {e:?}", opts.service),
        })?;
    let notifier = svc
        .command_ready
        .notifier_builder()
        .create()
        .map_err(|_| taken(&opts.service))?;
    let listener = svc
        .sample_ready
        .listener_builder()
        .create()
        .map_err(|_| taken(&opts.service))?;
    let mut ep = Endpoint {
        publisher,
        subscriber,
        notifier,
        listener,
        wake: Wake::Event,
    };
    if !opts.once {
        // A node started for one session is the plant's child: the plant reports for it.
        eprintln!(
            "controller: pid {} serving {:?}, mode {}{}",
            std::process::id(),
            opts.service,
            opts.mode.name(),
            if opts.echo { ", echo" } else { "" }
        );
    }
    let policy = ServePolicy {
        who: "controller",
        idle_slice: IDLE_SLICE,
        busy_slice: Duration::from_millis(10),
        idle_exit: opts.idle_exit,
        log_refusals: true,
        send_errors_fatal: false,
        watch_termination: true,
    };
    let mut firmware = Firmware {
        opts,
        controller: new_controller(opts),
    };
    loop {
        let (stop, stats) = serve(&policy, &node, &svc, &mut ep, &mut firmware)?;
        match stop {
            Stop::SessionEnded => {
                if stats.lost > 0 {
                    eprintln!(
                        "controller: {} realtime sample(s) lost in the queue",
                        stats.lost
                    );
                }
                if opts.once {
                    return Ok(ExitCode::SUCCESS);
                }
                eprintln!("controller: session ended; waiting for a plant");
            }
            Stop::PlantDied(pid) => {
                let n = svc.cleanup_dead(&node);
                eprintln!("controller: the plant (pid {pid}) died; {n} dead node(s) cleaned up");
                if opts.once {
                    return Ok(ExitCode::FAILURE);
                }
            }
            Stop::PlantLeft => {
                // The plant's node deregistered cleanly (a crash leaves it dead, not absent), so it
                // ended the session; its end frame can go with its memory before this node, woken
                // late (stopped, descheduled), reads it.
                eprintln!("controller: the plant left; session over");
                if opts.once {
                    return Ok(ExitCode::SUCCESS);
                }
            }
            Stop::Terminated => return Ok(ExitCode::SUCCESS),
            Stop::Idle => {
                eprintln!("controller: no sample for {:?}; exiting", opts.idle_exit);
                return Ok(ExitCode::FAILURE);
            }
        }
    }
}

/// Serves one plant session with `answer` behind the controller's seat `ep`: checks each
/// sample frame (checksum, session, sequence number: the next one, or any one when the plant
/// flags a resync or a realtime gap), answers it and publishes the command with the same
/// number; a refused frame is answered by [`reject`]. A new plant session resets `answer`.
pub(crate) fn serve<A: Answer>(
    policy: &ServePolicy,
    node: &Node<Ipc>,
    svc: &Services,
    ep: &mut Endpoint<CommandFrame, SampleFrame>,
    answer: &mut A,
) -> anyhow::Result<(Stop, ServeStats)> {
    let mut stats = ServeStats::default();
    let mut session: Option<Session> = None;
    let mut last_sample = Instant::now();
    let refusal_log = policy.log_refusals.then_some(policy.who);
    loop {
        // No session: wait on the event in short slices, polling too, so that the first
        // sample of a busy-polling plant is seen within the idle slice.
        if session.is_none() {
            ep.wake = Wake::Event;
        }
        let slice = if session.is_none() {
            policy.idle_slice
        } else {
            policy.busy_slice
        };
        let frame = ep
            .receive_until(Instant::now() + slice)
            .map_err(|e| anyhow::anyhow!(e))?;
        let Some(frame) = frame else {
            if policy.watch_termination && node.wait(Duration::ZERO).is_err() {
                return Ok((Stop::Terminated, stats));
            }
            match svc.peer(node) {
                Peer::Dead { pid } if session.is_some() => {
                    return Ok((Stop::PlantDied(pid), stats))
                }
                Peer::Dead { .. } => {
                    svc.cleanup_dead(node);
                }
                Peer::Absent if session.is_some() => return Ok((Stop::PlantLeft, stats)),
                _ => {}
            }
            if policy.idle_exit.is_some_and(|t| last_sample.elapsed() > t) {
                return Ok((Stop::Idle, stats));
            }
            continue;
        };
        last_sample = Instant::now();
        let h = frame.header;
        if !frame.verify() {
            stats.refused += 1;
            reject(ep, refusal_log, h.session, h.seq, reason::CORRUPT);
            continue;
        }
        if h.flags & FLAG_END != 0 {
            if session.as_ref().is_none_or(|s| s.id == h.session) {
                return Ok((Stop::SessionEnded, stats));
            }
            continue;
        }
        ep.wake = if h.flags & FLAG_WAKE_EVENT != 0 {
            Wake::Event
        } else {
            Wake::BusyPoll
        };
        let resync = h.flags & FLAG_RESYNC != 0;
        match &session {
            Some(s) if s.id == h.session && !resync => {
                let ahead = h.seq.wrapping_sub(s.next_seq) as i32;
                let realtime_gap = ahead > 0 && h.flags & FLAG_REALTIME != 0;
                if realtime_gap {
                    stats.lost += ahead as u64;
                } else if ahead != 0 || frame.sample.seq != h.seq {
                    let why = if ahead > 0 {
                        reason::OUT_OF_ORDER
                    } else {
                        reason::DUPLICATE
                    };
                    stats.refused += 1;
                    reject(ep, refusal_log, h.session, h.seq, why);
                    continue;
                }
            }
            Some(s) if s.id == h.session => {} // same plant, new controller state is kept
            _ => {
                // A new plant session: a fresh controller.
                answer.reset()?;
                stats.sessions += 1;
            }
        }
        let cmd = answer.answer(h.seq, &frame.sample)?;
        let mut out = CommandFrame {
            header: FrameHeader {
                session: h.session,
                seq: h.seq,
                flags: h.flags & FLAG_WAKE_EVENT,
                ..FrameHeader::default()
            },
            command: cmd,
        };
        answer.seal(&mut out, session.as_ref().map(|s| s.last));
        match ep.send(out) {
            Ok(()) => stats.forwarded += 1,
            Err(e) if policy.send_errors_fatal => {
                anyhow::bail!("{}: cannot send command {}: {e:?}", policy.who, h.seq)
            }
            Err(e) => eprintln!("{}: cannot send command {}: {e:?}", policy.who, h.seq),
        }
        session = Some(Session {
            id: h.session,
            next_seq: h.seq.wrapping_add(1),
            last: cmd,
        });
    }
}

/// One controller period (or the echo).
fn step(opts: &NodeOptions, controller: &mut Controller, sample: &SensorSample) -> ActuatorCommand {
    if opts.echo {
        ActuatorCommand {
            seq: sample.seq,
            t_us: sample.t_us,
            ..ActuatorCommand::default()
        }
    } else {
        controller.step(sample)
    }
}

/// A fresh controller in the node's mode; `--u1-max-v` sets its own output limit, so the
/// controller saturates (and its estimator sees) exactly what an in-process run's does.
fn new_controller(opts: &NodeOptions) -> Controller {
    let mut config = fip_firmware::Config::default();
    if let Some(max) = opts.u1_max_v {
        config.u1_max_v = max;
    }
    Controller::with_config(opts.mode, config)
}

/// Answers sample `seq` with a refusal (a safe command: zero outputs, `SAFE_HOLD`), printed
/// on stderr under the name `log` if given.
fn reject(
    ep: &Endpoint<CommandFrame, SampleFrame>,
    log: Option<&str>,
    session: u32,
    seq: u32,
    why: u32,
) {
    if let Some(who) = log {
        eprintln!("{who}: refused sample {seq}: {}", reason::describe(why));
    }
    let mut out = CommandFrame {
        header: FrameHeader {
            session,
            seq,
            flags: FLAG_REJECT,
            reason: why,
            ..FrameHeader::default()
        },
        command: ActuatorCommand {
            seq,
            status: status::SAFE_HOLD,
            ..ActuatorCommand::default()
        },
    };
    out.seal();
    let _ = ep.send(out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nodes_u1_limit_is_the_controllers_own() {
        let opts = NodeOptions {
            service: "unused".into(),
            iox_prefix: "unused".into(),
            mode: ControllerMode::Lqg,
            u1_max_v: Some(5.0),
            echo: false,
            once: true,
            idle_exit: None,
            fault: NodeFault::None,
        };
        let mut c = new_controller(&opts);
        // A 10 degree tilt asks for about 33 V.
        let s = SensorSample {
            y2_rad: 10f32.to_radians(),
            ..SensorSample::default()
        };
        let cmd = c.step(&s);
        assert_eq!(cmd.u1_v.abs(), 5.0, "{cmd:?}");
        assert_eq!(cmd.status & status::SATURATED, status::SATURATED);
    }
}
