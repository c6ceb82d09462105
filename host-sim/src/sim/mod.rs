//! Closing the loop: the link between plant and controller, the scenario runners and metrics.

pub mod closed_loop;
pub mod link;
pub mod open_loop;
