//! iceoryx2's `ZeroCopySend` for the records (feature `zero-copy`, host only; the firmware never
//! enables it).
//!
//! Every record is `#[repr(C)]`, `Copy`, self-contained and without hidden padding (see the
//! layout test in `records.rs`), which is exactly what `ZeroCopySend` demands. The type names
//! are spelled out and versioned so that both processes of the rig agree on them whatever the
//! crate path, and a layout change (bump the version) refuses to connect old to new.

use crate::{ActuatorCommand, FaultCounters, SensorSample, Telemetry};
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

// SAFETY: repr(C), no pointers, references or handles; every field is plain data.
unsafe impl ZeroCopySend for SensorSample {
    unsafe fn type_name() -> &'static str {
        "fip::SensorSample/v2"
    }
}

// SAFETY: as above.
unsafe impl ZeroCopySend for FaultCounters {
    unsafe fn type_name() -> &'static str {
        "fip::FaultCounters/v1"
    }
}

// SAFETY: as above (contains only f32 and FaultCounters).
unsafe impl ZeroCopySend for Telemetry {
    unsafe fn type_name() -> &'static str {
        "fip::Telemetry/v1"
    }
}

// SAFETY: as above (contains only integers, f32 and Telemetry).
unsafe impl ZeroCopySend for ActuatorCommand {
    unsafe fn type_name() -> &'static str {
        "fip::ActuatorCommand/v1"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn name_of<T: ZeroCopySend>() -> &'static str {
        // SAFETY: only reads the name.
        unsafe { <T as ZeroCopySend>::type_name() }
    }

    #[test]
    fn type_names_are_explicit() {
        assert_eq!(name_of::<SensorSample>(), "fip::SensorSample/v2");
        assert_eq!(name_of::<ActuatorCommand>(), "fip::ActuatorCommand/v1");
    }
}
