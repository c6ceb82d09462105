//! Records, constants and limits that the controller (firmware) and the plant rig (host) agree on.
//!
//! Everything here is plain data: `#[repr(C)]`, `Copy`, no pointers, so a record can be placed in
//! iceoryx2 shared memory as it is (feature `zero-copy`, host only) or framed over a UART.
#![cfg_attr(not(test), no_std)]
// No unsafe code in the records and the codec: forbidden outright in every build the target
// sees; the host-only `zero-copy` feature's marker impls (iceoryx2's unsafe ZeroCopySend) are
// the one exception, allowed in that module alone.
#![cfg_attr(not(feature = "zero-copy"), forbid(unsafe_code))]
#![cfg_attr(feature = "zero-copy", deny(unsafe_code))]

pub mod frame;
pub mod records;
#[cfg(feature = "zero-copy")]
#[allow(unsafe_code)]
pub mod zero_copy;

pub use records::*;

/// Control period d (s): the controller runs at 500 Hz.
pub const SAMPLE_PERIOD_S: f64 = 0.002;
/// Control period d (us), the unit of the sample times carried by the records.
pub const SAMPLE_PERIOD_US: u64 = 2_000;
/// Control rate (Hz).
pub const SAMPLE_RATE_HZ: u32 = 500;
