//! The wire of the HIL rig: framed records, the four iceoryx2 services and their ports.
//!
//! Per service name `NAME` (e.g. `fip/hil`):
//! - `NAME/sample` publish-subscribe of [`SampleFrame`], plant -> controller;
//! - `NAME/command` publish-subscribe of [`CommandFrame`], controller -> plant;
//! - `NAME/sample_ready`, `NAME/command_ready`: events, used only with [`Wake::Event`].
//!
//! Every service allows one publisher and one subscriber: a second plant or a second controller
//! is refused by iceoryx2 itself when it creates its first port ([`ROLE_TAKEN`]). Each frame
//! carries a magic word, the plant's session number, the sequence number and a checksum over
//! header and record, so a corrupted, foreign, lost, duplicated or reordered frame is detected
//! on the receiving side.

use fip_shared::{ActuatorCommand, SensorSample};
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

/// Magic word of every frame ("FIP1").
pub const FRAME_MAGIC: u32 = 0x3150_4946;

/// Header flag: the sender waits on the event service for the answer (notify it).
pub const FLAG_WAKE_EVENT: u32 = 1 << 0;
/// Header flag (sample): first sample after a (re)connection; the controller accepts its seq.
pub const FLAG_RESYNC: u32 = 1 << 1;
/// Header flag (sample): the session is over; the controller answers nothing.
pub const FLAG_END: u32 = 1 << 2;
/// Header flag (command): the controller refused the sample; `reason` says why.
pub const FLAG_REJECT: u32 = 1 << 3;
/// Header flag (sample): the plant runs in real time; samples the controller did not take in
/// time may be overwritten in its queue, so a forward gap in seq is a counted loss, not an error.
pub const FLAG_REALTIME: u32 = 1 << 4;

/// Reject reasons carried in [`FrameHeader::reason`].
pub mod reason {
    /// Bad magic word or checksum.
    pub const CORRUPT: u32 = 1;
    /// Sequence number other than the one expected (lost or reordered sample).
    pub const OUT_OF_ORDER: u32 = 2;
    /// Sequence number repeated or older than the last one (duplicate, replay).
    pub const DUPLICATE: u32 = 3;

    /// The reason in words.
    pub fn describe(code: u32) -> &'static str {
        match code {
            CORRUPT => "corrupt frame (magic or checksum)",
            OUT_OF_ORDER => "out-of-order sequence number (sample lost or reordered)",
            DUPLICATE => "duplicated or replayed sequence number",
            _ => "unknown reason",
        }
    }
}

/// Prefix of the message a refused second plant or controller gets.
pub const ROLE_TAKEN: &str = "refused: another";

/// Frame header, in front of each record (24 bytes, no padding).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("fip::hil::FrameHeader/v1")]
pub struct FrameHeader {
    /// [`FRAME_MAGIC`].
    pub magic: u32,
    /// The plant's run number: frames of another session are foreign.
    pub session: u32,
    /// Sample number k (a command answers the sample with the same number).
    pub seq: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// With [`FLAG_REJECT`]: a [`reason`] code.
    pub reason: u32,
    /// Checksum over the other header fields and the record (see [`checksum`]).
    pub checksum: u32,
}

/// A sensor sample on the wire.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("fip::hil::SampleFrame/v1")]
pub struct SampleFrame {
    /// Framing.
    pub header: FrameHeader,
    /// The record.
    pub sample: SensorSample,
}

/// An actuator command on the wire.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("fip::hil::CommandFrame/v1")]
pub struct CommandFrame {
    /// Framing.
    pub header: FrameHeader,
    /// The record.
    pub command: ActuatorCommand,
}

/// A frame type: plain data with a header, checkable and viewable as bytes.
///
/// # Safety
/// Implementors are `#[repr(C)]`, contain only integers and `f32` (every bit pattern is a valid
/// value) and have no padding bytes (asserted in the tests below).
pub unsafe trait Frame: Copy + Default {
    /// The header.
    fn header(&self) -> &FrameHeader;
    /// The header, to fill in.
    fn header_mut(&mut self) -> &mut FrameHeader;

    /// The frame's bytes (for the checksum and the UDP twin).
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: no padding (trait contract), so every byte is initialised.
        unsafe {
            core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>())
        }
    }

    /// The frame in `bytes`, if the length fits (values are not checked: see [`Frame::verify`]).
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != size_of::<Self>() {
            return None;
        }
        // SAFETY: length checked; every bit pattern is a valid value (trait contract).
        Some(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<Self>()) })
    }

    /// Fills in magic and checksum (call last, after every other field is set).
    fn seal(&mut self) {
        self.header_mut().magic = FRAME_MAGIC;
        self.header_mut().checksum = 0;
        let sum = checksum(self.as_bytes());
        self.header_mut().checksum = sum;
    }

    /// Whether magic and checksum hold.
    fn verify(&self) -> bool {
        let mut copy = *self;
        copy.header_mut().checksum = 0;
        self.header().magic == FRAME_MAGIC && checksum(copy.as_bytes()) == self.header().checksum
    }
}

// SAFETY: repr(C), u32/u64/f32 fields only, no padding (test `frames_have_no_padding`).
unsafe impl Frame for SampleFrame {
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

// SAFETY: as above.
unsafe impl Frame for CommandFrame {
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

/// FNV-1a over 32-bit little-endian words (frames are multiples of 4 bytes). Each step is a
/// bijection of the state, so any change confined to one word always changes the sum.
pub fn checksum(bytes: &[u8]) -> u32 {
    const OFFSET: u32 = 0x811c_9dc5;
    const PRIME: u32 = 0x0100_0193;
    let mut h = OFFSET;
    for w in bytes.chunks_exact(4) {
        h = (h ^ u32::from_le_bytes([w[0], w[1], w[2], w[3]])).wrapping_mul(PRIME);
    }
    h
}

/// How a side waits for the other's frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Wake {
    /// Spin on the subscriber (one core per side stays busy), sleep-polling after
    /// [`SPIN_BUDGET`].
    #[default]
    BusyPoll,
    /// Block on an iceoryx2 event the sender notifies after each frame.
    Event,
}

impl Wake {
    /// The name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            Wake::BusyPoll => "busy-poll",
            Wake::Event => "event",
        }
    }
}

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

/// A node under `config`, named `name`.
pub fn create_node(config: &Config, name: &str) -> anyhow::Result<Node<Ipc>> {
    let node_name = NodeName::new(name).map_err(|e| anyhow::anyhow!("node name {name}: {e:?}"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .create::<Ipc>()
        .map_err(|e| anyhow::anyhow!("cannot create the iceoryx2 node {name}: {e:?}"))
}

fn service_name(base: &str, leaf: &str) -> anyhow::Result<ServiceName> {
    let full = format!("{base}/{leaf}");
    ServiceName::new(&full).map_err(|e| anyhow::anyhow!("service name {full:?}: {e:?}"))
}

/// Depth of the subscriber queues: lockstep needs 1; realtime keeps a few late frames.
const QUEUE_DEPTH: usize = 8;
/// Nodes per service: plant and controller, plus room for a refused third and a dead one.
const MAX_NODES: usize = 4;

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

impl Services {
    /// Opens (or creates) the services of rig `base` on `node`.
    pub fn open(node: &Node<Ipc>, base: &str) -> anyhow::Result<Self> {
        let sample = node
            .service_builder(&service_name(base, "sample")?)
            .publish_subscribe::<SampleFrame>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(MAX_NODES)
            .history_size(0)
            .subscriber_max_buffer_size(QUEUE_DEPTH)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("cannot open service {base}/sample: {e:?}"))?;
        let command = node
            .service_builder(&service_name(base, "command")?)
            .publish_subscribe::<CommandFrame>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(MAX_NODES)
            .history_size(0)
            .subscriber_max_buffer_size(QUEUE_DEPTH)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("cannot open service {base}/command: {e:?}"))?;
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
        let own_id = *own.id();
        let mut peer = Peer::Absent;
        let _ = self.sample.nodes(|state| {
            match state {
                NodeState::Alive(view) if *view.id() != own_id && peer == Peer::Absent => {
                    peer = Peer::Alive;
                }
                NodeState::Dead(view) => {
                    let pid = view
                        .details()
                        .as_ref()
                        .map(|d| d.process_id().value())
                        .unwrap_or(-1);
                    peer = Peer::Dead { pid };
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        peer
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
                    self.listener
                        .timed_wait(|_| {}, until - now)
                        .map_err(|e| format!("event wait: {e:?}"))?;
                }
            }
        }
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

/// Busy-poll: spin this long on the subscriber, then poll with short sleeps. Half a control
/// period: far longer than any compute step of plant or controller, so a healthy lockstep
/// exchange never gets there; a side that has waited this long waits for a peer that lost its
/// core, or (realtime) for the next period, and spinning on would only keep the core from others.
/// (Measured on the 2-core build machine under load: a 200 us budget gave no better lockstep
/// factor than pure spinning, 10-82x vs 58-87x, and a worse p99.)
pub const SPIN_BUDGET: Duration = Duration::from_millis(1);
/// Busy-poll after [`SPIN_BUDGET`]: sleep between polls (plus the kernel's timer slack, 50 us).
pub const POLL_SLEEP: Duration = Duration::from_micros(20);

/// The idle steps of a busy-poll wait: spin, then sleep-poll (see [`SPIN_BUDGET`]).
#[derive(Debug)]
pub struct Poller {
    start: Instant,
    spins: u32,
    sleeping: bool,
}

impl Poller {
    /// A wait starting now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            spins: 0,
            sleeping: false,
        }
    }

    /// One idle step between two polls; `false` once `until` has passed.
    #[inline]
    pub fn idle(&mut self, until: Instant) -> bool {
        if self.sleeping {
            if Instant::now() >= until {
                return false;
            }
            std::thread::sleep(POLL_SLEEP);
            return true;
        }
        self.spins = self.spins.wrapping_add(1);
        if self.spins & 31 == 0 {
            let now = Instant::now();
            if now >= until {
                return false;
            }
            self.sleeping = now.duration_since(self.start) >= SPIN_BUDGET;
        }
        core::hint::spin_loop();
        true
    }
}

impl Default for Poller {
    fn default() -> Self {
        Self::new()
    }
}

/// Upper bound of one blocking slice while waiting, so liveness is checked this often.
pub const LIVENESS_SLICE: Duration = Duration::from_millis(2);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_have_no_padding() {
        assert_eq!(size_of::<FrameHeader>(), 24);
        assert_eq!(size_of::<SampleFrame>(), 24 + size_of::<SensorSample>());
        assert_eq!(size_of::<CommandFrame>(), 24 + size_of::<ActuatorCommand>());
        assert_eq!(size_of::<SampleFrame>() % 4, 0);
        assert_eq!(size_of::<CommandFrame>() % 4, 0);
    }

    #[test]
    fn checksum_detects_every_single_bit_flip() {
        let mut f = SampleFrame::default();
        f.header.seq = 7;
        f.sample.seq = 7;
        f.sample.y2_rad = 0.1;
        f.seal();
        assert!(f.verify());
        let bytes = f.as_bytes().to_vec();
        for i in 0..bytes.len() {
            for bit in 0..8 {
                let mut b = bytes.clone();
                b[i] ^= 1 << bit;
                let g = SampleFrame::from_bytes(&b).unwrap();
                assert!(!g.verify(), "flip of byte {i} bit {bit} not detected");
            }
        }
    }

    #[test]
    fn bytes_round_trip() {
        let mut f = CommandFrame::default();
        f.command.u1_v = -1.5;
        f.header.seq = 3;
        f.seal();
        let g = CommandFrame::from_bytes(f.as_bytes()).unwrap();
        assert_eq!(f, g);
        assert!(CommandFrame::from_bytes(&f.as_bytes()[1..]).is_none());
    }
}

#[cfg(test)]
mod cost {
    use super::*;

    /// CPU cost of one send + receive of a sample frame in one thread (no core-to-core
    /// transfer): `cargo test -p fip-host-sim --release -- --ignored --nocapture send_receive_cost`
    #[test]
    #[ignore = "timing, run by hand"]
    fn send_receive_cost() {
        let config = iox_config(&format!("fipcost{}_", std::process::id())).unwrap();
        let _domain = DomainGuard::new(&config);
        let node = create_node(&config, "cost").unwrap();
        let svc = Services::open(&node, "fip/cost").unwrap();
        let publisher = svc.sample.publisher_builder().create().unwrap();
        let subscriber = svc.sample.subscriber_builder().create().unwrap();
        let mut frame = SampleFrame::default();
        frame.seal();
        let n = 200_000;
        let mut v: Vec<f64> = crate::bench::time_each(1_000, n, || {
            publisher
                .loan_uninit()
                .unwrap()
                .write_payload(frame)
                .send()
                .unwrap();
            let s = subscriber.receive().unwrap().unwrap();
            assert!(s.payload().verify());
        });
        let p = crate::bench::Percentiles::of(&mut v);
        eprintln!(
            "send+receive+verify in one thread: p50 {} ns, p99 {} ns",
            p.p50, p.p99
        );
    }
}
