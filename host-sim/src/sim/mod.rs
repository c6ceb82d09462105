//! Closing the loop: the link between plant and controller, the scenario and its runner, the
//! events' response, metrics and summary.json.
//!
//! - [`link`]: the [`link::ControllerLink`] trait and the in-process link;
//! - [`scenario`]: what one run is; [`closed_loop`]: the runner, period by period;
//! - [`events`], [`metrics`], [`summary`]: what a run measured and how it ended;
//! - [`open_loop`], [`linear_loop`], [`paper`]: the plant alone, the linear loops, the
//!   paper's cases; [`interrupt`]: termination requests; [`stats`]: percentiles.

pub mod closed_loop;
pub mod events;
pub mod interrupt;
pub mod linear_loop;
pub mod link;
pub mod metrics;
pub mod open_loop;
pub mod paper;
pub mod scenario;
pub mod stats;
pub mod summary;
