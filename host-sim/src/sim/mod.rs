//! Closing the loop: the link between plant and controller, the scenario runners and metrics.

pub mod closed_loop;
pub mod interrupt;
pub mod linear_loop;
pub mod link;
pub mod metrics;
pub mod open_loop;
pub mod paper;
