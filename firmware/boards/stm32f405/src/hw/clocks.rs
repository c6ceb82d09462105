//! Clock tree. Silicon: HSE -> PLL -> 168 MHz SYSCLK, AHB 168 MHz, APB1 42 MHz (timers
//! 84 MHz), APB2 84 MHz, flash 5 wait states with prefetch and caches. QEMU (`qemu`): RCC and
//! the flash interface are not modelled, so nothing is set (the emulated timers run at 1 GHz).

use stm32f4::stm32f405 as pac;

/// The board's crystal (Hz): 8 MHz on Olimex STM32-H405 and most F4 boards (25 MHz on a
/// Netduino Plus 2: set PLLM to 25 there).
pub const HSE_HZ: u32 = 8_000_000;
/// Core clock after set-up (Hz).
pub const SYSCLK_HZ: u32 = 168_000_000;
/// Clock of TIM2..TIM5 (Hz): APB1 x 2 on silicon, 1 GHz in QEMU.
#[cfg(not(feature = "qemu"))]
pub const TIMER_HZ: u32 = 84_000_000;
/// Clock of TIM2..TIM5 (Hz): APB1 x 2 on silicon, 1 GHz in QEMU.
#[cfg(feature = "qemu")]
pub const TIMER_HZ: u32 = 1_000_000_000;

/// Enables the peripheral clocks used here (harmless in QEMU) and, on silicon, sets the PLL.
pub fn setup(rcc: &pac::RCC, flash: &pac::FLASH, pwr: &pac::PWR) {
    #[cfg(not(feature = "qemu"))]
    pll_168mhz(rcc, flash, pwr);
    #[cfg(feature = "qemu")]
    let _ = (flash, pwr);
    rcc.apb1enr().modify(|_, w| {
        w.tim2en().set_bit();
        w.tim3en().set_bit();
        w.tim4en().set_bit();
        w.tim5en().set_bit()
    });
    rcc.apb2enr().modify(|_, w| w.usart1en().set_bit());
    rcc.ahb1enr()
        .modify(|_, w| w.gpioaen().set_bit().gpioben().set_bit());
}

/// HSE and the PLL: 8 MHz / M 8 x N 336 / P 2 = 168 MHz (Q 7: 48 MHz).
#[cfg(not(feature = "qemu"))]
fn pll_168mhz(rcc: &pac::RCC, flash: &pac::FLASH, pwr: &pac::PWR) {
    rcc.apb1enr().modify(|_, w| w.pwren().set_bit());
    // Voltage scale 1 (needed above 144 MHz).
    pwr.cr().modify(|_, w| w.vos().set_bit());
    rcc.cr().modify(|_, w| w.hseon().set_bit());
    while rcc.cr().read().hserdy().bit_is_clear() {}
    // SAFETY (bits): values inside each field's documented range (RM0090 6.3.2).
    rcc.pllcfgr().write(|w| unsafe {
        w.pllm()
            .bits((HSE_HZ / 1_000_000) as u8)
            .plln()
            .bits(336)
            .pllp()
            .bits(0b00) // /2
            .pllq()
            .bits(7)
            .pllsrc()
            .set_bit() // HSE
    });
    rcc.cr().modify(|_, w| w.pllon().set_bit());
    while rcc.cr().read().pllrdy().bit_is_clear() {}
    // SAFETY (bits): LATENCY 5 wait states at 168 MHz and 3.3 V (RM0090 table 10).
    flash.acr().write(|w| unsafe {
        w.latency()
            .bits(5)
            .prften()
            .set_bit()
            .icen()
            .set_bit()
            .dcen()
            .set_bit()
    });
    while flash.acr().read().latency().bits() != 5 {}
    // SAFETY (bits): AHB /1, APB1 /4 (0b101), APB2 /2 (0b100), SYSCLK from the PLL (0b10).
    rcc.cfgr()
        .modify(|_, w| unsafe { w.hpre().bits(0).ppre1().bits(0b101).ppre2().bits(0b100) });
    rcc.cfgr().modify(|_, w| unsafe { w.sw().bits(0b10) });
    while rcc.cfgr().read().sws().bits() != 0b10 {}
}
