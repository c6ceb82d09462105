//! A deliberately faulting image: it executes an undefined instruction at start-up (a
//! UsageFault, escalated to HardFault), so a test can show that the HardFault path ends the QEMU
//! run with a failure status. On the host it is a stub.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
#[path = "common/halt.rs"]
mod halt;

#[cfg(target_os = "none")]
mod rt {
    use super::halt::{exit, fail};
    use cortex_m_rt::{entry, exception, ExceptionFrame};
    use cortex_m_semihosting::{debug, hprintln};

    #[entry]
    fn main() -> ! {
        hprintln!("fip-fault: start");
        // SAFETY: deliberately undefined: the point of this image is the fault that follows.
        unsafe { core::arch::asm!("udf #0") };
        hprintln!("fip-fault: unreachable");
        exit(debug::EXIT_SUCCESS)
    }

    #[exception]
    unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
        fail(format_args!("fip-fault: HardFault at pc={:#010x}", ef.pc()))
    }

    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo) -> ! {
        fail(format_args!("fip-fault: panic: {}", info))
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("fip-fault is a Cortex-M4F test image: build it for thumbv7em-none-eabihf");
    std::process::exit(2);
}
