//! A deliberately failing image: it panics at start-up, so a test can show that a panic on the
//! target ends the QEMU run with a failure status. On the host it is a stub.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
#[path = "common/halt.rs"]
mod halt;

#[cfg(target_os = "none")]
mod rt {
    use super::halt::{exit, fail};
    use cortex_m_rt::entry;
    use cortex_m_semihosting::{debug, hprintln};

    #[entry]
    fn main() -> ! {
        hprintln!("fip-panic: start");
        // Not const-foldable: the panic happens at run time, in the image's panic path.
        let divisor = core::hint::black_box(0u32);
        let q = 1u32
            .checked_div(divisor)
            .expect("division by zero on the target");
        hprintln!("fip-panic: unreachable {}", q);
        exit(debug::EXIT_SUCCESS)
    }

    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo) -> ! {
        fail(format_args!("fip-panic: panic: {}", info))
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("fip-panic is a Cortex-M4F test image: build it for thumbv7em-none-eabihf");
    std::process::exit(2);
}
