//! The wire of the HIL rig: framed records, the four iceoryx2 services and their ports.
//!
//! Per service name `NAME` (e.g. `fip/hil`):
//! - `NAME/sample` publish-subscribe of [`SampleFrame`], plant -> controller;
//! - `NAME/command` publish-subscribe of [`CommandFrame`], controller -> plant;
//! - `NAME/sample_ready`, `NAME/command_ready`: events, used only with [`Wake::Event`].
//!
//! Every service allows one publisher and one subscriber: a second plant or a second controller
//! is refused by iceoryx2 itself when it creates its first port ([`ROLE_TAKEN`]). The frames
//! are in [`super::frame`], the wake-up strategies in [`super::wake`].

pub use super::frame::*;
pub use super::wake::*;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use std::time::{Duration, Instant};

/// The iceoryx2 service flavour: inter-process, single-threaded ports.
pub type Ipc = ipc::Service;
/// Prefix of the message a refused second plant or controller gets.
pub const ROLE_TAKEN: &str = "refused: another";
/// How the iceoryx2 resources are named: only the file prefix is ours to choose (tests give
/// each run its own prefix and check that nothing with it is left in /dev/shm or /tmp/iceoryx2).
pub fn iox_config(prefix: &str) -> anyhow::Result<Config> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| anyhow::anyhow!("--iox-prefix {prefix:?} is not a valid file name: {e:?}"))?;
    Ok(config)
}

/// Keeps iceoryx2's own log to errors unless `IOX2_LOG_LEVEL` says otherwise.
pub fn quiet_iceoryx2_log() {
    set_log_level_from_env_or(LogLevel::Fatal);
}

/// A node under `config`, named `name`. iceoryx2's own SIGINT/SIGTERM handling is off: the
/// process's handlers are [`crate::sim::interrupt`]'s.
pub fn create_node(config: &Config, name: &str) -> anyhow::Result<Node<Ipc>> {
    let node_name = NodeName::new(name).map_err(|e| anyhow::anyhow!("node name {name}: {e:?}"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| anyhow::anyhow!("cannot create the iceoryx2 node {name}: {e:?}"))
}

fn service_name(base: &str, leaf: &str) -> anyhow::Result<ServiceName> {
    let full = format!("{base}/{leaf}");
    ServiceName::new(&full).map_err(|e| anyhow::anyhow!("service name {full:?}: {e:?}"))
}

/// Depth of the subscriber queues: lockstep needs 1; realtime keeps a few late frames.
const QUEUE_DEPTH: usize = 8;
/// Nodes per service: plant and controller, plus room for refused ones (two runs started at
/// once on one rig: two plants and their two children) and dead ones.
const MAX_NODES: usize = 8;

/// The four services of one rig (the same QoS on both sides: the opener must not ask more).
pub struct Services {
    /// Samples, plant -> controller.
    pub sample: publish_subscribe::PortFactory<Ipc, SampleFrame, ()>,
    /// Commands, controller -> plant.
    pub command: publish_subscribe::PortFactory<Ipc, CommandFrame, ()>,
    /// "A sample was published."
    pub sample_ready: event::PortFactory<Ipc>,
    /// "A command was published."
    pub command_ready: event::PortFactory<Ipc>,
}

/// The one-plant, one-controller publish/subscribe service `base/leaf` carrying `T`.
fn pub_sub<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    base: &str,
    leaf: &str,
) -> anyhow::Result<publish_subscribe::PortFactory<Ipc, T, ()>> {
    node.service_builder(&service_name(base, leaf)?)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(MAX_NODES)
        .history_size(0)
        .subscriber_max_buffer_size(QUEUE_DEPTH)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("cannot open service {base}/{leaf}: {e:?}"))
}

impl Services {
    /// Opens (or creates) the services of rig `base` on `node`.
    pub fn open(node: &Node<Ipc>, base: &str) -> anyhow::Result<Self> {
        let sample = pub_sub::<SampleFrame>(node, base, "sample")?;
        let command = pub_sub::<CommandFrame>(node, base, "command")?;
        let event = |leaf: &str| {
            node.service_builder(&service_name(base, leaf)?)
                .event()
                .max_notifiers(1)
                .max_listeners(1)
                .max_nodes(MAX_NODES)
                .open_or_create()
                .map_err(|e| anyhow::anyhow!("cannot open service {base}/{leaf}: {e:?}"))
        };
        Ok(Self {
            sample_ready: event("sample_ready")?,
            command_ready: event("command_ready")?,
            sample,
            command,
        })
    }

    /// The other side's node on this rig: alive, dead (its process is gone), or not there.
    pub fn peer(&self, own: &Node<Ipc>) -> Peer {
        self.peer_of(own, None)
    }

    /// [`Services::peer`], where the other side is the process `pid` when known (the one that
    /// answered the hello): a dead node of another process (the node of a run that lost the
    /// race for this rig, killed with it) is not this side's peer.
    pub fn peer_of(&self, own: &Node<Ipc>, pid: Option<u32>) -> Peer {
        let own_id = *own.id();
        let mut peer = Peer::Absent;
        let _ = self.sample.nodes(|state| {
            match state {
                NodeState::Alive(view) if *view.id() != own_id && peer == Peer::Absent => {
                    peer = Peer::Alive;
                }
                NodeState::Dead(view) => {
                    let dead = view
                        .details()
                        .as_ref()
                        .map(|d| d.process_id().value())
                        .unwrap_or(-1);
                    if pid.is_none_or(|p| i64::from(p) == i64::from(dead)) {
                        peer = Peer::Dead { pid: dead };
                    }
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        peer
    }

    /// The name of the live node (other than `own`) of process `pid` on this rig, from
    /// iceoryx2's node registry: who holds the seat a hello answer says `pid` holds.
    pub fn node_name_of(&self, own: &Node<Ipc>, pid: u32) -> Option<String> {
        let own_id = *own.id();
        let mut name = None;
        let _ = self.sample.nodes(|state| {
            if let NodeState::Alive(view) = state {
                if let Some(d) = view.details().as_ref() {
                    if *view.id() != own_id && i64::from(d.process_id().value()) == i64::from(pid) {
                        name = Some(d.name().as_str().to_string());
                    }
                }
            }
            CallbackProgression::Continue
        });
        name
    }

    /// Removes what dead nodes left in these services and in the node registry; returns how
    /// many dead nodes were cleaned up.
    pub fn cleanup_dead(&self, own: &Node<Ipc>) -> u64 {
        let a = self.sample.try_cleanup_dead_nodes().cleanups;
        let b = self.command.try_cleanup_dead_nodes().cleanups;
        let c = self.sample_ready.try_cleanup_dead_nodes().cleanups;
        let d = self.command_ready.try_cleanup_dead_nodes().cleanups;
        let e = own.try_cleanup_dead_nodes().cleanups;
        a + b + c + d + e
    }
}

/// The state of the other side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Peer {
    /// No other node has opened the services.
    Absent,
    /// Another node is there and its process lives.
    Alive,
    /// A node of the rig belongs to a process that died (its resources are stale).
    Dead {
        /// Its process id (-1 if unknown).
        pid: i32,
    },
}

/// Removes the stale resources of every dead node under `config` (before a run starts).
pub fn cleanup_dead_nodes(config: &Config) -> usize {
    let mut cleaned = 0;
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    });
    cleaned
}

/// Releases a private iceoryx2 domain when its last node is gone.
///
/// iceoryx2 keeps one small "global management" segment per domain (file prefix) in /dev/shm on
/// purpose, even with no node left. For a private domain (any prefix but iceoryx2's default
/// `iox2_`, e.g. one per test) the last process leaving removes it, so nothing stays behind.
/// Drop this after the node (declare it before the node, or as a later struct field).
pub struct DomainGuard {
    config: Config,
}

impl DomainGuard {
    /// Guards the domain of `config`.
    pub fn new(config: &Config) -> Self {
        Self {
            config: config.clone(),
        }
    }
}

impl Drop for DomainGuard {
    fn drop(&mut self) {
        if self.config.global.prefix.as_bytes() == Config::default().global.prefix.as_bytes() {
            return;
        }
        let mut nodes = 0;
        let _ = Node::<Ipc>::list(&self.config, |_| {
            nodes += 1;
            CallbackProgression::Continue
        });
        if nodes == 0 {
            // SAFETY: no node of this domain is left; a process joining in the very instant
            // would only recreate the counter segment (it holds node-id counters, no data).
            let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Ipc>(&self.config) };
        }
    }
}

/// One direction's ports: send `Tx` frames, receive `Rx` frames, with the chosen wake-up.
pub struct Endpoint<Tx, Rx>
where
    Tx: Frame + ZeroCopySend + core::fmt::Debug + 'static,
    Rx: Frame + ZeroCopySend + core::fmt::Debug + 'static,
{
    /// Outgoing frames.
    pub publisher: Publisher<Ipc, Tx, ()>,
    /// Incoming frames.
    pub subscriber: Subscriber<Ipc, Rx, ()>,
    /// Wakes the other side (used with [`Wake::Event`]).
    pub notifier: Notifier<Ipc>,
    /// Woken by the other side (used with [`Wake::Event`]).
    pub listener: Listener<Ipc>,
    /// How this side waits.
    pub wake: Wake,
}

/// Why a side could not take its seat on the rig.
#[derive(Debug)]
pub enum SeatError {
    /// The seat is taken (another plant, another controller): iceoryx2 allows one of each.
    Taken(anyhow::Error),
    /// Anything else.
    Other(anyhow::Error),
}

impl SeatError {
    /// The error, whatever the cause.
    pub fn into_error(self) -> anyhow::Error {
        match self {
            SeatError::Taken(e) | SeatError::Other(e) => e,
        }
    }
}

/// The plant's ports: publishes samples, receives commands.
pub type PlantEndpoint = Endpoint<SampleFrame, CommandFrame>;
/// The controller's ports: publishes commands, receives samples.
pub type ControllerEndpoint = Endpoint<CommandFrame, SampleFrame>;

impl PlantEndpoint {
    /// The plant's seat on rig `service` (the sample publisher: one per rig).
    pub fn plant(svc: &Services, service: &str, wake: Wake) -> Result<Self, SeatError> {
        use iceoryx2::port::publisher::PublisherCreateError;
        let publisher = svc
            .sample
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => {
                    SeatError::Taken(anyhow::anyhow!(
                        "{ROLE_TAKEN} plant is already running on HIL service {service:?}: one \
                         plant per rig"
                    ))
                }
                e => SeatError::Other(anyhow::anyhow!(
                    "cannot create the sample publisher on {service:?}: {e:?}"
                )),
            })?;
        let other = |what: &str, e: &dyn std::fmt::Debug| {
            SeatError::Other(anyhow::anyhow!(
                "cannot create {what} on {service:?}: {e:?}"
            ))
        };
        Ok(Self {
            publisher,
            subscriber: svc
                .command
                .subscriber_builder()
                .create()
                .map_err(|e| other("the command subscriber", &e))?,
            notifier: svc
                .sample_ready
                .notifier_builder()
                .create()
                .map_err(|e| other("the sample notifier", &e))?,
            listener: svc
                .command_ready
                .listener_builder()
                .create()
                .map_err(|e| other("the command listener", &e))?,
            wake,
        })
    }
}

impl ControllerEndpoint {
    /// The controller's seat on rig `service` (the sample subscriber and the command publisher:
    /// one each per rig); `who` names the side in messages ("controller", "PIL bridge").
    pub fn controller(svc: &Services, service: &str, who: &str) -> Result<Self, SeatError> {
        use iceoryx2::port::publisher::PublisherCreateError;
        use iceoryx2::port::subscriber::SubscriberCreateError;
        let taken = || {
            SeatError::Taken(anyhow::anyhow!(
                "{ROLE_TAKEN} controller is already attached to HIL service {service:?}: one \
                 controller per plant (stop the other node, or use another --service)"
            ))
        };
        let other = |what: &str, e: &dyn std::fmt::Debug| {
            SeatError::Other(anyhow::anyhow!(
                "{who} on {service:?}: cannot create {what}: {e:?}"
            ))
        };
        let subscriber = svc
            .sample
            .subscriber_builder()
            .create()
            .map_err(|e| match e {
                SubscriberCreateError::ExceedsMaxSupportedSubscribers => taken(),
                e => other("the sample subscriber", &e),
            })?;
        let publisher = svc
            .command
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => taken(),
                e => other("the command publisher", &e),
            })?;
        Ok(Self {
            subscriber,
            publisher,
            notifier: svc
                .command_ready
                .notifier_builder()
                .create()
                .map_err(|_| taken())?,
            listener: svc
                .sample_ready
                .listener_builder()
                .create()
                .map_err(|_| taken())?,
            wake: Wake::Event,
        })
    }
}

/// Why a frame could not be sent.
#[derive(Debug)]
pub enum SendFailure {
    /// Nobody subscribes (the other side is not there or gone).
    NoReceiver,
    /// iceoryx2 failed.
    Middleware(String),
}

impl<Tx, Rx> Endpoint<Tx, Rx>
where
    Tx: Frame + ZeroCopySend + core::fmt::Debug + 'static,
    Rx: Frame + ZeroCopySend + core::fmt::Debug + 'static,
{
    /// Sends `frame` (already sealed) and wakes the other side if it waits on events.
    pub fn send(&self, frame: Tx) -> Result<(), SendFailure> {
        let loaned = self
            .publisher
            .loan_uninit()
            .map_err(|e| SendFailure::Middleware(format!("loan: {e:?}")))?;
        let delivered = loaned
            .write_payload(frame)
            .send()
            .map_err(|e| SendFailure::Middleware(format!("send: {e:?}")))?;
        if delivered == 0 {
            return Err(SendFailure::NoReceiver);
        }
        if self.wake == Wake::Event {
            self.notifier
                .notify()
                .map_err(|e| SendFailure::Middleware(format!("notify: {e:?}")))?;
        }
        Ok(())
    }

    /// The next frame if one is there.
    pub fn try_receive(&self) -> Result<Option<Rx>, String> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(format!("receive: {e:?}")),
        }
    }

    /// The next frame, waiting at most until `until` (busy or on the event).
    pub fn receive_until(&self, until: Instant) -> Result<Option<Rx>, String> {
        let mut poller = Poller::new();
        loop {
            if let Some(frame) = self.try_receive()? {
                return Ok(Some(frame));
            }
            match self.wake {
                Wake::BusyPoll => {
                    if !poller.idle(until) {
                        return Ok(None);
                    }
                }
                Wake::Event => {
                    let now = Instant::now();
                    if now >= until {
                        return Ok(None);
                    }
                    self.wait_event(until - now)?;
                }
            }
        }
    }

    /// Waits up to `timeout` for the other side's wake-up on the listener's socket.
    ///
    /// With `ppoll` on the listener's file descriptor, not `Listener::timed_wait`: that one sets
    /// `SO_RCVTIMEO`, which the kernel counts in jiffies, so a 0.2-1 ms wait took 7-8 ms here
    /// (strace of a realtime run with a stalled node), and every controller miss then made the
    /// next releases late. `ppoll` sleeps on a high-resolution timer.
    fn wait_event(&self, timeout: Duration) -> Result<(), String> {
        // SAFETY: the descriptor belongs to the listener, which outlives this call; ppoll only
        // reads it.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        if rc > 0 {
            // Consume the wake-up(s); the frames themselves are read by the caller.
            self.listener
                .try_wait(|_| {})
                .map_err(|e| format!("event wait: {e:?}"))?;
        } else if rc < 0 {
            let e = std::io::Error::last_os_error();
            // A signal cut the wait short: the caller polls the request.
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(format!("event wait: {e}"));
            }
        }
        Ok(())
    }

    /// Drops every frame waiting in the queue; returns how many.
    pub fn drain(&self) -> Result<usize, String> {
        let mut n = 0;
        while self.try_receive()?.is_some() {
            n += 1;
        }
        // Pending wake-ups belong to the dropped frames.
        let _ = self.listener.try_wait(|_| {});
        Ok(n)
    }
}

/// Upper bound of one blocking slice while waiting, so liveness is checked this often.
pub const LIVENESS_SLICE: Duration = Duration::from_millis(2);
