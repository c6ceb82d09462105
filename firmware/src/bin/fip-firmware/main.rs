//! The Cortex-M4F application (thumbv7em-none-eabihf, QEMU mps2-an386): the controller in the
//! loop over UART0.
//!
//! At each received sample frame it runs `Controller::step` and answers with the command and the
//! step's instruction count. The link protocol (shared::frame) lives in [`app`], the UART in
//! [`uart`], the measurement in [`meter`]; the control code knows none of them. Start-up and
//! end of run are printed over semihosting; `Stop` ends the QEMU run with success, a panic or
//! HardFault with failure. On the host this file builds to a stub.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
mod app;
#[cfg(target_os = "none")]
#[path = "../common/halt.rs"]
mod halt;
#[cfg(target_os = "none")]
mod log;
#[cfg(target_os = "none")]
mod meter;
#[cfg(target_os = "none")]
#[path = "../common/stack.rs"]
mod stack;
#[cfg(target_os = "none")]
mod uart;

#[cfg(target_os = "none")]
mod rt {
    use super::halt::fail;
    use cortex_m_rt::{entry, exception, ExceptionFrame};

    #[entry]
    fn main() -> ! {
        cortex_m::interrupt::disable();
        super::stack::paint();
        super::app::run()
    }

    #[exception]
    unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
        fail(format_args!(
            "fip-firmware: HardFault at pc={:#010x}",
            ef.pc()
        ))
    }

    #[cfg(not(feature = "panic-never"))]
    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo) -> ! {
        fail(format_args!("fip-firmware: panic: {}", info))
    }

    /// CI's proof that no panic path is left: this handler references a symbol that exists
    /// nowhere, so the image links only if the optimiser removed every call to it.
    #[cfg(feature = "panic-never")]
    #[panic_handler]
    fn panic(_: &core::panic::PanicInfo) -> ! {
        extern "Rust" {
            fn fip_firmware_has_a_panic_path_left() -> !;
        }
        // SAFETY: never called in an image that links (the symbol is undefined).
        unsafe { fip_firmware_has_a_panic_path_left() }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("fip-firmware is the Cortex-M4F image: build it for thumbv7em-none-eabihf");
    std::process::exit(2);
}
