//! Test image (STM32F405): drives both outputs, then waits for one byte on USART1: 'p' panics,
//! 'f' executes an undefined instruction (HardFault), 'i' raises an interrupt that has no handler
//! (`DefaultHandler`), 's' recurses until the stack overflows (off the bottom of RAM, where
//! flip-link put the stack: a HardFault). The board's handlers must leave both
//! outputs at zero; the test reads them back through the QEMU monitor.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
mod rt {
    use cortex_m_rt::entry;
    use fip_board_stm32f405::{clocks, gpio, link, outputs};
    use stm32f4::stm32f405 as pac;

    /// A word in .data that only a stack overflowing into the statics would change: the test
    /// reads it back (by its symbol) after the overflow.
    #[unsafe(no_mangle)]
    #[used]
    static FAULT_CANARY: core::sync::atomic::AtomicU32 =
        core::sync::atomic::AtomicU32::new(0x5AFE_C0DE);

    #[entry]
    fn main() -> ! {
        let Some(mut dp) = pac::Peripherals::take() else {
            panic!("peripherals taken twice");
        };
        clocks::setup(&dp.RCC, &dp.FLASH, &dp.PWR);
        let pins = gpio::Pins::take(dp.GPIOA, dp.GPIOB, dp.GPIOC, &mut dp.RCC);
        let mut out = outputs::Outputs::new(dp.TIM3, dp.TIM4, pins.outputs);
        let mut link = link::Link::new(dp.USART1, pins.link);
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
                Some(Ok(b's')) => {
                    let _ = core::hint::black_box(super::deeper(0));
                }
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

/// Recursion that never ends: 64 words of stack a level, kept by `black_box`.
#[cfg(target_os = "none")]
#[allow(unconditional_recursion)]
fn deeper(depth: u32) -> u32 {
    let frame = core::hint::black_box([depth; 64]);
    deeper(frame[1].wrapping_add(1)).wrapping_add(frame[63])
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("fip-stm32f405-fault is an STM32F405 test image: build it for thumbv7em-none-eabihf");
    std::process::exit(2);
}
