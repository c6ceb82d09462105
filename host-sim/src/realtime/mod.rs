//! Real time on the host: what the machine does beside a run ([`machine`]) and how a real-time
//! run refuses a host that cannot meet its budget ([`EXIT_CANNOT_MEET_BUDGET`]).

pub mod machine;

/// Exit code of a real-time run that refused to start: its calibration showed that this host
/// cannot meet the loop's latency budget (the figures are printed and in summary.json).
pub const EXIT_CANNOT_MEET_BUDGET: u8 = 5;
