//! The independent watchdog: 32 kHz LSI / 32 = 1 kHz, reload 50: a reset 50 ms after the last
//! feed, frozen while a debugger halts the core (DBGMCU_APB1_FZ.DBG_IWDG_STOP, so that stepping
//! through the firmware does not reset it). Armed first thing at start, before the clock
//! set-up; fed only by a control tick that completed its period (`main.rs`): a hung tick, an
//! interrupt that spins above it, or a fatal handler's endless loop resets the board, whose
//! outputs come up at zero. QEMU's netduinoplus2 does not model the IWDG (the
//! writes are ignored): compiled and armed in both images, effective on silicon only.

use stm32f4::stm32f405 as pac;

/// Watchdog timeout (ms).
pub const TIMEOUT_MS: u16 = 50;

/// The armed watchdog.
pub struct Watchdog {
    iwdg: pac::IWDG,
}

impl Watchdog {
    /// Arms it (cannot be stopped again until reset), frozen in debug halt.
    pub fn arm(iwdg: pac::IWDG, dbgmcu: &pac::DBGMCU) -> Self {
        dbgmcu.apb1_fz().modify(|_, w| w.dbg_iwdg_stop().set_bit());
        iwdg.kr().write(|w| w.key().unlock());
        iwdg.pr().write(|w| w.pr().divide_by32());
        // SAFETY (bits): a 12-bit reload value.
        iwdg.rlr().write(|w| unsafe { w.rl().bits(TIMEOUT_MS) });
        iwdg.kr().write(|w| w.key().start());
        Self { iwdg }
    }

    /// Restarts the countdown.
    pub fn feed(&mut self) {
        self.iwdg.kr().write(|w| w.key().feed());
    }
}
