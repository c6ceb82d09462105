//! USART1, the link: receive by interrupt (RXNE, one byte per interrupt); transmit by DMA on
//! silicon, by polling TXE under QEMU.
//!
//! Silicon: the frames a task invocation sends are gathered in one of two static buffers
//! ([`TX_BATCH`] bytes) and handed to DMA2 stream 7 (channel 4, USART1_TX) in one transfer at
//! [`LinkTx::flush`], the end of the invocation; the next invocation fills the other buffer.
//! The control task does not wait on the line (a command is 0.3 ms at 2 Mbaud) unless a batch
//! is ready while the previous one is still going out. QEMU models no DMA for the USART (and
//! completes a DR write at once, with no TXE interrupt), so the `qemu` build writes DR directly.

use super::gpio::LinkPins;
use stm32f4::stm32f405 as pac;

/// Line rate (baud): 84 MHz APB2 / 16 / 2.625 (BRR 42) = 2,000,000 exactly.
pub const BAUD: u32 = 2_000_000;
const BRR_2MBAUD_AT_84MHZ: u16 = 42;

/// The link USART, owned.
pub struct Link {
    usart: pac::USART1,
    /// Held: the pins stay in their alternate function while the link lives.
    _pins: LinkPins,
}

impl Link {
    /// Sets 2 Mbaud 8N1 and enables TX, RX and the RXNE interrupt, on the pins `pins`
    /// ([`crate::pins::LINK_TX`] and [`crate::pins::LINK_RX`], PB6/PB7 AF7, their modes set by
    /// [`super::gpio::Pins::take`]; QEMU does not model the GPIO mux).
    pub fn new(usart: pac::USART1, pins: LinkPins) -> Self {
        usart
            .brr()
            .write(|w| unsafe { w.bits(BRR_2MBAUD_AT_84MHZ) });
        usart.cr1().write(|w| {
            w.ue().set_bit();
            w.te().set_bit();
            w.re().set_bit();
            w.rxneie().set_bit()
        });
        Self { usart, _pins: pins }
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

/// Bytes one DMA transfer carries: what one task invocation sends (a period's status, reading
/// and command: 185 B with framing), with room.
pub const TX_BATCH: usize = 512;

/// Bytes of each transmit buffer: [`TX_BATCH`] on silicon, none under QEMU (no DMA there).
pub const TX_BUFFER_BYTES: usize = if cfg!(feature = "qemu") { 0 } else { TX_BATCH };

/// The two transmit buffers (static: the DMA reads them after the call that filled one ends).
pub type TxBuffers = [[u8; TX_BUFFER_BYTES]; 2];

/// Polls of a transfer still going out before the next batch is dropped instead (about 6
/// cycles a poll: 2 ms at 168 MHz, a full batch's time on the line four times over).
#[cfg(not(feature = "qemu"))]
const DMA_BUSY_POLLS: u32 = 56_000;

/// The transmit half, usable from the timer task while the receive interrupt owns [`Link`]:
/// TX touches only DR (written by the DMA or by polling) and SR.TXE, RX reads SR and DR, so
/// they do not interfere.
pub struct LinkTx {
    #[cfg(not(feature = "qemu"))]
    dma: pac::DMA2,
    #[cfg(not(feature = "qemu"))]
    bufs: &'static mut TxBuffers,
    #[cfg(not(feature = "qemu"))]
    active: usize,
    #[cfg(not(feature = "qemu"))]
    len: usize,
    /// Frames in the batch being gathered.
    #[cfg(not(feature = "qemu"))]
    batch_frames: u32,
    /// Frames dropped since start: one that did not fit a batch, or each frame of a batch whose
    /// buffer the DMA still read.
    dropped: u32,
}

impl LinkTx {
    /// The transmit half over `dma` (DMA2 stream 7) and `bufs`. Call once, after [`Link::new`].
    pub fn new(dma: pac::DMA2, bufs: &'static mut TxBuffers, rcc: &pac::RCC) -> Self {
        #[cfg(feature = "qemu")]
        {
            let _ = (dma, bufs, rcc);
            Self { dropped: 0 }
        }
        #[cfg(not(feature = "qemu"))]
        {
            rcc.ahb1enr().modify(|_, w| w.dma2en().set_bit());
            // SAFETY: USART1's register block; DMAT lets the USART request the DMA at TXE.
            let usart = unsafe { &*pac::USART1::ptr() };
            usart.cr3().modify(|_, w| w.dmat().set_bit());
            let st = dma.st(7);
            // SAFETY (bits): the peripheral address, USART1's DR.
            st.par()
                .write(|w| unsafe { w.pa().bits(usart.dr().as_ptr() as u32) });
            st.cr().write(|w| {
                w.chsel().set(4);
                w.dir().memory_to_peripheral();
                w.minc().set_bit();
                w.psize().bits8();
                w.msize().bits8();
                w.pl().high()
            });
            Self {
                dma,
                bufs,
                active: 0,
                len: 0,
                batch_frames: 0,
                dropped: 0,
            }
        }
    }

    /// Frames dropped since start (one that did not fit a batch, or a batch's frames whose line
    /// did not drain).
    pub fn dropped(&self) -> u32 {
        self.dropped
    }

    /// Sends `bytes` (one frame): queued for the next [`LinkTx::flush`] on silicon, written at
    /// once under QEMU.
    pub fn write_all(&mut self, bytes: &[u8]) {
        #[cfg(feature = "qemu")]
        {
            // SAFETY: USART1's register block at its fixed address; writes to DR send a byte
            // and do not disturb the receiver (see the type's doc).
            let usart = unsafe { &*pac::USART1::ptr() };
            for &b in bytes {
                while usart.sr().read().txe().bit_is_clear() {}
                usart.dr().write(|w| w.dr().set(b as u16));
            }
        }
        #[cfg(not(feature = "qemu"))]
        {
            if self.len + bytes.len() > TX_BATCH {
                self.flush();
            }
            match self.bufs[self.active & 1].get_mut(self.len..self.len + bytes.len()) {
                Some(dst) => {
                    dst.copy_from_slice(bytes);
                    self.len += bytes.len();
                    self.batch_frames += 1;
                }
                None => self.dropped = self.dropped.wrapping_add(1),
            }
        }
    }

    /// Hands the bytes gathered since the last flush to the DMA (silicon; nothing to do under
    /// QEMU). Waits, bounded, for the transfer before it to end: its buffer is the other one.
    pub fn flush(&mut self) {
        #[cfg(not(feature = "qemu"))]
        {
            if self.len == 0 {
                return;
            }
            let st = self.dma.st(7);
            let mut polls = 0;
            while st.cr().read().en().bit_is_set() {
                polls += 1;
                if polls >= DMA_BUSY_POLLS {
                    self.dropped = self.dropped.wrapping_add(self.batch_frames);
                    self.len = 0;
                    self.batch_frames = 0;
                    return;
                }
            }
            // The stream's flags must be clear before it is enabled again.
            self.dma.hifcr().write(|w| {
                w.ctcif7().set_bit();
                w.chtif7().set_bit();
                w.cteif7().set_bit();
                w.cdmeif7().set_bit();
                w.cfeif7().set_bit()
            });
            let buf = &self.bufs[self.active & 1];
            // SAFETY (bits): the memory address of a static buffer, which stays untouched until
            // the transfer ended (the next batch fills the other one, and the one after waits
            // above for this transfer's end).
            st.m0ar()
                .write(|w| unsafe { w.m0a().bits(buf.as_ptr() as u32) });
            st.ndtr().write(|w| w.ndt().set(self.len as u16));
            st.cr().modify(|_, w| w.en().set_bit());
            self.active ^= 1;
            self.len = 0;
            self.batch_frames = 0;
        }
    }
}
