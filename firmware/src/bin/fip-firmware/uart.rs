//! Polled driver of the CMSDK APB UART (ARM DDI0479C) as QEMU models it on mps2-an386.
//!
//! Registers: DATA 0x00 (one-byte RX and TX buffers), STATE 0x04 (bit 0 TX full, bit 1 RX full,
//! bits 2/3 TX/RX overrun, write 1 to clear), CTRL 0x08 (bit 0 TX enable, bit 1 RX enable, bit 3
//! RX interrupt enable), INTSTATUS/INTCLEAR 0x0C, BAUDDIV 0x10 (>= 16). QEMU sends a written
//! byte at once (no baud timing) and holds RX bytes back while the RX buffer is full, so no byte
//! is lost; the receiver sleeps in WFI until the RX interrupt is pending (PRIMASK stays set: no
//! handler runs, WFI still wakes).

use core::ptr::{read_volatile, write_volatile};

const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const INTCLEAR: usize = 0x0C;
const BAUDDIV: usize = 0x10;

const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;
const STATE_OVERRUNS: u32 = 0b1100;
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_RX_EN: u32 = 1 << 1;
const CTRL_RX_INTEN: u32 = 1 << 3;
const INT_RX: u32 = 1 << 1;

/// APB clock of the UARTs on mps2-an386 (Hz).
const PCLK_HZ: u32 = 25_000_000;
/// Line rate set in BAUDDIV (QEMU does not time the line; a board would).
pub const BAUD: u32 = 115_200;

/// NVIC set-enable and clear-pending registers for IRQs 0..31.
const NVIC_ISER0: *mut u32 = 0xE000_E100 as *mut u32;
const NVIC_ICPR0: *mut u32 = 0xE000_E280 as *mut u32;

/// One UART at `base`.
pub struct Uart {
    base: usize,
    rx_irq: Option<u32>,
}

impl Uart {
    /// UART0 (the link): TX and RX, waking on its RX interrupt (IRQ 0).
    pub const fn link() -> Uart {
        Uart::at(0x4000_4000, Some(0))
    }

    /// UART1 (defmt log): TX only.
    pub const fn log() -> Uart {
        Uart::at(0x4000_5000, None)
    }

    /// The UART at `base`, not yet set up; `rx_irq` is its RX interrupt if it receives. Private:
    /// every register access below trusts `base` to be a CMSDK UART of this board, so only the
    /// two fixed instances above exist.
    const fn at(base: usize, rx_irq: Option<u32>) -> Self {
        Self { base, rx_irq }
    }

    /// Sets the baud divisor and enables TX, and RX with its wake-up interrupt if it receives.
    pub fn init(&self) {
        self.write(BAUDDIV, PCLK_HZ / BAUD);
        let mut ctrl = CTRL_TX_EN;
        if let Some(irq) = self.rx_irq {
            ctrl |= CTRL_RX_EN | CTRL_RX_INTEN;
            // SAFETY: a write-1-to-enable register of the NVIC; only this IRQ's bit is set.
            unsafe { write_volatile(NVIC_ISER0, 1 << irq) };
        }
        self.write(CTRL, ctrl);
    }

    fn read(&self, off: usize) -> u32 {
        // SAFETY: a register of the UART at `base` (a fixed MMIO address of the board).
        unsafe { read_volatile((self.base + off) as *const u32) }
    }

    fn write(&self, off: usize, v: u32) {
        // SAFETY: as in `read`.
        unsafe { write_volatile((self.base + off) as *mut u32, v) }
    }

    /// Sends one byte, waiting while the TX buffer is full.
    pub fn put(&self, b: u8) {
        while self.read(STATE) & STATE_TX_FULL != 0 {}
        self.write(DATA, b as u32);
    }

    /// Sends all of `bytes`.
    pub fn put_all(&self, bytes: &[u8]) {
        for &b in bytes {
            self.put(b);
        }
    }

    /// The next received byte, sleeping until one arrives.
    pub fn get(&self) -> u8 {
        loop {
            if self.read(STATE) & STATE_RX_FULL != 0 {
                return self.read(DATA) as u8;
            }
            if let Some(irq) = self.rx_irq {
                // Clear the source, then the NVIC's pending bit, then look again before
                // sleeping: a byte arriving after the look pends the IRQ and WFI returns.
                self.write(INTCLEAR, INT_RX);
                // SAFETY: write-1-to-clear register of the NVIC; only this IRQ's bit.
                unsafe { write_volatile(NVIC_ICPR0, 1 << irq) };
                if self.read(STATE) & STATE_RX_FULL == 0 {
                    cortex_m::asm::wfi();
                }
            }
        }
    }

    /// Overrun bits seen since the last call (cleared); QEMU's model never sets RX overrun.
    pub fn take_overruns(&self) -> u32 {
        let s = self.read(STATE) & STATE_OVERRUNS;
        self.write(STATE, s);
        s
    }
}
