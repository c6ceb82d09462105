//! Hardware-in-the-loop: the controller and the plant in separate processes, exchanging every
//! sample and command over iceoryx2 shared memory.
//!
//! - [`services`]: frames, service names, ports, wake-up strategies.
//! - [`plant_side`]: [`HilLink`], the plant's [`ControllerLink`](crate::sim::link::ControllerLink)
//!   (lockstep or realtime), with liveness checks, resync and statistics ([`stats`], [`pacer`]).
//! - [`controller_node`]: the controller behind the services (`host-sim controller`).
//! - [`spawn`]: starting and stopping the node process.
//! - [`udp`]: the UDP loopback twin, for the benchmark.
//! - [`run`]: the call into the closed-loop runner and a link-only driver.
//!
//! # Wake-up strategy
//!
//! Measured with `host-sim bench --json` (key `round_trip_ns` and `round_trip_ns_event`), see
//! [`DEFAULT_WAKE`].

pub mod controller_node;
pub mod pacer;
pub mod plant_side;
pub mod run;
pub mod services;
pub mod spawn;
pub mod stats;
pub mod udp;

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
