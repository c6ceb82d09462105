//! Hardware-in-the-loop: the controller and the plant in separate processes, exchanging every
//! sample and command over iceoryx2 shared memory.
//!
//! - [`frame`]: the framed records; [`handshake`]: the hello that binds a controller to its
//!   run (session token, mode, limits, coefficient hash); [`services`]: service names, the one
//!   place the ports are built, liveness, cleanup; [`wake`]: busy-poll and event wake-ups.
//! - [`plant_side`]: [`HilLink`], the plant's [`ControllerLink`](crate::sim::link::ControllerLink)
//!   (lockstep or realtime), with liveness checks, resync and statistics ([`stats`], [`pacer`]).
//! - [`controller_node`]: the controller behind the services (`host-sim controller`).
//! - [`spawn`]: starting and stopping the node process; CPU pinning: [`crate::realtime::affinity`].
//! - [`udp`]: the UDP loopback twin, for the benchmark.
//! - [`run`]: a link-only driver (synthetic samples, no plant) and the safe command.
//!
//! # Wake-up strategy, chosen by measurement
//!
//! `host-sim bench --json` (release build) measures both strategies over iceoryx2 and over the
//! UDP twin (same frames, same checks, same strategy, same CPU pinning), 100 000 round trips
//! each after 5 000 warm-up, between two processes, key `round_trip_ns_by_wake`. Three runs on
//! the 2-core build VM shared with four other agents' builds (load average 5-6), busy-poll
//! pinned to two CPUs (see [`crate::realtime::affinity`]):
//!
//! | wake      | iceoryx2 p50 / p99 / p99.9 (us) | UDP p50 / p99 / p99.9 (us) |
//! |-----------|---------------------------------|----------------------------|
//! | busy-poll | 1.49-1.54 / 1.95-2.06 / 6.7-11  | 3.32-3.45 / 4.6-4.7 / 132-2536 |
//! | event     | 8.36-8.43 / 10.9-53 / 38-1893   | 3.91-3.98 / 4.9-5.5 / 27-94    |
//!
//! UDP/iceoryx2 with busy-poll: 2.23-2.26 at p50, 12-278 at p99.9. The floor of this machine
//! is a cross-core cache-line ping-pong of 0.26-0.28 us per round trip, and one iceoryx2
//! send + receive + checks costs 0.2 us of CPU in one thread (`send_receive_cost`): the rest
//! of the 1.5 us is the cache lines an iceoryx2 message crosses (queue, chunk, return queue).
//! Busy-poll is 5.5x faster than iceoryx2's event wake-up at p50 (an event costs a
//! unix-datagram send plus a scheduler wake-up on each side; a blocking UDP `recv` is cheaper),
//! so lockstep busy-polls ([`DEFAULT_WAKE`]). Realtime blocks on events
//! ([`DEFAULT_WAKE_REALTIME`]): between periods a side has nothing to do, and two spinning
//! processes on two cores delayed the pacer's own wake-ups (median release lateness 1.57 ms
//! with busy-poll vs 0.1 us with events, 10 s runs). Realtime, link-only 10 s at 500 Hz, events:
//! 179 deadline misses of 5 000, release lateness p99 3.4 ms, round trip p50 33 us at normal
//! priority; with `--rt-priority 20` (SCHED_FIFO, both sides) 3-11 misses, lateness p99
//! 0.1-0.4 us, round trip p50 99-104 us (an idle vCPU's wake-up).
//!
//! On a second machine (2-core AMD EPYC VM, idle, 2026-12-16) busy-poll gave iceoryx2 p50 /
//! p99 / p99.9 1.16-1.19 / 1.32-1.55 / 10.1-11.1 us and UDP 7.58-7.66 / 11.4-14.3 / 21.2-24.5 us:
//! 6.4x at p50 but 2.1-2.2x at p99.9. Its tails are the machine's: a spinning core there loses
//! its CPU about 1,270 times a second for a median 7 us (`spinning_core_interruptions`), and
//! each gap lands in some exchange, so both p99.9 figures are a round trip plus a gap.
//!
//! Lockstep real-time factor, link only (synthetic samples, controller node stepping the
//! coordinated controller, no plant yet), `lockstep_realtime_factor`: median 483-501x over
//! 5 x 5 000 periods (worst segment 389-415x), pinned; unpinned 12-342x.

pub mod controller_node;
pub mod frame;
pub mod handshake;
pub mod pacer;
pub mod plant_side;
pub mod run;
pub mod services;
pub mod spawn;
pub mod stats;
pub mod udp;
pub mod wake;

pub use plant_side::{HilLink, LinkOptions};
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
