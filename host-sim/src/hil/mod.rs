//! Hardware-in-the-loop: the controller and the plant in separate processes, exchanging every
//! sample and command over iceoryx2 shared memory.
//!
//! - [`frame`]: the framed records; [`services`]: service names, ports, liveness, cleanup;
//!   [`wake`]: busy-poll and event wake-ups.
//! - [`plant_side`]: [`HilLink`], the plant's [`ControllerLink`](crate::sim::link::ControllerLink)
//!   (lockstep or realtime), with liveness checks, resync and statistics ([`stats`], [`pacer`]).
//! - [`controller_node`]: the controller behind the services (`host-sim controller`).
//! - [`spawn`]: starting and stopping the node process.
//! - [`udp`]: the UDP loopback twin, for the benchmark.
//! - [`run`]: the call into the closed-loop runner and a link-only driver.
//!
//! # Wake-up strategy, chosen by measurement
//!
//! `host-sim bench --json` (release build) measures both strategies over iceoryx2 and over the
//! UDP twin (same frames, same checks, same strategy), 100 000 round trips each after 5 000
//! warm-up, between two processes, key `round_trip_ns_by_wake`. Figures from seven runs on the
//! 2-core build VM shared with four other agents' builds (load average 4-8):
//!
//! | wake      | iceoryx2 p50 / p99 (us) | UDP p50 / p99 (us) | UDP/iceoryx2 p50 |
//! |-----------|-------------------------|--------------------|------------------|
//! | busy-poll | 1.46-1.58 / 1.8-2.2     | 3.2-3.6 / 4.3-6.8  | 2.2-2.3          |
//! | event     | 8.2-8.7 / 12.7-18       | 3.8-3.9 / 5-9      | 0.45-0.48        |
//!
//! p99.9 is set by the machine's load, not the link: 5.8-10.8 us (iceoryx2) vs 31-41 us (UDP),
//! ratio 4.6-7, in the quieter runs; milliseconds for both in runs with heavy compiles around.
//! Busy-poll is 5.5x faster than iceoryx2's event wake-up at p50 (an event costs a
//! unix-datagram send plus a scheduler wake-up on each side; a blocking UDP `recv` is cheaper),
//! so lockstep busy-polls ([`DEFAULT_WAKE`]). Realtime blocks on events
//! ([`DEFAULT_WAKE_REALTIME`]): between periods a side has nothing to do, and two spinning
//! processes on two cores delayed the pacer's own wake-ups (median release lateness 1.57 ms
//! with busy-poll vs 0.1 us with events, 10 s runs).

pub mod affinity;
pub mod controller_node;
pub mod frame;
pub mod pacer;
pub mod plant_side;
pub mod run;
pub mod services;
pub mod spawn;
pub mod stats;
pub mod udp;
pub mod wake;

pub use plant_side::{HilLink, LinkOptions, PlantFault};
pub use services::Wake;

/// The wake-up strategy of a lockstep run unless told otherwise (chosen by measurement, see
/// the module documentation).
pub const DEFAULT_WAKE: Wake = Wake::BusyPoll;
/// The wake-up strategy of a realtime run unless told otherwise: blocking wake-ups, so that an
/// idle side between periods gives its core away and is woken with the scheduler's priority.
pub const DEFAULT_WAKE_REALTIME: Wake = Wake::Event;

/// Default rig name.
pub const DEFAULT_SERVICE: &str = "fip/hil";
/// Default iceoryx2 file prefix (iceoryx2's own).
pub const DEFAULT_IOX_PREFIX: &str = "iox2_";
