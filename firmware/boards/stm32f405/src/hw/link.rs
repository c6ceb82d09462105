//! USART1, the link: receive by interrupt (RXNE, one byte per interrupt), transmit by polling
//! TXE (QEMU completes a DR write at once and has no TXE interrupt; a real board at 2 Mbaud
//! would hand the frame to DMA2 stream 7 instead of spinning 0.3 ms in the timer task).

use crate::pins;
use stm32f4::stm32f405 as pac;

/// Line rate (baud): 84 MHz APB2 / 16 / 2.625 (BRR 42) = 2,000,000 exactly.
pub const BAUD: u32 = 2_000_000;
const BRR_2MBAUD_AT_84MHZ: u16 = 42;

/// The link USART, owned.
pub struct Link {
    usart: pac::USART1,
}

impl Link {
    /// Sets 2 Mbaud 8N1 and enables TX, RX and the RXNE interrupt (pins [`pins::LINK_TX`] and
    /// [`pins::LINK_RX`], PB6/PB7 AF7, on silicon; QEMU does not model the GPIO mux).
    pub fn new(usart: pac::USART1, gpiob: &pac::GPIOB) -> Self {
        let (tx, rx) = (pins::LINK_TX, pins::LINK_RX);
        // SAFETY (bits): the AF and mode fields of the two pins (both in AFRL: pins 6, 7).
        gpiob.afrl().modify(|r, w| unsafe {
            w.bits(pins::with_af(
                pins::with_af(r.bits(), tx.pin, tx.af_field()),
                rx.pin,
                rx.af_field(),
            ))
        });
        gpiob.moder().modify(|r, w| unsafe {
            w.bits(pins::with_mode(
                pins::with_mode(r.bits(), tx.pin, pins::MODE_ALTERNATE),
                rx.pin,
                pins::MODE_ALTERNATE,
            ))
        });
        usart
            .brr()
            .write(|w| unsafe { w.bits(BRR_2MBAUD_AT_84MHZ) });
        usart.cr1().write(|w| {
            w.ue().set_bit();
            w.te().set_bit();
            w.re().set_bit();
            w.rxneie().set_bit()
        });
        Self { usart }
    }

    /// A received byte, if one is waiting (clears an overrun as a side effect: reading SR then
    /// DR); `Err(())` when the receiver overran (a byte was lost).
    pub fn read(&mut self) -> Option<Result<u8, ()>> {
        let sr = self.usart.sr().read();
        if sr.rxne().bit_is_set() {
            let b = self.usart.dr().read().dr().bits() as u8;
            return Some(if sr.ore().bit_is_set() {
                Err(())
            } else {
                Ok(b)
            });
        }
        if sr.ore().bit_is_set() {
            let _ = self.usart.dr().read();
            return Some(Err(()));
        }
        None
    }

    /// Sends `bytes`, polling TXE.
    pub fn write_all(&mut self, bytes: &[u8]) {
        for &b in bytes {
            while self.usart.sr().read().txe().bit_is_clear() {}
            self.usart.dr().write(|w| w.dr().set(b as u16));
        }
    }
}

/// The transmit half, usable from the timer task while the receive interrupt owns [`Link`]:
/// TX touches only DR (write) and SR.TXE (read), RX reads SR and DR, so they do not interfere.
pub struct LinkTx {
    _private: (),
}

impl LinkTx {
    /// The transmit half. Call once, after [`Link::new`].
    pub fn new() -> Self {
        Self { _private: () }
    }

    /// Sends `bytes`, polling TXE.
    pub fn write_all(&mut self, bytes: &[u8]) {
        // SAFETY: USART1's register block at its fixed address; writes to DR send a byte and
        // do not disturb the receiver (see the type's doc).
        let usart = unsafe { &*pac::USART1::ptr() };
        for &b in bytes {
            while usart.sr().read().txe().bit_is_clear() {}
            usart.dr().write(|w| w.dr().set(b as u16));
        }
    }
}

impl Default for LinkTx {
    fn default() -> Self {
        Self::new()
    }
}
