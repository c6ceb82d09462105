//! Fatal events: the panic handler, HardFault and `DefaultHandler` (every exception and
//! interrupt without its own handler) put both outputs to zero first, then (test
//! feature `semihosting`) say what happened, then wait for the watchdog's reset. They never
//! exit: on a board a reset is the way out, and under QEMU a test reads the outputs back
//! through the monitor while the core waits here.

use cortex_m_rt::{exception, ExceptionFrame};

#[cfg(not(feature = "panic-never"))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    super::outputs::force_zero();
    #[cfg(feature = "semihosting")]
    cortex_m_semihosting::hprintln!("fip-stm32f405: panic: {}; outputs at zero", _info);
    halt()
}

/// CI's proof that no panic path is left: the image links only if the optimiser removed every
/// call to this handler.
#[cfg(feature = "panic-never")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    extern "Rust" {
        fn fip_stm32f405_has_a_panic_path_left() -> !;
    }
    // SAFETY: never called in an image that links (the symbol is undefined).
    unsafe { fip_stm32f405_has_a_panic_path_left() }
}

#[exception]
unsafe fn HardFault(_ef: &ExceptionFrame) -> ! {
    super::outputs::force_zero();
    #[cfg(feature = "semihosting")]
    cortex_m_semihosting::hprintln!(
        "fip-stm32f405: HardFault at pc={:#010x}; outputs at zero",
        _ef.pc()
    );
    halt()
}

#[exception]
unsafe fn DefaultHandler(_irqn: i16) {
    super::outputs::force_zero();
    #[cfg(feature = "semihosting")]
    cortex_m_semihosting::hprintln!(
        "fip-stm32f405: unexpected exception {}; outputs at zero",
        _irqn
    );
    halt()
}

fn halt() -> ! {
    cortex_m::interrupt::disable();
    loop {
        cortex_m::asm::nop();
    }
}
