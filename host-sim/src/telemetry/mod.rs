//! The live view of a run: the plant side publishes a decimated stream of [`LiveRecord`]s
//! (state, outputs, inputs, the network's u_ad and weight norms, the link's counters) on a
//! read-only iceoryx2 publish-subscribe service; `host-sim watch` ([`view`]) and
//! `examples/python/watch_plot.py` subscribe to it.
//!
//! The loop never waits for the stream: it copies each record into a bounded hand-over queue
//! (dropped and counted when full) and a thread of normal priority publishes it; the service
//! keeps the last [`HISTORY`] records for a subscriber that joins late (the service appears
//! when the run starts, so a viewer waiting for it would otherwise lose the first records),
//! overflows safely (a full subscriber queue loses its oldest record) and the
//! publisher discards rather than retries. Each subscriber sees the jumps in
//! [`LiveRecord::seq`] as the records it lost. The last record of a run has [`FLAG_END`].
//!
//! Service QoS ([`open_service`], the same for both ends): 1 publisher, up to
//! [`MAX_SUBSCRIBERS`] subscribers, queues of up to [`MAX_BUFFER`] records.

pub mod record;
pub mod view;

pub use record::*;

use crate::hil::services::{self, DomainGuard, Ipc};
use crate::hil::stats::Recorder;
pub use crate::sim::closed_loop::PeriodView;
use fip_shared::SAMPLE_PERIOD_S;
use iceoryx2::node::NodeView;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as Stream;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Subscribers one stream serves at once (`watch`, a plot, a test, ...).
pub const MAX_SUBSCRIBERS: usize = 8;
/// Largest queue a subscriber may ask for (records): 20 s at 50 Hz.
pub const MAX_BUFFER: usize = 1024;
/// Records a late-joining subscriber is handed on connection (1.28 s at 50 Hz).
pub const HISTORY: usize = 64;
/// Queue of `watch` and of the Python example (records): 1.3 s at 50 Hz.
pub const WATCH_BUFFER: usize = 64;
/// Records per second the default decimation gives (500 Hz / 10).
pub const DEFAULT_RATE_HZ: f64 = 50.0;
/// The default decimation: a record every this many periods (50 Hz at d = 2 ms).
pub const DEFAULT_EVERY: u32 = (1.0 / (DEFAULT_RATE_HZ * SAMPLE_PERIOD_S) + 0.5) as u32;
/// The leaf `hil` publishes on by default: `NAME/telemetry` for rig `NAME`.
pub const HIL_LEAF: &str = "telemetry";

fn service_name(name: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(name).map_err(|e| anyhow::anyhow!("telemetry service name {name:?}: {e:?}"))
}

/// Opens (or creates) the telemetry service `name` with its QoS: the one place it is built, for
/// the publisher and for subscribers that must exist before the run starts (the tests).
pub fn open_service(node: &Node<Ipc>, name: &str) -> anyhow::Result<Stream<Ipc, LiveRecord, ()>> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<LiveRecord>()
        .max_publishers(1)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_SUBSCRIBERS + 4)
        .history_size(HISTORY)
        .subscriber_max_buffer_size(MAX_BUFFER)
        .subscriber_max_borrowed_samples(2)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("cannot open the telemetry service {name:?}: {e:?}"))
}

/// Records the loop may hand over before the publishing thread takes them (20 s at 50 Hz); a
/// record that finds the queue full is dropped and counted, never waited for.
pub const HANDOVER_QUEUE: usize = 1024;
/// How often the publishing thread looks for records.
const THREAD_POLL: Duration = Duration::from_millis(2);

/// What the loop side of the publisher measured (summary.json `telemetry`).
#[derive(Clone, Copy, Debug, Default)]
pub struct PublishCost {
    /// Periods seen.
    pub periods: u64,
    /// Time spent in [`TelemetryPublisher::period`] over all periods (ns).
    pub total_ns: u64,
    /// The longest single call (ns).
    pub max_ns: u64,
    /// Time spent in the calls that handed a record over (ns).
    pub publish_ns: u64,
    /// Calls that handed a record over (one per decimated period).
    pub publishing_calls: u64,
    /// Records that found the hand-over queue full (dropped).
    pub queue_full: u64,
}

/// What the publishing thread did.
#[derive(Clone, Debug, Default)]
struct ThreadReport {
    published: u64,
    failed: u64,
    send_ns: Recorder,
}

/// The plant side's publisher of one run's stream.
///
/// The loop only copies the record into a bounded queue (`try_send`, no lock, no system call:
/// the thread polls, so nobody waits on a wake-up); a thread of normal priority, on any CPU,
/// owns the iceoryx2 node and publisher and sends the records. iceoryx2's own work (mapping
/// the segment of a subscriber that just joined, returning overwritten samples) is thus never
/// done in the loop.
pub struct TelemetryPublisher {
    tx: Option<std::sync::mpsc::SyncSender<LiveRecord>>,
    thread: Option<std::thread::JoinHandle<ThreadReport>>,
    report: Option<ThreadReport>,
    subscribers: Arc<AtomicUsize>,
    name: String,
    every: u32,
    realtime: bool,
    seq: u64,
    last: LiveRecord,
    cost: PublishCost,
    /// The loop's cost of each handing-over call (ns), for its percentiles.
    record_ns: Recorder,
}

impl TelemetryPublisher {
    /// A publisher on service `name` (iceoryx2 file prefix `iox_prefix`), a record every
    /// `every` periods; fails (before any run) when the service cannot be published on.
    pub fn open(name: &str, iox_prefix: &str, every: u32, realtime: bool) -> anyhow::Result<Self> {
        if every == 0 {
            anyhow::bail!("--telemetry-every 0: give a positive number of periods");
        }
        let (tx, rx) = std::sync::mpsc::sync_channel::<LiveRecord>(HANDOVER_QUEUE);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<anyhow::Result<()>>();
        let subscribers = Arc::new(AtomicUsize::new(0));
        let (n, p, s) = (
            name.to_string(),
            iox_prefix.to_string(),
            subscribers.clone(),
        );
        let thread = std::thread::Builder::new()
            .name("fip-telemetry".into())
            .spawn(move || serve(&n, &p, rx, ready_tx, s))
            .map_err(|e| anyhow::anyhow!("cannot start the telemetry thread: {e}"))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => anyhow::bail!("the telemetry thread ended before it was ready"),
        }
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            report: None,
            subscribers,
            name: name.to_string(),
            every,
            realtime,
            seq: 0,
            last: LiveRecord::default(),
            cost: PublishCost::default(),
            record_ns: Recorder::default(),
        })
    }

    /// Room for the cost of `periods` periods' records (allocated now, not in the loop).
    pub fn reserve(&mut self, periods: u32) {
        self.record_ns = Recorder::with_capacity(periods as usize / self.every as usize + 2);
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Subscribers as the publishing thread last saw them (every few ms).
    pub fn subscribers(&self) -> usize {
        self.subscribers.load(Ordering::Relaxed)
    }

    /// What the publishing cost the loop so far.
    pub fn cost(&self) -> PublishCost {
        self.cost
    }

    /// Called once per period by the closed-loop runner: hands period `view.k` over if it is
    /// a multiple of the decimation. Never waits.
    pub fn period(&mut self, view: &PeriodView<'_>) {
        let t0 = Instant::now();
        let published = view.k.is_multiple_of(self.every);
        if published {
            let r = self.record_of(view);
            self.send(r);
        }
        let ns = t0.elapsed().as_nanos() as u64;
        self.cost.periods += 1;
        self.cost.total_ns += ns;
        self.cost.max_ns = self.cost.max_ns.max(ns);
        if published {
            self.cost.publish_ns += ns;
            self.cost.publishing_calls += 1;
            self.record_ns.push(ns as f64);
        }
    }

    fn record_of(&self, v: &PeriodView<'_>) -> LiveRecord {
        let row = v.row;
        let c = row.ctrl.unwrap_or_default();
        let (pos, _) = v.plant.pos_vel();
        let mut q = [0.0; MODAL];
        for (d, s) in q.iter_mut().zip(pos.iter().skip(2)) {
            *d = *s;
        }
        LiveRecord {
            magic: TELEMETRY_MAGIC,
            version: TELEMETRY_VERSION,
            seq: self.seq,
            k: u64::from(v.k),
            periods: u64::from(v.periods),
            flags: if self.realtime { FLAG_REALTIME } else { 0 },
            every: self.every,
            t_s: row.t_s,
            x_m: row.x_m,
            theta_rad: row.theta_rad,
            xdot_m_s: row.xdot_m_s,
            thetadot_rad_s: row.thetadot_rad_s,
            tip_w_m: row.tip_w_m,
            q,
            y1_m: row.y1_m,
            y2_rad: row.y2_rad,
            y3_m_s2: row.y3_m_s2,
            u1_v: row.u1_v,
            u2_n: row.u2_n,
            energy_j: row.energy_j,
            x_ref_m: c.x_ref_m,
            theta_ref_rad: c.theta_ref_rad,
            y3_ref_m_s2: c.y3_ref_m_s2,
            u_ad1: c.u_ad1,
            u_ad2: c.u_ad2,
            norm_m: c.norm_m,
            norm_n: c.norm_n,
            counters: v.link.live_counters(),
            faults: v.cmd.telemetry.faults.total(),
            status: v.cmd.status,
            n_modes: pos.len().saturating_sub(2) as u32,
            mode: v.mode as u32,
            link: link_bytes(v.link_name),
        }
    }

    fn send(&mut self, r: LiveRecord) {
        self.last = r;
        self.seq += 1;
        if let Some(tx) = &self.tx {
            if tx.try_send(r).is_err() {
                self.cost.queue_full += 1;
            }
        }
    }

    /// Publishes the end record (the last period's values with the final `counters` and how
    /// the run ended, `FLAG_*`), then waits for the thread to send what it holds and stop.
    pub fn finish(&mut self, counters: LiveCounters, end_flags: u32) {
        if self.tx.is_none() {
            return;
        }
        let mut r = self.last;
        r.magic = TELEMETRY_MAGIC;
        r.version = TELEMETRY_VERSION;
        r.seq = self.seq;
        r.flags = (r.flags & FLAG_REALTIME) | FLAG_END | end_flags;
        r.every = self.every;
        r.counters = counters;
        self.seq += 1;
        // After the loop: this one may wait for room.
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(r);
        }
        self.join();
    }

    fn join(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            self.report = t.join().ok();
        }
    }

    /// The keys summary.json records (`telemetry`: service, decimation, records, cost).
    pub fn summary(&self) -> serde_json::Value {
        let c = &self.cost;
        let per = |ns: u64, n: u64| ns as f64 / n.max(1) as f64;
        let rep = self.report.clone().unwrap_or_default();
        serde_json::json!({
            "service": self.name,
            "every": self.every,
            "records": self.seq,
            "published": rep.published,
            "dropped": c.queue_full + rep.failed,
            "loop_ns_per_period_mean": per(c.total_ns, c.periods),
            "loop_ns_per_record_mean": per(c.publish_ns, c.publishing_calls),
            "loop_us_per_record": self.record_ns.summary_us(),
            "loop_ns_max": c.max_ns,
            "thread_send_us": rep.send_ns.summary_us(),
            "subscribers_at_end": self.subscribers(),
        })
    }
}

impl Drop for TelemetryPublisher {
    fn drop(&mut self) {
        self.join();
    }
}

/// The publishing thread: leaves the loop's FIFO priority and CPU, opens the service, reports
/// ready (or why not), then sends what the loop hands over until the end record or the loop's
/// side is gone.
fn serve(
    name: &str,
    prefix: &str,
    rx: std::sync::mpsc::Receiver<LiveRecord>,
    ready: std::sync::mpsc::Sender<anyhow::Result<()>>,
    subscribers: Arc<AtomicUsize>,
) -> ThreadReport {
    leave_the_loops_seat();
    services::quiet_iceoryx2_log();
    let setup = || -> anyhow::Result<_> {
        let config = services::iox_config(prefix)?;
        let domain = DomainGuard::new(&config);
        let node = services::create_node(&config, "fip-telemetry")?;
        let service = open_service(&node, name)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| {
                anyhow::anyhow!(
                    "cannot publish telemetry on {name:?} ({e:?}): another run publishes there"
                )
            })?;
        Ok((publisher, service, node, domain))
    };
    // Drop order: port, service, node, domain.
    let (publisher, service, _node, _domain) = match setup() {
        Ok(s) => s,
        Err(e) => {
            let _ = ready.send(Err(e));
            return ThreadReport::default();
        }
    };
    let _ = ready.send(Ok(()));
    let mut rep = ThreadReport {
        send_ns: Recorder::with_capacity(1 << 16),
        ..Default::default()
    };
    use std::sync::mpsc::TryRecvError;
    'run: loop {
        loop {
            match rx.try_recv() {
                Ok(r) => {
                    let t0 = Instant::now();
                    // Loaned, written in place, sent: a full subscriber queue loses its oldest
                    // record (safe overflow); a failed loan drops this one.
                    let sent = match publisher.loan_uninit() {
                        Ok(s) => s.write_payload(r).send().is_ok(),
                        Err(_) => false,
                    };
                    rep.send_ns.push(t0.elapsed().as_nanos() as f64);
                    if sent {
                        rep.published += 1;
                    } else {
                        rep.failed += 1;
                    }
                    if r.is_end() {
                        break 'run;
                    }
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => break 'run,
            }
        }
        subscribers.store(
            service.dynamic_config().number_of_subscribers(),
            Ordering::Relaxed,
        );
        std::thread::sleep(THREAD_POLL);
    }
    subscribers.store(
        service.dynamic_config().number_of_subscribers(),
        Ordering::Relaxed,
    );
    rep
}

/// The publishing thread runs at normal priority on any allowed CPU (it inherits the loop's
/// SCHED_FIFO and its pinned CPU otherwise).
fn leave_the_loops_seat() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid pointer; pid 0 is the calling thread.
    let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.clamp(1, 1024) as usize;
    // SAFETY: plain data, zeroed is the empty set; every cpu < CPU_SETSIZE.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    for cpu in 0..n.min(libc::CPU_SETSIZE as usize) {
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    // SAFETY: valid pointer and size; pid 0 is the calling thread.
    let _ = unsafe { libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set) };
}

/// Why a subscriber could not attach.
#[derive(Debug)]
pub enum AttachError {
    /// No such service within the wait.
    NotFound(String),
    /// Anything else.
    Other(anyhow::Error),
}

impl core::fmt::Display for AttachError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            AttachError::NotFound(s) => write!(f, "{s}"),
            AttachError::Other(e) => write!(f, "{e:#}"),
        }
    }
}

/// What [`TelemetrySubscriber::poll`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)] // returned by value, never stored in bulk
pub enum Poll {
    /// A record (with the records lost just before it).
    Record(LiveRecord, u64),
    /// Nothing new.
    Empty,
    /// The publisher is gone without an end record (the run was killed).
    PublisherGone,
}

/// A subscriber of a telemetry stream, counting the records it lost.
pub struct TelemetrySubscriber {
    subscriber: Subscriber<Ipc, LiveRecord, ()>,
    service: Stream<Ipc, LiveRecord, ()>,
    node: Node<Ipc>,
    _domain: DomainGuard,
    next_seq: Option<u64>,
    /// Records received.
    pub received: u64,
    /// Records lost (jumps in seq; before the first received one they are not known).
    pub lost: u64,
    /// Records with a wrong magic or version (skipped).
    pub invalid: u64,
    seen_publisher: bool,
    last_liveness: Instant,
}

impl TelemetrySubscriber {
    /// Attaches to the existing service `name`, waiting up to `wait` for it to appear; a queue
    /// of `buffer` records (at most [`MAX_BUFFER`]).
    pub fn attach(
        name: &str,
        iox_prefix: &str,
        buffer: usize,
        wait: Duration,
    ) -> Result<Self, AttachError> {
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
        services::quiet_iceoryx2_log();
        let other = AttachError::Other;
        let config = services::iox_config(iox_prefix).map_err(other)?;
        let domain = DomainGuard::new(&config);
        let node = services::create_node(&config, "fip-watch").map_err(other)?;
        let sname = service_name(name).map_err(other)?;
        let until = Instant::now() + wait;
        let service = loop {
            match node
                .service_builder(&sname)
                .publish_subscribe::<LiveRecord>()
                .open()
            {
                Ok(s) => break s,
                Err(E::DoesNotExist) if Instant::now() < until => {
                    if crate::sim::interrupt::requested().is_some() {
                        return Err(AttachError::NotFound(format!(
                            "interrupted while waiting for the telemetry service {name:?}"
                        )));
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(E::DoesNotExist) => {
                    return Err(AttachError::NotFound(format!(
                        "no telemetry service {name:?} (iceoryx2 prefix {iox_prefix:?}) within \
                         {:.1} s: is a run going? `host-sim hil` publishes on NAME/telemetry \
                         (default fip/hil/telemetry), `run` and `pil` with --telemetry SERVICE",
                        wait.as_secs_f64()
                    )))
                }
                Err(E::IncompatibleTypes) => {
                    return Err(other(anyhow::anyhow!(
                        "service {name:?} exists but does not carry {TELEMETRY_TYPE_NAME} \
                         records (another version or another service)"
                    )))
                }
                Err(e) => {
                    return Err(other(anyhow::anyhow!(
                        "cannot open the telemetry service {name:?}: {e:?}"
                    )))
                }
            }
        };
        Self::on(service, node, domain, buffer).map_err(other)
    }

    /// Creates the service `name` if needed and subscribes at once (so that no record of a run
    /// started afterwards is missed): for tests and recorders.
    pub fn create(name: &str, iox_prefix: &str, buffer: usize) -> anyhow::Result<Self> {
        services::quiet_iceoryx2_log();
        let config = services::iox_config(iox_prefix)?;
        let domain = DomainGuard::new(&config);
        let node = services::create_node(&config, "fip-watch")?;
        let service = open_service(&node, name)?;
        Self::on(service, node, domain, buffer)
    }

    fn on(
        service: Stream<Ipc, LiveRecord, ()>,
        node: Node<Ipc>,
        domain: DomainGuard,
        buffer: usize,
    ) -> anyhow::Result<Self> {
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, MAX_BUFFER))
            .create()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to the telemetry: {e:?}"))?;
        Ok(Self {
            subscriber,
            service,
            node,
            _domain: domain,
            next_seq: None,
            received: 0,
            lost: 0,
            invalid: 0,
            seen_publisher: false,
            last_liveness: Instant::now(),
        })
    }

    /// The queue length this subscriber got.
    pub fn buffer_size(&self) -> usize {
        self.subscriber.buffer_size()
    }

    /// Whether the stream's publisher is there and its process alive.
    pub fn publisher_alive(&self) -> bool {
        if self.service.dynamic_config().number_of_publishers() == 0 {
            return false;
        }
        let own = *self.node.id();
        let mut dead = false;
        let _ = self.service.nodes(|state| {
            if let NodeState::Dead(view) = state {
                if *view.id() != own {
                    dead = true;
                }
            }
            CallbackProgression::Continue
        });
        !dead
    }

    /// The next record, or what happened instead.
    pub fn poll(&mut self) -> anyhow::Result<Poll> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let r = *sample.payload();
                    drop(sample);
                    if !r.is_valid() {
                        self.invalid += 1;
                        continue;
                    }
                    self.seen_publisher = true;
                    let lost = match self.next_seq {
                        Some(n) if r.seq > n => r.seq - n,
                        _ => 0,
                    };
                    self.lost += lost;
                    self.received += 1;
                    self.next_seq = Some(r.seq + 1);
                    return Ok(Poll::Record(r, lost));
                }
                Ok(None) => break,
                Err(e) => anyhow::bail!("telemetry receive: {e:?}"),
            }
        }
        if self.last_liveness.elapsed() > Duration::from_millis(100) {
            self.last_liveness = Instant::now();
            let alive = self.publisher_alive();
            if alive {
                self.seen_publisher = true;
            } else if self.seen_publisher {
                // A last look: records sent just before the publisher left.
                if let Ok(Some(sample)) = self.subscriber.receive() {
                    let r = *sample.payload();
                    drop(sample);
                    let lost = self.next_seq.map_or(0, |n| r.seq.saturating_sub(n));
                    self.lost += lost;
                    self.received += 1;
                    self.next_seq = Some(r.seq + 1);
                    return Ok(Poll::Record(r, lost));
                }
                return Ok(Poll::PublisherGone);
            }
        }
        Ok(Poll::Empty)
    }
}
