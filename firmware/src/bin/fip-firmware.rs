//! The Cortex-M4F application (thumbv7em-none-eabihf, QEMU mps2-an386).
//! On the host this file builds to a stub that says how to build the real image.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
mod app {
    use cortex_m_rt::{entry, exception, ExceptionFrame};
    use cortex_m_semihosting::{debug, hprintln};
    use fip_firmware::{Controller, ControllerMode, SensorSample};

    #[entry]
    fn main() -> ! {
        hprintln!("fip-firmware: start");
        let mut c = Controller::new(ControllerMode::Coordinated);
        let cmd = c.step(&SensorSample::default());
        hprintln!("fip-firmware: step seq={} u1={}", cmd.seq, cmd.u1_v);
        debug::exit(debug::EXIT_SUCCESS);
        loop {}
    }

    #[exception]
    unsafe fn HardFault(_ef: &ExceptionFrame) -> ! {
        hprintln!("fip-firmware: HardFault");
        debug::exit(debug::EXIT_FAILURE);
        loop {}
    }

    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo) -> ! {
        hprintln!("fip-firmware: panic: {}", info);
        debug::exit(debug::EXIT_FAILURE);
        loop {}
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("fip-firmware is the Cortex-M4F image: build it for thumbv7em-none-eabihf");
    std::process::exit(2);
}
