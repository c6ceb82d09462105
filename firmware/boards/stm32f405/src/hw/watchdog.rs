//! The independent watchdog, through `stm32f4xx-hal`'s `IndependentWatchdog`: asked for
//! [`TIMEOUT_MS`], which the HAL sets as LSI (32 kHz) / 256 with reload 6, a reset
//! [`EFFECTIVE_TIMEOUT_MS`] after the last feed; frozen while a debugger halts the core
//! (DBGMCU_APB1_FZ.DBG_IWDG_STOP, so that stepping through the firmware does not reset it).
//! Armed first thing at start, before the clock set-up; fed only by a control tick that
//! completed its period (`main.rs`): a hung tick, an interrupt that spins above it, or a fatal
//! handler's endless loop resets the board, whose outputs come up at zero. QEMU's
//! netduinoplus2 does not model the IWDG (the writes are ignored): compiled and armed in both
//! images, effective on silicon only.

use stm32f4::stm32f405 as pac;
use stm32f4xx_hal::prelude::_fugit_ExtU32;
use stm32f4xx_hal::watchdog::IndependentWatchdog;

/// The timeout asked of the HAL (ms).
pub const TIMEOUT_MS: u32 = 50;

/// The timeout it sets (ms): its prescaler for 50 ms is /256 (8 ms a reload count at the LSI's
/// nominal 32 kHz) and its reload 50 x 4095 / 32,768 = 6, so (6 + 1) x 8 ms. The LSI itself is
/// 17-47 kHz (the data sheet's range), so 38-105 ms on a given part.
pub const EFFECTIVE_TIMEOUT_MS: u32 = 56;

/// At most this many polls of the prescaler and reload updates after the start (they take 5
/// LSI periods, 0.3 ms at the LSI's slowest 17 kHz, about 1,200 polls at the 16 MHz the core
/// starts on).
pub const UPDATE_POLLS: u32 = 10_000;

/// The armed watchdog.
pub struct Watchdog {
    iwdg: IndependentWatchdog,
}

impl Watchdog {
    /// Arms it (cannot be stopped again until reset), frozen in debug halt, and loads its
    /// reload value at once: started, the counter runs from its reset value 0xFFF (RM0090's
    /// IWDG functional description: 33 s at /256), not from the reload, until the first feed; so the first feed
    /// follows as soon as the new prescaler and reload have taken effect (waited for at most
    /// [`UPDATE_POLLS`] polls), and the clock set-up after this runs under the 56 ms.
    pub fn arm(iwdg: pac::IWDG, dbgmcu: &pac::DBGMCU) -> Self {
        let mut iwdg = IndependentWatchdog::new(iwdg);
        iwdg.stop_on_debug(dbgmcu, true);
        iwdg.start(TIMEOUT_MS.millis());
        // SAFETY: reads of the status register only (the HAL owns the writes).
        let sr = unsafe { &*pac::IWDG::ptr() }.sr();
        let _ = (0..UPDATE_POLLS).any(|_| {
            let r = sr.read();
            r.pvu().bit_is_clear() && r.rvu().bit_is_clear()
        });
        iwdg.feed();
        Self { iwdg }
    }

    /// Restarts the countdown.
    pub fn feed(&mut self) {
        self.iwdg.feed();
    }
}
