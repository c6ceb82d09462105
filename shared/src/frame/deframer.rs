//! The receiving end of the byte stream: [`Deframer`] collects bytes up to each closing zero
//! and hands the frame to [`super::decode`]. Fixed buffer, no allocation.

use super::{decode, FrameError, Message, MAX_FRAME};

/// Collects bytes into frames: feed every received byte to [`Deframer::push`].
#[derive(Clone, Debug)]
pub struct Deframer {
    buf: [u8; MAX_FRAME],
    len: usize,
    overflow: bool,
}

impl Default for Deframer {
    fn default() -> Self {
        Self::new()
    }
}

impl Deframer {
    /// An empty deframer.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            overflow: false,
        }
    }

    /// Takes one byte; at a frame's closing zero returns the decoded message or why the frame
    /// was refused. Zeros with nothing before them (idle line) return `None`.
    pub fn push(&mut self, byte: u8) -> Option<Result<Message, FrameError>> {
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => self.overflow = true,
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.len = 0;
        self.overflow = false;
        if overflow {
            return Some(Err(FrameError::TooLong));
        }
        if len == 0 {
            return None;
        }
        Some(decode(self.buf.get_mut(..len).unwrap_or(&mut [])))
    }
}
