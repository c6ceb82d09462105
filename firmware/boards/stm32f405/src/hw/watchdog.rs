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

/// The armed watchdog.
pub struct Watchdog {
    iwdg: IndependentWatchdog,
}

impl Watchdog {
    /// Arms it (cannot be stopped again until reset), frozen in debug halt.
    pub fn arm(iwdg: pac::IWDG, dbgmcu: &pac::DBGMCU) -> Self {
        let mut iwdg = IndependentWatchdog::new(iwdg);
        iwdg.stop_on_debug(dbgmcu, true);
        iwdg.start(TIMEOUT_MS.millis());
        Self { iwdg }
    }

    /// Restarts the countdown.
    pub fn feed(&mut self) {
        self.iwdg.feed();
    }
}
