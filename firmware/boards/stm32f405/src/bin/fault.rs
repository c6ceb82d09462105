//! Test image (STM32F405): drives both outputs, then waits for one byte on USART1: 'p' panics,
//! 'f' executes an undefined instruction (HardFault), 'i' raises an interrupt that has no handler
//! (`DefaultHandler`). The board's handlers must leave both
//! outputs at zero; the test reads them back through the QEMU monitor.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
mod rt {
    use cortex_m_rt::entry;
    use fip_board_stm32f405::{clocks, link, outputs};
    use stm32f4::stm32f405 as pac;

    #[entry]
    fn main() -> ! {
        let Some(dp) = pac::Peripherals::take() else {
            panic!("peripherals taken twice");
        };
        clocks::setup(&dp.RCC, &dp.FLASH, &dp.PWR);
        let mut out = outputs::Outputs::new(dp.TIM3, dp.TIM4, &dp.GPIOA, &dp.GPIOB);
        let mut link = link::Link::new(dp.USART1, &dp.GPIOB);
        out.set(5.0, -0.5);
        #[cfg(feature = "semihosting")]
        cortex_m_semihosting::hprintln!("fip-stm32f405-fault: outputs driven; waiting");
        link.write_all(b"ready\n");
        loop {
            match link.read() {
                Some(Ok(b'p')) => {
                    let zero = core::hint::black_box(0u32);
                    let _ = core::hint::black_box(1u32 / zero);
                    panic!("division by zero did not trap");
                }
                Some(Ok(b'f')) => cortex_m::asm::udf(),
                Some(Ok(b'i')) => {
                    // An interrupt nothing binds: it lands in DefaultHandler.
                    // SAFETY: unmasking an interrupt whose handler is DefaultHandler.
                    unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::EXTI0) };
                    cortex_m::peripheral::NVIC::pend(pac::Interrupt::EXTI0);
                }
                _ => {}
            }
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("fip-stm32f405-fault is an STM32F405 test image: build it for thumbv7em-none-eabihf");
    std::process::exit(2);
}
