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

/// Polls of HSERDY before falling back to HSI: at 3 to 6 cycles a poll on the 16 MHz HSI the
/// core starts on, 7.5 to 15 ms, past the crystal's start-up time (2 ms typical on an F405)
/// and inside the watchdog's 56 ms.
pub const HSE_READY_POLLS: u32 = 40_000;

/// Enables the timers' and the USART's clocks (harmless in QEMU; the GPIO ports' are enabled
/// where they are split, `gpio::Pins::take`) and, on silicon, sets the PLL.
/// Returns the clock source (a code of `fip_shared::frame::clock_source`) for the `Hello`.
pub fn setup(rcc: &pac::RCC, flash: &pac::FLASH, pwr: &pac::PWR) -> u32 {
    #[cfg(not(feature = "qemu"))]
    let source = pll_168mhz(rcc, flash, pwr);
    #[cfg(feature = "qemu")]
    let source = {
        let _ = (flash, pwr);
        fip_shared::frame::clock_source::RESET_CLOCK
    };
    rcc.apb1enr().modify(|_, w| {
        w.tim2en().set_bit();
        w.tim3en().set_bit();
        w.tim4en().set_bit();
        w.tim5en().set_bit()
    });
    rcc.apb2enr().modify(|_, w| w.usart1en().set_bit());
    source
}

/// HSE and the PLL: 8 MHz / M 8 x N 336 / P 2 = 168 MHz (Q 7: 48 MHz). A crystal that is not
/// ready after [`HSE_READY_POLLS`] polls is switched off again and the PLL runs from HSI
/// (16 MHz / M 16: the same 168 MHz, about 1 % accurate instead of 50 ppm); the `Hello` says
/// which. The PLL-lock, wait-state and switch waits that follow have no bound of their own:
/// the watchdog is armed before this runs, so a PLL that never locks ends in its reset.
#[cfg(not(feature = "qemu"))]
fn pll_168mhz(rcc: &pac::RCC, flash: &pac::FLASH, pwr: &pac::PWR) -> u32 {
    use fip_shared::frame::clock_source;
    rcc.apb1enr().modify(|_, w| w.pwren().set_bit());
    // Voltage scale 1 (needed above 144 MHz).
    pwr.cr().modify(|_, w| w.vos().set_bit());
    rcc.cr().modify(|_, w| w.hseon().set_bit());
    let hse_ok = (0..HSE_READY_POLLS).any(|_| rcc.cr().read().hserdy().bit_is_set());
    if !hse_ok {
        rcc.cr().modify(|_, w| w.hseon().clear_bit());
    }
    // The PLL input divided down to 1 MHz: HSE / 8, or HSI / 16.
    let (pllm, source) = if hse_ok {
        ((HSE_HZ / 1_000_000) as u8, clock_source::HSE_PLL)
    } else {
        (16, clock_source::HSI_PLL_FALLBACK)
    };
    // SAFETY (bits): M, N and Q are plain numeric fields in the PAC; these values are inside
    // each field's documented range (RM0090 6.3.2: M 2-63, N 50-432, Q 2-15).
    rcc.pllcfgr().write(|w| unsafe {
        w.pllm().bits(pllm).plln().bits(336).pllq().bits(7);
        w.pllp().div2().pllsrc().bit(hse_ok) // HSE, else HSI
    });
    rcc.cr().modify(|_, w| w.pllon().set_bit());
    while rcc.cr().read().pllrdy().bit_is_clear() {}
    // 5 wait states at 168 MHz and 3.3 V (RM0090 table 10), prefetch and both caches.
    flash.acr().write(|w| {
        w.latency().ws5();
        w.prften().set_bit().icen().set_bit().dcen().set_bit()
    });
    while !flash.acr().read().latency().is_ws5() {}
    rcc.cfgr()
        .modify(|_, w| w.hpre().div1().ppre1().div4().ppre2().div2());
    rcc.cfgr().modify(|_, w| w.sw().pll());
    while !rcc.cfgr().read().sws().is_pll() {}
    source
}

/// Why the board started (bits of `fip_shared::frame::reset_cause`), from RCC_CSR's flags,
/// which are then cleared (RMVF) so that the next start reports its own cause. QEMU does not
/// model them: 0 there.
pub fn take_reset_cause(rcc: &pac::RCC) -> u32 {
    use fip_shared::frame::reset_cause as rc;
    let csr = rcc.csr().read();
    let mut bits = 0;
    for (set, bit) in [
        (csr.porrstf().bit_is_set(), rc::POWER_ON),
        (csr.padrstf().bit_is_set(), rc::PIN),
        (csr.sftrstf().bit_is_set(), rc::SOFTWARE),
        (csr.wdgrstf().bit_is_set(), rc::WATCHDOG),
        (csr.wwdgrstf().bit_is_set(), rc::WINDOW_WATCHDOG),
        (csr.lpwrrstf().bit_is_set(), rc::LOW_POWER),
        (csr.borrstf().bit_is_set(), rc::BROWN_OUT),
    ] {
        if set {
            bits |= bit;
        }
    }
    rcc.csr().modify(|_, w| w.rmvf().set_bit());
    bits
}
