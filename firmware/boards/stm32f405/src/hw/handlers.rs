//! Fatal events: the panic handler, HardFault (a stack overflow among them: the images are
//! linked with flip-link) and `DefaultHandler` (every exception and interrupt without its own
//! handler) put both outputs to zero first, then (test
//! feature `semihosting`) say what happened, then wait for the watchdog's reset. They never
//! exit: on a board a reset is the way out, and under QEMU a test reads the outputs back
//! through the monitor while the core waits here.

use cortex_m_rt::exception;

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

extern "C" {
    /// The top of the stack (cortex-m-rt's symbol; with flip-link, just below .data and .bss).
    static _stack_start: u32;
}

/// The HardFault entry, which needs no stack: flip-link puts the stack at the bottom of RAM, so
/// an overflow runs off RAM into a bus fault, and the exception's own register stacking fails
/// there too. Anything pushed before the stack pointer is good again would fault inside the
/// HardFault handler (a lockup, outputs still driven). So it puts MSP back at the top of the
/// stack first, then calls [`hard_fault`] with the stack pointer the fault left.
#[unsafe(no_mangle)]
#[unsafe(naked)]
pub unsafe extern "C" fn HardFault() -> ! {
    core::arch::naked_asm!(
        "mrs r0, msp",
        "ldr r1, ={top}",
        "msr msp, r1",
        "b {handler}",
        top = sym _stack_start,
        handler = sym hard_fault,
    )
}

/// RAM (`memory.x`): a stack pointer outside it is an overflow, and no exception frame exists.
const RAM: core::ops::Range<u32> = 0x2000_0000..0x2002_0000;

/// The HardFault handler proper, on a good stack; `sp` is where the fault left the stack
/// pointer (its exception frame, when it lies in RAM).
extern "C" fn hard_fault(sp: u32) -> ! {
    super::outputs::force_zero();
    #[cfg(feature = "semihosting")]
    if RAM.contains(&sp) && RAM.contains(&(sp + 32)) {
        // SAFETY: an exception frame of 8 words inside RAM, stacked at the fault.
        let ef = unsafe { &*(sp as *const cortex_m_rt::ExceptionFrame) };
        cortex_m_semihosting::hprintln!(
            "fip-stm32f405: HardFault at pc={:#010x}; outputs at zero",
            ef.pc()
        );
    } else {
        cortex_m_semihosting::hprintln!(
            "fip-stm32f405: HardFault with the stack pointer at {:#010x}, off RAM (a stack \
             overflow); outputs at zero",
            sp
        );
    }
    #[cfg(not(feature = "semihosting"))]
    let _ = (sp, RAM);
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
