//! Host side of the rig: the nonlinear flexible pendulum (the "hardware"), the controller design
//! tools, the ways of closing the loop (in-process, HIL over iceoryx2, PIL under QEMU), metrics,
//! reports and the `host-sim` CLI.

pub mod bench;
pub mod cli;
pub mod design;
pub mod firmware_image;
pub mod hil;
pub mod params;
pub mod pil;
pub mod plant;
pub mod provenance;
pub mod realtime;
pub mod report;
pub mod sim;
pub mod sweep;
pub mod telemetry;

pub use params::Params;
