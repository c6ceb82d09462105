//! The end-of-run glue the target images share (fip-firmware, fip-panic, fip-fault): end the
//! QEMU run over semihosting, and print a fatal event before ending it with failure.

use cortex_m_semihosting::{debug, hprintln};

/// Ends the QEMU run with `status` (semihosting exit); sleeps if the exit does not take
/// (no debugger or emulator attached).
pub fn exit(status: debug::ExitStatus) -> ! {
    debug::exit(status);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Prints `what` over semihosting, then ends the QEMU run with failure.
pub fn fail(what: core::fmt::Arguments) -> ! {
    hprintln!("{}", what);
    exit(debug::EXIT_FAILURE)
}
