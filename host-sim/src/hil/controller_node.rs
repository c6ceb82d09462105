//! The controller node: `fip_firmware::Controller` behind the rig's services, in its own
//! process, as a controller board would be.
//!
//! Per sample: check the frame (magic, checksum, session, sequence number: the next one, or any
//! one when the plant flags a resync), step the controller, publish the command with the same
//! number. The plant leads the wake-up strategy: the node follows the flag in its samples (and
//! waits on the event, polling every millisecond, while no session runs). A refused sample is
//! answered with [`FLAG_REJECT`] and a [`reason`] code (the controller's state is left
//! untouched).
//!
//! The serve loop reaches the wire only through a [`ControllerPort`]: the node's seat
//! ([`ControllerEndpoint`]) in the shipped binary; a test's node wraps the seat in a port that
//! tampers with what goes out ([`run_with_port`]), so the fault tests need no branch here.

use super::frame::WireSpec;
use super::handshake::{format_session, session_refusal};
use super::services::{
    self, reason, CommandFrame, ControllerEndpoint, Endpoint, Frame, FrameHeader, Ipc, Peer,
    SampleFrame, SeatError, Services, Wake, FLAG_END, FLAG_HELLO, FLAG_REALTIME, FLAG_REFUSED,
    FLAG_REJECT, FLAG_RESYNC, FLAG_WAKE_EVENT,
};
use crate::sim::interrupt;
use crate::sim::link::ControllerSpec;
use fip_firmware::Controller;
use fip_shared::{status, ActuatorCommand, ControllerMode, SensorSample};
use iceoryx2::prelude::*;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Exit code of a node the plant refused (another run's plant, or a spec it does not run).
pub const EXIT_REFUSED: u8 = 3;

/// The controller's end of the wire as the serve loop uses it: receive a sample frame, send a
/// command frame, follow the plant's wake-up strategy.
pub trait ControllerPort {
    /// The next sample frame, waiting at most until `until`.
    fn receive_until(&self, until: Instant) -> Result<Option<SampleFrame>, String>;
    /// Sends `frame` (sealed) and wakes the plant if it waits on events.
    fn send(&mut self, frame: CommandFrame) -> Result<(), services::SendFailure>;
    /// How the plant waits for the answers (and so how this side wakes it).
    fn set_wake(&mut self, wake: Wake);
}

impl ControllerPort for ControllerEndpoint {
    fn receive_until(&self, until: Instant) -> Result<Option<SampleFrame>, String> {
        Endpoint::receive_until(self, until)
    }

    fn send(&mut self, frame: CommandFrame) -> Result<(), services::SendFailure> {
        Endpoint::send(self, frame)
    }

    fn set_wake(&mut self, wake: Wake) {
        self.wake = wake;
    }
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
    /// The controller's |u2| limit (N), `Config::u2_max_n`.
    pub u2_max_n: Option<f32>,
    /// Serve only the plant of this session (the token the plant gave its child, or the one
    /// `hil --attach --session` is given); `None`: any plant whose hello matches the spec.
    pub session: Option<u64>,
    /// Answer with seq/time only, without running the controller (link benchmarks).
    pub echo: bool,
    /// Exit when the first plant session ends (else serve sessions until SIGINT/SIGTERM).
    pub once: bool,
    /// Exit if no sample arrives for this long.
    pub idle_exit: Option<Duration>,
    /// The coefficients the controller runs with (`controller --design-for params`); `None`:
    /// the nominal ones compiled into the firmware.
    pub coefficients: Option<fip_firmware::Coefficients>,
}

impl NodeOptions {
    /// The controller this node runs.
    pub fn spec(&self) -> ControllerSpec {
        ControllerSpec {
            coefficients: self
                .coefficients
                .unwrap_or(fip_firmware::coefficients::COEFFICIENTS),
            ..ControllerSpec::new(self.mode, node_config(self))
        }
    }
}

/// What answers the samples of a plant session: the firmware controller (the node) or the
/// firmware on the emulated target behind the PIL link (the PIL bridge).
pub(crate) trait Answer {
    /// Prepares a fresh controller for a new plant session.
    fn reset(&mut self) -> anyhow::Result<()>;
    /// The command for `sample`, which came in the frame numbered `seq`.
    fn answer(&mut self, seq: u32, sample: &SensorSample) -> anyhow::Result<ActuatorCommand>;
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
    /// The controller this side runs, as its hello answer says (`bound_session` included).
    pub spec: WireSpec,
}

/// What [`serve`] did.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ServeStats {
    /// Samples answered and sent.
    pub forwarded: u64,
    /// Samples refused (corrupt, out of order, duplicate, no hello).
    pub refused: u64,
    /// Plant sessions started (hellos accepted).
    pub sessions: u32,
    /// Hellos refused (another run's plant, another spec).
    pub hellos_refused: u32,
    /// Realtime samples overwritten in the queue before they were taken.
    pub lost: u64,
}

/// What the node knows about the plant session it serves.
struct Session {
    id: u64,
    /// The next seq expected (None: the first sample after the hello, any seq).
    next_seq: Option<u32>,
}

/// Longest wait for the first sample of a session before polling again.
const IDLE_SLICE: Duration = Duration::from_millis(1);
/// After a termination request, how long a node keeps serving a live session so that its
/// plant (which got the same signal from the terminal) can end it cleanly.
const TERMINATION_GRACE: Duration = Duration::from_millis(1500);
/// A node started for one session retries a taken seat this long (two runs started at once:
/// the other run's child may hold it until its plant gives up).
const SEAT_RETRY: Duration = Duration::from_secs(10);

/// Why [`serve`] stopped.
pub(crate) enum Stop {
    /// The plant ended its session.
    SessionEnded,
    /// The plant's process died during the session (its pid).
    PlantDied(i32),
    /// The plant's node deregistered during the session.
    PlantLeft,
    /// A termination request arrived (the signal).
    Terminated(i32),
    /// No sample for the policy's `idle_exit`.
    Idle,
    /// The plant refused this controller (why).
    Refused(String),
}

/// The node's [`Answer`]: the firmware controller in the node's mode (or the echo).
struct Firmware<'a> {
    opts: &'a NodeOptions,
    controller: Controller,
}

impl Answer for Firmware<'_> {
    fn reset(&mut self) -> anyhow::Result<()> {
        self.controller = new_controller(self.opts);
        Ok(())
    }

    fn answer(&mut self, _seq: u32, sample: &SensorSample) -> anyhow::Result<ActuatorCommand> {
        Ok(step(self.opts, &mut self.controller, sample))
    }
}

/// Takes the controller's seat; a node started for one session (`retry`) waits for a taken
/// seat to free up, for [`SEAT_RETRY`] at most.
pub(crate) fn take_seat(
    svc: &Services,
    node: &Node<Ipc>,
    service: &str,
    who: &str,
    retry: bool,
) -> anyhow::Result<ControllerEndpoint> {
    let until = Instant::now() + SEAT_RETRY;
    loop {
        match Endpoint::controller(svc, service, who) {
            Ok(ep) => return Ok(ep),
            Err(SeatError::Taken(e)) if retry && Instant::now() < until => {
                if interrupt::requested().is_some() {
                    return Err(e);
                }
                svc.cleanup_dead(node);
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => return Err(e.into_error()),
        }
    }
}

/// Runs the node until its session ends (with `once`), it is terminated or left idle.
pub fn run(opts: &NodeOptions) -> anyhow::Result<ExitCode> {
    run_with_port(opts, |seat| seat)
}

/// [`run`], with the node's seat wrapped by `port` before the serve loop uses it (a test's node
/// tampers with its answers there).
pub fn run_with_port<P: ControllerPort>(
    opts: &NodeOptions,
    port: impl FnOnce(ControllerEndpoint) -> P,
) -> anyhow::Result<ExitCode> {
    interrupt::install()?;
    services::quiet_iceoryx2_log();
    let config = services::iox_config(&opts.iox_prefix)?;
    services::cleanup_dead_nodes(&config);
    let _domain = services::DomainGuard::new(&config);
    let node = services::create_node(&config, "fip-controller")?;
    let svc = Services::open(&node, &opts.service)?;
    let mut ep = port(take_seat(
        &svc,
        &node,
        &opts.service,
        "controller",
        opts.session.is_some(),
    )?);
    let spec = WireSpec::of(&opts.spec(), opts.session);
    if !opts.once {
        // A node started for one session is the plant's child: the plant reports for it.
        eprintln!(
            "controller: pid {} serving {:?}, {}{}{}",
            std::process::id(),
            opts.service,
            spec.describe(),
            opts.session
                .map(|t| format!(", session {}", format_session(t)))
                .unwrap_or_default(),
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
        spec,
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
            Stop::Terminated(sig) => {
                if !opts.once {
                    eprintln!("controller: {}; exiting", interrupt::name(sig));
                }
                return Ok(ExitCode::SUCCESS);
            }
            Stop::Idle => {
                eprintln!("controller: no sample for {:?}; exiting", opts.idle_exit);
                return Ok(ExitCode::FAILURE);
            }
            Stop::Refused(why) => {
                eprintln!("controller: {why}");
                if opts.once {
                    return Ok(ExitCode::from(EXIT_REFUSED));
                }
            }
        }
    }
}

/// Serves one plant session with `answer` behind the controller's seat `ep`: answers the
/// plant's hello (accepts it only for its own session and spec), then checks each sample frame
/// (checksum, session, sequence number: the next one, or any one when the plant flags a resync
/// or a realtime gap), answers it and publishes the command with the same number; a refused
/// frame is answered by [`reject`]. An accepted hello resets `answer`.
pub(crate) fn serve<A: Answer, P: ControllerPort>(
    policy: &ServePolicy,
    node: &Node<Ipc>,
    svc: &Services,
    ep: &mut P,
    answer: &mut A,
) -> anyhow::Result<(Stop, ServeStats)> {
    let mut stats = ServeStats::default();
    let mut session: Option<Session> = None;
    let mut last_sample = Instant::now();
    let mut terminate_at: Option<(Instant, i32)> = None;
    let mut refused_sessions: Vec<u64> = Vec::new();
    let refusal_log = policy.log_refusals.then_some(policy.who);
    let pid = std::process::id();
    loop {
        if policy.watch_termination {
            if let (None, Some(sig)) = (terminate_at, interrupt::requested()) {
                terminate_at = Some((Instant::now() + TERMINATION_GRACE, sig));
            }
            if let Some((at, sig)) = terminate_at {
                if session.is_none() || Instant::now() >= at {
                    return Ok((Stop::Terminated(sig), stats));
                }
            }
        }
        // No session: wait on the event in short slices, polling too, so that the first
        // sample of a busy-polling plant is seen within the idle slice.
        if session.is_none() {
            ep.set_wake(Wake::Event);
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
        ep.set_wake(if h.flags & FLAG_WAKE_EVENT != 0 {
            Wake::Event
        } else {
            Wake::BusyPoll
        });
        if h.flags & FLAG_HELLO != 0 {
            if h.flags & FLAG_REFUSED != 0 {
                // The plant refuses this controller (it compared our answer).
                let why = format!(
                    "refused by the plant (pid {}, session {}): {}",
                    h.pid,
                    format_session(h.session),
                    reason::describe(h.reason)
                );
                return Ok((Stop::Refused(why), stats));
            }
            let why = if session_refusal(policy.spec.bound_session, h.session).is_some() {
                Some(reason::WRONG_SESSION)
            } else if WireSpec::mismatch(&frame.spec, &policy.spec).is_some() {
                Some(reason::SPEC_MISMATCH)
            } else {
                None
            };
            let mut out = CommandFrame {
                header: FrameHeader {
                    session: h.session,
                    seq: h.seq,
                    flags: FLAG_HELLO | (h.flags & FLAG_WAKE_EVENT),
                    pid,
                    ..FrameHeader::default()
                },
                spec: policy.spec,
                command: ActuatorCommand::default(),
            };
            match why {
                Some(code) => {
                    out.header.flags |= FLAG_REJECT;
                    out.header.reason = code;
                    if !refused_sessions.contains(&h.session) {
                        refused_sessions.push(h.session);
                        stats.hellos_refused += 1;
                        if let Some(who) = refusal_log {
                            let detail = match code {
                                reason::WRONG_SESSION => {
                                    session_refusal(policy.spec.bound_session, h.session)
                                }
                                _ => WireSpec::mismatch(&frame.spec, &policy.spec),
                            }
                            .unwrap_or_default();
                            eprintln!(
                                "{who}: refused the hello of plant pid {} (it needs {}): {detail}",
                                h.pid,
                                frame.spec.describe()
                            );
                        }
                    }
                    if session.as_ref().is_some_and(|s| s.id == h.session) {
                        session = None;
                    }
                }
                None => {
                    if session.as_ref().is_none_or(|s| s.id != h.session) {
                        answer.reset()?;
                        stats.sessions += 1;
                    }
                    session = Some(Session {
                        id: h.session,
                        next_seq: None,
                    });
                }
            }
            out.seal();
            match ep.send(out) {
                // The plant gave up on the hello and left meanwhile.
                Ok(()) | Err(services::SendFailure::NoReceiver) => {}
                Err(e) => eprintln!("{}: cannot answer a hello: {e:?}", policy.who),
            }
            continue;
        }
        if h.flags & FLAG_END != 0 {
            if session.as_ref().is_some_and(|s| s.id == h.session) {
                return Ok((Stop::SessionEnded, stats));
            }
            continue;
        }
        let resync = h.flags & FLAG_RESYNC != 0;
        let Some(s) = session.as_mut().filter(|s| s.id == h.session) else {
            // Not the session that said hello: never answered with a command.
            stats.refused += 1;
            if !refused_sessions.contains(&h.session) {
                refused_sessions.push(h.session);
                reject(ep, refusal_log, h.session, h.seq, reason::NO_HELLO);
            } else {
                reject(ep, None, h.session, h.seq, reason::NO_HELLO);
            }
            continue;
        };
        if let (Some(next), false) = (s.next_seq, resync) {
            let ahead = h.seq.wrapping_sub(next) as i32;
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
        let cmd = answer.answer(h.seq, &frame.sample)?;
        let mut out = CommandFrame {
            header: FrameHeader {
                session: h.session,
                seq: h.seq,
                flags: h.flags & FLAG_WAKE_EVENT,
                pid,
                ..FrameHeader::default()
            },
            spec: WireSpec::default(),
            command: cmd,
        };
        out.seal();
        match ep.send(out) {
            Ok(()) => stats.forwarded += 1,
            Err(e) if policy.send_errors_fatal => {
                anyhow::bail!("{}: cannot send command {}: {e:?}", policy.who, h.seq)
            }
            Err(e) => eprintln!("{}: cannot send command {}: {e:?}", policy.who, h.seq),
        }
        s.next_seq = Some(h.seq.wrapping_add(1));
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

/// The node's configuration: `--u1-max-v` and `--u2-max-n` set its own output limits, so the
/// controller saturates (and its estimator sees) exactly what an in-process run's does.
fn node_config(opts: &NodeOptions) -> fip_firmware::Config {
    let mut config = fip_firmware::Config::default();
    if let Some(max) = opts.u1_max_v {
        config.u1_max_v = max;
    }
    if let Some(max) = opts.u2_max_n {
        config.u2_max_n = max;
    }
    config
}

/// A fresh controller as the node runs it.
fn new_controller(opts: &NodeOptions) -> Controller {
    let spec = opts.spec();
    Controller::with_coefficients(spec.mode, spec.config, spec.coefficients)
}

/// Answers sample `seq` with a refusal (a safe command: zero outputs, `SAFE_HOLD`), printed
/// on stderr under the name `log` if given.
fn reject(ep: &mut impl ControllerPort, log: Option<&str>, session: u64, seq: u32, why: u32) {
    if let Some(who) = log {
        eprintln!("{who}: refused sample {seq}: {}", reason::describe(why));
    }
    let mut out = CommandFrame {
        header: FrameHeader {
            session,
            seq,
            flags: FLAG_REJECT,
            reason: why,
            pid: std::process::id(),
            ..FrameHeader::default()
        },
        spec: WireSpec::default(),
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
            u2_max_n: None,
            session: None,
            echo: false,
            once: true,
            idle_exit: None,
            coefficients: None,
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
